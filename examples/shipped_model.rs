//! Loads a shipped WAM from `models/` through the facade, shows one prediction (action chunk,
//! value, imagined frame) and evaluates it in closed loop on a few test-split trials of one task.
//!
//! ```sh
//! cargo run --release --example shipped_model -- models/goal_base goal 0 5
//! ```
//! (arguments: model stem, suite, task id, trials; defaults `models/goal_base goal 0 5`).

use regen::eval::{EvalConfig, evaluate_blocking};
use regen::render::Renderer;
use regen::suites::{Split, Suite, TaskId, render_world};
use regen::wam::{CandleWam, PredictOptions, WorldActionModel};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let stem = args.next().unwrap_or_else(|| "models/goal_base".into());
    let suite: Suite = args.next().unwrap_or_else(|| "goal".into()).parse()?;
    let task_id: usize = args.next().map_or(Ok(0), |s| s.parse())?;
    let trials: usize = args.next().map_or(Ok(5), |s| s.parse())?;
    let model = CandleWam::load(stem.as_ref())?;
    println!("{stem}: {} parameters, {}px, suite {}", model.num_params()?, model.resolution(), suite.name());

    let task = suite.task(TaskId(task_id))?;
    let world = task.build_world(suite.init_state(TaskId(task_id), Split::Test, 0)?);
    let mut renderer = pollster::block_on(Renderer::new(model.resolution()))?;
    let (agentview, wrist) = pollster::block_on(render_world(&world, &mut renderer))?;
    let obs = regen::data::Observation { agentview, wrist, proprio: world.proprio() };
    let p = &model.predict(&[obs], &[task.instruction], &PredictOptions::default())?[0];
    println!("\"{}\": value {:.3}, first action {:?}", task.instruction, p.value, p.actions[0]);

    let cfg = EvalConfig { trials, ..EvalConfig::new(suite, vec![task_id]) };
    let report = evaluate_blocking(&model, &mut renderer, &cfg, &mut |_| Ok(()))?;
    for t in &report.tasks {
        println!("task {}: {}/{} successes (test split)", t.task, t.successes, t.trials);
    }
    Ok(())
}
