//! The bridge's safety layer: every servo target passes [`Safety::clip`] before it is sent.
//!
//! Limits, in order of application:
//! 1. non-finite components (NaN, ±inf) are replaced by the last sent value;
//! 2. the TCP position is clamped into the workspace box (base frame, mm);
//! 3. the position step from the last sent target is limited to
//!    `min(max_step_mm, max_speed_mm_s · period)`, the rotation step to
//!    `min(max_rot_step_rad, max_ang_speed_rad_s · period)`;
//! 4. the target must have an IK solution (seeded from the last one) with every joint at least
//!    `joint_margin_rad` inside [`JOINT_LIMITS`]; otherwise the arm holds the last target;
//! 5. no joint may move more than `max_joint_speed_rad_s · period`: a faster step is shortened
//!    (the largest fraction of the way from the last target that respects the limit, found by
//!    bisection on IK solutions), or held if even a small fraction is too fast.
//!
//! The box is convex and the first target is the (checked) start pose, so every output is inside
//! the box, within one step of the previous output, and reachable inside the joint limits.

use std::fmt;

use regen_core::sim::Pose;
use regen_core::sim::kinematics::{IkSolver, JOINT_LIMITS};
use serde::Serialize;

use super::pose::{pose_from_wire, pose_to_wire, rotation_angle};

/// The limits the safety layer enforces.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyLimits {
    /// Workspace box minimum corner (x, y, z), mm, base frame.
    pub workspace_min: [f32; 3],
    /// Workspace box maximum corner (x, y, z), mm, base frame.
    pub workspace_max: [f32; 3],
    /// Largest TCP speed, mm/s.
    pub max_speed_mm_s: f32,
    /// Largest TCP translation per command, mm (the protocol's servo guard is 10 mm).
    pub max_step_mm: f32,
    /// Largest TCP rotation per command, rad.
    pub max_rot_step_rad: f32,
    /// Largest TCP angular speed, rad/s.
    pub max_ang_speed_rad_s: f32,
    /// Largest joint speed, rad/s (a target whose IK moves any joint faster is not sent).
    pub max_joint_speed_rad_s: f32,
    /// Margin kept inside the joint limits, rad.
    pub joint_margin_rad: f32,
    /// TCP offset along the flange's z axis, mm (the controller's TCP offset).
    pub tcp_offset_mm: f32,
}

impl Default for SafetyLimits {
    /// A tabletop box in front of the arm (x 150..700, y ±450, z 20..600 mm), 250 mm/s and 5 mm
    /// per command, 1 rad/s and 0.05 rad per command, joints at most 1.5 rad/s and 0.05 rad inside
    /// their limits, the xArm Gripper's 172 mm TCP.
    fn default() -> Self {
        SafetyLimits {
            workspace_min: [150.0, -450.0, 20.0],
            workspace_max: [700.0, 450.0, 600.0],
            max_speed_mm_s: 250.0,
            max_step_mm: 5.0,
            max_rot_step_rad: 0.05,
            max_ang_speed_rad_s: 1.0,
            max_joint_speed_rad_s: 1.5,
            joint_margin_rad: 0.05,
            tcp_offset_mm: 172.0,
        }
    }
}

impl SafetyLimits {
    /// Checks that the limits make sense (finite, positive, a non-empty box).
    pub fn validate(&self) -> Result<(), String> {
        let all = self.workspace_min.iter().chain(&self.workspace_max).chain([
            &self.max_speed_mm_s,
            &self.max_step_mm,
            &self.max_rot_step_rad,
            &self.max_ang_speed_rad_s,
            &self.max_joint_speed_rad_s,
            &self.joint_margin_rad,
        ]);
        if !all.into_iter().all(|v| v.is_finite()) || !self.tcp_offset_mm.is_finite() {
            return Err("safety limits must be finite".into());
        }
        if (0..3).any(|i| self.workspace_min[i] >= self.workspace_max[i]) {
            return Err(format!("empty workspace box {:?}..{:?}", self.workspace_min, self.workspace_max));
        }
        let rates = [
            self.max_speed_mm_s,
            self.max_step_mm,
            self.max_rot_step_rad,
            self.max_ang_speed_rad_s,
            self.max_joint_speed_rad_s,
        ];
        if rates.iter().any(|&r| r <= 0.0) {
            return Err("speed and step limits must be positive".into());
        }
        if self.joint_margin_rad < 0.0 {
            return Err("the joint margin must not be negative".into());
        }
        Ok(())
    }

