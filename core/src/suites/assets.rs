//! Object and fixture models (sizes from LIBERO's asset XMLs, see `libero-facts.md`).
//!
//! Every free object's origin is its geometric centre (as MuJoCo body origins sit inside objects,
//! which LIBERO's `On`/`In` thresholds assume); fixtures' origins are at the centre of their
//! footprint on the supporting surface.

use std::f32::consts::{PI, TAU};

use glam::{Quat, Vec3};

use crate::sim::{Body, BodyKind, Joint, Part, Pose, Shape};

/// Colours, chosen so every object is distinguishable at 64x64.
pub mod color {
    /// Light wood (table).
    pub const TABLE: [f32; 3] = [0.72, 0.58, 0.42];
    /// Floor grey.
    pub const FLOOR: [f32; 3] = [0.55, 0.55, 0.58];
    /// Cabinet wood.
    pub const CABINET: [f32; 3] = [0.52, 0.33, 0.18];
    /// Drawer fronts.
    pub const DRAWER: [f32; 3] = [0.62, 0.40, 0.22];
    /// Metal handles and knobs.
    pub const METAL: [f32; 3] = [0.75, 0.75, 0.78];
    /// Stove body.
    pub const STOVE: [f32; 3] = [0.15, 0.15, 0.17];
    /// Burner.
    pub const BURNER: [f32; 3] = [0.55, 0.12, 0.08];
}

fn part(shape: Shape, x: f32, y: f32, z: f32, color: [f32; 3]) -> Part {
    Part::new(shape, Pose::from_pos(Vec3::new(x, y, z)), color)
}

/// A static box body (table, floor) whose top surface is at `top_z`.
pub fn slab(name: &str, center_xy: (f32, f32), size: (f32, f32, f32), top_z: f32, color: [f32; 3]) -> Body {
    let pose = Pose::from_pos(Vec3::new(center_xy.0, center_xy.1, top_z - size.2 * 0.5));
    Body::new(
        name,
        vec![part(Shape::cuboid(size.0, size.1, size.2), 0.0, 0.0, 0.0, color)],
        pose,
        BodyKind::Static,
    )
}

/// A free box-shaped object (sizes x, y, z), resting on a surface at `base_z`.
pub fn boxy(
    name: &str,
    size: (f32, f32, f32),
    at: (f32, f32),
    yaw: f32,
    base_z: f32,
    color: [f32; 3],
) -> Body {
    let parts = vec![part(Shape::cuboid(size.0, size.1, size.2), 0.0, 0.0, 0.0, color)];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + size.2 * 0.5, yaw), BodyKind::Free)
}

/// A free cylinder (can, ramekin, plate) with an optional darker lid band.
pub fn can(name: &str, diameter: f32, height: f32, at: (f32, f32), base_z: f32, color: [f32; 3]) -> Body {
    let parts = vec![part(Shape::cylinder(diameter, height), 0.0, 0.0, 0.0, color)];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + height * 0.5, 0.0), BodyKind::Free)
}

/// A hollow round container (bowl, plate): a base disc of thickness `base_h` and a ring of wall
/// segments. Its origin sits `origin_up` above its bottom, inside the base (as the MuJoCo assets'
/// body origins, which LIBERO's `On` thresholds were written for).
pub fn dish(
    name: &str,
    diameter: f32,
    height: f32,
    base_h: f32,
    at: (f32, f32),
    base_z: f32,
    color: [f32; 3],
) -> Body {
    let origin_up = base_h * 0.8;
    let r = diameter * 0.5;
    let wall = 0.006;
    let zc = height * 0.5 - origin_up;
    let mut parts =
        vec![part(Shape::cylinder(diameter - 0.01, base_h), 0.0, 0.0, base_h * 0.5 - origin_up, color)];
    let n = 14;
    let rm = r - wall * 0.5;
    let seg = TAU * rm / n as f32 * 1.08;
    for k in 0..n {
        let a = TAU * k as f32 / n as f32;
        let local = Pose::new(Vec3::new(rm * a.cos(), rm * a.sin(), zc), Quat::from_rotation_z(a));
        parts.push(Part::new(Shape::cuboid(wall, seg, height), local, color));
    }
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + origin_up, 0.0), BodyKind::Free)
}

/// LIBERO's akita black bowl (diameter 0.107, height 0.051).
pub fn black_bowl(name: &str, at: (f32, f32), base_z: f32) -> Body {
    dish(name, 0.107, 0.051, 0.005, at, base_z, [0.07, 0.07, 0.08])
}

/// LIBERO's plate (diameter 0.138, height 0.019).
pub fn plate(name: &str, at: (f32, f32), base_z: f32) -> Body {
    dish(name, 0.138, 0.019, 0.005, at, base_z, [0.93, 0.93, 0.9])
}

