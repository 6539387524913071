use regen_core::suites::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let suite: Suite = args[1].parse().unwrap();
    let tasks: Vec<usize> = if args.len() > 2 {
        args[2].split(',').map(|s| s.parse().unwrap()).collect()
    } else {
        (0..suite.num_tasks()).collect()
    };
    let n: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(10);
    let verbose = args.len() > 4;
    for t in tasks {
        let task = suite.task(TaskId(t)).unwrap();
        let mut ok = 0;
        let mut lens = vec![];
        let t0 = std::time::Instant::now();
        let mut steps_total = 0;
        for i in args.get(5).map(|s| s.parse().unwrap()).unwrap_or(0)..n {
            let init = suite.init_state(TaskId(t), Split::Train, i).unwrap();
            let mut w = task.build_world(init);
            let mut ex = task.expert(&w, init.seed, 1.0);
            let mut success = false;
            let mut k = 0;
            for step in 0..suite.step_budget() + 100 {
                let a = ex.act(&w);
                let info = w.step(&a);
                k = step;
                if verbose && (21..30).contains(&step) {
                    dbg_bodies(&w);
                }
                if verbose && step % 5 == 0 {
                    let tcp = w.tcp_pose();
                    println!(
                        "  s{step} tcp {:.3?} a {:.2?} frac {:.2} g {:.0} held {:?} ikerr {:.4}",
                        tcp.pos,
                        a.0,
                        info.motion_fraction,
                        w.gripper_units(),
                        w.grasped(),
                        info.ik_pos_err
                    );
                    if verbose && (21..30).contains(&step) {
                        dbg_bodies(&w);
                    }
                    if info.motion_fraction < 0.5 {
                        println!(
                            "     contacts {:?} blocked by {:?}",
                            w.hand_contacts(),
                            info.blocked_by.map(|i| w.bodies()[i].name.clone())
                        );
                    }
                }
                if task.success(&w) {
                    success = true;
                    break;
                }
                if ex.done() {
                    break;
                }
            }
            steps_total += (k + 1) as usize;
            if success {
                ok += 1;
                lens.push(k + 1);
            } else if !verbose {
                println!("  fail init {i}: steps {k} held {:?} tcp {:.3?}", w.grasped(), w.tcp_pose().pos);
                for b in w.bodies() {
                    if b.is_free() || b.joint_value().is_some() {
                        println!("     {} {:.3?} q {:?}", b.name, b.pose.pos, b.joint_value());
                    }
                }
            }
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{} task {t}: {ok}/{n}  mean len {:.0}  ({:.0} steps/s) {}",
            suite,
            lens.iter().sum::<u32>() as f64 / lens.len().max(1) as f64,
            steps_total as f64 / dt,
            task.instruction
        );
    }
}
#[allow(dead_code)]
fn dbg_bodies(w: &regen_core::sim::World) {
    for b in w.bodies() {
        if b.is_free() {
            println!("     {} {:.4?}", b.name, b.pose.pos);
        }
    }
}
