//! LIBERO-Goal: one scene (regions from the BDDL files), ten goals.

use glam::Vec3;
use rand_chacha::ChaCha8Rng;

use super::assets::{self, cabinet, color};
use super::expert::{GraspMode, Skill};
use super::init::jitter;
use super::predicates::{Place, Predicate};
use super::scene::Scene;
use crate::sim::{Pose, World};

/// Instructions in the paper's task order (0-5 base, 6-9 continual).
pub const INSTRUCTIONS: [&str; 10] = [
    "Open the middle drawer of the cabinet.",
    "Put the bowl on the stove.",
    "Put the wine bottle on top of the cabinet.",
    "Open the top drawer and put the bowl inside.",
    "Put the bowl on top of the cabinet.",
    "Push the plate to the front of the stove.",
    "Put the cream cheese in the bowl.",
    "Turn on the stove.",
    "Put the bowl on the plate.",
    "Put the wine bottle on the rack.",
];

/// Table top height (LIBERO's tabletop arena).
pub const TABLE_Z: f32 = 0.90;
/// Robot base x (the xArm7 is mounted closer than LIBERO's Panda at -0.66: it reaches 0.7 m).
pub const BASE_X: f32 = -0.50;
/// `main_table_stove_front_region` (x, y ranges).
pub const STOVE_FRONT: ((f32, f32), (f32, f32)) = ((-0.09, -0.01), (0.17, 0.25));

const BOWL: &str = "akita_black_bowl_1";
const PLATE: &str = "plate_1";
const BOTTLE: &str = "wine_bottle_1";
const CHEESE: &str = "cream_cheese_1";
const CABINET: &str = "wooden_cabinet_1";
const STOVE: &str = "flat_stove_1";
const RACK: &str = "wine_rack_1";
const TABLE: &str = "main_table";

/// The goal of task `id`.
pub fn goal(id: usize) -> Vec<Predicate> {
    let site =
        |body: &str, site: &str, fixture| Place::Site { body: body.into(), site: site.into(), fixture };
    match id {
        0 => vec![Predicate::Open(format!("{CABINET}_middle"))],
        1 => vec![Predicate::On(BOWL.into(), site(STOVE, "cook_region", true))],
        2 => vec![Predicate::On(BOTTLE.into(), site(CABINET, "top_side", true))],
        3 => vec![Predicate::In(BOWL.into(), format!("{CABINET}_top"), "top_region".into())],
        4 => vec![Predicate::On(BOWL.into(), site(CABINET, "top_side", true))],
        5 => vec![Predicate::On(PLATE.into(), site(TABLE, "stove_front_region", false))],
        6 => vec![Predicate::On(CHEESE.into(), Place::Object(BOWL.into()))],
        7 => vec![Predicate::TurnOn(format!("{STOVE}_knob"))],
        8 => vec![Predicate::On(BOWL.into(), Place::Object(PLATE.into()))],
        _ => vec![Predicate::On(BOTTLE.into(), site(RACK, "top_region", true))],
    }
}

/// The scene: objects ±1.5 cm about their region centres, fixtures ±1 cm.
pub fn scene(_id: usize, rng: &mut ChaCha8Rng) -> Scene {
    let mut j = |c: (f32, f32), s: f32| (c.0 + jitter(rng, s), c.1 + jitter(rng, s));
    let z = TABLE_Z;
    let ((x0, x1), (y0, y1)) = STOVE_FRONT;
    let table = assets::slab(TABLE, (0.0, 0.0), (1.0, 1.2, 0.05), z, color::TABLE).with_site(
        "stove_front_region",
        Pose::from_pos(Vec3::new((x0 + x1) * 0.5, (y0 + y1) * 0.5, 0.025)),
        Vec3::new((x1 - x0) * 0.5, (y1 - y0) * 0.5, 0.007),
    );
    let cab = j((0.03, -0.24), 0.01);
    let stove = j((-0.41, 0.21), 0.01);
    let rack = j((-0.26, -0.26), 0.01);
    let mut bodies = vec![table];
    bodies.extend(assets::wooden_cabinet(
        CABINET,
        Pose::from_xyz_yaw(cab.0, cab.1, z, std::f32::consts::PI),
        [0.0; 3],
    ));
    bodies.extend(assets::flat_stove(STOVE, Pose::from_xyz_yaw(stove.0, stove.1, z, 0.0), 0.0));
    bodies.push(assets::wine_rack(RACK, Pose::from_xyz_yaw(rack.0, rack.1, z, std::f32::consts::PI)));
    bodies.push(assets::plate(PLATE, j((0.05, -0.02), 0.015), z));
    bodies.push(assets::black_bowl(BOWL, j((-0.09, 0.0), 0.015), z));
    bodies.push(assets::bottle(BOTTLE, j((-0.20, -0.05), 0.015), z, [0.1, 0.35, 0.15]));
    bodies.push(assets::boxy(
        CHEESE,
        (0.081, 0.043, 0.018),
        j((-0.05, 0.13), 0.015),
        0.0,
        z,
        [0.55, 0.75, 0.95],
    ));
    Scene { bodies, robot_base: Pose::from_pos(Vec3::new(BASE_X, 0.0, z)), surface_z: z, joint_noise: 0.03 }
}

