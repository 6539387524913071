//! Scripted experts: skills (pick, place, push, pull a drawer, turn a knob) expanded into TCP
//! waypoints when they start, tracked by a proportional controller with seeded noise.

use std::collections::VecDeque;
use std::f32::consts::{FRAC_PI_2, PI};

use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::sim::hand::MAX_GAP;
use crate::sim::{Action, BodyKind, Joint, POS_SCALE, ROT_SCALE, Shape, World};

/// How a skill grasps a body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GraspMode {
    /// Fingers close across the body's narrowest horizontal side, near its centre (or top).
    Side,
    /// Pinch the wall of a bowl on the side facing the robot.
    Rim,
}

/// One high-level step of a scripted demonstration.
#[derive(Clone, Debug, PartialEq)]
pub enum Skill {
    /// Grasp a free body and lift it.
    Pick {
        /// Body name.
        body: String,
        /// Grasp mode.
        mode: GraspMode,
        /// How high to lift after grasping, metres (small values slide the body along its support).
        lift: f32,
    },
    /// Carry the held body so its centre lands at `center` (world), clearing `clear_z` on the way.
    Place {
        /// Target of the body's centre (z: its resting height).
        center: Vec3,
        /// World height the body's bottom must clear while carried.
        clear_z: f32,
    },
    /// Grasp a drawer handle and slide the drawer to joint value `to`.
    Drawer {
        /// Drawer body name.
        body: String,
        /// Target slide value.
        to: f32,
    },
    /// Grasp a knob and turn it by `by` radians.
    Knob {
        /// Knob body name.
        body: String,
        /// Turn, radians (positive = counter-clockwise seen from above).
        by: f32,
    },
    /// Move the TCP to a world position, gripper open.
    Retreat {
        /// World TCP target.
        to: Vec3,
    },
}

#[derive(Clone, Copy, Debug)]
struct Waypoint {
    pos: Vec3,
    rot: Quat,
    close: bool,
    tol: f32,
    speed: f32,
    dwell: u32,
    timeout: u32,
}

impl Waypoint {
    fn new(pos: Vec3, yaw: f32, close: bool) -> Waypoint {
        Waypoint::oriented(pos, down(yaw), close)
    }
    fn oriented(pos: Vec3, rot: Quat, close: bool) -> Waypoint {
        Waypoint { pos, rot, close, tol: 0.004, speed: 0.5, dwell: 0, timeout: 80 }
    }
    fn slow(mut self) -> Waypoint {
        self.speed = 0.25;
        self
    }
    fn dwell(mut self, n: u32) -> Waypoint {
        self.dwell = n;
        self
    }
}

/// A scripted expert for one task instance.
#[derive(Clone, Debug)]
pub struct Expert {
    skills: VecDeque<Skill>,
    waypoints: VecDeque<Waypoint>,
    current: Option<Waypoint>,
    steps_on_wp: u32,
    reached_for: u32,
    yaw: f32,
    rng: ChaCha8Rng,
    noise: f32,
}

/// How far the yaw interval of [`wrap_half`] is turned from (-pi/2, pi/2], radians. A bowl straight
/// ahead of the robot puts its rim grasp at a yaw of +-pi/2; with an edge of the interval there, the
/// expert's noise picked +90 or -90 degrees about equally often: two opposite wrist turns for one
/// grasp, which a policy trained on both averages into a tilted hand.
const YAW_EDGE_OFFSET: f32 = 0.25;

/// Wraps an angle to (-pi/2 + [`YAW_EDGE_OFFSET`], pi/2 + [`YAW_EDGE_OFFSET`]] (fingers are
/// symmetric, so yaw is defined modulo pi).
fn wrap_half(mut a: f32) -> f32 {
    while a > FRAC_PI_2 + YAW_EDGE_OFFSET {
        a -= PI;
    }
    while a <= -FRAC_PI_2 + YAW_EDGE_OFFSET {
        a += PI;
    }
    a
}

