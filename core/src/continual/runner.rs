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

use serde::{Deserialize, Serialize};

use super::plan::StagePlan;
use super::plugin::{ContinualStrategy, Replay};
use super::{EwcConfig, PruneReport};
use crate::data::Episode;
use crate::error::{Error, Result};
use crate::eval::{EvalConfig, EvalReport, evaluate_blocking};
use crate::regen::{GenerateConfig, GroundedReport, PseudoTrajectory};
use crate::render::Renderer;
use crate::suites::Suite;
use crate::wam::augment::AugmentConfig;
use crate::wam::{CandleWam, LoraConfig, PredictOptions, SampleSet, TrainConfig, Trainer};

/// Every setting a stage depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContinualConfig {
    /// The suite.
    pub suite: Suite,
    /// Tasks per stage.
    pub plan: StagePlan,
    /// Test-split trials per task after every stage.
    pub trials: usize,
    /// Environments per evaluation model call.
    pub eval_batch: usize,
    /// Step budget per evaluation trial (`None` = the suite's).
    pub step_budget: Option<u32>,
    /// Actions of each predicted chunk executed before re-planning in the evaluations (a config
    /// written before this setting existed ran whole chunks, and reads back so).
    #[serde(default = "whole_chunk")]
    pub exec_horizon: usize,
    /// Fine-tuning steps per stage.
    pub iters: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Peak learning rate of full fine-tuning.
    pub lr: f64,
    /// Peak learning rate of the LoRA adapters.
    pub lora_lr: f64,
    /// Augmented copies per frame.
    pub aug_copies: usize,
    /// Replays per previous task (ReGen's N; ER and RAR use the same count).
    pub replays: usize,
    /// Generation settings of ReGen and ReGen-dagger.
    pub generate: GenerateConfig,
    /// Online EWC.
    pub ewc: EwcConfig,
    /// LoRA adapters.
    pub lora: LoraConfig,
    /// PackNet prune fraction after every stage.
    pub packnet_prune: f64,
    /// PackNet re-training steps after each pruning.
    pub packnet_retrain: usize,
    /// Base seed (data order, flow noise, evaluation, generation).
    pub seed: u64,
}

fn whole_chunk() -> usize {
    crate::wam::CHUNK
}

impl ContinualConfig {
    /// The evaluation protocol: test split, `trials` per task, the suite's budget, one seed for all
    /// methods and stages.
    pub fn eval_config(&self, tasks: Vec<usize>, stage: usize) -> EvalConfig {
        let mut cfg = EvalConfig::new(self.suite, tasks);
        cfg.trials = self.trials;
        cfg.max_batch = self.eval_batch;
        cfg.step_budget = self.step_budget;
        cfg.exec_horizon = self.exec_horizon;
        cfg.predict = PredictOptions { seed: self.seed, ..PredictOptions::default() };
        cfg.stage = stage as u32;
        cfg
    }

    /// Optimiser settings of a stage's fine-tuning: `steps` steps at peak `lr`, 10% warm-up, and
    /// the last weights evaluated (stages train a few hundred steps: no EMA).
    pub fn train_config(&self, steps: usize, lr: f64) -> TrainConfig {
        TrainConfig {
            lr,
            warmup_steps: (steps / 10).max(1),
            total_steps: steps,
            ema: None,
            ..TrainConfig::default()
        }
    }

    /// Training samples of `episodes` for stage `stage`, encoded by `model`, augmented with the
    /// stage's seed.
    pub fn sample_set(&self, model: &CandleWam, episodes: &[&Episode], stage: usize) -> Result<SampleSet> {
        let aug = AugmentConfig { copies: self.aug_copies, ..AugmentConfig::default() };
        let seed = self.seed ^ (stage as u64).wrapping_mul(0x9E37_79B9);
        SampleSet::build_augmented(
            episodes,
            model.stats(),
            model.tokenizer(),
            model.text_encoder(),
            model.device(),
            &aug,
            seed,
        )
    }
}

/// What a stage hands its strategy: the settings, the stage, the demonstrations, a renderer, a log.
pub struct StageContext<'a> {
    /// The run's settings.
    pub config: &'a ContinualConfig,
    /// 1-based stage number (1 = the base tasks).
    pub stage: usize,
    /// Every train-split demonstration available (the new task's data, ER's pool, EWC's data).
    pub demos: &'a [Episode],
    /// The renderer (rollouts, grounding, evaluation).
    pub renderer: &'a mut Renderer,
    /// One line per step of the work.
    pub log: &'a mut dyn FnMut(&str),
}

