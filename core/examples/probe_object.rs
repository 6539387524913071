//! temporary robustness probe (to be deleted)
use regen_core::suites::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let suite: Suite = args[1].parse().unwrap();
    let n: usize = args[2].parse().unwrap();
    let noise: f32 = args[3].parse().unwrap();
    let split = if args.get(4).map(|s| s == "train").unwrap_or(false) { Split::Train } else { Split::Test };
    for t in 0..suite.num_tasks() {
        let task = suite.task(TaskId(t)).unwrap();
        let (mut ok, mut touching, mut maxlen, mut sum) = (0, 0, 0, 0);
        for i in 0..n {
            let init = suite.init_state(TaskId(t), split, i).unwrap();
            let mut w = task.build_world(init);
            let free: Vec<usize> = (0..w.bodies().len()).filter(|&k| w.bodies()[k].is_free()).collect();
            for a in 0..free.len() { for b in a + 1..free.len() { if w.in_contact(free[a], free[b]) { touching += 1; } } }
            if task.success(&w) { println!("  success at init! {i}"); }
            let mut ex = task.expert(&w, init.seed ^ 77, noise);
            let mut k = 0;
            let mut s = false;
            while k < suite.step_budget() {
                let a = ex.act(&w);
                w.step(&a);
                k += 1;
                if task.success(&w) { s = true; break; }
                if ex.done() { break; }
            }
            if s { ok += 1; maxlen = maxlen.max(k); sum += k; } else { println!("  fail task {t} init {i}"); }
        }
        println!("{suite} task {t}: {ok}/{n} mean {:.0} max {maxlen} touching-pairs {touching}", sum as f64 / ok.max(1) as f64);
    }
}
