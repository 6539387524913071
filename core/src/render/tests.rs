//! Renderer tests, each on both engines: wgpu (on whatever adapter the machine has: lavapipe on
//! CI) and the CPU rasteriser.

use glam::Vec3;

use super::sample::{orbit_camera, sample_scene};
use super::{BACKGROUND, Camera, Primitive, Renderer, View};
use crate::data::Image;
use crate::sim::{Pose, Shape};

/// Both engines at `res`: wgpu first, then the CPU rasteriser.
fn engines(res: u32) -> [Renderer; 2] {
    [super::test_wgpu_renderer(res), Renderer::cpu(res).expect("cpu engine")]
}

fn camera_at(eye: Vec3) -> Camera {
    Camera { eye, target: Vec3::ZERO, up: Vec3::Z, fov_y_deg: 45.0, near: 0.05, far: 10.0 }
}

fn cube(size: f32, pos: Vec3, color: [f32; 3]) -> Primitive {
    Primitive { shape: Shape::cuboid(size, size, size), pose: Pose::from_pos(pos), color }
}

const RED: [f32; 3] = [1.0, 0.0, 0.0];
const BLUE: [f32; 3] = [0.0, 0.0, 1.0];

fn is_red([r, g, b]: [u8; 3]) -> bool {
    r > 100 && g < 40 && b < 40
}

fn is_background(px: [u8; 3]) -> bool {
    px.iter().zip(BACKGROUND).all(|(&c, want)| (c as f64 - want * 255.0).abs() <= 2.0)
}

fn render_one(r: &mut Renderer, prims: &[Primitive], camera: Camera) -> Image {
    let mut images = r.render_blocking(&[View { primitives: prims, camera }]).expect("render");
    assert_eq!(images.len(), 1);
    images.remove(0)
}

#[test]
fn red_cube_is_red_in_the_centre_and_background_in_the_corners() {
    for mut r in engines(64) {
        assert_eq!(r.res(), 64);
        assert!(!r.adapter_info().is_empty());
        let img = render_one(&mut r, &[cube(0.3, Vec3::ZERO, RED)], camera_at(Vec3::new(1.2, 0.0, 0.6)));
        assert_eq!((img.width, img.height, img.data.len()), (64, 64, 64 * 64 * 3));
        assert!(is_red(img.pixel(32, 32)), "centre {:?}", img.pixel(32, 32));
        for (x, y) in [(0, 0), (63, 0), (0, 63), (63, 63)] {
            assert!(is_background(img.pixel(x, y)), "corner {:?}", img.pixel(x, y));
        }
        // The lit top face is brighter than the side face facing the camera, so it reads as 3-D.
        let top = img.pixel(32, 26);
        let side = img.pixel(32, 40);
        assert!(is_red(top) && is_red(side) && top[0] > side[0] + 30, "top {top:?} side {side:?}");
    }
}

#[test]
fn depth_test_keeps_the_nearest_surface() {
    for mut r in engines(32) {
        let near = cube(0.1, Vec3::new(1.0, 0.0, 0.0), BLUE);
        let far = cube(0.8, Vec3::ZERO, RED);
        let camera = camera_at(Vec3::new(2.0, 0.0, 0.0));
        for prims in [[near.clone(), far.clone()], [far, near]] {
            let img = render_one(&mut r, &prims, camera);
            let [red, green, blue] = img.pixel(16, 16);
            assert!(blue > 80 && red < 30 && green < 30, "centre {:?}", [red, green, blue]);
            assert!(is_red(img.pixel(16, 10)), "far box around the near one {:?}", img.pixel(16, 10));
        }
    }
}