/// An open-top box container (basket) with walls of thickness 8 mm and a site `contain_region`.
pub fn basket(name: &str, size: (f32, f32, f32), at: (f32, f32), base_z: f32, color: [f32; 3]) -> Body {
    let (sx, sy, sz) = size;
    let t = 0.008;
    let parts = vec![
        part(Shape::cuboid(sx, sy, t), 0.0, 0.0, -sz * 0.5 + t * 0.5, color),
        part(Shape::cuboid(t, sy, sz), sx * 0.5 - t * 0.5, 0.0, 0.0, color),
        part(Shape::cuboid(t, sy, sz), -sx * 0.5 + t * 0.5, 0.0, 0.0, color),
        part(Shape::cuboid(sx, t, sz), 0.0, sy * 0.5 - t * 0.5, 0.0, color),
        part(Shape::cuboid(sx, t, sz), 0.0, -sy * 0.5 + t * 0.5, 0.0, color),
    ];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + sz * 0.5, 0.0), BodyKind::Free).with_site(
        "contain_region",
        Pose::from_pos(Vec3::new(0.0, 0.0, -sz * 0.5 + 0.072)),
        Vec3::new(0.061, 0.061, 0.069),
    )
}

/// A wine bottle: body and neck.
pub fn bottle(name: &str, at: (f32, f32), base_z: f32, color: [f32; 3]) -> Body {
    let h = 0.157;
    let body_h = 0.11;
    let parts = vec![
        part(Shape::cylinder(0.044, body_h), 0.0, 0.0, -h * 0.5 + body_h * 0.5, color),
        part(Shape::cylinder(0.02, h - body_h), 0.0, 0.0, -h * 0.5 + body_h + (h - body_h) * 0.5, color),
    ];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + h * 0.5, 0.0), BodyKind::Free)
}

/// Cabinet geometry (wooden_cabinet: 0.255 x 0.221, h 0.218; drawers slide along local -y).
pub mod cabinet {
    /// Width (local x).
    pub const WIDTH: f32 = 0.255;
    /// Depth (local y).
    pub const DEPTH: f32 = 0.221;
    /// Height.
    pub const HEIGHT: f32 = 0.218;
    /// Drawer names (suffixes) from top to bottom and their region-centre heights.
    pub const DRAWERS: [(&str, f32); 3] = [("top", 0.186), ("middle", 0.117), ("bottom", 0.047)];
    /// Handle bar standoff in front of the drawer face (local -y), metres.
    pub const HANDLE_STANDOFF: f32 = 0.035;
    /// Drawer travel range: -0.16 (open) .. 0.01.
    pub const RANGE: (f32, f32) = (-0.16, 0.01);
    /// Height of each drawer's floor (bottom face) in the cabinet frame, top to bottom.
    pub const DRAWER_FLOORS: [f32; 3] = [0.155, 0.085, 0.01];
}

