//! The deterministic quasi-static world: `step(&mut self, action)` moves the hand by IK, pushes,
//! grasps, carries and drops objects, slides drawers and turns knobs. It does no I/O.

use glam::{Quat, Vec3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};

use super::action::{Action, POS_SCALE, ROT_SCALE};
use super::body::{Body, BodyKind, Joint};
use super::camera::Camera;
use super::collide;
use super::hand::{self, GRIPPER_OPEN, GRIPPER_SPEED};
use super::kinematics::{self, GRIPPER_TCP_OFFSET, IkSolver};
use super::pose::Pose;
use super::state::SimState;

mod grasp;
mod motion;
mod queries;
mod settle;

/// Penetration (metres) tolerated before a contact counts as interpenetration.
pub const PENETRATION_TOL: f32 = 1e-3;
/// Distance (metres) under which two bodies count as touching (predicates).
pub const CONTACT_DIST: f32 = 2e-3;
/// Largest fall per control step of a released object (metres).
pub const MAX_FALL: f32 = 0.05;
/// Height from which downward casts start (finds contacts that are exactly touching).
const LIFT_EPS: f32 = 2e-3;
/// Slip distance: a grasped handle farther than this from the TCP is released.
const SLIP_DIST: f32 = 0.03;

/// The TCP workspace box in the robot base frame (targets are clipped to it).
pub const WORKSPACE_MIN: Vec3 = Vec3::new(-0.2, -0.7, -0.25);
/// Upper corner of [`WORKSPACE_MIN`]'s box.
pub const WORKSPACE_MAX: Vec3 = Vec3::new(0.8, 0.7, 0.65);

#[derive(Clone, Copy, Debug, PartialEq)]
enum GraspKind {
    /// A free body rigidly attached: its pose in the TCP frame.
    Rigid(Pose),
    /// An articulated body held at a point (body frame).
    Handle(Vec3),
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Grasp {
    body: usize,
    kind: GraspKind,
}

/// What happened during one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Fraction (0..1) of the commanded hand motion executed before something was hit (1 =
    /// unobstructed); a blocked step then slides along the obstacle (`motion.rs`).
    pub motion_fraction: f32,
    /// IK residual position error after the step, metres.
    pub ik_pos_err: f32,
    /// Whether something is held after the step.
    pub grasping: bool,
    /// Index of the body that cut the motion short, if any.
    pub blocked_by: Option<usize>,
}

/// Static description of a world (everything that does not change while it runs).
#[derive(Clone, Debug)]
pub struct WorldSpec {
    /// The bodies, in their initial configuration.
    pub bodies: Vec<Body>,
    /// Robot base pose in the world.
    pub robot_base: Pose,
    /// Control rate, Hz (20 for LIBERO-like suites, 15 for kitchen).
    pub control_hz: f32,
    /// The fixed front camera.
    pub agentview: Camera,
}

/// A running world.
#[derive(Clone, Debug)]
pub struct World {
    bodies: Vec<Body>,
    robot_base: Pose,
    control_hz: f32,
    agentview: Camera,
    q: [f32; 7],
    gripper: f32,
    grasp: Option<Grasp>,
    step: u32,
    ik: IkSolver,
    hand_cache: Vec<(Pose, parry3d::shape::SharedShape)>,
    hand_cache_gap: f32,
    /// Bodies moved during the current step (only they, what rests on them and unsupported
    /// bodies need settling).
    moved: Vec<bool>,
}

impl World {
    /// A world from its spec, with the arm at `joints` and the gripper at `gripper` units.
    pub fn new(spec: WorldSpec, joints: [f32; 7], gripper: f32) -> World {
        let gripper = gripper.clamp(0.0, GRIPPER_OPEN);
        World {
            bodies: spec.bodies,
            robot_base: spec.robot_base,
            control_hz: spec.control_hz,
            agentview: spec.agentview,
            q: kinematics::clamp_to_limits(&joints),
            gripper,
            grasp: None,
            step: 0,
            ik: IkSolver::default(),
            hand_cache: hand::hand_colliders(hand::gap_of_units(gripper)),
            hand_cache_gap: hand::gap_of_units(gripper),
            moved: Vec::new(),
        }
    }

    /// Control rate, Hz.
    pub fn control_hz(&self) -> f32 {
        self.control_hz
    }

    /// Steps taken so far.
    pub fn step_count(&self) -> u32 {
        self.step
    }

    /// The bodies.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Index of the body called `name`.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// The body called `name`.
    pub fn body(&self, name: &str) -> Option<&Body> {
        self.bodies.iter().find(|b| b.name == name)
    }

    /// Joint angles, radians.
    pub fn joints(&self) -> [f32; 7] {
        self.q
    }

