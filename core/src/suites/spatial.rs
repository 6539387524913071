//! LIBERO-Spatial: one scene, two identical black bowls; every task picks the bowl the instruction
//! singles out by its location (`akita_black_bowl_1`) and places it on the plate.
//!
//! Layout: LIBERO-Spatial's BDDL regions (`libero-facts.md` §1), robot base at [`BASE_X`] as in
//! LIBERO-Goal (every bowl start and the plate lie 0.2–0.67 m from the base). Deviations from
//! LIBERO (LIBERO-like rather than exact):
//! - Our bowl and plate have straight walls (LIBERO's meshes taper), so footprints that overlap at
//!   LIBERO's region centres (bowl "between the plate and the ramekin", "next to the plate") would
//!   interpenetrate here: a bowl on the table moves to the nearest spot clear of everything else
//!   (see [`clear_spot`]; typically 1–1.5 cm for those two regions, rarely up to ~4.5 cm).
//! - Our cabinet's top drawer is lower than LIBERO's (a bowl does not fit under the cabinet top), so
//!   the bowl "in the top drawer" sits in the part of the open drawer outside the carcass, 1.2 cm
//!   off the drawer's centre line away from the robot (room for the near finger).
//! - The ramekin is a solid cylinder (Ø 0.089, h 0.042); the cookie box is LIBERO's size.

use glam::Vec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::assets::{self, cabinet, color};
use super::expert::{GraspMode, Skill};
use super::init::jitter;
use super::predicates::{Place, Predicate};
use super::scene::Scene;
use crate::sim::{Body, Pose, World, collide};

/// Instructions in the paper's task order (0-5 base, 6-9 continual).
pub const INSTRUCTIONS: [&str; 10] = [
    "Pick up the black bowl between the plate and the ramekin and place it on the plate.",
    "Pick up the black bowl next to the ramekin and place it on the plate.",
    "Pick up the black bowl from table center and place it on the plate.",
    "Pick up the black bowl on the cookie box and place it on the plate.",
    "Pick up the black bowl in the top drawer of the wooden cabinet and place it on the plate.",
    "Pick up the black bowl on the ramekin and place it on the plate.",
    "Pick up the black bowl next to the cookie box and place it on the plate.",
    "Pick up the black bowl on the stove and place it on the plate.",
    "Pick up the black bowl next to the plate and place it on the plate.",
    "Pick up the black bowl on the wooden cabinet and place it on the plate.",
];

/// Table top height (LIBERO's tabletop arena).
pub const TABLE_Z: f32 = 0.90;
/// Robot base x (as LIBERO-Goal's: the xArm7 reaches ~0.7 m, LIBERO's Panda sits at -0.66).
pub const BASE_X: f32 = -0.56;
/// Cabinet yaw range, radians (LIBERO-Spatial's BDDL).
pub const CABINET_YAW: (f32, f32) = (2.66, 2.72);
/// Top-drawer slide range when the bowl starts inside it (open).
pub const DRAWER_OPEN: (f32, f32) = (-0.16, -0.14);

const BOWL: &str = "akita_black_bowl_1";
const BOWL_2: &str = "akita_black_bowl_2";
const PLATE: &str = "plate_1";
const COOKIES: &str = "cookies_1";
const RAMEKIN: &str = "glazed_rim_porcelain_ramekin_1";
const CABINET: &str = "wooden_cabinet_1";
const STOVE: &str = "flat_stove_1";
const TABLE: &str = "main_table";

/// Cookie box size (LIBERO's cookies: 0.083 x 0.062 x 0.019).
const COOKIES_SIZE: (f32, f32, f32) = (0.083, 0.062, 0.019);
/// Ramekin diameter and height.
const RAMEKIN_SIZE: (f32, f32) = (0.089, 0.042);
/// How far above its support an object is spawned before settling.
const SPAWN_UP: f32 = 0.01;
/// Drawer-frame x of a bowl in the top drawer: 1.2 cm off centre, away from the side wall facing
/// the robot, so the fingers fit between the bowl and that wall on the near side.
const DRAWER_BOWL_X: f32 = -0.012;
/// Clearance kept between a bowl on the table and its neighbours, metres.
const CLEARANCE: f32 = 0.004;

/// Where a bowl starts.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Spot {
    /// A table region (centre xy).
    Table(f32, f32),
    /// On the cookie box.
    Cookies,
    /// On the ramekin.
    Ramekin,
    /// On the stove's `cook_region`.
    Stove,
    /// On the cabinet's `top_side`.
    CabinetTop,
    /// In the (open) top drawer.
    Drawer,
}

