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
    for _ in 0..55 { let a = ex.act(&w); w.step(&a); }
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
