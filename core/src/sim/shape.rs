//! Geometric primitives shared by the physics (parry3d) and the renderer.
//!
//! Conventions: cylinders have their axis along local +z (parry's along +y; [`Shape::to_parry`]
//! handles the difference).

use glam::Vec3;
use parry3d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use super::pose::Pose;

/// One convex primitive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A box with half-extents `half`.
    Cuboid {
        /// Half-extents (x, y, z), metres.
        half: Vec3,
    },
    /// A cylinder along local z.
    Cylinder {
        /// Half the height, metres.
        half_height: f32,
        /// Radius, metres.
        radius: f32,
    },
    /// A sphere.
    Ball {
        /// Radius, metres.
        radius: f32,
    },
    /// The convex hull of a point set (local frame).
    ConvexHull {
        /// The points, metres.
        points: Vec<Vec3>,
    },
}

impl Shape {
    /// A cuboid from full sizes.
    pub fn cuboid(sx: f32, sy: f32, sz: f32) -> Shape {
        Shape::Cuboid { half: Vec3::new(sx, sy, sz) * 0.5 }
    }

    /// A cylinder from diameter and height.
    pub fn cylinder(diameter: f32, height: f32) -> Shape {
        Shape::Cylinder { half_height: height * 0.5, radius: diameter * 0.5 }
    }

    /// The parry3d shape (cylinder axes rotated from z to parry's y by the caller via
    /// [`Shape::parry_local`]).
    pub fn to_parry(&self) -> SharedShape {
        match self {
            Shape::Cuboid { half } => SharedShape::cuboid(half.x, half.y, half.z),
            Shape::Cylinder { half_height, radius } => SharedShape::cylinder(*half_height, *radius),
            Shape::Ball { radius } => SharedShape::ball(*radius),
            Shape::ConvexHull { points } => {
                SharedShape::convex_hull(points).unwrap_or_else(|| SharedShape::ball(1e-3))
            }
        }
    }

    /// The extra local rotation that maps this shape's convention onto parry's.
    pub fn parry_local(&self) -> Pose {
        match self {
            Shape::Cylinder { .. } => {
                Pose::new(Vec3::ZERO, glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2))
            }
            _ => Pose::IDENTITY,
        }
    }
}

/// A shape placed in a body's frame, with a display colour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    /// The geometry.
    pub shape: Shape,
    /// Its pose in the owning body's frame.
    pub local: Pose,
    /// Linear RGB colour in [0,1].
    pub color: [f32; 3],
}

impl Part {
    /// A part at `local` with `color`.
    pub fn new(shape: Shape, local: Pose, color: [f32; 3]) -> Part {
        Part { shape, local, color }
    }
}