    /// Gripper position, xArm units (0 closed .. 850 open).
    pub fn gripper_units(&self) -> f32 {
        self.gripper
    }

    /// Finger gap, metres.
    pub fn gripper_gap(&self) -> f32 {
        hand::gap_of_units(self.gripper)
    }

    /// Robot base pose in the world.
    pub fn robot_base(&self) -> Pose {
        self.robot_base
    }

    /// The fixed front camera.
    pub fn agentview_camera(&self) -> Camera {
        self.agentview
    }

    /// The wrist camera (mounted behind the fingers, looking along the approach axis).
    pub fn wrist_camera(&self) -> Camera {
        let tcp = self.tcp_pose();
        Camera {
            eye: tcp.transform_point(Vec3::new(-0.09, 0.0, -0.09)),
            target: tcp.transform_point(Vec3::new(-0.05, 0.0, 0.15)),
            up: tcp.transform_vector(Vec3::new(-1.0, 0.0, 0.0)),
            fov_y_deg: 75.0,
            near: 0.01,
            far: 3.0,
        }
    }

    /// TCP (between the finger pads) pose in the world.
    pub fn tcp_pose(&self) -> Pose {
        self.robot_base.mul(&kinematics::tcp_pose(&self.q, GRIPPER_TCP_OFFSET))
    }

    /// Name of the held body, if any.
    pub fn grasped(&self) -> Option<&str> {
        self.grasp.map(|g| self.bodies[g.body].name.as_str())
    }

    /// Proprio (`docs/architecture.md` §4): TCP position (base frame, m), quaternion xyzw, finger
    /// positions (m).
    pub fn proprio(&self) -> [f32; 9] {
        let t = kinematics::tcp_pose(&self.q, GRIPPER_TCP_OFFSET);
        let half = self.gripper_gap() * 0.5;
        [t.pos.x, t.pos.y, t.pos.z, t.rot.x, t.rot.y, t.rot.z, t.rot.w, half, -half]
    }

    /// Whether bodies `a` and `b` touch (within [`CONTACT_DIST`]).
    pub fn in_contact(&self, a: usize, b: usize) -> bool {
        let (ba, bb) = (&self.bodies[a], &self.bodies[b]);
        collide::distance(ba.colliders(), &ba.pose, bb.colliders(), &bb.pose, CONTACT_DIST) < CONTACT_DIST
    }

    /// The full mutable state.
    pub fn state(&self) -> SimState {
        let mut objects = Vec::new();
        let mut articulations = Vec::new();
        for b in &self.bodies {
            match &b.kind {
                BodyKind::Free => objects.push((b.name.clone(), b.pose)),
                BodyKind::Articulated { q, .. } => articulations.push((b.name.clone(), *q)),
                BodyKind::Static => {}
            }
        }
        let grasped = self.grasp.map(|g| {
            let pose = match g.kind {
                GraspKind::Rigid(p) => p,
                GraspKind::Handle(p) => Pose::from_pos(p),
            };
            (self.bodies[g.body].name.clone(), pose)
        });
        SimState { joints: self.q, gripper: self.gripper, objects, articulations, grasped, step: self.step }
    }

    /// Restores a state produced by [`World::state`] on a world of the same task. Unknown names are
    /// ignored.
    pub fn set_state(&mut self, s: &SimState) {
        self.q = kinematics::clamp_to_limits(&s.joints);
        self.gripper = s.gripper.clamp(0.0, GRIPPER_OPEN);
        self.step = s.step;
        for (name, q) in &s.articulations {
            if let Some(i) = self.body_index(name) {
                self.bodies[i].set_joint_value(*q);
            }
        }
        for (name, pose) in &s.objects {
            if let Some(i) = self.body_index(name) {
                self.bodies[i].pose = *pose;
            }
        }
        self.grasp = s.grasped.as_ref().and_then(|(name, pose)| {
            let i = self.body_index(name)?;
            let kind =
                if self.bodies[i].is_free() { GraspKind::Rigid(*pose) } else { GraspKind::Handle(pose.pos) };
            Some(Grasp { body: i, kind })
        });
        self.recompute_supports();
    }

