//! A suite scene: bodies, robot placement and the agentview camera.

use glam::Vec3;

use crate::render::Camera;
use crate::sim::{Body, Pose, WorldSpec};

/// Everything a task's init state places in the world.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Bodies (table first).
    pub bodies: Vec<Body>,
    /// Robot base pose.
    pub robot_base: Pose,
    /// Height of the work surface (table top or floor).
    pub surface_z: f32,
    /// Per-joint spread of the initial arm posture, radians.
    pub joint_noise: f32,
}

impl Scene {
    /// The agentview camera: in front of the table, looking back at the robot (as LIBERO's).
    pub fn agentview(&self) -> Camera {
        let z = self.surface_z;
        Camera {
            eye: Vec3::new(0.5, 0.0, z + 0.7),
            target: Vec3::new(-0.14, 0.0, z),
            up: Vec3::Z,
            fov_y_deg: 50.0,
            near: 0.05,
            far: 4.0,
        }
    }

    /// The static world description.
    pub fn spec(self, control_hz: f32) -> WorldSpec {
        let agentview = self.agentview();
        WorldSpec { bodies: self.bodies, robot_base: self.robot_base, control_hz, agentview }
    }
}
