//! xArm7 forward kinematics, geometric Jacobian and damped-least-squares inverse kinematics.
//!
//! Geometry: the Modified D-H (Craig) table of the xArm7 (`docs/xarm-protocol.md` §5.1), per
//! link `RotX(alpha)·TransX(a)·RotZ(theta)·TransZ(d)`, all theta offsets zero. Every joint turns
//! about the local +z axis of its MDH frame. The flange (`link_eef`) coincides with the joint-7
//! frame. Everything here is in **metres and radians**, in the robot base frame (z up); the
//! controller protocol uses millimetres on the wire.
//!
//! All maths runs in `f64` internally; the public API takes and returns `f32`.

use std::f32::consts::{PI, TAU};

use glam::{DMat3, DQuat, DVec3};

use super::pose::Pose;

mod ik;
mod linalg;

pub use ik::{IkResult, IkSolver};

/// Number of arm joints.
pub const DOF: usize = 7;

/// Joint position limits `(min, max)` in radians: the SDK table for type "7 (X4, current)"
/// (§5.4). The continuous joints J1, J3, J5, J7 are limited to ±2π as on the controller.
pub const JOINT_LIMITS: [(f32, f32); DOF] = [
    (-TAU, TAU),
    (-2.059488, 2.094395),
    (-TAU, TAU),
    (-0.191986, 3.92699),
    (-TAU, TAU),
    (-1.692969, PI),
    (-TAU, TAU),
];

/// Distance from the flange to the xArm Gripper TCP along the flange's local +z, metres (§3.6).
pub const GRIPPER_TCP_OFFSET: f32 = 0.172;

/// A "ready" posture for tabletop work, radians: with [`GRIPPER_TCP_OFFSET`] the TCP sits at
/// (0.40, 0.0, 0.25) m in the base frame, pointing straight down (TCP z = −base z, TCP x = +base x,
/// i.e. xArm rpy (180°, 0, 0)), elbow up, all joints well inside their limits. Found with
/// [`IkSolver`] from the seed (0, 0, 0, π/2, 0, π/2, 0); J1, J3, J5, J7 are zero (planar arm).
pub const READY_JOINTS: [f32; DOF] = [0.0, -0.259044, 0.0, 0.961664, 0.0, 1.220708, 0.0];

/// MDH rows `[d, a, sin(alpha), cos(alpha)]`, metres (alpha is 0 or ±π/2, so sin/cos are exact).
const MDH: [[f64; 4]; DOF] = [
    [0.267, 0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0, 0.0],
    [0.293, 0.0, 1.0, 0.0],
    [0.0, 0.0525, 1.0, 0.0],
    [0.3425, 0.0775, 1.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.097, 0.076, -1.0, 0.0],
];

/// Base-frame rotation and origin of each joint frame 1..7.
type Frames = [(DMat3, DVec3); DOF];

fn frames64(q: &[f64; DOF]) -> Frames {
    let mut r = DMat3::IDENTITY;
    let mut p = DVec3::ZERO;
    let mut out = [(DMat3::IDENTITY, DVec3::ZERO); DOF];
    for (i, o) in out.iter_mut().enumerate() {
        let [d, a, sa, ca] = MDH[i];
        // TransX(a), then RotX(alpha), then RotZ(theta), then TransZ(d) (column operations).
        p += r.x_axis * a;
        let y = r.y_axis * ca + r.z_axis * sa;
        let z = r.z_axis * ca - r.y_axis * sa;
        let (s, c) = q[i].sin_cos();
        let x = r.x_axis * c + y * s;
        let y = y * c - r.x_axis * s;
        r = DMat3::from_cols(x, y, z);
        p += z * d;
        *o = (r, p);
    }
    out
}

fn to_pose(r: &DMat3, p: DVec3) -> Pose {
    Pose { pos: p.as_vec3(), rot: DQuat::from_mat3(r).normalize().as_quat() }
}

fn q64(q: &[f32; DOF]) -> [f64; DOF] {
    q.map(f64::from)
}

/// TCP rotation and position from the joint frames.
fn tcp64(f: &Frames, tcp_offset: f64) -> (DMat3, DVec3) {
    let (r, p) = f[DOF - 1];
    (r, p + r.z_axis * tcp_offset)
}

