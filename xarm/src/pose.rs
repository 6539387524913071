//! Conversions between the wire's TCP pose `[x, y, z (mm), roll, pitch, yaw (rad)]` and the
//! simulator's [`Pose`] (metres, unit quaternion).
//!
//! The xArm's roll/pitch/yaw are fixed-axis XYZ angles: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`
//! (`docs/xarm-protocol.md` §3.3). Conversions run in f64.

use regen_core::glam::{DMat3, DQuat, DVec3, Quat, Vec3};
use regen_core::sim::Pose;

/// Millimetres per metre.
pub const MM_PER_M: f32 = 1000.0;

/// A wire pose (mm, rad) as a [`Pose`] (m, quaternion).
pub fn pose_from_wire(p: &[f32; 6]) -> Pose {
    let [x, y, z, roll, pitch, yaw] = p.map(f64::from);
    let r = DMat3::from_rotation_z(yaw) * DMat3::from_rotation_y(pitch) * DMat3::from_rotation_x(roll);
    Pose {
        pos: Vec3::new((x / 1000.0) as f32, (y / 1000.0) as f32, (z / 1000.0) as f32),
        rot: DQuat::from_mat3(&r).normalize().as_quat(),
    }
}

/// A [`Pose`] as a wire pose (mm, rad). Roll and yaw are in (−π, π], pitch in [−π/2, π/2].
pub fn pose_to_wire(p: &Pose) -> [f32; 6] {
    let [roll, pitch, yaw] = rpy_of_quat(p.rot);
    let pos = p.pos.as_dvec3() * 1000.0;
    [pos.x as f32, pos.y as f32, pos.z as f32, roll as f32, pitch as f32, yaw as f32]
}

/// Roll, pitch, yaw (rad) of a rotation (f64).
pub fn rpy_of_quat(q: Quat) -> [f64; 3] {
    let m = DMat3::from_quat(q.as_dquat().normalize());
    // Column-major: m.col(j)[i] = R[i][j].
    let r = |i: usize, j: usize| m.col(j)[i];
    let pitch = (-r(2, 0)).clamp(-1.0, 1.0).asin();
    let (roll, yaw) = if r(2, 0).abs() < 1.0 - 1e-9 {
        (r(2, 1).atan2(r(2, 2)), r(1, 0).atan2(r(0, 0)))
    } else {
        // Gimbal lock: put everything into yaw.
        (0.0, (-r(0, 1)).atan2(r(1, 1)))
    };
    [roll, pitch, yaw]
}

/// The angle between two rotations, radians.
pub fn rotation_angle(a: Quat, b: Quat) -> f32 {
    let d = (a.as_dquat().normalize().conjugate() * b.as_dquat().normalize()).normalize();
    (2.0 * d.w.abs().min(1.0).acos()) as f32
}

/// A TCP offset given on the wire (mm, rad) applied after the flange: `tcp = flange · offset`.
pub fn apply_offset(flange: &Pose, offset: &[f32; 6]) -> Pose {
    flange.mul(&pose_from_wire(offset))
}

/// The flange pose that puts the TCP (at `offset` from the flange) at `tcp`.
pub fn remove_offset(tcp: &Pose, offset: &[f32; 6]) -> Pose {
    tcp.mul(&pose_from_wire(offset).inverse())
}

/// Euclidean distance of the positions of two wire poses, mm.
pub fn wire_distance(a: &[f32; 6], b: &[f32; 6]) -> f32 {
    let d = DVec3::new(f64::from(a[0] - b[0]), f64::from(a[1] - b[1]), f64::from(a[2] - b[2]));
    d.length() as f32
}

/// The wire pose `p` with each non-finite entry replaced by the entry of `current` (the SDK sends
/// +inf for "unspecified").
pub fn fill_unspecified<const N: usize>(p: &[f32; N], current: &[f32; N]) -> [f32; N] {
    std::array::from_fn(|i| if p[i].is_finite() { p[i] } else { current[i] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use regen_core::sim::kinematics::flange_pose;
    use std::f32::consts::PI;

    #[test]
    fn wire_pose_round_trips() {
        for p in [
            [206.0, 0.0, 120.5, PI, 0.0, 0.0],
            [100.0, -50.0, 300.0, 0.3, -0.4, 2.0],
            [0.0, 0.0, 0.0, -2.5, 1.2, -3.0],
        ] {
            let back = pose_to_wire(&pose_from_wire(&p));
            let a = pose_from_wire(&p);
            let b = pose_from_wire(&back);
            assert!((a.pos - b.pos).length() < 1e-6);
            assert!(rotation_angle(a.rot, b.rot) < 1e-5, "{p:?} -> {back:?}");
        }
    }

    #[test]
    fn zero_joints_give_the_documented_home_pose() {
        // §5.3: all zero -> (206.0, 0, 120.5, 180°, 0, 0).
        let w = pose_to_wire(&flange_pose(&[0.0; 7]));
        assert!((w[0] - 206.0).abs() < 0.01 && w[1].abs() < 0.01 && (w[2] - 120.5).abs() < 0.01, "{w:?}");
        assert!((w[3].abs() - PI).abs() < 1e-4 && w[4].abs() < 1e-4 && w[5].abs() < 1e-4, "{w:?}");
        // J1 = 90° -> yaw 90°.
        let w = pose_to_wire(&flange_pose(&[PI / 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert!((w[1] - 206.0).abs() < 0.01 && (w[5] - PI / 2.0).abs() < 1e-4, "{w:?}");
    }

    #[test]
    fn offsets_invert() {
        let flange = pose_from_wire(&[300.0, 20.0, 400.0, PI, 0.1, 0.2]);
        let off = [0.0, 0.0, 172.0, 0.0, 0.0, 0.0];
        let tcp = apply_offset(&flange, &off);
        let back = remove_offset(&tcp, &off);
        assert!((back.pos - flange.pos).length() < 1e-6);
        assert!((tcp.pos - (flange.pos + flange.rot * Vec3::Z * 0.172)).length() < 1e-6);
        assert_eq!(fill_unspecified(&[1.0, f32::INFINITY], &[5.0, 6.0]), [1.0, 6.0]);
    }
}
