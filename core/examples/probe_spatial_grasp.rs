//! temp debug
use regen_core::suites::*;
use regen_core::sim::hand::MAX_GAP;
use glam::{Vec2, Vec3};
use std::f32::consts::{PI, FRAC_PI_2};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let t: usize = args[1].parse().unwrap();
    let i: usize = args[2].parse().unwrap();
    let name = args.get(3).cloned().unwrap_or("akita_black_bowl_1".into());
    let suite = Suite::Spatial;
    let task = suite.task(TaskId(t)).unwrap();
    let w = task.build_world(suite.init_state(TaskId(t), Split::Train, i).unwrap());
    let b = w.body(&name).unwrap();
    let aabb = b.aabb();
    let (bottom, top) = (aabb.mins.z, aabb.maxs.z);
    let c = b.pose.pos;
    println!("bowl {c:.3?} bottom {bottom:.3} top {top:.3}");
    let toward = (w.robot_base().pos - c).truncate().normalize();
    let r = (aabb.maxs.x - aabb.mins.x) * 0.5 - 0.003;
    let pref = toward.y.atan2(toward.x);
    let z = (top - 0.02).max(bottom + 0.021);
    for k in [0i32, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6] {
        let phi = pref + k as f32 * PI / 6.0;
        let dir = Vec2::new(phi.cos(), phi.sin());
        let g = c + (dir * r).extend(0.0);
        let yaw = phi + FRAC_PI_2;
        let at = regen_core::sim::Pose::new(Vec3::new(g.x, g.y, z), regen_core::suites::expert::down(yaw));
        let between = w.between_fingers_at(&at, MAX_GAP);
        let mut blocked = vec![];
        let mut h = z;
        while h <= z + 0.09 {
            let at = regen_core::sim::Pose::new(Vec3::new(g.x, g.y, h), regen_core::suites::expert::down(yaw));
            for bb in w.bodies() { if w.hand_blocked_at(&at, MAX_GAP, &w.bodies().iter().filter(|o| o.name != bb.name).map(|o| o.name.as_str()).collect::<Vec<_>>()) { blocked.push(format!("{}@{:.3}", bb.name, h)); } }
            h += 0.01;
        }
        blocked.dedup_by(|a, b| a.split('@').next() == b.split('@').next());
        let d = w.body("wooden_cabinet_1_top").unwrap();
        for (pi, col) in d.colliders().iter().enumerate() {
            if let Some(e) = regen_core::sim::hand::pinch_extent(&at, &d.pose, std::slice::from_ref(col), MAX_GAP) { println!("   part {pi} {e:.3?}"); }
        }
        println!("k {k:2} g {:.3?} between {:?} blocked {:?}", g, between, blocked);
    }
}