/// The hand orientation pointing straight down with yaw `yaw` (fingers close along
/// (sin yaw, -cos yaw)).
pub fn down(yaw: f32) -> Quat {
    Quat::from_rotation_z(yaw) * Quat::from_rotation_x(PI)
}

impl Expert {
    /// An expert executing `skills`, with action noise scale `noise` (0 = none) seeded by `seed`.
    pub fn new(skills: Vec<Skill>, seed: u64, noise: f32) -> Expert {
        Expert {
            skills: skills.into(),
            waypoints: VecDeque::new(),
            current: None,
            steps_on_wp: 0,
            reached_for: 0,
            yaw: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
        }
    }

    /// Whether every skill has been executed.
    pub fn done(&self) -> bool {
        self.skills.is_empty() && self.waypoints.is_empty() && self.current.is_none()
    }

    fn jitter(&mut self, scale: f32) -> Vec3 {
        if self.noise <= 0.0 {
            return Vec3::ZERO;
        }
        let s = scale * self.noise;
        Vec3::new(self.rng.random_range(-s..=s), self.rng.random_range(-s..=s), 0.0)
    }

    /// The next action for `world`.
    pub fn act(&mut self, world: &World) -> Action {
        loop {
            if self.current.is_none() {
                if self.waypoints.is_empty() {
                    let Some(skill) = self.skills.pop_front() else { break };
                    let wps = self.expand(&skill, world);
                    self.waypoints.extend(wps);
                }
                self.current = self.waypoints.pop_front();
                self.steps_on_wp = 0;
                self.reached_for = 0;
                if self.current.is_none() {
                    continue;
                }
            }
            let wp = self.current.expect("set above");
            let tcp = world.tcp_pose();
            let err = wp.pos - tcp.pos;
            let rot_err = (wp.rot * tcp.rot.conjugate()).normalize();
            let rot_err = if rot_err.w < 0.0 { -rot_err } else { rot_err };
            let rot_mag = rot_err.to_scaled_axis().length();
            let grip_ok = !wp.close || world.grasped().is_some() || world.gripper_units() <= 1.0;
            if err.length() < wp.tol && rot_mag < 0.03 && grip_ok {
                self.reached_for += 1;
            }
            if self.reached_for > wp.dwell || self.steps_on_wp >= wp.timeout {
                self.current = None;
                continue;
            }
            self.steps_on_wp += 1;
            return self.control(world, &wp);
        }
        let mut a = Action::zero();
        a.0[6] = if world.grasped().is_some() { 1.0 } else { -1.0 };
        a
    }

    fn control(&mut self, world: &World, wp: &Waypoint) -> Action {
        let tcp = world.tcp_pose();
        let base_rot = world.robot_base().rot.conjugate();
        let mut d = base_rot * ((wp.pos - tcp.pos) / POS_SCALE);
        let n = d.length();
        if n > wp.speed {
            d *= wp.speed / n;
        }
        let rot_err = (wp.rot * tcp.rot.conjugate()).normalize();
        let rot_err = if rot_err.w < 0.0 { -rot_err } else { rot_err };
        let mut r = base_rot * (rot_err.to_scaled_axis() / ROT_SCALE);
        if r.length() > 0.5 {
            r *= 0.5 / r.length();
        }
        if self.noise > 0.0 {
            let s = 0.04 * self.noise;
            d += Vec3::new(
                self.rng.random_range(-s..=s),
                self.rng.random_range(-s..=s),
                self.rng.random_range(-s..=s),
            );
        }
        Action([d.x, d.y, d.z, r.x, r.y, r.z, if wp.close { 1.0 } else { -1.0 }])
    }

