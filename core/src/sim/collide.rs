//! Contact queries between sets of convex parts (parry3d), with AABB pre-checks.

use glam::Vec3;
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::query::{self, ShapeCastOptions};
use parry3d::shape::SharedShape;

use super::pose::Pose;

/// A set of convex parts in some frame, placed in the world by a pose.
pub type Parts = [(Pose, SharedShape)];

fn part_aabb(frame: &Pose, local: &Pose, shape: &SharedShape) -> (Pose, Aabb) {
    let world = frame.mul(local);
    let aabb = shape.compute_aabb(&world.to_parry());
    (world, aabb)
}

/// Whether any part of `a` (at `pa`) overlaps any part of `b` (at `pb`) by more than `tol` metres of
/// penetration (a negative `tol` also reports near-contact within `-tol`).
pub fn intersects(a: &Parts, pa: &Pose, b: &Parts, pb: &Pose, tol: f32) -> bool {
    for (la, sa) in a {
        let (wa, aa) = part_aabb(pa, la, sa);
        let aa = aa.loosened((-tol).max(0.0));
        for (lb, sb) in b {
            let (wb, ab) = part_aabb(pb, lb, sb);
            if !aa.intersects(&ab) {
                continue;
            }
            if tol <= 0.0 {
                if let Ok(d) = query::distance(&wa.to_parry(), sa.as_ref(), &wb.to_parry(), sb.as_ref()) {
                    if d.distance <= -tol {
                        return true;
                    }
                }
            } else if penetration(&wa, sa, &wb, sb) > tol {
                return true;
            }
        }
    }
    false
}

/// Penetration depth between two convex parts (0 if apart).
fn penetration(wa: &Pose, sa: &SharedShape, wb: &Pose, sb: &SharedShape) -> f32 {
    match query::contact(&wa.to_parry(), sa.as_ref(), &wb.to_parry(), sb.as_ref(), 0.0) {
        Ok(Some(c)) => (-c.dist).max(0.0),
        _ => 0.0,
    }
}

/// Smallest distance between `a` and `b`, capped at `cap` (returns `cap` when the AABBs are farther).
pub fn distance(a: &Parts, pa: &Pose, b: &Parts, pb: &Pose, cap: f32) -> f32 {
    let mut best = cap;
    for (la, sa) in a {
        let (wa, aa) = part_aabb(pa, la, sa);
        let aa = aa.loosened(cap);
        for (lb, sb) in b {
            let (wb, ab) = part_aabb(pb, lb, sb);
            if !aa.intersects(&ab) {
                continue;
            }
            if let Ok(d) = query::distance(&wa.to_parry(), sa.as_ref(), &wb.to_parry(), sb.as_ref()) {
                best = best.min(d.distance);
            }
        }
    }
    best
}

/// How far `a` (at `pa`) can translate along unit `dir` before touching `b`, up to `max` metres.
/// Parts already overlapping `b` are ignored when they separate along `dir`.
pub fn cast(a: &Parts, pa: &Pose, dir: Vec3, b: &Parts, pb: &Pose, max: f32) -> f32 {
    let mut best = max;
    let opts = ShapeCastOptions {
        max_time_of_impact: max,
        target_distance: 0.0,
        stop_at_penetration: false,
        compute_impact_geometry_on_penetration: false,
    };
    for (la, sa) in a {
        let (wa, aa) = part_aabb(pa, la, sa);
        let swept = aa.merged(&Aabb::new(aa.mins + dir * max, aa.maxs + dir * max));
        for (lb, sb) in b {
            let (wb, ab) = part_aabb(pb, lb, sb);
            if !swept.intersects(&ab) {
                continue;
            }
            if let Ok(Some(hit)) = query::cast_shapes(
                &wa.to_parry(),
                dir,
                sa.as_ref(),
                &wb.to_parry(),
                Vec3::ZERO,
                sb.as_ref(),
                opts,
            ) {
                // Added (LIBERO-Spatial): parry's cuboid-cuboid cast sometimes reports an impact for
                // parts that slide past each other (a bowl wall lowered beside a plate wall); keep a
                // hit only if the parts really touch just past the reported time of impact.
                let toi = hit.time_of_impact.max(0.0);
                let past = Pose::new(wa.pos + dir * (toi + 2e-4), wa.rot);
                let touching = query::distance(&past.to_parry(), sa.as_ref(), &wb.to_parry(), sb.as_ref())
                    .map_or(true, |d| d.distance < 5e-4);
                if touching {
                    best = best.min(toi);
                }
            }
        }
    }
    best
}