    /// Whether a position (mm) is inside the box.
    pub fn in_box(&self, p: &[f32; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.workspace_min[i] && p[i] <= self.workspace_max[i])
    }

    /// Whether joints are at least the margin inside [`JOINT_LIMITS`].
    pub fn joints_ok(&self, q: &[f32; 7]) -> bool {
        q.iter().zip(JOINT_LIMITS).all(|(&v, (lo, hi))| {
            v.is_finite() && v >= lo + self.joint_margin_rad && v <= hi - self.joint_margin_rad
        })
    }
}

/// One limit a command broke (and how it was made safe).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Violation {
    /// A component was NaN or infinite; the last value was kept.
    NonFinite {
        /// Index of the component (0-5 pose, 6 gripper).
        component: usize,
    },
    /// The position was outside the workspace box; it was clamped.
    OutsideWorkspace {
        /// Axis (0 x, 1 y, 2 z).
        axis: usize,
        /// The requested coordinate, mm.
        value: f32,
    },
    /// The translation step was too large; it was shortened.
    StepTooLarge {
        /// The requested step, mm.
        step_mm: f32,
        /// The limit, mm.
        max_mm: f32,
    },
    /// The rotation step was too large; it was shortened.
    RotationTooLarge {
        /// The requested rotation, radians.
        step_rad: f32,
        /// The limit, radians.
        max_rad: f32,
    },
    /// No IK solution inside the joint limits (with margin); the arm holds the last target.
    JointLimit {
        /// The rejected IK solution, radians.
        joints: [f32; 7],
    },
    /// The IK solution moves a joint faster than the limit; the step was shortened to `kept`
    /// of the way (0 = held at the last target).
    JointSpeed {
        /// The fastest joint (0-based).
        joint: usize,
        /// Its requested step, radians.
        step_rad: f32,
        /// The limit, radians per step.
        max_rad: f32,
        /// Fraction of the step that was kept.
        kept: f32,
    },
    /// The gripper target was out of 0..850 or not finite; it was clamped.
    Gripper {
        /// The requested gripper position.
        value: f32,
    },
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Violation::NonFinite { component } => write!(f, "component {component} not finite (kept last)"),
            Violation::OutsideWorkspace { axis, value } => {
                write!(f, "{} = {value} mm outside the workspace (clamped)", ["x", "y", "z"][*axis])
            }
            Violation::StepTooLarge { step_mm, max_mm } => {
                write!(f, "step {step_mm:.1} mm > {max_mm:.1} mm (shortened)")
            }
            Violation::RotationTooLarge { step_rad, max_rad } => {
                write!(f, "rotation step {step_rad:.3} rad > {max_rad:.3} rad (shortened)")
            }
            Violation::JointLimit { joints } => {
                write!(f, "no IK inside the joint limits {joints:?} (holding)")
            }
            Violation::JointSpeed { joint, step_rad, max_rad, kept } if *kept > 0.0 => write!(
                f,
                "J{} step {step_rad:.3} rad > {max_rad:.3} rad (shortened to {:.0}%)",
                joint + 1,
                kept * 100.0
            ),
            Violation::JointSpeed { joint, step_rad, max_rad, .. } => {
                write!(f, "J{} step {step_rad:.3} rad > {max_rad:.3} rad (holding)", joint + 1)
            }
            Violation::Gripper { value } => write!(f, "gripper target {value} outside 0..850 (clamped)"),
        }
    }
}

/// A servo command: the TCP target (wire units: mm, roll/pitch/yaw rad) and the gripper target
/// (xArm units, 0 closed … 850 open).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ServoCommand {
    /// TCP pose, mm and rad, base frame.
    pub pose: [f32; 6],
    /// Gripper target, units.
    pub gripper: f32,
}

/// The safety layer's state: the limits and the last command that left it.
#[derive(Clone, Debug)]
pub struct Safety {
    limits: SafetyLimits,
    period_s: f32,
    last: ServoCommand,
    last_joints: [f32; 7],
    ik: IkSolver,
}