    fn expand(&mut self, skill: &Skill, w: &World) -> Vec<Waypoint> {
        match skill {
            Skill::Pick { body, mode, lift } => self.pick(w, body, *mode, *lift),
            Skill::Place { center, clear_z } => self.place(w, *center, *clear_z),
            Skill::Drawer { body, to } => self.drawer(w, body, *to),
            Skill::Knob { body, by } => self.knob(w, body, *by),
            Skill::Retreat { to } => self.transit(w, *to, down(self.yaw), false, 0.02),
        }
    }

    /// Waypoints that bring the TCP from where it is to above `to` without sweeping through anything:
    /// rise to the corridor's clearance height, cross, then arrive. `below` is how far the hand (or
    /// held body) reaches below the TCP.
    fn transit(&self, w: &World, to: Vec3, rot: Quat, close: bool, below: f32) -> Vec<Waypoint> {
        let from = w.tcp_pose().pos;
        let held = w.grasped();
        let top = corridor_top(w, from, to, 0.07, held);
        let safe = top + below + 0.015;
        let cross_z = safe.max(to.z);
        let mut wps = Vec::new();
        if from.z < cross_z - 0.005 && (from - to).truncate().length() > 0.03 {
            wps.push(Waypoint {
                tol: 0.01,
                ..Waypoint::oriented(Vec3::new(from.x, from.y, cross_z), w.tcp_pose().rot, close)
            });
        }
        if cross_z > to.z + 0.005 {
            wps.push(Waypoint {
                tol: 0.01,
                ..Waypoint::oriented(Vec3::new(to.x, to.y, cross_z), rot, close)
            });
        }
        wps.push(Waypoint::oriented(to, rot, close).dwell(1));
        wps
    }

