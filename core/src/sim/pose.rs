//! Rigid transforms (position + unit quaternion), serialisable.

use glam::{Mat4, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// A rigid transform: rotate by `rot`, then translate by `pos`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation, metres.
    pub pos: Vec3,
    /// Rotation (unit quaternion).
    pub rot: Quat,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose { pos: Vec3::ZERO, rot: Quat::IDENTITY };

    /// A pure translation.
    pub fn from_pos(pos: Vec3) -> Self {
        Pose { pos, rot: Quat::IDENTITY }
    }

    /// Translation plus rotation.
    pub fn new(pos: Vec3, rot: Quat) -> Self {
        Pose { pos, rot }
    }

    /// Translation plus a yaw (rotation about +z), radians.
    pub fn from_xyz_yaw(x: f32, y: f32, z: f32, yaw: f32) -> Self {
        Pose { pos: Vec3::new(x, y, z), rot: Quat::from_rotation_z(yaw) }
    }

    /// `self * other`: apply `other` first, then `self`.
    pub fn mul(&self, other: &Pose) -> Pose {
        Pose { pos: self.pos + self.rot * other.pos, rot: (self.rot * other.rot).normalize() }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let rot = self.rot.conjugate();
        Pose { pos: -(rot * self.pos), rot }
    }

    /// Transform a point.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.pos + self.rot * p
    }

    /// Transform a direction.
    pub fn transform_vector(&self, v: Vec3) -> Vec3 {
        self.rot * v
    }

    /// The 4x4 matrix.
    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_rotation_translation(self.rot, self.pos)
    }

    /// Convert to parry's pose type.
    pub fn to_parry(&self) -> parry3d::math::Pose3 {
        parry3d::math::Pose3::from_parts(self.pos, self.rot)
    }
}
