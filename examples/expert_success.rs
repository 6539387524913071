//! Scripted-expert success rates of a suite, without cameras.
//!
//! ```sh
//! cargo run --release --example expert_success -- goal 50        # the 50 train init states
//! cargo run --release --example expert_success -- goal 200 test   # the evaluation generator
//! ```

use regen::suites::{Split, Suite, TaskId, run_expert};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let suite: Suite = args.next().unwrap_or_else(|| "goal".into()).parse()?;
    let episodes: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10);
    let split = match args.next().as_deref() {
        None | Some("train") => Split::Train,
        Some("test") => Split::Test,
        Some(other) => anyhow::bail!("unknown split `{other}` (train or test)"),
    };
    for id in 0..suite.num_tasks() {
        let task = suite.task(TaskId(id))?;
        let (mut ok, mut steps) = (0, 0);
        for i in 0..episodes {
            let init = suite.init_state(TaskId(id), split, i)?;
            let run = run_expert(&task, init, suite.step_budget(), 1.0, init.seed);
            if run.success {
                ok += 1;
                steps += run.len();
            }
        }
        let mean = if ok > 0 { steps as f64 / ok as f64 } else { 0.0 };
        println!("{suite} task {id}: {ok}/{episodes} (mean {mean:.0} steps)  {}", task.instruction);
    }
    Ok(())
}