    fn pick(&mut self, w: &World, name: &str, mode: GraspMode, lift: f32) -> Vec<Waypoint> {
        let Some(b) = w.body(name) else { return Vec::new() };
        let aabb = b.aabb();
        let (bottom, top) = (aabb.mins.z, aabb.maxs.z);
        let c = b.pose.pos;
        let body_yaw = b.pose.rot.to_euler(glam::EulerRot::ZYX).0;
        let toward = (w.robot_base().pos - c).truncate().normalize_or(glam::Vec2::NEG_X);
        // Candidate grasps (point, yaw, outward direction), in order of preference.
        let (candidates, z): (Vec<(Vec3, f32, glam::Vec2)>, f32) = match mode {
            GraspMode::Rim => {
                let r = (aabb.maxs.x - aabb.mins.x) * 0.5 - 0.003;
                let pref = toward.y.atan2(toward.x);
                let c = [0i32, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6]
                    .iter()
                    .map(|k| {
                        let phi = pref + *k as f32 * PI / 6.0;
                        let dir = glam::Vec2::new(phi.cos(), phi.sin());
                        (c + (dir * r).extend(0.0), wrap_half(phi + FRAC_PI_2), dir)
                    })
                    .collect();
                (c, (top - 0.02).max(bottom + 0.024))
            }
            GraspMode::Side => {
                let (sx, sy) = horizontal_size(b);
                let yaw = if sy <= sx { body_yaw } else { body_yaw + FRAC_PI_2 };
                (vec![(c, wrap_half(yaw), toward)], (bottom + 0.017).max(top - 0.03))
            }
        };
        let free = |p: Vec2, yaw: f32, from: f32, to: f32| {
            let mut h = from;
            while h <= to {
                let at = crate::sim::Pose::new(Vec3::new(p.x, p.y, h), down(yaw));
                if w.hand_blocked_at(&at, MAX_GAP, &[]) {
                    return false;
                }
                h += 0.01;
            }
            true
        };
        // Prefer a clear vertical approach; otherwise come in sideways just above the body.
        let side_z = top + 0.022;
        let mut plan: Option<(Vec3, f32, Option<Vec2>)> = None;
        let only_target = |g: &Vec3, yaw: f32| {
            // Margin added (LIBERO-Spatial): also check a 1 cm wider gap and the hand shifted by
            // 4 mm, so a neighbour grazing the open fingers (a ramekin beside the bowl) is not
            // pinched once noise moves the hand.
            let shifts = [Vec2::ZERO, Vec2::X, Vec2::NEG_X, Vec2::Y, Vec2::NEG_Y];
            shifts.iter().all(|d| {
                let at = crate::sim::Pose::new(Vec3::new(g.x, g.y, z) + (*d * 0.004).extend(0.0), down(yaw));
                w.between_fingers_at(&at, MAX_GAP + 0.01).iter().all(|n| *n == name)
            })
        };
        for (g, yaw, _) in &candidates {
            if only_target(g, *yaw) && free(g.truncate(), *yaw, z, z + 0.09) {
                plan = Some((*g, *yaw, None));
                break;
            }
        }
        if plan.is_none() {
            'outer: for (g, yaw, out) in &candidates {
                if !only_target(g, *yaw) || !free(g.truncate(), *yaw, z, side_z) {
                    continue;
                }
                for k in 3..25 {
                    let p = g.truncate() + *out * (k as f32 * 0.01);
                    if free(p, *yaw, side_z, side_z + 0.09) {
                        plan = Some((*g, *yaw, Some(p)));
                        break 'outer;
                    }
                }
            }
        }
        let (grasp, yaw, side) = plan.unwrap_or((candidates[0].0, candidates[0].1, None));
        self.yaw = yaw;
        let j = self.jitter(0.003);
        let g = Vec3::new(grasp.x, grasp.y, z) + j;
        let mut wps = match side {
            None => self.transit(w, g + Vec3::Z * 0.08, down(yaw), false, 0.02),
            Some(p) => {
                let mut v = self.transit(w, Vec3::new(p.x, p.y, side_z), down(yaw), false, 0.02);
                v.push(Waypoint::new(Vec3::new(g.x, g.y, side_z), yaw, false).slow());
                v
            }
        };
        wps.extend([
            Waypoint::new(g, yaw, false).slow().dwell(1),
            Waypoint { timeout: 12, ..Waypoint::new(g, yaw, true).dwell(2) },
        ]);
        // Slide out from under anything overhanging the body before lifting it.
        let escape = overhang_escape(w, name);
        if escape.length() > 0.0 {
            wps.push(Waypoint::new(g + escape + Vec3::Z * 0.004, yaw, true));
        }
        wps.push(Waypoint::new(g + escape + Vec3::Z * lift, yaw, true));
        wps
    }

    fn place(&mut self, w: &World, center: Vec3, clear_z: f32) -> Vec<Waypoint> {
        let tcp = w.tcp_pose().pos;
        let Some(held) = w.grasped().and_then(|n| w.body(n)) else { return Vec::new() };
        let off = tcp - held.pose.pos;
        let half_h = held.pose.pos.z - held.aabb().mins.z;
        let yaw = self.yaw;
        let j = self.jitter(0.003);
        let dest = Vec3::new(center.x + off.x, center.y + off.y, tcp.z) + j;
        let top = corridor_top(w, tcp, dest, 0.06, Some(held.name.as_str())).max(clear_z);
        let carry_z = (top + 0.015 + half_h + off.z).max(clear_z + half_h + off.z);
        let above = Vec3::new(dest.x, dest.y, carry_z);
        let release = Vec3::new(above.x, above.y, center.z + off.z + 0.008);
        vec![
            Waypoint { tol: 0.01, ..Waypoint::new(Vec3::new(tcp.x, tcp.y, carry_z.max(tcp.z)), yaw, true) },
            Waypoint::new(above, yaw, true).dwell(1),
            Waypoint::new(release, yaw, true).slow().dwell(1),
            Waypoint { timeout: 6, ..Waypoint::new(release, yaw, false).dwell(3) },
            Waypoint::new(Vec3::new(release.x, release.y, carry_z), yaw, false),
        ]
    }

    fn drawer(&mut self, w: &World, name: &str, to: f32) -> Vec<Waypoint> {
        let Some(b) = w.body(name) else { return Vec::new() };
        let BodyKind::Articulated { joint: Joint::Prismatic { axis }, rest, q, .. } = &b.kind else {
            return Vec::new();
        };
        let axis_w = rest.rot * *axis;
        // Opening moves the drawer along -axis: that is "out" of the cabinet.
        let out = -axis_w;
        // The handle is the last-but-two part (bar) of a drawer body.
        let bar =
            b.parts.iter().rev().nth(2).map(|p| b.pose.transform_point(p.local.pos)).unwrap_or(b.pose.pos);
        // Grasp the bar from the front: approach axis into the cabinet, fingers closing vertically.
        let tz = -out;
        let ty = Vec3::Z;
        let rot = Quat::from_mat3(&glam::Mat3::from_cols(ty.cross(tz), ty, tz)).normalize();
        let front = |p: Vec3, d: f32| p + out * d;
        // Pull the drawer by `to - q` from `from`, let go, back off.
        let pull_from = |from: Vec3| {
            let pulled = from + axis_w * (to - q);
            [
                Waypoint { tol: 0.003, ..Waypoint::oriented(pulled, rot, true).slow() },
                Waypoint { timeout: 6, ..Waypoint::oriented(pulled, rot, false).dwell(3) },
                Waypoint { tol: 0.01, timeout: 15, ..Waypoint::oriented(front(pulled, 0.05), rot, false) },
            ]
        };
        if w.grasped() == Some(name) {
            // Taking over a hand that already holds this drawer (however wide its fingers closed):
            // pull from where it is rather than let go and grasp again.
            return pull_from(w.tcp_pose().pos).to_vec();
        }
        let g = bar + self.jitter(0.002) * 0.5 - out * 0.004;
        let mut wps = self.transit(w, front(g, 0.08), rot, false, 0.06);
        wps.extend([
            Waypoint::oriented(g, rot, false).slow().dwell(1),
            Waypoint { timeout: 12, ..Waypoint::oriented(g, rot, true).dwell(2) },
        ]);
        wps.extend(pull_from(g));
        wps
    }

    fn knob(&mut self, w: &World, name: &str, by: f32) -> Vec<Waypoint> {
        let Some(b) = w.body(name) else { return Vec::new() };
        let g = Vec3::new(b.pose.pos.x, b.pose.pos.y, b.aabb().mins.z + 0.02) + self.jitter(0.002);
        let yaw = self.yaw;
        let mut wps = self.transit(w, g + Vec3::Z * 0.08, down(yaw), false, 0.02);
        wps.extend([
            Waypoint::new(g, yaw, false).slow().dwell(1),
            Waypoint { timeout: 12, ..Waypoint::new(g, yaw, true).dwell(2) },
        ]);
        let n = (by.abs() / 0.15).ceil().max(1.0) as usize;
        for k in 1..=n {
            wps.push(Waypoint { tol: 0.006, ..Waypoint::new(g, yaw + by * k as f32 / n as f32, true) });
        }
        let end = yaw + by;
        self.yaw = end;
        wps.push(Waypoint { timeout: 6, ..Waypoint::new(g, end, false).dwell(3) });
        wps.push(Waypoint::new(g + Vec3::Z * 0.08, end, false));
        wps
    }
}

