//! A deterministic tabletop scene and orbiting cameras, for benchmarks, tests and demos.

use glam::{Quat, Vec3};

use super::scene::{Camera, Primitive};
use crate::sim::{Pose, Shape};

/// A table top plus `count - 1` objects (boxes, cylinders, balls, convex hulls) on a grid over it.
pub fn sample_scene(count: usize) -> Vec<Primitive> {
    let mut prims = Vec::with_capacity(count);
    if count == 0 {
        return prims;
    }
    prims.push(Primitive {
        shape: Shape::cuboid(1.0, 1.0, 0.04),
        pose: Pose::from_pos(Vec3::new(0.0, 0.0, -0.02)),
        color: [0.55, 0.40, 0.25],
    });
    let n = count - 1;
    let side = (n as f32).sqrt().ceil().max(1.0) as usize;
    let pitch = 0.8 / side as f32;
    let hull = vec![
        Vec3::new(-0.03, -0.03, 0.0),
        Vec3::new(0.03, -0.03, 0.0),
        Vec3::new(0.03, 0.03, 0.0),
        Vec3::new(-0.03, 0.03, 0.0),
        Vec3::new(0.0, 0.0, 0.06),
    ];
    for k in 0..n {
        let (gx, gy) = ((k % side) as f32, (k / side) as f32);
        let x = -0.4 + pitch * (gx + 0.5);
        let y = -0.4 + pitch * (gy + 0.5);
        let hue = k as f32 / n.max(1) as f32;
        let color = hue_to_rgb(hue);
        let (shape, z) = match k % 4 {
            0 => (Shape::cuboid(0.05, 0.04, 0.06), 0.03),
            1 => (Shape::cylinder(0.05, 0.08), 0.04),
            2 => (Shape::Ball { radius: 0.03 }, 0.03),
            _ => (Shape::ConvexHull { points: hull.clone() }, 0.0),
        };
        let pose = Pose::new(Vec3::new(x, y, z), Quat::from_rotation_z(0.7 * k as f32));
        prims.push(Primitive { shape, pose, color });
    }
    prims
}

/// Camera `i` of `n` on a circle around the table, looking at its centre from above the front.
pub fn orbit_camera(i: usize, n: usize) -> Camera {
    let a = std::f32::consts::TAU * i as f32 / n.max(1) as f32;
    Camera {
        eye: Vec3::new(1.1 * a.cos(), 1.1 * a.sin(), 0.8),
        target: Vec3::ZERO,
        up: Vec3::Z,
        fov_y_deg: 45.0,
        near: 0.05,
        far: 5.0,
    }
}

/// A saturated colour for `h` in [0, 1).
fn hue_to_rgb(h: f32) -> [f32; 3] {
    let f = |n: f32| {
        let k = (n + h * 6.0) % 6.0;
        1.0 - k.min(4.0 - k).clamp(0.0, 1.0)
    };
    [f(5.0), f(3.0), f(1.0)]
}