const BETWEEN: Spot = Spot::Table(-0.05, 0.20);
const NEXT_TO_RAMEKIN: Spot = Spot::Table(-0.18, 0.32);
const NEXT_TO_BOX: Spot = Spot::Table(0.13, -0.07);
const CENTER: Spot = Spot::Table(-0.075, 0.0);
const NEXT_TO_PLATE: Spot = Spot::Table(0.01, 0.31);

/// (bowl_1, bowl_2) start spots per task (libero-facts.md §1, LIBERO-Spatial table).
const SPOTS: [(Spot, Spot); 10] = [
    (BETWEEN, NEXT_TO_RAMEKIN),
    (NEXT_TO_RAMEKIN, NEXT_TO_BOX),
    (CENTER, NEXT_TO_PLATE),
    (Spot::Cookies, Spot::CabinetTop),
    (Spot::Drawer, Spot::CabinetTop),
    (Spot::Ramekin, Spot::Cookies),
    (NEXT_TO_BOX, Spot::Stove),
    (Spot::Stove, Spot::CabinetTop),
    (NEXT_TO_PLATE, NEXT_TO_RAMEKIN),
    (Spot::CabinetTop, Spot::Stove),
];

/// The goal of task `id`: the target bowl on the plate (the same in every task).
pub fn goal(_id: usize) -> Vec<Predicate> {
    vec![Predicate::On(BOWL.into(), Place::Object(PLATE.into()))]
}

/// The scene: objects ±1.5 cm about their region centres (±1 cm on objects), fixtures ±1 cm.
pub fn scene(id: usize, rng: &mut ChaCha8Rng) -> Scene {
    let z = TABLE_Z;
    let (spot_1, spot_2) = SPOTS[id.min(SPOTS.len() - 1)];
    let j = |c: (f32, f32), s: f32, rng: &mut ChaCha8Rng| (c.0 + jitter(rng, s), c.1 + jitter(rng, s));
    let cab = j((0.03, -0.27), 0.01, rng);
    let cab_yaw = rng.random_range(CABINET_YAW.0..=CABINET_YAW.1);
    let stove = j((-0.41, -0.14), 0.01, rng);
    let slide = rng.random_range(DRAWER_OPEN.0..=DRAWER_OPEN.1);
    let open = if spot_1 == Spot::Drawer { [slide, 0.0, 0.0] } else { [0.0; 3] };
    let mut bodies = vec![assets::slab(TABLE, (0.0, 0.0), (1.0, 1.2, 0.05), z, color::TABLE)];
    bodies.extend(assets::wooden_cabinet(CABINET, Pose::from_xyz_yaw(cab.0, cab.1, z, cab_yaw), open));
    bodies.extend(assets::flat_stove(STOVE, Pose::from_xyz_yaw(stove.0, stove.1, z, 0.0), 0.0));
    bodies.push(assets::plate(PLATE, j((0.06, 0.20), 0.015, rng), z));
    let cookies = j((0.07, 0.03), 0.015, rng);
    bodies.push(assets::boxy(COOKIES, COOKIES_SIZE, cookies, 0.0, z, [0.85, 0.32, 0.12]));
    let ramekin = j((-0.20, 0.20), 0.015, rng);
    bodies.push(assets::can(RAMEKIN, RAMEKIN_SIZE.0, RAMEKIN_SIZE.1, ramekin, z, [0.93, 0.86, 0.70]));
    for (name, spot) in [(BOWL, spot_1), (BOWL_2, spot_2)] {
        let bowl = place_bowl(name, spot, &bodies, rng);
        bodies.push(bowl);
    }
    Scene { bodies, robot_base: Pose::from_pos(Vec3::new(BASE_X, 0.0, z)), surface_z: z, joint_noise: 0.03 }
}

