//! Damped-least-squares inverse kinematics for the xArm7 TCP pose.

use glam::{DMat3, DQuat, DVec3};

use super::linalg::{chol_solve6, cholesky6, mul_jty, mul_jv, normal_matrix};
use super::{DOF, Frames, JOINT_LIMITS, READY_JOINTS, clamp_to_limits, frames64, jacobian64, q64, tcp64};
use crate::sim::pose::Pose;

/// The outcome of [`IkSolver::solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkResult {
    /// The joint angles found (always finite and within [`JOINT_LIMITS`]); the best effort when
    /// not converged.
    pub q: [f32; DOF],
    /// Remaining TCP position error, metres (infinite when the target was not finite).
    pub pos_err: f32,
    /// Remaining TCP orientation error (rotation angle), radians (infinite for a non-finite target).
    pub rot_err: f32,
    /// Whether both errors are within the solver's tolerances.
    pub converged: bool,
    /// Iterations used: each is one Jacobian, one or more 6x6 solves and one forward-kinematics
    /// evaluation (the restart and the null-space step count one each).
    pub iters: usize,
}

/// Damped-least-squares (Levenberg–Marquardt) IK for the TCP pose, seeded from the current joints.
///
/// Each iteration solves `(J Jᵀ + λ² I) y = e` (6x6 Cholesky, `J` with its angular rows scaled by
/// [`rot_weight`](Self::rot_weight)), steps `Δq = Jᵀ y` with the largest joint change limited to
/// [`max_step`](Self::max_step), clamps to [`JOINT_LIMITS`] (joints pinned at a limit and pushed
/// outward are frozen for that step) and accepts the step only if the weighted error
/// `|e_pos|² + (rot_weight·|e_rot|)²` drops; otherwise λ grows and the step is retried. If progress
/// stalls short of the tolerances (the stretched-elbow saddle, or an unreachable target) it
/// restarts once from a posture nudged toward [`rest`](Self::rest) and keeps the better end. After
/// convergence, one exact null-space step pulls the redundant elbow toward `rest`.
///
/// Everything runs in `f64` on the stack (no allocation): about 2–3 µs and 2–3 iterations for a
/// 2 cm target move in release builds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolver {
    /// Minimum damping λ, in weighted task units (metres); it adapts upward on rejected steps.
    pub damping: f32,
    /// Iteration cap.
    pub max_iters: usize,
    /// Position tolerance, metres.
    pub pos_tol: f32,
    /// Orientation tolerance, radians.
    pub rot_tol: f32,
    /// Largest change of any joint per iteration, radians.
    pub max_step: f32,
    /// Metres of position error worth one radian of orientation error.
    pub rot_weight: f32,
    /// Preferred posture, radians: the null-space step pulls toward it (keeping the redundant elbow
    /// away from limits and singularities) and a stalled solve restarts toward it.
    pub rest: [f32; DOF],
    /// Fraction of the way toward `rest` (projected into the null space, at most 0.1 rad) that the
    /// elbow moves per converged solve; 0 disables the null-space step.
    pub rest_gain: f32,
}

impl Default for IkSolver {
    fn default() -> Self {
        IkSolver {
            damping: 0.01,
            max_iters: 100,
            pos_tol: 1e-4,
            rot_tol: 1e-3,
            max_step: 0.3,
            rot_weight: 0.3,
            rest: READY_JOINTS,
            rest_gain: 0.1,
        }
    }
}

/// Position error (target − current) and rotation-vector error (axis·angle taking the current
/// orientation to the target, base frame).
fn pose_error(r: &DMat3, p: DVec3, tq: DQuat, tp: DVec3) -> (DVec3, DVec3) {
    let mut qe = tq * DQuat::from_mat3(r).normalize().conjugate();
    if qe.w < 0.0 {
        qe = -qe;
    }
    let v = DVec3::new(qe.x, qe.y, qe.z);
    let s = v.length();
    let rot = if s > 1e-12 { v * (2.0 * s.atan2(qe.w) / s) } else { v * 2.0 };
    (tp - p, rot)
}

