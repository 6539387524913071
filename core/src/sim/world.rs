//! The deterministic quasi-static world: `step(&mut self, action)` moves the hand by IK, pushes,
//! grasps, carries and drops objects, slides drawers and turns knobs. It does no I/O.

use glam::{Quat, Vec3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};

use super::action::{Action, POS_SCALE, ROT_SCALE};
use super::body::{Body, BodyKind, Joint};
use super::collide;
use super::hand::{self, GRIPPER_OPEN, GRIPPER_SPEED};
use super::kinematics::{self, GRIPPER_TCP_OFFSET, IkSolver};
use super::pose::Pose;
use super::state::SimState;
use crate::render::Camera;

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
    /// Fraction (0..1) of the commanded hand motion that was executed (1 = unobstructed).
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

    /// Proprio (DESIGN.md §3): TCP position (base frame, m), quaternion xyzw, finger positions (m).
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

    /// Whether the open hand with finger gap `gap` would penetrate any body if its TCP were at `tcp`
    /// (world frame); bodies named in `ignore` are skipped. Used by planners.
    pub fn hand_blocked_at(&self, tcp: &Pose, gap: f32, ignore: &[&str]) -> bool {
        let hand = hand::hand_colliders(gap);
        self.bodies.iter().any(|b| {
            !ignore.contains(&b.name.as_str()) && collide::intersects(&hand, tcp, b.colliders(), &b.pose, PENETRATION_TOL)
        })
    }

    /// Whether body `name` placed at `pose` would penetrate any other body except its support and
    /// the bodies resting on it. Used by planners.
    pub fn body_blocked_at(&self, name: &str, pose: &Pose) -> bool {
        let Some(i) = self.body_index(name) else { return true };
        let b = &self.bodies[i];
        self.bodies.iter().enumerate().any(|(j, o)| {
            j != i
                && b.support != Some(j)
                && o.support != Some(i)
                && collide::intersects(b.colliders(), pose, o.colliders(), &o.pose, PENETRATION_TOL)
        })
    }

    /// Names of the movable bodies that would lie between the fingers (gap `gap`) with the TCP at
    /// `tcp`: what closing the gripper there could pinch. Used by planners.
    pub fn between_fingers_at(&self, tcp: &Pose, gap: f32) -> Vec<&str> {
        self.bodies
            .iter()
            .filter(|b| !matches!(b.kind, BodyKind::Static))
            .filter(|b| hand::pinch_extent(tcp, &b.pose, b.colliders(), gap).is_some())
            .map(|b| b.name.as_str())
            .collect()
    }

    /// Names of the bodies the hand touches (within [`CONTACT_DIST`]), for diagnostics.
    pub fn hand_contacts(&self) -> Vec<&str> {
        let hand = hand::hand_colliders(self.gripper_gap());
        let tcp = self.tcp_pose();
        self.bodies
            .iter()
            .filter(|b| collide::distance(&hand, &tcp, b.colliders(), &b.pose, CONTACT_DIST) < CONTACT_DIST)
            .map(|b| b.name.as_str())
            .collect()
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
            let kind = if self.bodies[i].is_free() { GraspKind::Rigid(*pose) } else { GraspKind::Handle(pose.pos) };
            Some(Grasp { body: i, kind })
        });
        self.recompute_supports();
    }

    /// Lets every free object fall until it rests (used after building an init state).
    pub fn settle_all(&mut self) {
        for _ in 0..200 {
            self.moved = vec![true; self.bodies.len()];
            if !self.settle(1.0) {
                break;
            }
        }
        self.recompute_supports();
    }

    /// Advances one control step.
    pub fn step(&mut self, action: &Action) -> StepInfo {
        let a = action.clamped();
        self.moved.clear();
        self.moved.resize(self.bodies.len(), false);
        let base_inv = self.robot_base.inverse();
        let tcp_base = kinematics::tcp_pose(&self.q, GRIPPER_TCP_OFFSET);
        let d_pos = Vec3::new(a[0], a[1], a[2]) * POS_SCALE;
        let d_rot = Quat::from_scaled_axis(Vec3::new(a[3], a[4], a[5]) * ROT_SCALE);
        let target_pos = (tcp_base.pos + d_pos).clamp(WORKSPACE_MIN, WORKSPACE_MAX);
        let target = Pose::new(target_pos, (d_rot * tcp_base.rot).normalize());
        let ik = self.ik.solve(&self.q, &target, GRIPPER_TCP_OFFSET);
        let q_new = ik.q;
        let _ = base_inv;

        // Largest collision-free fraction of the joint motion.
        let old_tcp = self.tcp_pose();
        let mut pushes = Vec::new();
        let mut fraction = 1.0;
        let mut blocked_by = None;
        match self.motion_feasible(&old_tcp, &lerp_q(&self.q, &q_new, 1.0)) {
            Ok(p) => pushes = p,
            Err(b) => {
                blocked_by = Some(b);
                let (mut lo, mut hi) = (0.0f32, 1.0f32);
                for _ in 0..7 {
                    let mid = 0.5 * (lo + hi);
                    if let Ok(p) = self.motion_feasible(&old_tcp, &lerp_q(&self.q, &q_new, mid)) {
                        lo = mid;
                        pushes = p;
                    } else {
                        hi = mid;
                    }
                }
                fraction = lo;
            }
        }
        let q_applied = lerp_q(&self.q, &q_new, fraction);
        let mut moved = fraction > 0.0;
        self.q = q_applied;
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

    /// Moves body `i` to `pose`, carrying whatever rests on it.
    fn move_body(&mut self, i: usize, pose: Pose) {
        let old = self.bodies[i].pose;
        self.bodies[i].pose = pose;
        if let Some(m) = self.moved.get_mut(i) {
            *m = true;
        }
        let delta = pose.mul(&old.inverse());
        let held = self.grasp.map(|g| g.body);
        let riders: Vec<usize> = (0..self.bodies.len())
            .filter(|&j| j != i && self.bodies[j].support == Some(i) && Some(j) != held)
            .collect();
        for j in riders {
            let p = delta.mul(&self.bodies[j].pose);
            self.move_body(j, p);
        }
    }

    fn update_grasped(&mut self, old_tcp: &Pose, new_tcp: &Pose) {
        let Some(g) = self.grasp else { return };
        match g.kind {
            GraspKind::Rigid(rel) => {
                self.move_body(g.body, new_tcp.mul(&rel));
                self.bodies[g.body].support = None;
            }
            GraspKind::Handle(point) => {
                let body = &self.bodies[g.body];
                let BodyKind::Articulated { joint, rest, q, .. } = body.kind.clone() else { return };
                let dq = match joint {
                    Joint::Prismatic { axis } => (new_tcp.pos - old_tcp.pos).dot(rest.rot * axis),
                    Joint::Revolute { axis } => {
                        let rel = (new_tcp.rot * old_tcp.rot.conjugate()).normalize();
                        let ax = body.pose.rot * axis;
                        2.0 * Vec3::new(rel.x, rel.y, rel.z).dot(ax).atan2(rel.w)
                    }
                };
                let old_pose = self.bodies[g.body].pose;
                self.bodies[g.body].set_joint_value(q + dq);
                let new_pose = self.bodies[g.body].pose;
                self.bodies[g.body].pose = old_pose;
                self.move_body(g.body, new_pose);
                let handle = self.bodies[g.body].pose.transform_point(point);
                if handle.distance(new_tcp.pos) > SLIP_DIST {
                    self.grasp = None;
                }
            }
        }
    }

    /// Gripper command: close (> 0) pinches whatever lies between the fingers, open (<= 0) releases.
    fn update_gripper(&mut self, cmd: f32, tcp: &Pose) -> bool {
        if cmd <= 0.0 {
            let released = self.grasp.take().is_some();
            self.gripper = (self.gripper + GRIPPER_SPEED).min(GRIPPER_OPEN);
            return released;
        }
        if self.grasp.is_some() {
            return false;
        }
        let gap = self.gripper_gap();
        let new_gap = hand::gap_of_units(self.gripper - GRIPPER_SPEED);
        // The widest pinchable body between the fingers decides where they stop.
        let mut best: Option<(usize, f32, f32)> = None;
        for (i, b) in self.bodies.iter().enumerate() {
            if matches!(b.kind, BodyKind::Static) {
                continue;
            }
            if let Some((lo, hi)) = hand::pinch_extent(tcp, &b.pose, b.colliders(), gap) {
                let reach = hi.max(-lo);
                if reach * 2.0 >= new_gap && best.is_none_or(|(_, l, h)| reach > h.max(-l)) {
                    best = Some((i, lo, hi));
                }
            }
        }
        match best {
            None => {
                self.gripper = (self.gripper - GRIPPER_SPEED).max(0.0);
                false
            }
            Some((i, lo, hi)) => {
                let width = (hi - lo).max(0.0);
                self.gripper = hand::units_of_gap(width);
                let body = &self.bodies[i];
                if body.is_free() {
                    // The closing fingers centre the body between them, unless that would push it
                    // into something else (then they simply stop on it).
                    let shift = tcp.transform_vector(Vec3::new(0.0, -(lo + hi) * 0.5, 0.0));
                    let pose = Pose::new(body.pose.pos + shift, body.pose.rot);
                    let clear = self.bodies.iter().enumerate().all(|(j, o)| {
                        j == i
                            || o.support == Some(i)
                            || !collide::intersects(body.colliders(), &pose, o.colliders(), &o.pose, PENETRATION_TOL)
                    });
                    if clear {
                        self.move_body(i, pose);
                    }
                    let rel = tcp.inverse().mul(&self.bodies[i].pose);
                    self.bodies[i].support = None;
                    self.grasp = Some(Grasp { body: i, kind: GraspKind::Rigid(rel) });
                } else {
                    let point = body.pose.inverse().transform_point(tcp.pos);
                    self.grasp = Some(Grasp { body: i, kind: GraspKind::Handle(point) });
                }
                true
            }
        }
    }

    /// Drops every free, unheld body by up to `max_fall` onto whatever is below. Returns whether
    /// anything moved.
    fn settle(&mut self, max_fall: f32) -> bool {
        let held = self.grasp.map(|g| g.body);
        let restless = |i: usize| {
            let b = &self.bodies[i];
            let moved = |j: usize| self.moved.get(j).copied().unwrap_or(true);
            b.support.is_none() || moved(i) || b.support.is_some_and(moved)
        };
        let mut order: Vec<usize> = (0..self.bodies.len())
            .filter(|&i| self.bodies[i].is_free() && Some(i) != held && restless(i))
            .collect();
        order.sort_by(|&a, &b| self.bodies[a].aabb().mins.z.total_cmp(&self.bodies[b].aabb().mins.z));
        let mut any = false;
        for i in order {
            let (drop, support) = self.drop_distance(i, max_fall);
            if drop > 1e-6 {
                let p = self.bodies[i].pose;
                self.move_body(i, Pose::new(p.pos - Vec3::Z * drop, p.rot));
                any = true;
            }
            self.bodies[i].support = support;
        }
        any
    }

    /// How far body `i` can fall (up to `max`) and what it lands on.
    fn drop_distance(&self, i: usize, max: f32) -> (f32, Option<usize>) {
        let b = &self.bodies[i];
        let mut best = max;
        let mut support = None;
        let bb = b.aabb();
        let swept = Aabb::new(bb.mins - Vec3::Z * (max + 1e-3), bb.maxs + Vec3::Z * LIFT_EPS);
        for (j, o) in self.bodies.iter().enumerate() {
            if j == i || o.support == Some(i) || !swept.intersects(&o.aabb()) {
                continue;
            }
            // Cast from a little above so that resting (exactly touching) contacts are found.
            let raised = Pose::new(b.pose.pos + Vec3::Z * LIFT_EPS, b.pose.rot);
            let d = collide::cast(b.colliders(), &raised, -Vec3::Z, o.colliders(), &o.pose, best + LIFT_EPS + 1e-4)
                - LIFT_EPS;
            let d = d.max(0.0);
            if d <= best + 1e-5 && d < max {
                if d < best || support.is_none() {
                    support = Some(j);
                }
                best = best.min(d);
            }
        }
        (best.min(max), support)
    }

    fn recompute_supports(&mut self) {
        let held = self.grasp.map(|g| g.body);
        for i in 0..self.bodies.len() {
            if self.bodies[i].is_free() && Some(i) != held {
                let (_, s) = self.drop_distance(i, 2e-3);
                self.bodies[i].support = s;
            } else {
                self.bodies[i].support = None;
            }
        }
    }
}

fn lerp_q(a: &[f32; 7], b: &[f32; 7], t: f32) -> [f32; 7] {
    let mut q = [0.0; 7];
    for k in 0..7 {
        q[k] = a[k] + (b[k] - a[k]) * t;
    }
    q
}