impl StageContext<'_> {
    /// Tasks this stage introduces.
    pub fn introduced(&self) -> &[usize] {
        &self.config.plan.stages[self.stage - 1]
    }

    /// Tasks of the earlier stages (what a replay covers).
    pub fn previous(&self) -> Vec<usize> {
        self.config.plan.previous(self.stage - 1)
    }

    /// The demonstrations of `tasks`.
    pub fn demos_of(&self, tasks: &[usize]) -> Vec<&Episode> {
        self.demos.iter().filter(|e| tasks.contains(&e.meta.task)).collect()
    }

    /// Trains `trainer` for `steps` steps on `set` with the stage's data order.
    pub fn train(&mut self, trainer: &mut Trainer, set: &SampleSet, steps: usize) -> Result<TrainRecord> {
        let clock = Clock::start();
        let c = self.config;
        let mut sampler = set.sampler(c.batch, c.seed.wrapping_add(self.stage as u64))?;
        let mut rec = TrainRecord { samples: set.len(), ..TrainRecord::default() };
        for i in 0..steps {
            let loss = trainer.step(&sampler.next_batch(set)?)?;
            if i == 0 {
                rec.first_loss = loss;
            }
            rec.last_loss = loss;
            if (i + 1) % 25 == 0 {
                (self.log)(&format!(
                    "  step {}/{steps} loss {loss:.4} penalty {:.4}",
                    i + 1,
                    trainer.last_penalty()
                ));
            }
        }
        rec.steps = steps;
        rec.last_penalty = trainer.last_penalty();
        rec.seconds = clock.seconds();
        Ok(rec)
    }
}

/// Fine-tuning figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    /// Optimiser steps.
    pub steps: usize,
    /// Training samples.
    pub samples: usize,
    /// Demonstrations of the new task(s).
    pub new_task_episodes: usize,
    /// Replay episodes mixed in.
    pub replay_episodes: usize,
    /// Loss of the first step.
    pub first_loss: f32,
    /// Loss of the last step.
    pub last_loss: f32,
    /// The strategy's penalty at the last step (EWC), 0 otherwise.
    pub last_penalty: f32,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Replay figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    /// The generated pseudo-trajectories (ReGen, ReGen-dagger).
    pub trajectories: Vec<PseudoTrajectory>,
    /// Their grounded re-execution.
    pub grounded: Option<GroundedReport>,
    /// PackNet's pruning of this stage.
    pub prune: Option<PruneReport>,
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
            trajectories: Vec::new(),
            grounded: None,
            prune: base.prune,
        });
    }
    let introduced = ctx.introduced().to_vec();
    let n_new = ctx.demos_of(&introduced).len();
    if n_new == 0 {
        return Err(Error::InvalidArgument(format!("no demonstration of tasks {introduced:?}")));
    }
    // Replay.
    let clock = Clock::start();
    let Replay { episodes: replay, successes, trajectories, grounded } = strategy.replay(&model, ctx)?;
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
    // Fine-tuning on the new task's demos plus the replay.
    let set = {
        let mut data = ctx.demos_of(&introduced);
        data.extend(replay.iter().filter(|e| !e.steps.is_empty()));
        ctx.config.sample_set(&model, &data, ctx.stage)?
    };
    let mut trainer = strategy.trainer(model, ctx)?;
    if let Some(h) = strategy.hook(trainer.model(), ctx)? {
        trainer.set_hook(h);
    }
    (ctx.log)(&format!(
        "{name} stage {}: fine-tuning on {} samples ({} replay episodes)",
        ctx.stage,
        set.len(),
        replay.len()
    ));
    let mut train = ctx.train(&mut trainer, &set, ctx.config.iters)?;
    train.new_task_episodes = n_new;
    train.replay_episodes = replay.len();
    // End of stage.
    let (model, prune) = strategy.end_stage(trainer.into_model(), ctx)?;
    Ok(StageOutcome {
        model,
        model_changed: true,
        train: Some(train),
        replay: replay_record,
        replay_episodes: replay,
        trajectories,
        grounded,
        prune,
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

/// Wall time of a step of the work.
struct Clock(std::time::Instant);

impl Clock {
    fn start() -> Clock {
        Clock(std::time::Instant::now())
    }

    fn seconds(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}
