//! The paper's real-world xArm7 kitchen tasks (15 Hz): a carrot, an eggplant, a bowl and a plate on
//! a table; every object is present in every task.
//!
//! Frame: the robot is mounted on the tabletop, so the table top is z = 0 ([`TABLE_Z`]) and the base
//! stands on it at `(BASE_X, 0, 0)`. Objects start ±2 cm about fixed centres with fixed yaws.
//! Goals follow LIBERO's conventions: "in the bowl" is `On(carrot, bowl)` (as LIBERO-Goal's "put
//! the cream cheese in the bowl"), "on the plate" is `On(carrot, plate)`: origins within 3 cm in
//! xy, the item above and touching the container. The bowl (Ø0.20, h 0.06) and plate (Ø0.20,
//! h 0.02) are larger than LIBERO's so the 0.15 m vegetables lie flat inside them.

use std::f32::consts::FRAC_PI_2;

use glam::Vec3;
use rand_chacha::ChaCha8Rng;

use super::assets::{self, color};
use super::expert::{GraspMode, Skill};
use super::init::jitter;
use super::predicates::{Place, Predicate};
use super::scene::Scene;
use crate::sim::{Pose, World};

/// Instructions in the paper's task order (T1 base, T2 and T3 continual).
pub const INSTRUCTIONS: [&str; 3] =
    ["put the carrot in the bowl", "put the carrot on the plate", "put the eggplant in the bowl"];

/// Table top height (the robot is mounted on the table: its base frame is the table frame).
pub const TABLE_Z: f32 = 0.0;
/// Robot base x.
pub const BASE_X: f32 = -0.5;

const TABLE: &str = "kitchen_table";
const BOWL: &str = "bowl_1";
const PLATE: &str = "plate_1";
const CARROT: &str = "carrot_1";
const EGGPLANT: &str = "eggplant_1";

/// Bowl: diameter, height, base thickness.
const BOWL_DIMS: (f32, f32, f32) = (0.20, 0.06, 0.008);
/// Plate: diameter, height, base thickness.
const PLATE_DIMS: (f32, f32, f32) = (0.20, 0.02, 0.006);

/// Object centres (the init spread is ±2 cm about them).
/// The vegetables lie side by side across the table (long axes along y), the bowl to their left and
/// the plate to their right, far enough apart that no two objects touch at any init state.
const BOWL_AT: (f32, f32) = (0.0, 0.22);
const PLATE_AT: (f32, f32) = (0.0, -0.22);
const CARROT_AT: (f32, f32) = (-0.16, 0.0);
const EGGPLANT_AT: (f32, f32) = (0.10, 0.0);
/// Init spread, metres.
const SPREAD: f32 = 0.02;

/// The item task `id` moves and where it goes: (item, container, container base thickness).
fn task_parts(id: usize) -> (&'static str, &'static str, f32) {
    match id {
        0 => (CARROT, BOWL, BOWL_DIMS.2),
        1 => (CARROT, PLATE, PLATE_DIMS.2),
        _ => (EGGPLANT, BOWL, BOWL_DIMS.2),
    }
}

/// The goal of task `id`.
pub fn goal(id: usize) -> Vec<Predicate> {
    let (item, container, _) = task_parts(id);
    vec![Predicate::On(item.into(), Place::Object(container.into()))]
}

/// The scene (the same objects in every task), objects ±2 cm about their centres.
pub fn scene(_id: usize, rng: &mut ChaCha8Rng) -> Scene {
    let mut j = |c: (f32, f32)| (c.0 + jitter(rng, SPREAD), c.1 + jitter(rng, SPREAD));
    let z = TABLE_Z;
    let (bd, bh, bb) = BOWL_DIMS;
    let (pd, ph, pb) = PLATE_DIMS;
    let bodies = vec![
        assets::slab(TABLE, (0.0, 0.0), (1.2, 1.4, 0.05), z, color::TABLE),
        assets::dish(BOWL, bd, bh, bb, j(BOWL_AT), z, [0.30, 0.45, 0.75]),
        assets::dish(PLATE, pd, ph, pb, j(PLATE_AT), z, [0.93, 0.93, 0.90]),
        assets::carrot(CARROT, j(CARROT_AT), FRAC_PI_2, z),
        assets::eggplant(EGGPLANT, j(EGGPLANT_AT), FRAC_PI_2, z),
    ];
    Scene { bodies, robot_base: Pose::from_pos(Vec3::new(BASE_X, 0.0, z)), surface_z: z, joint_noise: 0.03 }
}

/// The scripted plan of task `id` on `w`: grasp the item across its narrow side, lower it onto the
/// container's floor at the container's centre, retreat.
pub fn plan(id: usize, w: &World) -> Vec<Skill> {
    let (item, container, base_h) = task_parts(id);
    let z = TABLE_Z;
    let (centre, floor, top) = w
        .body(container)
        .map(|b| {
            let bb = b.aabb();
            (b.pose.pos, bb.mins.z + base_h, bb.maxs.z)
        })
        .unwrap_or((Vec3::ZERO, z + base_h, z + BOWL_DIMS.1));
    let half_h = w.body(item).map(|b| b.pose.pos.z - b.aabb().mins.z).unwrap_or(0.0);
    vec![
        Skill::Pick { body: item.into(), mode: GraspMode::Side, lift: 0.06 },
        Skill::Place { center: Vec3::new(centre.x, centre.y, floor + half_h + 0.003), clear_z: top + 0.02 },
        Skill::Retreat { to: Vec3::new(BASE_X + 0.42, 0.0, z + 0.25) },
    ]
}