#[test]
fn a_batch_equals_each_view_rendered_alone() {
    for mut r in engines(48) {
        let scene = sample_scene(20);
        let views: Vec<View> =
            (0..11).map(|i| View { primitives: &scene, camera: orbit_camera(i, 11) }).collect();
        let batch = r.render_blocking(&views).expect("batch");
        assert_eq!(batch.len(), views.len());
        for (i, v) in views.iter().enumerate() {
            let alone = render_one(&mut r, v.primitives, v.camera);
            let diff: Vec<(usize, u8, u8)> = alone
                .data
                .iter()
                .zip(&batch[i].data)
                .enumerate()
                .filter(|(_, (a, b))| a != b)
                .map(|(k, (a, b))| (k / 3, *a, *b))
                .collect();
            assert!(diff.is_empty(), "view {i} differs between batch and alone: {diff:?}");
            assert!(!is_background(alone.pixel(24, 24)), "view {i} shows the table");
        }
        // Empty batches and empty scenes are fine.
        assert!(r.render_blocking(&[]).expect("empty").is_empty());
        let empty = render_one(&mut r, &[], orbit_camera(0, 1));
        assert!(empty.data.chunks(3).all(|p| is_background([p[0], p[1], p[2]])));
    }
}

#[test]
fn long_batches_are_split_and_layers_grow() {
    for mut r in engines(16) {
        let scene = sample_scene(6);
        let n = r.max_batch() + 3;
        let views: Vec<View> =
            (0..n).map(|i| View { primitives: &scene, camera: orbit_camera(i % 5, 5) }).collect();
        let images = r.render_blocking(&views).expect("long batch");
        assert_eq!(images.len(), n);
        for (i, img) in images.iter().enumerate() {
            assert!(*img == images[i % 5], "view {i} differs from view {}", i % 5);
        }
    }
}

#[test]
fn convex_hull_renders() {
    for mut r in engines(32) {
        let points = vec![
            Vec3::new(0.2, 0.0, 0.0),
            Vec3::new(-0.2, 0.0, 0.0),
            Vec3::new(0.0, 0.2, 0.0),
            Vec3::new(0.0, -0.2, 0.0),
            Vec3::new(0.0, 0.0, 0.2),
            Vec3::new(0.0, 0.0, -0.2),
            Vec3::new(0.0, 0.0, 0.0), // interior point
        ];
        let hull =
            Primitive { shape: Shape::ConvexHull { points }, pose: Pose::IDENTITY, color: [0.0, 1.0, 0.0] };
        let degenerate =
            Primitive { shape: Shape::ConvexHull { points: vec![Vec3::ZERO; 3] }, ..hull.clone() };
        let img = render_one(&mut r, &[hull, degenerate], camera_at(Vec3::new(1.0, 0.3, 0.5)));
        let [red, green, blue] = img.pixel(16, 16);
        assert!(green > 80 && red < 30 && blue < 30, "centre {:?}", [red, green, blue]);
        assert!(is_background(img.pixel(0, 0)));
    }
}

#[test]
fn images_are_upright_and_not_mirrored() {
    for mut r in engines(32) {
        let camera = camera_at(Vec3::new(2.0, 0.0, 0.0));
        let ball = |pos: Vec3| Primitive {
            shape: Shape::Ball { radius: 0.1 },
            pose: Pose::from_pos(pos),
            color: RED,
        };
        // Above the look-at point: top half only.
        let img = render_one(&mut r, &[ball(Vec3::new(0.0, 0.0, 0.4))], camera);
        let red: Vec<(u32, u32)> = (0..32)
            .flat_map(|y| (0..32).map(move |x| (x, y)))
            .filter(|&(x, y)| is_red(img.pixel(x, y)))
            .collect();
        assert!(!red.is_empty() && red.iter().all(|&(_, y)| y < 16), "red pixels {red:?}");
        // Looking along -x with z up, +y is on the right.
        let img = render_one(&mut r, &[ball(Vec3::new(0.0, 0.4, 0.0))], camera);
        let red: Vec<(u32, u32)> = (0..32)
            .flat_map(|y| (0..32).map(move |x| (x, y)))
            .filter(|&(x, y)| is_red(img.pixel(x, y)))
            .collect();
        assert!(!red.is_empty() && red.iter().all(|&(x, _)| x >= 16), "red pixels {red:?}");
    }
}

#[test]
fn bad_resolutions_are_rejected() {
    for res in [0, 15, 513] {
        let err = pollster::block_on(Renderer::new(res)).err().expect("rejected");
        assert!(matches!(err, crate::Error::InvalidArgument(_)), "{err}");
    }
}
