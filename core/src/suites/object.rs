//! LIBERO-Object: pick one of ten grocery items off the floor and place it in the basket.
//!
//! Layout (`libero-facts.md` §1): a floor scene (surface z = 0) with 7 free objects: the target,
//! the basket (centre (0, 0.26), ±1.5 cm) and 5 distractors, objects 0–1 cm about their BDDL
//! region centres, no yaw randomisation. The robot base stands on the floor at
//! `(BASE_X, 0, 0)`: LIBERO's Panda stands at x = −0.6, but from there the basket (0.141 tall, so
//! a carried item's TCP is up to ~0.27 m above the floor) and the far regions lie at the edge of
//! the xArm7's reach (measured: still 100 % there, but some demos stall on unreachable waypoints
//! and take ~125 steps instead of ~65); −0.5 keeps every region within 0.56–0.66 m of the base
//! (documented deviation). Distractors are fixed per task, as in LIBERO's BDDL files, but chosen by a simple
//! rule (the five items after the target in task order) rather than copied from those files.
//! Success follows LIBERO's `In`: it holds as soon as the target's origin is inside
//! `contain_region`, so demonstrations usually end while the item is being lowered into the basket.

use std::f32::consts::FRAC_PI_2;

use glam::Vec3;
use rand_chacha::ChaCha8Rng;

use super::assets::{self, color};
use super::expert::{GraspMode, Skill};
use super::init::jitter;
use super::predicates::Predicate;
use super::scene::Scene;
use crate::sim::{Body, BodyKind, Part, Pose, Shape, World};

/// Instructions in the paper's task order (0-5 base, 6-9 continual).
pub const INSTRUCTIONS: [&str; 10] = [
    "Pick up the alphabet soup and place it in the basket.",
    "Pick up the cream cheese and place it in the basket.",
    "Pick up the salad dressing and place it in the basket.",
    "Pick up the BBQ sauce and place it in the basket.",
    "Pick up the ketchup and place it in the basket.",
    "Pick up the tomato sauce and place it in the basket.",
    "Pick up the butter and place it in the basket.",
    "Pick up the milk and place it in the basket.",
    "Pick up the chocolate pudding and place it in the basket.",
    "Pick up the orange juice and place it in the basket.",
];

/// Floor height (LIBERO's floor arena).
pub const FLOOR_Z: f32 = 0.0;
/// Robot base x (LIBERO: −0.6; moved 10 cm closer for the xArm7's reach, see the module docs).
pub const BASE_X: f32 = -0.5;

/// The basket's name.
pub const BASKET: &str = "basket_1";
/// The basket's footprint and height (LIBERO's basket: 0.17 × 0.157, h 0.141).
const BASKET_SIZE: (f32, f32, f32) = (0.17, 0.157, 0.141);
/// Thickness of the basket's floor (see [`assets::basket`]).
const BASKET_FLOOR: f32 = 0.008;
/// Basket region centre.
const BASKET_AT: (f32, f32) = (0.0, 0.26);
/// The target's region centre in most tasks.
const TARGET_AT: (f32, f32) = (-0.12, -0.24);
/// Distractor region centres; in the swapped tasks the target takes the first and the first
/// distractor takes [`TARGET_AT`].
const OTHERS_AT: [(f32, f32); 5] =
    [(0.05, -0.10), (-0.15, 0.06), (0.10, -0.20), (0.15, 0.03), (-0.20, -0.08)];
/// Tasks whose target starts at `OTHERS_AT[0]` (bbq sauce, cream cheese, orange juice, salad
/// dressing, tomato sauce).
const SWAPPED: [usize; 5] = [1, 2, 3, 5, 9];

/// Shape of a grocery item.
#[derive(Clone, Copy, Debug)]
enum Form {
    /// A box (x, y, z sizes); placed with its long side facing the camera.
    Box(f32, f32, f32),
    /// A can (diameter, height).
    Can(f32, f32),
}

/// A grocery item: LIBERO body name, shape (sizes from the facts), body and cap colours.
struct Item {
    name: &'static str,
    form: Form,
    body: [f32; 3],
    cap: [f32; 3],
}

/// The ten items, in task order.
const ITEMS: [Item; 10] = [
    Item {
        name: "alphabet_soup_1",
        form: Form::Can(0.062, 0.076),
        body: [0.92, 0.86, 0.70],
        cap: [0.80, 0.10, 0.08],
    },
    Item {
        name: "cream_cheese_1",
        form: Form::Box(0.081, 0.043, 0.018),
        body: [0.55, 0.75, 0.95],
        cap: [0.85, 0.9, 0.98],
    },
    Item {
        name: "salad_dressing_1",
        form: Form::Box(0.053, 0.036, 0.146),
        body: [0.45, 0.70, 0.20],
        cap: [0.95, 0.95, 0.9],
    },
    Item {
        name: "bbq_sauce_1",
        form: Form::Box(0.047, 0.029, 0.107),
        body: [0.16, 0.11, 0.09],
        cap: [0.75, 0.35, 0.10],
    },
    Item {
        name: "ketchup_1",
        form: Form::Box(0.056, 0.037, 0.146),
        body: [0.82, 0.07, 0.05],
        cap: [0.95, 0.95, 0.95],
    },
    Item {
        name: "tomato_sauce_1",
        form: Form::Can(0.062, 0.076),
        body: [0.90, 0.32, 0.15],
        cap: [0.20, 0.50, 0.20],
    },
    Item {
        name: "butter_1",
        form: Form::Box(0.076, 0.040, 0.017),
        body: [0.96, 0.86, 0.30],
        cap: [0.98, 0.95, 0.75],
    },
    Item {
        name: "milk_1",
        form: Form::Box(0.053, 0.053, 0.131),
        body: [0.96, 0.96, 0.96],
        cap: [0.20, 0.35, 0.80],
    },
    Item {
        name: "chocolate_pudding_1",
        form: Form::Box(0.080, 0.046, 0.027),
        body: [0.40, 0.22, 0.10],
        cap: [0.60, 0.40, 0.25],
    },
    Item {
        name: "orange_juice_1",
        form: Form::Box(0.053, 0.053, 0.131),
        body: [0.98, 0.55, 0.10],
        cap: [0.30, 0.65, 0.20],
    },
];

