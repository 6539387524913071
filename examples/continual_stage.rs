//! Runs continual-learning stages through the library API alone: the shipped base model learns one
//! new task with a chosen strategy (stage 1: the strategy's base step; stage 2: replay, fine-tuning,
//! end of stage), then every task seen so far is evaluated. No file is written.
//!
//! ```sh
//! cargo run --release --example continual_stage -- regen object 20
//! ```
//! (arguments: method `seq-ft|seq-lora|ewc|packnet|er|rar|regen|regen-dagger|regen-chunk`, suite,
//! fine-tuning steps; defaults `regen object 20`). The library's quick preset cut down: 2
//! demonstrations per task, 1 replay per previous task, 2 test trials per task, so it takes a few
//! minutes on 2 CPU cores.

use regen::continual::{
    ContinualConfig, Preset, StageContext, StagePlan, Strategy, evaluate_stage, run_stage,
};
use regen::data::Episode;
use regen::render::Renderer;
use regen::suites::{Split, Suite, TaskId, run_expert};
use regen::wam::CandleWam;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let method: Strategy = args.next().unwrap_or_else(|| "regen".into()).parse()?;
    let suite: Suite = args.next().unwrap_or_else(|| "object".into()).parse()?;
    let iters: usize = args.next().map_or(Ok(20), |s| s.parse())?;
    let base_path = match suite {
        Suite::Kitchen => "models/kitchen_t1".to_string(),
        s => format!("models/{}_base", s.name()),
    };
    let model = CandleWam::load(base_path.as_ref())?;
    let mut renderer = pollster::block_on(Renderer::new(model.resolution()))?;

    // The quick preset (evaluated at the base model's own inference settings), cut to two stages
    // of the paper's plan and to a few minutes: 2 demonstrations per task, 1 replay per previous
    // task, 2 test trials per task.
    let mut config = ContinualConfig::preset(Preset::Quick, suite, model.config());
    config.plan = StagePlan::first_stages(suite, 2)?;
    config.demos_per_task = 2;
    config.eval.trials = 2;
    config.finetune.iters = iters;
    config.replay.per_task = 1;
    config.validate()?;
    let plan = config.plan.clone();

    // Train-split demonstrations of every task of the plan, from the scripted experts.
    let mut demos: Vec<Episode> = Vec::new();
    for &t in plan.stages.iter().flatten() {
        let task = suite.task(TaskId(t))?;
        for i in 0..config.demos_per_task {
            let run = run_expert(
                &task,
                suite.init_state(TaskId(t), Split::Train, i)?,
                suite.step_budget(),
                1.0,
                i as u64,
            );
            if run.success {
                demos.push(pollster::block_on(run.into_episode(&task, &mut renderer))?);
            }
        }
    }
    println!("{method} on {}: {} demonstrations of tasks {:?}", suite.name(), demos.len(), plan.stages);

    let mut strategy = method.plugin(&config, &model, None)?;
    let mut log = |line: &str| println!("  {line}");
    let mut model = model;
    for stage in 1..=plan.len() {
        let mut ctx =
            StageContext { config: &config, stage, demos: &demos, renderer: &mut renderer, log: &mut log };
        let out = run_stage(strategy.as_mut(), model, &mut ctx)?;
        if let Some(t) = &out.train {
            println!(
                "stage {stage}: trained {} steps, loss {:.4} -> {:.4}",
                t.steps, t.first_loss, t.last_loss
            );
        }
        if let Some(r) = &out.replay {
            println!("stage {stage}: replayed {} episodes ({} successes)", r.episodes, r.successes);
        }
        for name in out.analyses.names() {
            println!("stage {stage}: analysis `{name}` filed by {method}");
        }
        model = out.model;
        if stage == plan.len() {
            for report in evaluate_stage(strategy.as_ref(), &model, &mut ctx)? {
                for t in &report.tasks {
                    println!("stage {stage}: task {} success {:.0}%", t.task, 100.0 * t.success_rate);
                }
            }
        }
    }
    Ok(())
}
