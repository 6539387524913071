//! The xArm gripper: finger geometry in the TCP frame, gap <-> xArm units, pinch detection.
//!
//! TCP frame: +z is the approach direction (out of the flange), the fingers close along ±y.

use glam::Vec3;
use parry3d::shape::SharedShape;

use super::pose::Pose;
use super::shape::Shape;

/// xArm gripper position when fully open (xArm units; 0 = closed).
pub const GRIPPER_OPEN: f32 = 850.0;
/// Finger gap at [`GRIPPER_OPEN`], metres.
pub const MAX_GAP: f32 = 0.085;
/// Gripper travel per control step, xArm units (a full close takes ~9 steps).
pub const GRIPPER_SPEED: f32 = 100.0;

const FINGER_HALF: Vec3 = Vec3::new(0.009, 0.005, 0.025);
const FINGER_Z: f32 = -0.01;
const PALM_HALF: Vec3 = Vec3::new(0.022, 0.055, 0.02);
const PALM_Z: f32 = -0.055;

/// Finger gap (metres) for a gripper position in xArm units.
pub fn gap_of_units(units: f32) -> f32 {
    (units / GRIPPER_OPEN).clamp(0.0, 1.0) * MAX_GAP
}

/// Gripper position (xArm units) for a finger gap in metres.
pub fn units_of_gap(gap: f32) -> f32 {
    (gap / MAX_GAP).clamp(0.0, 1.0) * GRIPPER_OPEN
}

/// The three hand parts (palm, left finger, right finger) in the TCP frame, for a finger gap.
pub fn hand_parts(gap: f32) -> [(Pose, Shape); 3] {
    let off = gap * 0.5 + FINGER_HALF.y;
    [
        (Pose::from_pos(Vec3::new(0.0, 0.0, PALM_Z)), Shape::Cuboid { half: PALM_HALF }),
        (Pose::from_pos(Vec3::new(0.0, off, FINGER_Z)), Shape::Cuboid { half: FINGER_HALF }),
        (Pose::from_pos(Vec3::new(0.0, -off, FINGER_Z)), Shape::Cuboid { half: FINGER_HALF }),
    ]
}

/// The hand parts as parry colliders in the TCP frame.
pub fn hand_colliders(gap: f32) -> Vec<(Pose, SharedShape)> {
    hand_parts(gap).iter().map(|(p, s)| (*p, s.to_parry())).collect()
}

/// The pinch extent of a body between the fingers: the min and max TCP-frame y of the body's parts
/// that overlap the finger pads (in x and z) and lie within the current gap.
pub fn pinch_extent(
    tcp: &Pose,
    body_pose: &Pose,
    colliders: &[(Pose, SharedShape)],
    gap: f32,
) -> Option<(f32, f32)> {
    let inv = tcp.inverse();
    let half_gap = gap * 0.5;
    let (zmin, zmax) = (FINGER_Z - FINGER_HALF.z, FINGER_Z + FINGER_HALF.z);
    let mut ext: Option<(f32, f32)> = None;
    for (local, shape) in colliders {
        let in_tcp = inv.mul(body_pose).mul(local);
        let aabb = shape.compute_aabb(&in_tcp.to_parry());
        let (mn, mx) = (aabb.mins, aabb.maxs);
        let overlap_x = mn.x < FINGER_HALF.x && mx.x > -FINGER_HALF.x;
        // Parts that only graze the pads (a base plate under the fingertips) are not pinched.
        let overlap_z = mn.z < zmax - 0.002 && mx.z > zmin + 0.002;
        let overlap_y = mn.y < half_gap && mx.y > -half_gap;
        if overlap_x && overlap_z && overlap_y {
            let (lo, hi) = (mn.y.max(-half_gap), mx.y.min(half_gap));
            // Added for LIBERO-Spatial (bowl in an open drawer turned relative to the fingers): the
            // TCP-frame AABB of a rotated part over-covers the pads, so narrow it to where the part
            // itself meets the finger slab.
            let Some((lo, hi)) = refine_pinch(&in_tcp, shape, lo, hi) else { continue };
            ext = Some(match ext {
                None => (lo, hi),
                Some((a, b)) => (a.min(lo), b.max(hi)),
            });
        }
    }
    ext
}

/// The sub-range of TCP-frame y in `[lo, hi]` over which the convex `shape` at `pose` (TCP frame)
/// really meets the finger slab (|x| < pad half-width, the pads' z range less the 2 mm graze
/// margin), or `None` where it does not; bisection to ~0.3 mm, rounded outwards. (Added with the
/// AABB refinement in [`pinch_extent`].)
fn refine_pinch(pose: &Pose, shape: &SharedShape, lo: f32, hi: f32) -> Option<(f32, f32)> {
    let meets = |a: f32, b: f32| {
        let half = Vec3::new(FINGER_HALF.x, ((b - a) * 0.5).max(1e-5), FINGER_HALF.z - 0.002);
        let slab = parry3d::shape::Cuboid::new(half);
        let at = Pose::from_pos(Vec3::new(0.0, (a + b) * 0.5, FINGER_Z));
        parry3d::query::intersection_test(&at.to_parry(), &slab, &pose.to_parry(), shape.as_ref())
            .map(|r| r.intersecting)
            .unwrap_or(true)
    };
    if !meets(lo, hi) {
        return None;
    }
    let (mut a, mut b) = (lo, hi);
    for _ in 0..8 {
        let m = 0.5 * (a + b);
        if meets(lo, m) { b = m } else { a = m }
    }
    let new_lo = a;
    let (mut a, mut b) = (new_lo, hi);
    for _ in 0..8 {
        let m = 0.5 * (a + b);
        if meets(m, hi) { a = m } else { b = m }
    }
    Some((new_lo, b))
}
