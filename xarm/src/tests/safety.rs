//! The safety layer: seeded random commands (including NaN, ±inf and huge values) never leave it
//! outside the workspace box, beyond the step limits, or without an IK solution inside the joint
//! limits.
//!
//! `XARM_SAFETY_CASES` sets the number of commands (default 20 000).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use regen_core::sim::kinematics::{IkSolver, READY_JOINTS, tcp_pose};

use crate::pose::{pose_from_wire, pose_to_wire, rotation_angle};
use crate::safety::{Safety, SafetyLimits, ServoCommand, Violation};

fn cases() -> usize {
    std::env::var("XARM_SAFETY_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000)
}

fn start(limits: &SafetyLimits) -> Safety {
    let pose = pose_to_wire(&tcp_pose(&READY_JOINTS, limits.tcp_offset_mm / 1000.0));
    Safety::new(limits.clone(), 0.01, READY_JOINTS, pose, 850.0).expect("ready pose is safe")
}

fn wild(r: &mut ChaCha8Rng, near: f32, spread: f32) -> f32 {
    match r.random_range(0..12) {
        0 => f32::NAN,
        1 => f32::INFINITY,
        2 => f32::NEG_INFINITY,
        3 => r.random_range(-1e30..1e30),
        4 => f32::MAX,
        _ => near + r.random_range(-spread..spread),
    }
}

#[test]
fn nothing_outside_the_limits_leaves_the_safety_layer() {
    let limits = SafetyLimits::default();
    let mut s = start(&limits);
    let mut r = ChaCha8Rng::seed_from_u64(0x5afe_5afe);
    let t0 = Instant::now();
    let n = cases();
    let (mut violations, mut held) = (0usize, 0usize);
    let check_ik = IkSolver::default();
    for i in 0..n {
        let prev = s.last();
        let prev_q = s.last_joints();
        // Mostly small moves around the last target (so the arm wanders), sometimes wild ones.
        let spread = if i % 3 == 0 { 2000.0 } else { 8.0 };
        let pose: [f32; 6] = std::array::from_fn(|k| {
            if k < 3 { wild(&mut r, prev.pose[k], spread) } else { wild(&mut r, prev.pose[k], 0.2) }
        });
        let gripper = wild(&mut r, 400.0, 1000.0);
        let (out, v) = s.clip(&ServoCommand { pose, gripper });
        violations += v.len();
        held += v
            .iter()
            .any(|x| matches!(x, Violation::JointLimit { .. } | Violation::JointSpeed { kept: 0.0, .. }))
            as usize;
        assert!(out.pose.iter().all(|x| x.is_finite()), "non-finite output {out:?}");
        let p = [out.pose[0], out.pose[1], out.pose[2]];
        assert!(limits.in_box(&p), "case {i}: {p:?} outside the box");
        let step = ((0..3).map(|k| (out.pose[k] - prev.pose[k]).powi(2)).sum::<f32>()).sqrt();
        assert!(step <= s.max_step_mm() + 1e-3, "case {i}: step {step} mm");
        let rot = rotation_angle(pose_from_wire(&prev.pose).rot, pose_from_wire(&out.pose).rot);
        assert!(rot <= s.max_rot_step() + 1e-4, "case {i}: rotation step {rot}");
        let dq = (0..7).map(|j| (s.last_joints()[j] - prev_q[j]).abs()).fold(0.0, f32::max);
        assert!(dq <= s.max_joint_step() + 1e-6, "case {i}: joint step {dq}");
        assert!((0.0..=850.0).contains(&out.gripper), "case {i}: gripper {}", out.gripper);
        // Reachable inside the joint limits: the layer's own joints and an independent solve.
        assert!(limits.joints_ok(&s.last_joints()), "case {i}: joints {:?}", s.last_joints());
        if i % 50 == 0 {
            let q = check_ik.solve(&prev_q, &pose_from_wire(&out.pose), limits.tcp_offset_mm / 1000.0);
            assert!(q.pos_err < 2e-3, "case {i}: output not reachable ({} m)", q.pos_err);
        }
    }
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    println!("safety: {n} random commands in {ms:.0} ms, {violations} violations, {held} held");
    assert!(violations > n / 4, "the generator must exercise the limits");
}

#[test]
fn each_limit_is_reported() {
    let limits = SafetyLimits::default();
    let mut s = start(&limits);
    let p = s.last().pose;
    // NaN keeps the last value.
    let (out, v) = s.clip(&ServoCommand { pose: [f32::NAN, p[1], p[2], p[3], p[4], p[5]], gripper: 850.0 });
    assert_eq!(out.pose[0], p[0]);
    assert!(v.contains(&Violation::NonFinite { component: 0 }), "{v:?}");
    // A big jump is shortened to one step.
    let (out, v) =
        s.clip(&ServoCommand { pose: [p[0] + 100.0, p[1], p[2], p[3], p[4], p[5]], gripper: 850.0 });
    assert!(v.iter().any(|x| matches!(x, Violation::StepTooLarge { .. })), "{v:?}");
    assert!((out.pose[0] - p[0] - s.max_step_mm()).abs() < 0.01, "{out:?}");
    // Outside the box: clamped (and then step-limited).
    let (_, v) = s.clip(&ServoCommand { pose: [p[0], p[1], -500.0, p[3], p[4], p[5]], gripper: 850.0 });
    assert!(v.iter().any(|x| matches!(x, Violation::OutsideWorkspace { axis: 2, .. })), "{v:?}");
    // A big rotation is shortened.
    let q = s.last().pose;
    let (out, v) = s.clip(&ServoCommand { pose: [q[0], q[1], q[2], q[3] + 1.0, q[4], q[5]], gripper: 850.0 });
    assert!(v.iter().any(|x| matches!(x, Violation::RotationTooLarge { .. })), "{v:?}");
    let ang = rotation_angle(pose_from_wire(&q).rot, pose_from_wire(&out.pose).rot);
    assert!(ang <= s.max_rot_step() + 1e-4 && ang > 0.0, "{ang}");
    // Gripper out of range.
    let (out, v) = s.clip(&ServoCommand { pose: s.last().pose, gripper: 5000.0 });
    assert_eq!(out.gripper, 850.0);
    assert!(matches!(v[..], [Violation::Gripper { .. }]), "{v:?}");
    // A clean command passes untouched.
    let c = ServoCommand { pose: s.last().pose, gripper: 0.0 };
    let (out, v) = s.clip(&c);
    assert!(v.is_empty(), "{v:?}");
    assert_eq!(out, c);
}

#[test]
fn a_too_fast_joint_step_is_shortened_not_held() {
    // 0.2 rad/s at 100 Hz: 0.002 rad per command; a 0.01 rad yaw turns the wrist ~0.01 rad.
    let limits = SafetyLimits { max_joint_speed_rad_s: 0.2, ..SafetyLimits::default() };
    let mut s = start(&limits);
    let (p, q0) = (s.last().pose, s.last_joints());
    let (out, v) =
        s.clip(&ServoCommand { pose: [p[0], p[1], p[2], p[3], p[4], p[5] + 0.01], gripper: 850.0 });
    let kept = match v[..] {
        [Violation::JointSpeed { kept, step_rad, max_rad, .. }] => {
            assert!(step_rad > max_rad, "{v:?}");
            kept
        }
        _ => panic!("expected one joint-speed violation, got {v:?}"),
    };
    assert!(kept > 0.05 && kept < 0.5, "kept {kept}");
    let dq = (0..7).map(|j| (s.last_joints()[j] - q0[j]).abs()).fold(0.0, f32::max);
    assert!(dq <= s.max_joint_step() + 1e-6 && dq > 0.5 * s.max_joint_step(), "joint step {dq}");
    let ang = rotation_angle(pose_from_wire(&p).rot, pose_from_wire(&out.pose).rot);
    assert!((ang - kept * 0.01).abs() < 2e-4, "turned {ang} rad for {kept} of 0.01");
    assert!(v[0].to_string().contains("shortened"), "{}", v[0]);
}

#[test]
fn unsafe_starts_and_limits_are_refused() {
    let limits = SafetyLimits::default();
    let pose = pose_to_wire(&tcp_pose(&READY_JOINTS, 0.172));
    let mut far = pose;
    far[2] = 2000.0;
    assert!(Safety::new(limits.clone(), 0.01, READY_JOINTS, far, 850.0).is_err());
    let mut q = READY_JOINTS;
    q[3] = -0.19; // J4 at its lower limit
    assert!(Safety::new(limits.clone(), 0.01, q, pose, 850.0).is_err());
    let bad = SafetyLimits { max_speed_mm_s: f32::NAN, ..limits.clone() };
    assert!(Safety::new(bad, 0.01, READY_JOINTS, pose, 850.0).is_err());
    let empty = SafetyLimits { workspace_min: [500.0, 0.0, 0.0], workspace_max: [400.0, 1.0, 1.0], ..limits };
    assert!(empty.validate().is_err());
}
