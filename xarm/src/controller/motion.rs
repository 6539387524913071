//! The simulated controller's motion primitives: a discrete-time trapezoidal speed profile along a
//! path, straight TCP lines (interpolated in Cartesian space, tracked with IK every tick) and
//! synchronised joint moves.

use regen_core::sim::Pose;
use regen_core::sim::kinematics::{DOF, IkSolver, flange_pose};

use crate::pose::{remove_offset, rotation_angle};

/// Path length, in millimetres, that one radian of pure rotation counts as: a pure-orientation
/// move maps TCP speed 0–1000 mm/s to 0–180°/s (reference §5.5), so π rad ≙ 1000 mm.
pub const MM_PER_RAD: f64 = 1000.0 / std::f64::consts::PI;

/// A speed profile along a path of length `len`: accelerate at `acc` up to `vmax`, and brake at
/// `acc` so as to stop exactly at the end; it can start moving (`speed` > 0, online replanning)
/// and can be told to brake to a stop early.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Profile {
    /// Path length (mm-equivalent for lines, rad of the leading joint for joint moves).
    pub len: f64,
    /// Distance travelled.
    pub s: f64,
    /// Current path speed.
    pub speed: f64,
    /// Cruise speed.
    pub vmax: f64,
    /// Acceleration and braking rate.
    pub acc: f64,
    /// Braking to a stop wherever that ends (decelerated stop).
    pub stopping: bool,
}

impl Profile {
    /// A profile over `len` starting at `speed`.
    pub fn new(len: f64, speed: f64, vmax: f64, acc: f64) -> Profile {
        Profile { len: len.max(0.0), s: 0.0, speed: speed.clamp(0.0, vmax), vmax, acc, stopping: false }
    }

    /// Advances by `dt` seconds; returns true once the end (or, when stopping, standstill) is reached.
    pub fn advance(&mut self, dt: f64) -> bool {
        if self.stopping {
            self.speed = (self.speed - self.acc * dt).max(0.0);
            self.s = (self.s + self.speed * dt).min(self.len);
            return self.speed <= 0.0 || self.s >= self.len;
        }
        let remaining = self.len - self.s;
        let braking = self.speed * self.speed / (2.0 * self.acc);
        if remaining <= braking + self.speed * dt {
            // Brake, but keep a creep of one tick's acceleration so that the end is reached.
            self.speed = (self.speed - self.acc * dt).max(self.acc * dt);
        } else {
            self.speed = (self.speed + self.acc * dt).min(self.vmax);
        }
        self.s = (self.s + self.speed * dt).min(self.len);
        if self.len - self.s <= 1e-9 {
            self.s = self.len;
            self.speed = 0.0;
            true
        } else {
            false
        }
    }

    /// Fraction of the path done, 0..=1.
    pub fn fraction(&self) -> f64 {
        if self.len <= 0.0 { 1.0 } else { (self.s / self.len).clamp(0.0, 1.0) }
    }
}

/// What a planned motion interpolates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Path {
    /// A straight TCP line with slerped orientation.
    Line {
        /// TCP pose at the start.
        from: Pose,
        /// TCP pose at the end.
        to: Pose,
        /// The TCP offset from the flange (wire units: mm, rad).
        offset: [f32; 6],
    },
    /// A synchronised joint move.
    Joint {
        /// Joints at the start.
        from: [f32; DOF],
        /// Joints at the end.
        to: [f32; DOF],
    },
    /// A dwell of `Profile::len` seconds.
    Dwell,
}

impl Path {
    /// Path length for a line: mm, or rotation at [`MM_PER_RAD`], whichever is longer.
    pub fn line_len(from: &Pose, to: &Pose) -> f64 {
        let trans = f64::from((to.pos - from.pos).length()) * 1000.0;
        let rot = f64::from(rotation_angle(from.rot, to.rot)) * MM_PER_RAD;
        trans.max(rot)
    }

    /// Path length for a joint move: the largest joint change, rad.
    pub fn joint_len(from: &[f32; DOF], to: &[f32; DOF]) -> f64 {
        from.iter().zip(to).fold(0.0f64, |m, (a, b)| m.max(f64::from((b - a).abs())))
    }
}

/// Result of one tracking step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Track {
    /// New joints.
    Joints([f32; DOF]),
    /// The IK could not follow the line (unreachable or singular waypoint).
    Unreachable,
}

/// Interpolates `path` at fraction `u` from the current joints `q`.
pub fn track(path: &Path, u: f64, q: &[f32; DOF], ik: &IkSolver) -> Track {
    match path {
        Path::Dwell => Track::Joints(*q),
        Path::Joint { from, to } => {
            Track::Joints(std::array::from_fn(|i| from[i] + (to[i] - from[i]) * u as f32))
        }
        Path::Line { from, to, offset } => {
            let u = u as f32;
            let tcp = Pose::new(from.pos.lerp(to.pos, u), from.rot.slerp(to.rot, u).normalize());
            let r = ik.solve(q, &remove_offset(&tcp, offset), 0.0);
            if r.converged || (r.pos_err < 1e-4 && r.rot_err < 1e-3) {
                Track::Joints(r.q)
            } else {
                Track::Unreachable
            }
        }
    }
}

/// The IK used for tracking: like the default solver, but 10x tighter (0.01 mm, 0.1 mrad) and
/// without the null-space pull toward the rest posture (that would move the elbow every tick).
pub fn tracking_ik() -> IkSolver {
    IkSolver { rest_gain: 0.0, pos_tol: 1e-5, rot_tol: 1e-4, ..IkSolver::default() }
}

/// Solves the flange pose `target` from `q`, accepting only a converged solution.
pub fn solve(q: &[f32; DOF], target: &Pose, ik: &IkSolver) -> Option<[f32; DOF]> {
    let r = ik.solve(q, target, 0.0);
    r.converged.then_some(r.q)
}

/// Flange pose of joints (re-exported for the controller's modules).
pub fn flange(q: &[f32; DOF]) -> Pose {
    flange_pose(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_reaches_the_end_at_the_commanded_speed() {
        let mut p = Profile::new(100.0, 0.0, 50.0, 500.0);
        let dt = 0.004;
        let mut t = 0.0;
        let mut vmax_seen: f64 = 0.0;
        while !p.advance(dt) {
            t += dt;
            vmax_seen = vmax_seen.max(p.speed);
            assert!(t < 10.0);
        }
        // 100 mm at 50 mm/s with 0.1 s ramps: about 2.1 s.
        assert!((t - 2.1).abs() < 0.05, "took {t}");
        assert!((vmax_seen - 50.0).abs() < 1e-9);
        assert_eq!(p.fraction(), 1.0);
    }

    #[test]
    fn profile_stops_early_when_told() {
        let mut p = Profile::new(1000.0, 0.0, 100.0, 1000.0);
        for _ in 0..100 {
            p.advance(0.004);
        }
        p.stopping = true;
        let mut n = 0;
        while !p.advance(0.004) {
            n += 1;
        }
        assert!(n < 30 && p.s < 1000.0 && p.speed == 0.0);
    }

    #[test]
    fn zero_length_paths_finish_at_once() {
        let mut p = Profile::new(0.0, 0.0, 1.0, 1.0);
        assert!(p.advance(0.01));
    }
}