/// Largest null-space (rest-posture) step per solve, radians.
const NULL_STEP_MAX: f64 = 0.1;

/// Stop after this many accepted steps in a row that each cut the cost by less than
/// [`STALL_GAIN`] (a target at the edge of the workspace or beyond it).
const STALL_ITERS: usize = 5;
/// Relative cost decrease below which a step counts as stalled.
const STALL_GAIN: f64 = 1e-3;

/// Fraction of the way toward the rest posture of the restart after a stall.
const ESCAPE_FRACTION: f64 = 0.2;
/// Largest joint move of that restart, radians.
const ESCAPE_MAX: f64 = 0.3;

/// One IK problem (target, solver settings) in f64.
struct Problem {
    tq: DQuat,
    tp: DVec3,
    off: f64,
    w: f64,
    lambda_min: f64,
    max_step: f64,
    pos_tol: f64,
    rot_tol: f64,
    lim: [(f64, f64); DOF],
}

/// A joint configuration with its frames and task error.
#[derive(Clone, Copy)]
struct State {
    q: [f64; DOF],
    frames: Frames,
    ep: DVec3,
    er: DVec3,
    cost: f64,
}

impl Problem {
    fn eval(&self, q: [f64; DOF]) -> State {
        let frames = frames64(&q);
        let (r, p) = tcp64(&frames, self.off);
        let (ep, er) = pose_error(&r, p, self.tq, self.tp);
        let cost = ep.length_squared() + self.w * self.w * er.length_squared();
        State { q, frames, ep, er, cost }
    }

    fn within(&self, s: &State) -> bool {
        s.ep.length() < self.pos_tol && s.er.length() < self.rot_tol
    }

    fn jacobian(&self, s: &State) -> [[f64; DOF]; 6] {
        jacobian64(&s.frames, tcp64(&s.frames, self.off).1, self.w)
    }

    fn clamp(&self, q: &mut [f64; DOF]) {
        for (v, &(lo, hi)) in q.iter_mut().zip(&self.lim) {
            *v = v.clamp(lo, hi);
        }
    }