impl Safety {
    /// A safety layer for commands sent every `period_s` seconds, starting from the arm's
    /// reported `joints` and TCP `pose`. Fails if the limits are invalid or the start pose is
    /// outside the box or the joint limits (the bridge then refuses to move).
    pub fn new(
        limits: SafetyLimits,
        period_s: f32,
        joints: [f32; 7],
        pose: [f32; 6],
        gripper: f32,
    ) -> Result<Safety, String> {
        limits.validate()?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(format!("bad servo period {period_s} s"));
        }
        if !pose.iter().all(|v| v.is_finite()) || !limits.in_box(&[pose[0], pose[1], pose[2]]) {
            return Err(format!(
                "start pose {pose:?} is outside the workspace {:?}..{:?} mm",
                limits.workspace_min, limits.workspace_max
            ));
        }
        if !limits.joints_ok(&joints) {
            return Err(format!("start joints {joints:?} are within the margin of the joint limits"));
        }
        let gripper = if gripper.is_finite() { gripper.clamp(0.0, 850.0) } else { 850.0 };
        // The simulated controller's tracking settings, so that its joint steps are the ones checked.
        let ik = IkSolver { rest_gain: 0.0, pos_tol: 1e-5, rot_tol: 1e-4, ..IkSolver::default() };
        Ok(Safety { limits, period_s, last: ServoCommand { pose, gripper }, last_joints: joints, ik })
    }

    /// The limits.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The last command that left the layer (the hold target).
    pub fn last(&self) -> ServoCommand {
        self.last
    }

    /// The IK joints of the last command.
    pub fn last_joints(&self) -> [f32; 7] {
        self.last_joints
    }

    /// Takes the arm's measured joints as the reference of the next joint-speed check (a 7-joint
    /// arm reaches one TCP pose with many elbow positions, so the controller's own IK may have
    /// drifted from ours). Ignored unless finite and inside the joint limits with the margin.
    pub fn sync_joints(&mut self, joints: &[f32; 7]) {
        if self.limits.joints_ok(joints) {
            self.last_joints = *joints;
        }
    }

    /// The largest translation per command, mm.
    pub fn max_step_mm(&self) -> f32 {
        self.limits.max_step_mm.min(self.limits.max_speed_mm_s * self.period_s)
    }

    /// The largest rotation per command, rad.
    pub fn max_rot_step(&self) -> f32 {
        self.limits.max_rot_step_rad.min(self.limits.max_ang_speed_rad_s * self.period_s)
    }

    /// The largest joint change per command, rad.
    pub fn max_joint_step(&self) -> f32 {
        self.limits.max_joint_speed_rad_s * self.period_s
    }

    /// Makes `cmd` safe: returns the command to send and the limits it broke. The result is
    /// remembered as the next step's reference.
    pub fn clip(&mut self, cmd: &ServoCommand) -> (ServoCommand, Vec<Violation>) {
        let mut v = Vec::new();
        let lim = &self.limits;
        let mut pose = cmd.pose;
        for (i, p) in pose.iter_mut().enumerate() {
            if !p.is_finite() {
                v.push(Violation::NonFinite { component: i });
                *p = self.last.pose[i];
            }
        }
        for (i, p) in pose.iter_mut().enumerate().take(3) {
            let c = p.clamp(lim.workspace_min[i], lim.workspace_max[i]);
            if c != *p {
                v.push(Violation::OutsideWorkspace { axis: i, value: *p });
                *p = c;
            }
        }
        // Translation step (the box is convex and `last` is inside it, so the result stays inside).
        let d: [f64; 3] = std::array::from_fn(|i| f64::from(pose[i]) - f64::from(self.last.pose[i]));
        let step = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let max_step = f64::from(self.max_step_mm());
        if step > max_step {
            v.push(Violation::StepTooLarge { step_mm: step as f32, max_mm: max_step as f32 });
            // A hair short of the limit so that f32 rounding never lands just past it.
            let k = max_step * (1.0 - 1e-4) / step;
            for i in 0..3 {
                let p = (f64::from(self.last.pose[i]) + d[i] * k) as f32;
                pose[i] = p.clamp(lim.workspace_min[i], lim.workspace_max[i]);
            }
        }
        // Rotation step.
        let last_pose = pose_from_wire(&self.last.pose);
        let mut target = pose_from_wire(&pose);
        let ang = rotation_angle(last_pose.rot, target.rot);
        let max_rot = self.max_rot_step();
        if ang > max_rot {
            v.push(Violation::RotationTooLarge { step_rad: ang, max_rad: max_rot });
            let t = max_rot * 0.98 / ang;
            target.rot = last_pose.rot.slerp(target.rot, t).normalize();
            let w = pose_to_wire(&Pose { pos: target.pos, rot: target.rot });
            pose[3..].copy_from_slice(&w[3..]);
            target = pose_from_wire(&pose);
        }
        let max_joint_step = self.max_joint_step();
        let mut gripper = cmd.gripper;
        if !gripper.is_finite() {
            v.push(Violation::Gripper { value: gripper });
            gripper = self.last.gripper;
        } else if !(0.0..=850.0).contains(&gripper) {
            v.push(Violation::Gripper { value: gripper });
            gripper = gripper.clamp(0.0, 850.0);
        }
        // Joint limits: the target must be reachable inside them.
        let r = self.ik.solve(&self.last_joints, &target, lim.tcp_offset_mm / 1000.0);
        let reach_ok = r.converged || (r.pos_err < 1e-3 && r.rot_err < 1e-2);
        if !(reach_ok && lim.joints_ok(&r.q)) {
            v.push(Violation::JointLimit { joints: r.q });
            let held = ServoCommand { pose: self.last.pose, gripper };
            self.last = held;
            return (held, v);
        }
        let fastest = fastest_joint(&r.q, &self.last_joints);
        if fastest.1 > max_joint_step {
            let kept = self.shorten(&last_pose, &target, max_joint_step);
            v.push(Violation::JointSpeed {
                joint: fastest.0,
                step_rad: fastest.1,
                max_rad: max_joint_step,
                kept: kept.map_or(0.0, |k| k.0),
            });
            let Some((_, q, short)) = kept else {
                let held = ServoCommand { pose: self.last.pose, gripper };
                self.last = held;
                return (held, v);
            };
            self.last_joints = q;
            self.last = ServoCommand { pose: short, gripper };
            return (self.last, v);
        }
        self.last_joints = r.q;
        self.last = ServoCommand { pose, gripper };
        (self.last, v)
    }

    /// The largest fraction (of 8 bisection halvings, at least 1/256) of the way from `from` to
    /// `to` whose IK solution stays inside the joint limits with no joint moving more than
    /// `max_joint_step`: (fraction, joints, wire pose), or `None` if even the smallest is too fast.
    fn shorten(&self, from: &Pose, to: &Pose, max_joint_step: f32) -> Option<(f32, [f32; 7], [f32; 6])> {
        let offset = self.limits.tcp_offset_mm / 1000.0;
        let at = |t: f32| -> Option<([f32; 7], [f32; 6])> {
            let p = Pose { pos: from.pos.lerp(to.pos, t), rot: from.rot.slerp(to.rot, t).normalize() };
            let r = self.ik.solve(&self.last_joints, &p, offset);
            let reach_ok = r.converged || (r.pos_err < 1e-3 && r.rot_err < 1e-2);
            let ok = reach_ok
                && self.limits.joints_ok(&r.q)
                && fastest_joint(&r.q, &self.last_joints).1 <= max_joint_step;
            let wire = pose_to_wire(&p);
            // The shortened pose must stay inside the box (it is between two points inside it).
            ok.then_some((r.q, wire)).filter(|(_, w)| self.limits.in_box(&[w[0], w[1], w[2]]))
        };
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        let mut best = None;
        for _ in 0..8 {
            let mid = 0.5 * (lo + hi);
            match at(mid) {
                Some((q, w)) => {
                    lo = mid;
                    best = Some((mid, q, w));
                }
                None => hi = mid,
            }
        }
        best
    }
}

/// The joint that moves most between `a` and `b`, and by how much (rad).
fn fastest_joint(a: &[f32; 7], b: &[f32; 7]) -> (usize, f32) {
    (0..7).map(|j| (j, (a[j] - b[j]).abs())).fold((0, 0.0f32), |x, y| if y.1 > x.1 { y } else { x })
}