/// The body name of task `id`'s target.
pub fn target(id: usize) -> &'static str {
    ITEMS[id.min(ITEMS.len() - 1)].name
}

/// The goal of task `id`: the target in the basket's `contain_region`.
pub fn goal(id: usize) -> Vec<Predicate> {
    vec![Predicate::In(target(id).into(), BASKET.into(), "contain_region".into())]
}

/// An item body standing on `base_z` at `at`: a main part and a cap band on top (a lid, a carton
/// roof) so that items of equal shape look different. The origin is the geometric centre.
fn item(it: &Item, at: (f32, f32), base_z: f32) -> Body {
    let (h, yaw) = match it.form {
        Form::Box(_, _, h) => (h, FRAC_PI_2),
        Form::Can(_, h) => (h, 0.0),
    };
    let cap_h = (h * 0.18).min(0.02);
    let (main, cap) = match it.form {
        Form::Box(sx, sy, _) => (Shape::cuboid(sx, sy, h - cap_h), Shape::cuboid(sx, sy, cap_h)),
        Form::Can(d, _) => (Shape::cylinder(d, h - cap_h), Shape::cylinder(d, cap_h)),
    };
    let parts = vec![
        Part::new(main, Pose::from_pos(Vec3::new(0.0, 0.0, -cap_h * 0.5)), it.body),
        Part::new(cap, Pose::from_pos(Vec3::new(0.0, 0.0, h * 0.5 - cap_h * 0.5)), it.cap),
    ];
    Body::new(it.name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + h * 0.5, yaw), BodyKind::Free)
}

/// The five distractors of task `id`: the items after the target in task order.
fn distractors(id: usize) -> [usize; 5] {
    let mut out = [0; 5];
    for (k, o) in out.iter_mut().enumerate() {
        *o = (id + 1 + k) % ITEMS.len();
    }
    out
}

/// The scene: floor, basket (±1.5 cm), target and distractors (0–1 cm about their regions).
pub fn scene(id: usize, rng: &mut ChaCha8Rng) -> Scene {
    let id = id.min(ITEMS.len() - 1);
    let z = FLOOR_Z;
    let mut j = |c: (f32, f32), s: f32| (c.0 + jitter(rng, s), c.1 + jitter(rng, s));
    let mut bodies = vec![assets::slab("floor", (0.0, 0.0), (2.4, 2.4, 0.05), z, color::FLOOR)];
    bodies.push(assets::basket(BASKET, BASKET_SIZE, j(BASKET_AT, 0.015), z, [0.62, 0.45, 0.25]));
    let mut regions = OTHERS_AT;
    let target_at = if SWAPPED.contains(&id) {
        regions[0] = TARGET_AT;
        OTHERS_AT[0]
    } else {
        TARGET_AT
    };
    bodies.push(item(&ITEMS[id], j(target_at, 0.01), z));
    for (k, d) in distractors(id).iter().enumerate() {
        bodies.push(item(&ITEMS[*d], j(regions[k], 0.01), z));
    }
    Scene { bodies, robot_base: Pose::from_pos(Vec3::new(BASE_X, 0.0, z)), surface_z: z, joint_noise: 0.03 }
}

/// The scripted plan of task `id` on `w`: pick the target from the side, lower it onto the
/// basket's floor, retreat.
pub fn plan(id: usize, w: &World) -> Vec<Skill> {
    let name = target(id);
    let z = FLOOR_Z;
    let (centre, floor, top) = w
        .body(BASKET)
        .map(|b| {
            let bb = b.aabb();
            (b.pose.pos, bb.mins.z + BASKET_FLOOR, bb.maxs.z)
        })
        .unwrap_or((Vec3::new(BASKET_AT.0, BASKET_AT.1, z), z + BASKET_FLOOR, z + BASKET_SIZE.2));
    let half_h = w.body(name).map(|b| b.pose.pos.z - b.aabb().mins.z).unwrap_or(0.0);
    vec![
        Skill::Pick { body: name.into(), mode: GraspMode::Side, lift: 0.06 },
        Skill::Place { center: Vec3::new(centre.x, centre.y, floor + half_h + 0.003), clear_z: top + 0.02 },
        Skill::Retreat { to: Vec3::new(BASE_X + 0.42, 0.0, z + 0.30) },
    ]
}