/// The wooden cabinet: a static carcass plus three prismatic drawers `<name>_<top|middle|bottom>`.
/// `open` gives each drawer's initial slide value.
pub fn wooden_cabinet(name: &str, pose: Pose, open: [f32; 3]) -> Vec<Body> {
    use cabinet::*;
    let (w, d, h) = (WIDTH, DEPTH, HEIGHT);
    let t = 0.01;
    let c = super::assets::color::CABINET;
    let carcass = vec![
        part(Shape::cuboid(w, d, t), 0.0, 0.0, h - t * 0.5, c),
        part(Shape::cuboid(w, d, t), 0.0, 0.0, t * 0.5, c),
        part(Shape::cuboid(t, d, h), w * 0.5 - t * 0.5, 0.0, h * 0.5, c),
        part(Shape::cuboid(t, d, h), -w * 0.5 + t * 0.5, 0.0, h * 0.5, c),
        part(Shape::cuboid(w, t, h), 0.0, d * 0.5 - t * 0.5, h * 0.5, c),
        part(Shape::cuboid(w - 2.0 * t, d - t, 0.006), 0.0, t * 0.5, 0.152, c),
        part(Shape::cuboid(w - 2.0 * t, d - t, 0.006), 0.0, t * 0.5, 0.082, c),
    ];
    let mut bodies = vec![Body::new(name, carcass, pose, BodyKind::Static).with_site(
        "top_side",
        Pose::from_pos(Vec3::new(0.0, 0.0, h + 0.0015)),
        Vec3::new(0.125, 0.094, 0.0015),
    )];
    let floors = DRAWER_FLOORS;
    for (k, (suffix, region_z)) in DRAWERS.iter().enumerate() {
        let floor = floors[k];
        let dh = 0.058;
        let (iw, id) = (w - 2.0 * t - 0.006, d - t - 0.004);
        let fc = super::assets::color::DRAWER;
        let zc = floor + dh * 0.5;
        let parts = vec![
            part(Shape::cuboid(iw, id, 0.006), 0.0, 0.0, floor + 0.003, fc),
            part(Shape::cuboid(iw, 0.012, dh + 0.008), 0.0, -id * 0.5 + 0.006, zc + 0.004, fc),
            part(Shape::cuboid(iw, 0.006, dh * 0.7), 0.0, id * 0.5 - 0.003, floor + dh * 0.35, fc),
            part(Shape::cuboid(0.006, id, dh * 0.7), iw * 0.5 - 0.003, 0.0, floor + dh * 0.35, fc),
            part(Shape::cuboid(0.006, id, dh * 0.7), -iw * 0.5 + 0.003, 0.0, floor + dh * 0.35, fc),
            // Handle: a bar along x held by two posts.
            part(
                Shape::cuboid(0.09, 0.01, 0.012),
                0.0,
                -id * 0.5 - HANDLE_STANDOFF,
                zc,
                super::assets::color::METAL,
            ),
            part(
                Shape::cuboid(0.01, HANDLE_STANDOFF, 0.01),
                0.04,
                -id * 0.5 - HANDLE_STANDOFF * 0.5,
                zc,
                super::assets::color::METAL,
            ),
            part(
                Shape::cuboid(0.01, HANDLE_STANDOFF, 0.01),
                -0.04,
                -id * 0.5 - HANDLE_STANDOFF * 0.5,
                zc,
                super::assets::color::METAL,
            ),
        ];
        let rest = pose.mul(&Pose::from_pos(Vec3::new(0.0, t * 0.5 - 0.002, 0.0)));
        let kind =
            BodyKind::Articulated { joint: Joint::Prismatic { axis: Vec3::Y }, rest, q: 0.0, range: RANGE };
        let mut b = Body::new(format!("{name}_{suffix}"), parts, rest, kind).with_site(
            &format!("{suffix}_region"),
            Pose::from_pos(Vec3::new(0.0, 0.0, *region_z)),
            Vec3::new(0.102, 0.076, 0.030),
        );
        b.set_joint_value(open[k]);
        bodies.push(b);
    }
    bodies
}

/// Stove geometry.
pub mod stove {
    /// Burner box (x, y, z).
    pub const BURNER: (f32, f32, f32) = (0.19, 0.19, 0.04);
    /// Knob offset from the burner centre along local +x.
    pub const KNOB_OFFSET: f32 = 0.15;
    /// Knob range, radians.
    pub const KNOB_RANGE: (f32, f32) = (-0.005, 2.1);
    /// Knob diameter.
    pub const KNOB_D: f32 = 0.03;
    /// Knob height above the stove base top.
    pub const KNOB_H: f32 = 0.035;
    /// Height of the knob's plinth.
    pub const PLINTH_H: f32 = 0.03;
}

/// The flat stove: a static burner body with `cook_region`, and a revolute knob `<name>_knob`.
pub fn flat_stove(name: &str, pose: Pose, knob: f32) -> Vec<Body> {
    use stove::*;
    let (bx, by, bz) = BURNER;
    let parts = vec![
        part(Shape::cuboid(bx, by, bz), 0.0, 0.0, bz * 0.5, super::assets::color::STOVE),
        part(Shape::cylinder(0.15, 0.004), 0.0, 0.0, bz + 0.002, super::assets::color::BURNER),
        part(
            Shape::cuboid(0.05, 0.06, PLINTH_H),
            KNOB_OFFSET,
            0.0,
            PLINTH_H * 0.5,
            super::assets::color::STOVE,
        ),
    ];
    let base = Body::new(name, parts, pose, BodyKind::Static).with_site(
        "cook_region",
        Pose::from_pos(Vec3::new(0.0, 0.0, bz + 0.004)),
        Vec3::new(0.075, 0.075, 0.0025),
    );
    let knob_parts = vec![
        part(Shape::cylinder(KNOB_D, KNOB_H), 0.0, 0.0, KNOB_H * 0.5, super::assets::color::METAL),
        part(Shape::cuboid(0.006, KNOB_D * 0.5, 0.004), 0.0, KNOB_D * 0.25, KNOB_H + 0.002, [0.9, 0.1, 0.1]),
    ];
    let rest = pose.mul(&Pose::from_pos(Vec3::new(KNOB_OFFSET, 0.0, PLINTH_H)));
    let kind =
        BodyKind::Articulated { joint: Joint::Revolute { axis: Vec3::Z }, rest, q: 0.0, range: KNOB_RANGE };
    let mut k = Body::new(format!("{name}_knob"), knob_parts, rest, kind);
    k.set_joint_value(knob);
    vec![base, k]
}

