//! Turns a world into render primitives: bodies, the xArm7 links and the gripper. The renderer
//! reads the world; the simulator knows nothing of drawing (`docs/architecture.md` §3).

use glam::{Quat, Vec3};

use super::scene::Primitive;
use crate::sim::{Pose, Shape, World, hand, kinematics};

const ARM_COLOR: [f32; 3] = [0.88, 0.88, 0.9];
const JOINT_COLOR: [f32; 3] = [0.35, 0.36, 0.4];
const HAND_COLOR: [f32; 3] = [0.2, 0.2, 0.22];

/// A cylinder primitive from `a` to `b`.
fn segment(a: Vec3, b: Vec3, radius: f32, color: [f32; 3]) -> Option<Primitive> {
    let d = b - a;
    let len = d.length();
    if len < 1e-4 {
        return None;
    }
    let rot = Quat::from_rotation_arc(Vec3::Z, d / len);
    Some(Primitive {
        shape: Shape::Cylinder { half_height: len * 0.5, radius },
        pose: Pose::new((a + b) * 0.5, rot),
        color,
    })
}

impl World {
    /// Everything to draw, in world coordinates.
    pub fn primitives(&self) -> Vec<Primitive> {
        let mut out = Vec::with_capacity(64);
        for b in self.bodies() {
            for p in &b.parts {
                out.push(Primitive { shape: p.shape.clone(), pose: b.pose.mul(&p.local), color: p.color });
            }
        }
        self.push_robot(&mut out);
        out
    }

    fn push_robot(&self, out: &mut Vec<Primitive>) {
        let base = self.robot_base();
        out.push(Primitive {
            shape: Shape::Cylinder { half_height: 0.06, radius: 0.065 },
            pose: base.mul(&Pose::from_pos(Vec3::new(0.0, 0.0, 0.06))),
            color: JOINT_COLOR,
        });
        let frames = kinematics::link_frames(&self.joints());
        let mut prev = base.pos;
        for (k, f) in frames.iter().enumerate() {
            let p = base.transform_point(f.pos);
            if let Some(s) = segment(prev, p, if k < 4 { 0.045 } else { 0.038 }, ARM_COLOR) {
                out.push(s);
            }
            out.push(Primitive {
                shape: Shape::Ball { radius: 0.048 },
                pose: Pose::from_pos(p),
                color: JOINT_COLOR,
            });
            prev = p;
        }
        let tcp = self.tcp_pose();
        let flange = tcp.transform_point(Vec3::new(0.0, 0.0, -kinematics::GRIPPER_TCP_OFFSET));
        let wrist = tcp.transform_point(Vec3::new(0.0, 0.0, -0.075));
        if let Some(s) = segment(flange, wrist, 0.035, HAND_COLOR) {
            out.push(s);
        }
        for (local, shape) in hand::hand_parts(self.gripper_gap()) {
            out.push(Primitive { shape, pose: tcp.mul(&local), color: HAND_COLOR });
        }
    }
}