/// Base-frame poses of the joint frames 1..7 (indices 0..=6) and the flange (index 7, which
/// coincides with frame 7), for joint angles `q`. Frame `i` turns with joint `i` about its local +z;
/// use these to place the link meshes (link `i` is rigid with frame `i`, link 0 with the base).
pub fn link_frames(q: &[f32; DOF]) -> [Pose; DOF + 1] {
    let f = frames64(&q64(q));
    let mut out = [Pose::IDENTITY; DOF + 1];
    for (o, (r, p)) in out.iter_mut().zip(f.iter()) {
        *o = to_pose(r, *p);
    }
    out[DOF] = out[DOF - 1];
    out
}

/// Base-frame pose of the flange (tool mounting face) for joint angles `q`.
pub fn flange_pose(q: &[f32; DOF]) -> Pose {
    let (r, p) = frames64(&q64(q))[DOF - 1];
    to_pose(&r, p)
}

/// Base-frame pose of the tool centre point: the flange pose translated by `tcp_offset` metres
/// along the flange's local +z (use [`GRIPPER_TCP_OFFSET`] for the xArm Gripper).
pub fn tcp_pose(q: &[f32; DOF], tcp_offset: f32) -> Pose {
    let (r, p) = tcp64(&frames64(&q64(q)), f64::from(tcp_offset));
    to_pose(&r, p)
}

/// Geometric Jacobian, f64, rows (vx, vy, vz, wx, wy, wz) in the base frame; `rot_w` scales the
/// angular rows.
fn jacobian64(f: &Frames, p_tcp: DVec3, rot_w: f64) -> [[f64; DOF]; 6] {
    let mut j = [[0.0; DOF]; 6];
    for (i, (r, p)) in f.iter().enumerate() {
        let z = r.z_axis;
        let v = z.cross(p_tcp - *p);
        let col = [v.x, v.y, v.z, z.x * rot_w, z.y * rot_w, z.z * rot_w];
        for (row, c) in j.iter_mut().zip(col) {
            row[i] = c;
        }
    }
    j
}

/// The geometric Jacobian of the TCP (at `tcp_offset` beyond the flange) for joint angles `q`:
/// `J[row][joint]`, rows (vx, vy, vz, wx, wy, wz) in the base frame, so that the TCP linear
/// velocity (m/s) and angular velocity (rad/s) are `J · q̇`. Column `i` is
/// `[z_i × (p_tcp − p_i); z_i]` with `z_i`, `p_i` the axis and origin of joint frame `i`.
pub fn jacobian(q: &[f32; DOF], tcp_offset: f32) -> [[f32; DOF]; 6] {
    let f = frames64(&q64(q));
    let (_, p) = tcp64(&f, f64::from(tcp_offset));
    jacobian64(&f, p, 1.0).map(|row| row.map(|v| v as f32))
}