/// The highest body top (world z) over the horizontal corridor from `a` to `b` widened by `pad`,
/// ignoring the body `skip`.
fn corridor_top(w: &World, a: Vec3, b: Vec3, pad: f32, skip: Option<&str>) -> f32 {
    let (lo, hi) = (a.truncate().min(b.truncate()) - pad, a.truncate().max(b.truncate()) + pad);
    let dir = (b - a).truncate();
    let len = dir.length();
    let mut top = f32::MIN;
    for body in w.bodies() {
        if Some(body.name.as_str()) == skip {
            continue;
        }
        let bb = body.aabb();
        let (bmin, bmax) = (bb.mins.truncate(), bb.maxs.truncate());
        if bmax.x < lo.x || bmin.x > hi.x || bmax.y < lo.y || bmin.y > hi.y {
            continue;
        }
        // Distance from the box centre to the segment, against the box's half-diagonal.
        let c = (bmin + bmax) * 0.5;
        let r = (bmax - bmin).length() * 0.5;
        let t = if len > 1e-6 { ((c - a.truncate()).dot(dir) / (len * len)).clamp(0.0, 1.0) } else { 0.0 };
        if (a.truncate() + dir * t - c).length() > r + pad {
            continue;
        }
        top = top.max(bb.maxs.z);
    }
    top
}