/// A wine rack: a base, two uprights and a cradle in which a bottle stands upright; `top_region`
/// is the cradle (LIBERO tilts it ~62 degrees; our quasi-static world keeps bottles upright, so the
/// cradle is level — documented deviation).
pub fn wine_rack(name: &str, pose: Pose) -> Body {
    let c = [0.45, 0.28, 0.16];
    let shelf_z = 0.10;
    let parts = vec![
        part(Shape::cuboid(0.27, 0.12, 0.012), 0.0, 0.0, 0.006, c),
        part(Shape::cuboid(0.012, 0.12, 0.20), 0.129, 0.0, 0.10, c),
        part(Shape::cuboid(0.012, 0.12, 0.20), -0.129, 0.0, 0.10, c),
        part(Shape::cuboid(0.246, 0.10, 0.01), 0.0, 0.0, shelf_z - 0.005, c),
        part(Shape::cuboid(0.246, 0.008, 0.03), 0.0, 0.045, shelf_z + 0.015, c),
        part(Shape::cuboid(0.246, 0.008, 0.03), 0.0, -0.045, shelf_z + 0.015, c),
    ];
    Body::new(name, parts, pose, BodyKind::Static).with_site(
        "top_region",
        Pose::from_pos(Vec3::new(0.0, 0.0, shelf_z + 0.0025)),
        Vec3::new(0.101, 0.022, 0.0025),
    )
}

/// Yaw that keeps a box's long side facing the robot.
pub fn quarter_turn() -> f32 {
    PI * 0.5
}

/// A cylinder part lying along the body's local x axis, centred at `x` on it.
fn lying_cylinder(diameter: f32, length: f32, x: f32, color: [f32; 3]) -> Part {
    let local = Pose::new(Vec3::new(x, 0.0, 0.0), Quat::from_rotation_y(std::f32::consts::FRAC_PI_2));
    Part::new(Shape::cylinder(diameter, length), local, color)
}

/// A tapered convex part along local x: a ring of radius `r0` at `x0` joined to one of radius `r1`
/// at `x1`.
fn taper(x0: f32, r0: f32, x1: f32, r1: f32, color: [f32; 3]) -> Part {
    let mut points = Vec::with_capacity(24);
    for k in 0..12 {
        let a = TAU * k as f32 / 12.0;
        let (s, c) = a.sin_cos();
        points.push(Vec3::new(x0, r0 * c, r0 * s));
        points.push(Vec3::new(x1, r1 * c, r1 * s));
    }
    Part::new(Shape::ConvexHull { points }, Pose::IDENTITY, color)
}

/// A carrot (orange, ~0.145 long, 0.03 thick) lying on a surface at `base_z`, its long axis along
/// the body's local x (tip at +x, green leaves at −x), rotated by `yaw`. The first part is the
/// main cylinder, so side grasps close across it. The origin is on the axis, near the middle.
pub fn carrot(name: &str, at: (f32, f32), yaw: f32, base_z: f32) -> Body {
    let orange = [0.95, 0.45, 0.08];
    let green = [0.25, 0.60, 0.15];
    let d = 0.03;
    let parts = vec![
        lying_cylinder(d, 0.08, -0.01, orange),
        taper(0.03, 0.0145, 0.075, 0.003, orange),
        part(Shape::cuboid(0.022, 0.008, 0.008), -0.061, 0.005, 0.0, green),
        part(Shape::cuboid(0.02, 0.008, 0.008), -0.06, -0.005, 0.002, green),
    ];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + d * 0.5, yaw), BodyKind::Free)
}

/// An eggplant (purple, ~0.15 long, 0.05 thick) lying on a surface at `base_z`, its long axis along
/// the body's local x (round end at +x, green calyx and stem at −x), rotated by `yaw`. The first
/// part is the main cylinder, so side grasps close across it.
pub fn eggplant(name: &str, at: (f32, f32), yaw: f32, base_z: f32) -> Body {
    let purple = [0.33, 0.10, 0.42];
    let green = [0.30, 0.50, 0.18];
    let d = 0.05;
    let parts = vec![
        lying_cylinder(d, 0.075, 0.0075, purple),
        Part::new(Shape::Ball { radius: d * 0.5 }, Pose::from_pos(Vec3::new(0.045, 0.0, 0.0)), purple),
        taper(-0.03, 0.024, -0.058, 0.012, purple),
        lying_cylinder(0.026, 0.01, -0.063, green),
        lying_cylinder(0.008, 0.014, -0.075, green),
    ];
    Body::new(name, parts, Pose::from_xyz_yaw(at.0, at.1, base_z + d * 0.5, yaw), BodyKind::Free)
}