/// `q` clamped into [`JOINT_LIMITS`]; non-finite entries become 0 (then clamped).
pub fn clamp_to_limits(q: &[f32; DOF]) -> [f32; DOF] {
    let mut out = *q;
    for (v, &(lo, hi)) in out.iter_mut().zip(JOINT_LIMITS.iter()) {
        *v = if v.is_finite() { v.clamp(lo, hi) } else { 0.0f32.clamp(lo, hi) };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat3, Vec3};

    /// Tiny deterministic xorshift64 PRNG for tests.
    pub(super) struct XorShift(pub u64);

    impl XorShift {
        /// Uniform in [lo, hi).
        pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
        }

        /// A random configuration within the joint limits.
        pub fn joints(&mut self) -> [f32; DOF] {
            std::array::from_fn(|i| self.range(JOINT_LIMITS[i].0, JOINT_LIMITS[i].1))
        }
    }

    /// Angle between two rotation matrices, from their Frobenius distance (well conditioned).
    fn mat_angle(a: &Mat3, b: &Mat3) -> f32 {
        let d = *a - *b;
        let f = (d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()).sqrt();
        2.0 * (f / (2.0 * 2f32.sqrt())).min(1.0).asin()
    }

    #[test]
    fn fk_matches_protocol_test_vectors() {
        // §5.3: joints (deg) -> flange (x, y, z mm, roll, pitch, yaw deg).
        let cases: [([f32; 7], [f32; 6]); 5] = [
            ([0.0; 7], [206.0, 0.0, 120.5, 180.0, 0.0, 0.0]),
            ([90.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 206.0, 120.5, 180.0, 0.0, 90.0]),
            ([0.0, 0.0, 0.0, 90.0, 0.0, 90.0, 0.0], [471.0, 0.0, 540.5, 180.0, 0.0, 0.0]),
            ([0.0, -30.0, 0.0, 60.0, 0.0, 90.0, 0.0], [317.466, 0.0, 527.495, 180.0, 0.0, 0.0]),
            (
                [10.0, 20.0, -15.0, 45.0, 5.0, 30.0, -20.0],
                [431.068, -43.199, 148.788, 178.653, 4.801, 11.195],
            ),
        ];
        for (deg, [x, y, z, roll, pitch, yaw]) in cases {
            let q = deg.map(f32::to_radians);
            let p = flange_pose(&q);
            let want = Vec3::new(x, y, z) / 1000.0;
            assert!((p.pos - want).length() < 0.5e-3, "{deg:?}: {:?} vs {want:?}", p.pos);
            let r_want = Mat3::from_rotation_z(yaw.to_radians())
                * Mat3::from_rotation_y(pitch.to_radians())
                * Mat3::from_rotation_x(roll.to_radians());
            let ang = mat_angle(&Mat3::from_quat(p.rot), &r_want);
            assert!(ang < 0.1f32.to_radians(), "{deg:?}: rotation off by {} deg", ang.to_degrees());
            // The TCP is the flange moved along its own z.
            let t = tcp_pose(&q, GRIPPER_TCP_OFFSET);
            assert!((t.pos - (p.pos + p.rot * Vec3::Z * GRIPPER_TCP_OFFSET)).length() < 1e-6);
        }
    }

    #[test]
    fn link_frames_are_consistent() {
        let q = [0.3, -0.4, 0.5, 1.2, -0.6, 0.9, 0.2];
        let f = link_frames(&q);
        assert!((f[0].pos - Vec3::new(0.0, 0.0, 0.267)).length() < 1e-6);
        assert!((f[0].rot * Vec3::Z - Vec3::Z).length() < 1e-6);
        assert_eq!(f[7], f[6]);
        assert_eq!(f[7], flange_pose(&q));
        // Frame 2 shares its origin with frame 1 (d2 = a1 = 0).
        assert!((f[1].pos - f[0].pos).length() < 1e-6);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = XorShift(0x5eed_1234_abcd_9876);
        let h = 1e-6;
        for _ in 0..50 {
            let q = rng.joints();
            let q0 = q64(&q);
            let f = frames64(&q0);
            let (_, p) = tcp64(&f, 0.172);
            let j = jacobian64(&f, p, 1.0);
            for i in 0..DOF {
                let (mut qp, mut qm) = (q0, q0);
                qp[i] += h;
                qm[i] -= h;
                let (rp, pp) = tcp64(&frames64(&qp), 0.172);
                let (rm, pm) = tcp64(&frames64(&qm), 0.172);
                let v = (pp - pm) / (2.0 * h);
                let dr = DQuat::from_mat3(&rp) * DQuat::from_mat3(&rm).conjugate();
                let dr = if dr.w < 0.0 { -dr } else { dr };
                let w = dr.to_scaled_axis() / (2.0 * h);
                let fd = [v.x, v.y, v.z, w.x, w.y, w.z];
                for (row, want) in fd.iter().enumerate() {
                    assert!((j[row][i] - want).abs() < 1e-6, "J[{row}][{i}] {} vs {want}", j[row][i]);
                }
            }
            // The public f32 Jacobian is the same matrix.
            let jf = jacobian(&q, 0.172);
            for (a, b) in jf.iter().flatten().zip(j.iter().flatten()) {
                assert!((f64::from(*a) - b).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn clamp_handles_out_of_range_and_nan() {
        let q = clamp_to_limits(&[10.0, -3.0, f32::NAN, 5.0, f32::INFINITY, -2.0, -7.0]);
        assert_eq!(q, [TAU, -2.059488, 0.0, 3.92699, 0.0, -1.692969, -TAU]);
        let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
        assert_eq!(clamp_to_limits(&q), q);
    }
}