/// The shortest horizontal displacement (along an axis or a diagonal) that takes body `name` out from under any
/// body overhanging it without running into anything; zero if nothing overhangs it.
fn overhang_escape(w: &World, name: &str) -> Vec3 {
    let Some(b) = w.body(name) else { return Vec3::ZERO };
    let bb = b.aabb();
    let overhangs: Vec<_> = w
        .bodies()
        .iter()
        .filter(|o| o.name != name && o.aabb().mins.z >= bb.maxs.z - 0.002)
        // Added (LIBERO-Spatial): the AABB of a turned fixture (drawers of a cabinet at yaw 2.7)
        // covers bodies beside it; keep only bodies really above this one (a vertical cast hits).
        .filter(|o| {
            crate::sim::collide::cast(b.colliders(), &b.pose, Vec3::Z, o.colliders(), &o.pose, 0.3) < 0.3
        })
        .map(|o| o.aabb())
        .collect();
    let covered = |shift: Vec2| {
        let (lo, hi) = (bb.mins.truncate() + shift, bb.maxs.truncate() + shift);
        overhangs
            .iter()
            .any(|ob| lo.x < ob.maxs.x && hi.x > ob.mins.x && lo.y < ob.maxs.y && hi.y > ob.mins.y)
    };
    if !covered(Vec2::ZERO) {
        return Vec3::ZERO;
    }
    let mut best: Option<Vec2> = None;
    let diag = std::f32::consts::FRAC_1_SQRT_2;
    let dirs = [
        Vec2::X,
        Vec2::NEG_X,
        Vec2::Y,
        Vec2::NEG_Y,
        Vec2::new(diag, diag),
        Vec2::new(diag, -diag),
        Vec2::new(-diag, diag),
        Vec2::new(-diag, -diag),
    ];
    for dir in dirs {
        let mut d = 0.01;
        while d < 0.25 && covered(dir * d) {
            d += 0.01;
        }
        let shift = dir * (d + 0.01);
        let path_clear = (1..=4).all(|k| {
            let p = b.pose.pos + (shift * (k as f32 / 4.0)).extend(0.004);
            !w.body_blocked_at(name, &crate::sim::Pose::new(p, b.pose.rot))
        });
        if d < 0.25 && path_clear && best.is_none_or(|s| shift.length() < s.length()) {
            best = Some(shift);
        }
    }
    best.unwrap_or(Vec2::ZERO).extend(0.0)
}

/// Horizontal (body-frame x, y) size of a body's first part.
fn horizontal_size(b: &crate::sim::Body) -> (f32, f32) {
    match b.parts.first().map(|p| &p.shape) {
        Some(Shape::Cuboid { half }) => (half.x * 2.0, half.y * 2.0),
        Some(Shape::Cylinder { radius, .. }) => (radius * 2.0, radius * 2.0),
        Some(Shape::Ball { radius }) => (radius * 2.0, radius * 2.0),
        _ => {
            let a = b.aabb();
            (a.maxs.x - a.mins.x, a.maxs.y - a.mins.y)
        }
    }
}