    /// Advances one control step.
    pub fn step(&mut self, action: &Action) -> StepInfo {
        let a = action.clamped();
        self.moved.clear();
        self.moved.resize(self.bodies.len(), false);
        let tcp_base = kinematics::tcp_pose(&self.q, GRIPPER_TCP_OFFSET);
        let d_pos = Vec3::new(a[0], a[1], a[2]) * POS_SCALE;
        let d_rot = Quat::from_scaled_axis(Vec3::new(a[3], a[4], a[5]) * ROT_SCALE);
        let target_pos = (tcp_base.pos + d_pos).clamp(WORKSPACE_MIN, WORKSPACE_MAX);
        let target = Pose::new(target_pos, (d_rot * tcp_base.rot).normalize());
        let ik = self.ik.solve(&self.q, &target, GRIPPER_TCP_OFFSET);
        let q_new = ik.q;

        // Largest collision-free fraction of the joint motion, then a slide along the obstacle.
        let old_tcp = self.tcp_pose();
        let motion = self.free_motion(&old_tcp, &q_new, target_pos);
        let (fraction, pushes, blocked_by) = (motion.fraction, motion.pushes, motion.blocked_by);
        let mut moved = motion.q != self.q;
        self.q = motion.q;
        let new_tcp = self.tcp_pose();
        for (i, d) in pushes {
            let p = self.bodies[i].pose;
            self.move_body(i, Pose::new(p.pos + d, p.rot));
            self.bodies[i].support = None;
        }
        self.update_grasped(&old_tcp, &new_tcp);
        moved |= self.update_gripper(a[6], &new_tcp);
        if moved || self.grasp.is_some() {
            self.settle(MAX_FALL);
        }
        self.step += 1;
        StepInfo {
            motion_fraction: fraction,
            ik_pos_err: (kinematics::tcp_pose(&self.q, GRIPPER_TCP_OFFSET).pos - target_pos).length(),
            grasping: self.grasp.is_some(),
            blocked_by,
        }
    }

    fn hand_colliders(&mut self) -> &[(Pose, parry3d::shape::SharedShape)] {
        let gap = self.gripper_gap();
        if (gap - self.hand_cache_gap).abs() > 1e-6 {
            self.hand_cache = hand::hand_colliders(gap);
            self.hand_cache_gap = gap;
        }
        &self.hand_cache
    }

    /// Whether the hand (and a rigidly held object) can move to joint configuration `q`; on success
    /// the horizontal pushes (body, displacement) it implies.
    fn motion_feasible(&mut self, old_tcp: &Pose, q: &[f32; 7]) -> Result<Vec<(usize, Vec3)>, usize> {
        let tcp = self.robot_base.mul(&kinematics::tcp_pose(q, GRIPPER_TCP_OFFSET));
        let hand = self.hand_colliders().to_vec();
        let held = self.grasp;
        let held_pose = match held {
            Some(Grasp { body, kind: GraspKind::Rigid(rel) }) => Some((body, tcp.mul(&rel))),
            _ => None,
        };
        let mut pushes = Vec::new();
        let push = Vec3::new(tcp.pos.x - old_tcp.pos.x, tcp.pos.y - old_tcp.pos.y, 0.0);
        let mut hand_box = Aabb::new_invalid();
        for (local, shape) in &hand {
            hand_box.merge(&shape.compute_aabb(&tcp.mul(local).to_parry()));
        }
        let held_box = held_pose.map(|(h, hp)| self.bodies[h].aabb_at(&hp));
        for (i, b) in self.bodies.iter().enumerate() {
            if held.map(|g| g.body) == Some(i) {
                continue;
            }
            if let Some((h, hp)) = held_pose {
                let hb = &self.bodies[h];
                if b.support != Some(h)
                    && held_box.is_some_and(|bx| bx.intersects(&b.aabb()))
                    && collide::intersects(hb.colliders(), &hp, b.colliders(), &b.pose, PENETRATION_TOL)
                {
                    return Err(i);
                }
            }
            if !hand_box.intersects(&b.aabb())
                || !collide::intersects(&hand, &tcp, b.colliders(), &b.pose, PENETRATION_TOL)
            {
                continue;
            }
            if !b.is_free() || push.length() < 1e-5 {
                return Err(i);
            }
            // Push the object horizontally by the hand's displacement (and a little more).
            let d = push * 1.05;
            let moved = Pose::new(b.pose.pos + d, b.pose.rot);
            if collide::intersects(&hand, &tcp, b.colliders(), &moved, PENETRATION_TOL) {
                return Err(i);
            }
            for (j, o) in self.bodies.iter().enumerate() {
                if j == i || o.support == Some(i) || held.map(|g| g.body) == Some(j) {
                    continue;
                }
                if collide::intersects(b.colliders(), &moved, o.colliders(), &o.pose, PENETRATION_TOL) {
                    return Err(j);
                }
            }
            pushes.push((i, d));
        }
        Ok(pushes)
    }
}

fn lerp_q(a: &[f32; 7], b: &[f32; 7], t: f32) -> [f32; 7] {
    let mut q = [0.0; 7];
    for k in 0..7 {
        q[k] = a[k] + (b[k] - a[k]) * t;
    }
    q
}