    /// Levenberg–Marquardt iterations on `s` until within tolerance, stalled or `budget` is
    /// spent; returns the iterations used. `s` only ever improves.
    fn converge(&self, s: &mut State, budget: usize) -> usize {
        let mut lambda = self.lambda_min;
        let mut iters = 0;
        let mut stalled = 0;
        while iters < budget && !self.within(s) && stalled < STALL_ITERS {
            iters += 1;
            let j = self.jacobian(s);
            let (ep, er, w) = (s.ep, s.er, self.w);
            let e = [ep.x, ep.y, ep.z, w * er.x, w * er.y, w * er.z];
            // Freeze joints pinned at a limit that the step pushes further out, then re-solve.
            let mut frozen = [false; DOF];
            let mut dq = [0.0; DOF];
            for _pass in 0..3 {
                let (a, jf) = normal_matrix(&j, &frozen, lambda * lambda);
                let Some(l) = cholesky6(&a) else { break };
                dq = mul_jty(&jf, &chol_solve6(&l, &e));
                let mut changed = false;
                for (i, (f, &(lo, hi))) in frozen.iter_mut().zip(&self.lim).enumerate() {
                    let q = s.q[i];
                    if !*f && ((q <= lo && dq[i] < 0.0) || (q >= hi && dq[i] > 0.0)) {
                        *f = true;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let biggest = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if !biggest.is_finite() || biggest < 1e-12 {
                break;
            }
            let scale = (self.max_step / biggest).min(1.0);
            let mut qn = s.q;
            for (v, d) in qn.iter_mut().zip(dq) {
                *v += d * scale;
            }
            self.clamp(&mut qn);
            let n = self.eval(qn);
            if n.cost < s.cost {
                if n.cost > s.cost * (1.0 - STALL_GAIN) {
                    stalled += 1;
                } else {
                    stalled = 0;
                }
                *s = n;
                lambda = (lambda * 0.5).max(self.lambda_min);
            } else {
                lambda *= 4.0;
                if lambda > 1e3 {
                    break;
                }
            }
        }
        iters
    }

    /// The joint step `P z` with `z = gain · (rest − q)` (capped) and `P` the projector onto the
    /// null space of the Jacobian, or `None` when it is negligible.
    fn null_step(&self, s: &State, rest: &[f32; DOF], gain: f64) -> Option<[f64; DOF]> {
        let mut z = [0.0; DOF];
        for (i, zi) in z.iter_mut().enumerate() {
            let r = f64::from(rest[i]);
            let r = if r.is_finite() { r.clamp(self.lim[i].0, self.lim[i].1) } else { s.q[i] };
            *zi = gain * (r - s.q[i]);
        }
        let biggest = z.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if biggest < 1e-6 {
            return None;
        }
        let j = self.jacobian(s);
        let (a, _) = normal_matrix(&j, &[false; DOF], 1e-10);
        let back = mul_jty(&j, &chol_solve6(&cholesky6(&a)?, &mul_jv(&j, &z)));
        let mut dz = [0.0; DOF];
        for ((d, zi), b) in dz.iter_mut().zip(z).zip(back) {
            *d = zi - b;
        }
        let biggest = dz.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !biggest.is_finite() || biggest < 1e-6 {
            return None;
        }
        let scale = (NULL_STEP_MAX / biggest).min(1.0);
        Some(dz.map(|d| d * scale))
    }
}

impl IkSolver {
    /// Joint angles that put the TCP (`tcp_offset` beyond the flange) at `target` (base frame),
    /// starting from `q0` (the current joints, clamped into the limits first; non-finite entries
    /// are replaced by [`rest`](Self::rest)).
    ///
    /// Once converged, one null-space step moves the redundant elbow by `rest_gain` of the way
    /// toward [`rest`](Self::rest) (at most 0.1 rad) and the pose is re-converged; that step is
    /// kept only if it re-converges. Never panics and never returns NaN: a non-finite target returns
    /// the (sanitised) `q0` with infinite errors, and an unreachable one returns the best clipped
    /// solution found with `converged == false`.
    pub fn solve(&self, q0: &[f32; DOF], target: &Pose, tcp_offset: f32) -> IkResult {
        let mut start = *q0;
        for (v, r) in start.iter_mut().zip(self.rest) {
            if !v.is_finite() {
                *v = r;
            }
        }
        let q = q64(&clamp_to_limits(&start));
        let out = |q: &[f64; DOF]| clamp_to_limits(&q.map(|v| v as f32));
        let finite = target.pos.is_finite() && target.rot.is_finite() && tcp_offset.is_finite();
        let (inf, converged, iters) = (f32::INFINITY, false, 0);
        let bail = IkResult { q: out(&q), pos_err: inf, rot_err: inf, converged, iters };
        if !finite || target.rot.length() < 1e-6 {
            return bail;
        }
        let pick = |v: f32, default: f64| {
            if v.is_finite() && v > 0.0 { f64::from(v) } else { default }
        };
        let pb = Problem {
            tq: target.rot.as_dquat().normalize(),
            tp: target.pos.as_dvec3(),
            off: f64::from(tcp_offset),
            w: pick(self.rot_weight, 0.3),
            lambda_min: pick(self.damping, 1e-3),
            max_step: pick(self.max_step, 0.3),
            pos_tol: f64::from(self.pos_tol),
            rot_tol: f64::from(self.rot_tol),
            lim: JOINT_LIMITS.map(|(lo, hi)| (f64::from(lo), f64::from(hi))),
        };
        let mut s = pb.eval(q);
        if !s.cost.is_finite() {
            return bail;
        }
        let mut iters = pb.converge(&mut s, self.max_iters);
        if !pb.within(&s) && iters < self.max_iters {
            // Stalled, typically on the stretched-elbow saddle: restart once from a posture moved
            // part of the way toward `rest` and keep whichever end is better.
            let mut qn = s.q;
            for (v, r) in qn.iter_mut().zip(self.rest) {
                let r = if r.is_finite() { f64::from(r) } else { *v };
                *v += ((r - *v) * ESCAPE_FRACTION).clamp(-ESCAPE_MAX, ESCAPE_MAX);
            }
            pb.clamp(&mut qn);
            let mut n = pb.eval(qn);
            iters += 1 + pb.converge(&mut n, self.max_iters - iters - 1);
            if n.cost < s.cost {
                s = n;
            }
        }
        let gain = f64::from(self.rest_gain);
        if pb.within(&s) && gain.is_finite() && gain > 0.0 && iters < self.max_iters {
            if let Some(dz) = pb.null_step(&s, &self.rest, gain.min(1.0)) {
                let mut qn = s.q;
                for (v, d) in qn.iter_mut().zip(dz) {
                    *v += d;
                }
                pb.clamp(&mut qn);
                let mut n = pb.eval(qn);
                iters += 1 + pb.converge(&mut n, self.max_iters - iters - 1);
                if pb.within(&n) {
                    s = n;
                }
            }
        }
        IkResult {
            q: out(&s.q),
            pos_err: s.ep.length() as f32,
            rot_err: s.er.length() as f32,
            converged: pb.within(&s),
            iters,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::XorShift;
    use super::super::{GRIPPER_TCP_OFFSET, link_frames, tcp_pose};
    use super::*;
    use glam::{Quat, Vec3};
    use std::f32::consts::PI;

    fn within_limits(q: &[f32; DOF]) -> bool {
        q.iter().zip(JOINT_LIMITS).all(|(v, (lo, hi))| v.is_finite() && *v >= lo && *v <= hi)
    }

    /// Position and rotation error of `q` against `target`, recomputed independently.
    fn errors(q: &[f32; DOF], target: &Pose) -> (f32, f32) {
        let t = tcp_pose(q, GRIPPER_TCP_OFFSET);
        (t.pos.distance(target.pos), t.rot.angle_between(target.rot))
    }

    #[test]
    fn round_trip_from_noisy_seeds() {
        let mut rng = XorShift(0x0123_4567_89ab_cdef);
        let ik = IkSolver::default();
        let mut total = 0;
        for k in 0..200 {
            let q_true = rng.joints();
            let target = tcp_pose(&q_true, GRIPPER_TCP_OFFSET);
            let seed: [f32; DOF] = std::array::from_fn(|i| q_true[i] + rng.range(-0.3, 0.3));
            let r = ik.solve(&seed, &target, GRIPPER_TCP_OFFSET);
            let (pe, re) = errors(&r.q, &target);
            assert!(r.converged && pe < 1e-3 && re < 0.01, "case {k}: {q_true:?} -> {r:?} ({pe}, {re})");
            assert!(within_limits(&r.q), "case {k}: {r:?}");
            total += r.iters;
        }
        assert!(total < 200 * 20, "mean iterations {}", total as f32 / 200.0);
    }

    #[test]
    fn small_tracking_steps_are_fast() {
        // A tabletop trajectory in 2 cm steps with slowly changing yaw, as the controller calls it.
        let ik = IkSolver::default();
        let mut q = READY_JOINTS;
        let mut worst = 0;
        for k in 0..200 {
            let s = k as f32 * 0.05;
            let pos = Vec3::new(0.45 + 0.1 * s.cos(), 0.2 * (0.7 * s).sin(), 0.15 + 0.1 * (1.3 * s).sin());
            let rot = Quat::from_rotation_z(0.5 * (0.3 * s).sin()) * Quat::from_rotation_x(PI);
            let r = ik.solve(&q, &Pose::new(pos, rot), GRIPPER_TCP_OFFSET);
            assert!(r.converged, "step {k}: {r:?}");
            worst = worst.max(r.iters);
            q = r.q;
        }
        assert!(worst <= 10, "worst iterations {worst}");
    }

    #[test]
    fn unreachable_target_gives_clipped_best_effort() {
        let ik = IkSolver::default();
        let far = Pose::new(Vec3::new(2.0, 0.3, 0.5), Quat::from_rotation_x(PI));
        for q0 in [READY_JOINTS, [0.0; DOF], [1.0, 2.0, -1.0, 3.9, 0.5, 3.1, 6.0]] {
            let r = ik.solve(&q0, &far, GRIPPER_TCP_OFFSET);
            assert!(!r.converged && within_limits(&r.q), "{r:?}");
            assert!(r.pos_err.is_finite() && r.pos_err > 1.0 && r.rot_err.is_finite());
            // Best effort: the arm reaches toward the target.
            let (pe, _) = errors(&r.q, &far);
            assert!((pe - r.pos_err).abs() < 1e-4 && pe < far.pos.length() - 0.5, "{pe}");
        }
        // Seeds outside the limits, or with NaNs, still give finite, in-limit answers.
        let target = tcp_pose(&READY_JOINTS, GRIPPER_TCP_OFFSET);
        let r = ik.solve(&[9.0, -3.0, f32::NAN, 5.0, 0.0, -2.0, f32::INFINITY], &target, GRIPPER_TCP_OFFSET);
        assert!(within_limits(&r.q) && r.pos_err.is_finite(), "{r:?}");
        let r =
            ik.solve(&[f32::NAN, -0.2, f32::INFINITY, 1.0, f32::NAN, 1.2, 0.1], &target, GRIPPER_TCP_OFFSET);
        assert!(within_limits(&r.q) && r.converged, "{r:?}");
    }

    #[test]
    fn non_finite_target_returns_q0() {
        let ik = IkSolver::default();
        let q0 = [0.1, 0.2, 0.3, 1.4, 0.5, 0.6, 0.7];
        let nan = Pose::new(Vec3::new(f32::NAN, 0.0, 0.3), Quat::IDENTITY);
        let inf_rot = Pose::new(Vec3::new(0.4, 0.0, 0.3), Quat::from_xyzw(f32::INFINITY, 0.0, 0.0, 1.0));
        let zero_rot = Pose::new(Vec3::new(0.4, 0.0, 0.3), Quat::from_xyzw(0.0, 0.0, 0.0, 0.0));
        for t in [nan, inf_rot, zero_rot] {
            let r = ik.solve(&q0, &t, GRIPPER_TCP_OFFSET);
            assert_eq!(r.q, q0);
            assert!(!r.converged && r.iters == 0 && !r.pos_err.is_nan() && !r.rot_err.is_nan());
        }
        let good = tcp_pose(&q0, GRIPPER_TCP_OFFSET);
        assert_eq!(ik.solve(&q0, &good, f32::NAN).q, q0);
    }

    #[test]
    fn ready_joints_point_down_at_the_table() {
        let t = tcp_pose(&READY_JOINTS, GRIPPER_TCP_OFFSET);
        assert!(t.pos.distance(Vec3::new(0.40, 0.0, 0.25)) < 1e-3, "{:?}", t.pos);
        assert!((t.rot * Vec3::Z).dot(-Vec3::Z) > 0.1f32.to_radians().cos());
        // Elbow up: the elbow (frame 4) is above both the shoulder (frame 2) and the wrist (frame 6).
        let f = link_frames(&READY_JOINTS);
        assert!(f[3].pos.z > f[1].pos.z + 0.2 && f[3].pos.z > f[5].pos.z);
        // Well inside the limits.
        for (v, (lo, hi)) in READY_JOINTS.iter().zip(JOINT_LIMITS) {
            assert!(*v > lo + 0.5 && *v < hi - 0.5);
        }
        // It is (to within tolerance) the IK solution from the documented seed.
        let seed = [0.0, 0.0, 0.0, PI / 2.0, 0.0, PI / 2.0, 0.0];
        let target = Pose::new(Vec3::new(0.40, 0.0, 0.25), Quat::from_rotation_x(PI));
        let ik = IkSolver { rest: seed, pos_tol: 1e-6, rot_tol: 1e-6, ..Default::default() };
        let r = ik.solve(&seed, &target, GRIPPER_TCP_OFFSET);
        assert!(r.converged);
        for (a, b) in r.q.iter().zip(READY_JOINTS) {
            assert!((a - b).abs() < 1e-3, "{:?}", r.q);
        }
    }
}