/// A black bowl `name` at `spot`, spawned [`SPAWN_UP`] above its support among `bodies`.
fn place_bowl(name: &str, spot: Spot, bodies: &[Body], rng: &mut ChaCha8Rng) -> Body {
    let find = |n: &str| bodies.iter().find(|b| b.name == n);
    let top = |n: &str| find(n).map(|b| b.aabb().maxs.z).unwrap_or(TABLE_Z);
    let on = |n: &str, s: f32, rng: &mut ChaCha8Rng| {
        let p = find(n).map(|b| b.pose.pos).unwrap_or(Vec3::ZERO);
        (p.x + jitter(rng, s), p.y + jitter(rng, s))
    };
    let site = |n: &str, site: &str, rng: &mut ChaCha8Rng| {
        let (p, _) = find(n).and_then(|b| b.site_pose(site)).unwrap_or((Pose::IDENTITY, Vec3::ZERO));
        (p.pos.x + jitter(rng, 0.015), p.pos.y + jitter(rng, 0.015))
    };
    match spot {
        Spot::Table(x, y) => {
            let at = (x + jitter(rng, 0.015), y + jitter(rng, 0.015));
            clear_spot(assets::black_bowl(name, at, TABLE_Z + SPAWN_UP), bodies)
        }
        Spot::Cookies => assets::black_bowl(name, on(COOKIES, 0.01, rng), top(COOKIES) + SPAWN_UP),
        Spot::Ramekin => assets::black_bowl(name, on(RAMEKIN, 0.01, rng), top(RAMEKIN) + SPAWN_UP),
        Spot::Stove => assets::black_bowl(name, site(STOVE, "cook_region", rng), top(STOVE) + SPAWN_UP),
        Spot::CabinetTop => assets::black_bowl(name, site(CABINET, "top_side", rng), top(CABINET) + SPAWN_UP),
        Spot::Drawer => {
            let drawer = find(&format!("{CABINET}_top"));
            let (pose, q) =
                drawer.map(|d| (d.pose, d.joint_value().unwrap_or(0.0))).unwrap_or((Pose::IDENTITY, 0.0));
            let p = pose.transform_point(Vec3::new(
                DRAWER_BOWL_X + jitter(rng, 0.008),
                drawer_bowl_y(q),
                cabinet::DRAWER_FLOORS[0] + 0.006,
            ));
            assets::black_bowl(name, (p.x, p.y), p.z + SPAWN_UP)
        }
    }
}

/// Drawer-frame y of a bowl in the top drawer opened to `q`: midway between the drawer's front wall
/// and the carcass's front edge, so the bowl is clear of the cabinet top (which it would not fit
/// under) and of the front wall.
fn drawer_bowl_y(q: f32) -> f32 {
    let r = 0.107 * 0.5;
    let depth = cabinet::DEPTH - 0.014;
    // Drawer frame = cabinet frame shifted by the rest offset (+0.003 y) and q.
    let carcass_front = -cabinet::DEPTH * 0.5 - 0.003 - q;
    let front_wall = -depth * 0.5 + 0.012;
    ((carcass_front - r) + (front_wall + r)) * 0.5
}

/// Moves a bowl on the table to the nearest spot (2 mm rings, 24 directions, up to 5 cm away) where
/// it keeps [`CLEARANCE`] from every other body; unchanged if none is found.
fn clear_spot(mut bowl: Body, bodies: &[Body]) -> Body {
    let start = bowl.pose.pos;
    let clear = |p: Vec3| {
        let at = Pose::new(p, bowl.pose.rot);
        !bodies.iter().any(|b| {
            b.name != TABLE && collide::intersects(bowl.colliders(), &at, b.colliders(), &b.pose, -CLEARANCE)
        })
    };
    let ring = |r: usize| {
        let n = if r == 0 { 1 } else { 24 };
        (0..n).map(move |k| {
            let a = std::f32::consts::TAU * k as f32 / n as f32;
            start + Vec3::new(a.cos(), a.sin(), 0.0) * (r as f32 * 0.002)
        })
    };
    if let Some(p) = (0..=25).flat_map(ring).find(|p| clear(*p)) {
        bowl.pose.pos = p;
    }
    bowl
}

/// Height of a body's origin above its lowest point.
fn origin_height(w: &World, body: &str) -> f32 {
    w.body(body).map(|b| b.pose.pos.z - b.aabb().mins.z).unwrap_or(0.0)
}

/// The scripted plan of task `id` on `w`: rim-grasp the target bowl, carry it onto the plate.
pub fn plan(_id: usize, w: &World) -> Vec<Skill> {
    let z = TABLE_Z;
    let (p, base, top) = w
        .body(PLATE)
        .map(|b| (b.pose.pos, b.aabb().mins.z + 0.005, b.aabb().maxs.z))
        .unwrap_or((Vec3::new(0.06, 0.2, z), z, z));
    vec![
        Skill::Pick { body: BOWL.into(), mode: GraspMode::Rim, lift: 0.08 },
        Skill::Place {
            center: Vec3::new(p.x, p.y, base + origin_height(w, BOWL) + 0.003),
            clear_z: top + 0.02,
        },
        Skill::Retreat { to: Vec3::new(BASE_X + 0.42, 0.0, z + 0.25) },
    ]
}
