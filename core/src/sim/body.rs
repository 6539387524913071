//! Bodies of the world: static fixtures, articulated parts (drawers, knobs) and free objects.

use glam::Vec3;
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::shape::SharedShape;

use super::pose::Pose;
use super::shape::Part;

/// A one-degree-of-freedom joint of an articulated body, expressed in the body's rest frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Joint {
    /// Slides along `axis` (unit, rest frame) by `q` metres.
    Prismatic {
        /// Unit axis in the rest frame.
        axis: Vec3,
    },
    /// Turns about `axis` (unit, rest frame) by `q` radians.
    Revolute {
        /// Unit axis in the rest frame.
        axis: Vec3,
    },
}

/// How a body may move.
#[derive(Clone, Debug, PartialEq)]
pub enum BodyKind {
    /// Never moves (table, cabinet carcass, stove base).
    Static,
    /// Moves only along its joint (drawer, knob).
    Articulated {
        /// The joint.
        joint: Joint,
        /// World pose at q = 0.
        rest: Pose,
        /// Current joint value.
        q: f32,
        /// Joint range (min, max).
        range: (f32, f32),
    },
    /// Rests on supports, can be grasped and pushed.
    Free,
}

/// A named box-shaped region attached to a body (LIBERO "sites": cook_region, top_side, ...).
#[derive(Clone, Debug, PartialEq)]
pub struct Site {
    /// Name, e.g. `top_side`.
    pub name: String,
    /// Pose in the body frame.
    pub local: Pose,
    /// Half-extents.
    pub half: Vec3,
}

/// A rigid body made of convex parts.
#[derive(Clone, Debug)]
pub struct Body {
    /// Unique name (`akita_black_bowl_1`, `wooden_cabinet_1_top`, ...).
    pub name: String,
    /// Its convex parts, in the body frame.
    pub parts: Vec<Part>,
    /// World pose.
    pub pose: Pose,
    /// Static, articulated or free.
    pub kind: BodyKind,
    /// Regions attached to the body.
    pub sites: Vec<Site>,
    /// Index of the body it rests on (free bodies, after settling).
    pub support: Option<usize>,
    /// parry shapes of the parts, with their local poses (cached, built from `parts`).
    colliders: Vec<(Pose, SharedShape)>,
    /// Local AABB of the whole body.
    local_aabb: Aabb,
}

impl Body {
    /// A body from its parts.
    pub fn new(name: impl Into<String>, parts: Vec<Part>, pose: Pose, kind: BodyKind) -> Body {
        let colliders: Vec<(Pose, SharedShape)> =
            parts.iter().map(|p| (p.local.mul(&p.shape.parry_local()), p.shape.to_parry())).collect();
        let mut local_aabb = Aabb::new_invalid();
        for (lp, s) in &colliders {
            local_aabb.merge(&s.compute_aabb(&lp.to_parry()));
        }
        Body { name: name.into(), parts, pose, kind, sites: Vec::new(), support: None, colliders, local_aabb }
    }

    /// Adds a site.
    pub fn with_site(mut self, name: &str, local: Pose, half: Vec3) -> Body {
        self.sites.push(Site { name: name.to_string(), local, half });
        self
    }

    /// The collision shapes with their local poses.
    pub fn colliders(&self) -> &[(Pose, SharedShape)] {
        &self.colliders
    }

    /// World-space AABB at pose `at`.
    pub fn aabb_at(&self, at: &Pose) -> Aabb {
        self.local_aabb.transform_by(&at.to_parry())
    }

    /// World-space AABB at the current pose.
    pub fn aabb(&self) -> Aabb {
        self.aabb_at(&self.pose)
    }

    /// Whether the body is free (movable object).
    pub fn is_free(&self) -> bool {
        matches!(self.kind, BodyKind::Free)
    }

    /// The joint value of an articulated body.
    pub fn joint_value(&self) -> Option<f32> {
        match &self.kind {
            BodyKind::Articulated { q, .. } => Some(*q),
            _ => None,
        }
    }

    /// Sets the joint value (clamped to its range) and updates the pose; returns the applied value.
    pub fn set_joint_value(&mut self, value: f32) -> Option<f32> {
        if let BodyKind::Articulated { joint, rest, q, range } = &mut self.kind {
            let v = value.clamp(range.0, range.1);
            *q = v;
            self.pose = match joint {
                Joint::Prismatic { axis } => Pose::new(rest.pos + rest.rot * (*axis * v), rest.rot),
                Joint::Revolute { axis } => {
                    Pose::new(rest.pos, (rest.rot * glam::Quat::from_axis_angle(*axis, v)).normalize())
                }
            };
            Some(v)
        } else {
            None
        }
    }

    /// World pose of a site.
    pub fn site_pose(&self, name: &str) -> Option<(Pose, Vec3)> {
        self.sites.iter().find(|s| s.name == name).map(|s| (self.pose.mul(&s.local), s.half))
    }
}
