//! Cameras as the simulator places them: a pinhole pose (eye, target, up) and its intrinsics. The
//! renderer reads them; the simulator never draws.

use glam::{Mat4, Vec3};

/// A pinhole camera looking from `eye` at `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position, world frame, metres.
    pub eye: Vec3,
    /// Point looked at.
    pub target: Vec3,
    /// Up direction.
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f32,
    /// Near plane, metres.
    pub near: f32,
    /// Far plane, metres.
    pub far: f32,
}

impl Camera {
    /// Right-handed view matrix.
    pub fn view(&self) -> Mat4 {
        glam::camera::rh::view::look_at_mat4(self.eye, self.target, self.up)
    }

    /// Perspective projection (square image, wgpu depth range 0..1).
    pub fn proj(&self) -> Mat4 {
        glam::camera::rh::proj::directx::perspective(self.fov_y_deg.to_radians(), 1.0, self.near, self.far)
    }

    /// `proj * view`.
    pub fn view_proj(&self) -> Mat4 {
        self.proj() * self.view()
    }
}