/// Where a body's origin rests when set on the top of `support` at its xy (metres above the top).
fn top_of(w: &World, support: &str) -> f32 {
    w.body(support).map(|b| b.aabb().maxs.z).unwrap_or(TABLE_Z)
}

fn origin_height(w: &World, body: &str) -> f32 {
    w.body(body).map(|b| b.pose.pos.z - b.aabb().mins.z).unwrap_or(0.0)
}

fn xy(w: &World, body: &str) -> (f32, f32) {
    w.body(body).map(|b| (b.pose.pos.x, b.pose.pos.y)).unwrap_or((0.0, 0.0))
}

/// The scripted plan of task `id` on `w`.
pub fn plan(id: usize, w: &World) -> Vec<Skill> {
    let z = TABLE_Z;
    let pick = |b: &str, mode| Skill::Pick { body: b.into(), mode, lift: 0.08 };
    let retreat = Skill::Retreat { to: Vec3::new(BASE_X + 0.42, 0.0, z + 0.25) };
    let cab_top = || {
        let c = xy(w, CABINET);
        (c, z + cabinet::HEIGHT)
    };
    let mut skills = match id {
        0 => vec![Skill::Drawer { body: format!("{CABINET}_middle"), to: -0.155 }],
        1 => {
            let (c, surface) = w
                .body(STOVE)
                .and_then(|b| b.site_pose("cook_region"))
                .map(|(p, s)| ((p.pos.x, p.pos.y), p.pos.z - s.z))
                .unwrap_or(((0.0, 0.0), z));
            vec![
                pick(BOWL, GraspMode::Rim),
                Skill::Place {
                    center: Vec3::new(c.0, c.1, surface + origin_height(w, BOWL) + 0.003),
                    clear_z: surface + 0.04,
                },
            ]
        }
        2 | 4 => {
            let (c, top) = cab_top();
            let (body, mode) = if id == 2 { (BOTTLE, GraspMode::Side) } else { (BOWL, GraspMode::Rim) };
            vec![
                pick(body, mode),
                Skill::Place {
                    center: Vec3::new(c.0, c.1, top + origin_height(w, body) + 0.003),
                    clear_z: top + 0.03,
                },
            ]
        }
        3 => {
            let drawer = format!("{CABINET}_top");
            let target = w.body(&drawer).map(|d| {
                let crate::sim::BodyKind::Articulated { rest, .. } = &d.kind else { return Vec3::ZERO };
                rest.transform_point(Vec3::new(0.0, -0.155 - 0.03, cabinet::DRAWER_FLOORS[0] + 0.006))
            });
            let t = target.unwrap_or(Vec3::ZERO);
            vec![
                Skill::Drawer { body: drawer, to: -0.155 },
                pick(BOWL, GraspMode::Rim),
                Skill::Place { center: t + Vec3::Z * (origin_height(w, BOWL) + 0.003), clear_z: z + 0.235 },
            ]
        }
        5 => {
            let ((x0, x1), (y0, y1)) = STOVE_FRONT;
            let p = w.body(PLATE).map(|b| b.pose.pos).unwrap_or(Vec3::ZERO);
            vec![
                Skill::Pick { body: PLATE.into(), mode: GraspMode::Rim, lift: 0.004 },
                Skill::Place {
                    center: Vec3::new((x0 + x1) * 0.5, (y0 + y1) * 0.5 + 0.005, p.z + 0.002),
                    clear_z: z + 0.003,
                },
            ]
        }
        6 => {
            let (bx, by) = xy(w, BOWL);
            let base = w.body(BOWL).map(|b| b.aabb().mins.z).unwrap_or(z) + 0.005;
            vec![
                pick(CHEESE, GraspMode::Side),
                Skill::Place {
                    center: Vec3::new(bx, by, base + origin_height(w, CHEESE) + 0.003),
                    clear_z: top_of(w, BOWL) + 0.02,
                },
            ]
        }
        7 => vec![Skill::Knob { body: format!("{STOVE}_knob"), by: 0.9 }],
        8 => {
            let (px, py) = xy(w, PLATE);
            let base = w.body(PLATE).map(|b| b.aabb().mins.z).unwrap_or(z) + 0.005;
            vec![
                pick(BOWL, GraspMode::Rim),
                Skill::Place {
                    center: Vec3::new(px, py, base + origin_height(w, BOWL) + 0.003),
                    clear_z: top_of(w, PLATE) + 0.02,
                },
            ]
        }
        _ => {
            let (c, surface) = w
                .body(RACK)
                .and_then(|b| b.site_pose("top_region"))
                .map(|(p, s)| ((p.pos.x, p.pos.y), p.pos.z - s.z))
                .unwrap_or(((0.0, 0.0), z));
            vec![
                pick(BOTTLE, GraspMode::Side),
                Skill::Place {
                    center: Vec3::new(c.0, c.1, surface + origin_height(w, BOTTLE) + 0.003),
                    clear_z: surface + 0.05,
                },
            ]
        }
    };
    skills.push(retreat);
    skills
}
