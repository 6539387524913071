//! temp debug
use regen_core::suites::*;
use regen_core::sim::collide;
use glam::Vec3;
fn main() {
    let suite = Suite::Spatial;
    let task = suite.task(TaskId(5)).unwrap();
    let init = suite.init_state(TaskId(5), Split::Train, 44).unwrap();
    let mut w = task.build_world(init);
    let mut ex = task.expert(&w, init.seed, 1.0);
    for k in 0..55 { let a = ex.act(&w); let info = w.step(&a);
        if k >= 42 { let b = w.body("akita_black_bowl_1").unwrap(); let o = w.body("plate_1").unwrap();
            let c = collide::cast(b.colliders(), &b.pose, -Vec3::Z, o.colliders(), &o.pose, 0.05);
            let d = collide::distance(b.colliders(), &b.pose, o.colliders(), &o.pose, 0.05);
            println!("k {k} held {:?} bowl {:.4?} cast {c:.4} dist {d:.4} frac {:.2} blocked {:?} tcp {:.4?} a {:.2?}", w.grasped(), b.pose.pos, info.motion_fraction, info.blocked_by, w.tcp_pose().pos, a.0); } }
    {
        let b = w.body("akita_black_bowl_1").unwrap().clone(); let o = w.body("plate_1").unwrap();
        for k in -6..12 { let dz = k as f32 * 0.001; let pose = regen_core::sim::Pose::new(b.pose.pos + Vec3::Z * dz, b.pose.rot);
            let c = collide::cast(&b.colliders()[1..2], &pose, -Vec3::Z, &o.colliders()[14..15], &o.pose, 0.05);
            let d = collide::distance(&b.colliders()[1..2], &pose, &o.colliders()[14..15], &o.pose, 0.05);
            println!("dz {dz:.3} bottom {:.4} cast {c:.4} dist {d:.4}", b.aabb_at(&pose).mins.z); }
    }
    let a = w.body("akita_black_bowl_1").unwrap();
    println!("bowl pose {:?} support {:?}", a.pose, a.support);
    for o in w.bodies() {
        if o.name == a.name { continue; }
        let d = collide::distance(a.colliders(), &a.pose, o.colliders(), &o.pose, 0.05);
        let c = collide::cast(a.colliders(), &a.pose, -Vec3::Z, o.colliders(), &o.pose, 0.05);
        if d < 0.05 { println!("{} dist {d:.4} cast {c:.4}", o.name); }
        if o.name == "plate_1" {
            for (i, ca) in a.colliders().iter().enumerate() { for (j, cb) in o.colliders().iter().enumerate() {
                let c = collide::cast(std::slice::from_ref(ca), &a.pose, -Vec3::Z, std::slice::from_ref(cb), &o.pose, 0.05);
                if c < 0.05 { println!("  part {i} vs {j}: cast {c:.4}"); }
            }}
        }
    }
}
