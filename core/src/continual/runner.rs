//! The stage runner: one continual-learning stage of any [`ContinualStrategy`], without files.
//!
//! A stage is, in this order: the strategy's replay of the previous tasks, fine-tuning on the new
//! task's demonstrations plus that replay (under the strategy's training hook), the strategy's
//! end-of-stage step, then an evaluation on every task seen so far. Stage 1 instead runs the
//! strategy's base step on the base model (EWC consolidates it, PackNet prunes and re-trains it).
//! Everything is seeded from [`ContinualConfig::seed`] and the stage number, so a stage redone from
//! the previous stage's model gives the same numbers. Files, resumption and reports belong to the
//! caller (the `regen continual` command keeps each stage in a folder).
//!
//! The runner blocks on rendering (RAR's rollouts, ReGen's grounding, evaluations), so it exists on
//! hosts, not on wasm32.

use super::analyses::Analyses;
use super::context::{Clock, StageContext, TrainRecord};
use super::plugin::{ContinualStrategy, Replay};
use crate::data::Episode;
use crate::error::{Error, Result};
use crate::eval::{EvalReport, evaluate_blocking};
use crate::wam::CandleWam;

/// Replay figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReplayRecord {
    /// Replay episodes.
    pub episodes: usize,
    /// Their steps.
    pub steps: usize,
    /// Mean episode length.
    pub mean_len: f64,
    /// Generated trajectories the value rule stopped (ReGen) / successful rollouts (RAR).
    pub successes: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// What one stage produced.
pub struct StageOutcome {
    /// The model at the end of the stage.
    pub model: CandleWam,
    /// Whether the stage changed the model (false: stage 1 of a strategy without a base step).
    pub model_changed: bool,
    /// Fine-tuning figures (PackNet's base stage: its re-training).
    pub train: Option<TrainRecord>,
    /// Replay figures (strategies that replay).
    pub replay: Option<ReplayRecord>,
    /// The replay the stage trained on.
    pub replay_episodes: Vec<Episode>,
    /// The strategy's own analyses of the stage (its replay's and its end step's).
    pub analyses: Analyses,
}

/// Runs stage `ctx.stage` of `strategy` from `model` (the previous stage's): stage 1 runs the base
/// step, later stages replay, fine-tune and end the stage. The evaluation is separate
/// ([`evaluate_stage`]) so a caller can reuse the base model's.
pub fn run_stage(
    strategy: &mut dyn ContinualStrategy,
    model: CandleWam,
    ctx: &mut StageContext<'_>,
) -> Result<StageOutcome> {
    let name = strategy.kind();
    if ctx.stage == 0 || ctx.stage > ctx.config.plan.len() {
        return Err(Error::InvalidArgument(format!(
            "stage {} outside the plan's 1..={}",
            ctx.stage,
            ctx.config.plan.len()
        )));
    }
    if ctx.stage == 1 {
        let base = strategy.base_stage(model, ctx)?;
        return Ok(StageOutcome {
            model: base.model,
            model_changed: base.changed,
            train: base.train,
            replay: None,
            replay_episodes: Vec::new(),
            analyses: base.analyses,
        });
    }
    let introduced = ctx.introduced().to_vec();
    let n_new = ctx.demos_of(&introduced).len();
    if n_new == 0 {
        return Err(Error::InvalidArgument(format!("no demonstration of tasks {introduced:?}")));
    }
    // Replay.
    let clock = Clock::start();
    let Replay { episodes: replay, successes, mut analyses } = strategy.replay(&model, ctx)?;
    let replay_record = (!replay.is_empty()).then(|| {
        let steps: usize = replay.iter().map(|e| e.steps.len()).sum();
        ReplayRecord {
            episodes: replay.len(),
            steps,
            mean_len: steps as f64 / replay.len() as f64,
            successes,
            seconds: clock.seconds(),
        }
    });
    // Fine-tuning on the new task's demos plus the replay, mixed per batch as the run says.
    let data = {
        let new = ctx.demos_of(&introduced);
        let rep: Vec<&Episode> = replay.iter().collect();
        ctx.stage_data(&model, &new, &rep)?
    };
    let mut trainer = strategy.trainer(model, ctx)?;
    if let Some(h) = strategy.hook(trainer.model(), ctx)? {
        trainer.set_hook(h);
    }
    (ctx.log)(&format!(
        "{name} stage {}: fine-tuning on {} samples ({} of {} replay episodes)",
        ctx.stage,
        data.set.len(),
        data.replay_samples(),
        replay.len()
    ));
    let mut train = ctx.train(&mut trainer, &data, ctx.config.finetune.iters)?;
    train.new_task_episodes = n_new;
    train.replay_episodes = replay.len();
    // End of stage.
    let mut model = trainer.into_model();
    model.add_trained_tasks(&introduced);
    let (model, end) = strategy.end_stage(model, ctx)?;
    analyses.extend(end);
    Ok(StageOutcome {
        model,
        model_changed: true,
        train: Some(train),
        replay: replay_record,
        replay_episodes: replay,
        analyses,
    })
}

/// Evaluates `model` after stage `ctx.stage` on every task seen so far, one report per group of
/// tasks the strategy answers with one model (PackNet: one per stage, each under its mask).
pub fn evaluate_stage(
    strategy: &dyn ContinualStrategy,
    model: &CandleWam,
    ctx: &mut StageContext<'_>,
) -> Result<Vec<EvalReport>> {
    let c = ctx.config;
    let mut out = Vec::new();
    for (group_stage, tasks) in strategy.eval_groups(&c.plan, ctx.stage) {
        let masked = strategy.model_for_stage(model, group_stage)?;
        let m = masked.as_ref().unwrap_or(model);
        out.push(evaluate_blocking(m, ctx.renderer, &c.eval_config(tasks, ctx.stage), &mut |_| Ok(()))?);
    }
    Ok(out)
}
