//! The protocol of a continual-learning run: every setting a stage depends on, once, and the two
//! presets (`quick`, `paper`) built from a suite and the base model's own inference settings.
//!
//! The `regen continual` command, the `continual_stage` example and the tests all start from
//! [`ContinualConfig::preset`] and override what they need; nothing else restates a setting.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::ewc::EwcConfig;
use super::plan::StagePlan;
use crate::data::Episode;
use crate::error::{Error, Result};
use crate::eval::{DEFAULT_MAX_BATCH, EvalConfig};
use crate::regen::GenerateConfig;
use crate::suites::{Suite, TRAIN_INITS};
use crate::wam::augment::AugmentConfig;
use crate::wam::{CandleWam, LoraConfig, PredictOptions, SampleSet, TrainConfig, WamConfig};

/// A named starting point of the protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Minutes on 2 CPU cores: base + 2 stages, 10 demonstrations and 4 trials per task, 2 replays
    /// per previous task. For trying the pipeline, not for the table.
    Quick,
    /// The paper's protocol (`docs/continual.md`): base + every stage, 50 demonstrations and 50
    /// trials per task, 10 replays per previous task, T_max 200, the calibrated stage recipe.
    Paper,
}

impl Preset {
    /// Both, `quick` first.
    pub const ALL: [Preset; 2] = [Preset::Quick, Preset::Paper];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Paper => "paper",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = Error;

    fn from_str(s: &str) -> Result<Preset> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| Error::InvalidArgument(format!("unknown preset `{s}` (expected quick or paper)")))
    }
}

/// The stage recipe: how every method fine-tunes on a stage's data.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinetuneConfig {
    /// Optimiser steps per stage.
    pub iters: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Peak learning rate of full fine-tuning (10% linear warm-up, cosine decay to the end).
    pub lr: f64,
    /// Peak learning rate of the LoRA adapters (Seq-LoRA).
    pub lora_lr: f64,
    /// Augmented copies of every frame (random shift + colour jitter; 0: none).
    pub aug_copies: usize,
}

/// How replay is drawn into the mini-batches of ER, RAR, ReGen and its variants.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayMix {
    /// Uniform over the union of the new task's samples and the replay's (the paper's
    /// `D_k ∪ R_k`): the replay's share grows with the number of previous tasks and with the length
    /// of its episodes.
    Union,
    /// This fraction of every mini-batch (rounded to whole samples) from the replay, the rest from
    /// the new task, whatever the two sets' sizes.
    Fraction(f64),
}

impl ReplayMix {
    /// Replay samples in a batch of `batch` (`replay` and `new` available samples; a side without
    /// samples gets none).
    pub fn replay_per_batch(self, batch: usize, new: usize, replay: usize) -> usize {
        if replay == 0 {
            return 0;
        }
        if new == 0 {
            return batch;
        }
        match self {
            ReplayMix::Union => (batch as f64 * replay as f64 / (replay + new) as f64).round() as usize,
            ReplayMix::Fraction(f) => ((batch as f64 * f).round() as usize).min(batch),
        }
    }
}

/// Replay settings shared by the methods that replay.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayConfig {
    /// Replay episodes per previous task (ReGen's N; ER's stored demonstrations and RAR's rollouts
    /// use the same count).
    pub per_task: usize,
    /// How the replay is mixed into the batches.
    pub mix: ReplayMix,
    /// RAR keeps only its successful rollouts (a previous task none of whose rollouts succeeds
    /// contributes nothing).
    pub rar_success_only: bool,
    /// ReGen and ReGen-chunk: start phases per seed demonstration ([`crate::regen::phase_seeds`]).
    /// 1 (the paper's, the default) starts every chain at a demonstration's first frame; 2 starts
    /// every other chain half a chunk (H/2 steps) into it. The chunk loop records one sample per H
    /// steps, at the chunk starts of its chain, while a policy executing H/2 actions per query is
    /// also queried half a chunk later; a second phase puts replay samples at such states.
    /// ReGen-dagger's seeds are still scenes and ignore it. The grounded check re-executes a
    /// chain from the simulator state at its seed's frame where the seed's scene is the previous
    /// task's (Goal, the kitchen); where it is not (Object) it starts from the previous task's
    /// init state, as for phase 0 ([`crate::regen::grounding_world`]).
    #[serde(default = "one_phase")]
    pub seed_phases: usize,
    /// ReGen and ReGen-chunk: keep out of the replay every chunk-loop pseudo-trajectory one of
    /// whose blocks imagines the hand farther than this (m, horizontally) from where its own
    /// actions command it ([`crate::regen::Consistency`]; `None`, the default: keep every one).
    /// The paper's loop has no such check and ignores it.
    #[serde(default)]
    pub max_residual: Option<f32>,
}

fn one_phase() -> usize {
    1
}

/// How the models are evaluated after every stage (test split, one seed for every method).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageEvalConfig {
    /// Trials per task.
    pub trials: usize,
    /// Environments per model call.
    pub batch: usize,
    /// Step budget per trial (`None`: the suite's).
    pub step_budget: Option<u32>,
    /// Actions of each predicted chunk executed before re-planning.
    pub exec_horizon: usize,
    /// Scale of the initial flow noise.
    pub temperature: f32,
    /// Flow-integration steps per prediction.
    pub flow_steps: usize,
}

impl StageEvalConfig {
    /// `trials` per task at the inference settings `model` names (its JSON's `inference` and
    /// `flow_steps`).
    pub fn for_model(trials: usize, model: &WamConfig) -> StageEvalConfig {
        StageEvalConfig {
            trials,
            batch: DEFAULT_MAX_BATCH,
            step_budget: None,
            exec_horizon: model.inference.exec_horizon,
            temperature: model.inference.temperature,
            flow_steps: model.flow_steps,
        }
    }
}

/// How much of a stage's free weights PackNet prunes after the stage. Serialised as the fraction
/// or as the rule's name (`"by-tasks"`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Prune {
    /// The same fraction, in [0, 1), after every stage.
    Fraction(f64),
    /// A rule that sets each stage's fraction.
    Rule(PruneRule),
}

/// The rules of [`Prune::Rule`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PruneRule {
    /// Capacity in proportion to tasks: a stage that introduces `k` of the `n` tasks from it to
    /// the plan's end keeps `k / n` of the free weights (prunes `1 - k / n`). Every task then owns
    /// about the same share of the network, and the last stage keeps all that is left.
    ByTasks,
}

impl Prune {
    /// The fraction pruned after stage `stage` (1-based) of `plan`.
    pub fn fraction(&self, plan: &StagePlan, stage: usize) -> f64 {
        match *self {
            Prune::Fraction(f) => f,
            Prune::Rule(PruneRule::ByTasks) => {
                let rest: usize = plan.stages.iter().skip(stage - 1).map(Vec::len).sum();
                let own = plan.stages.get(stage - 1).map_or(0, Vec::len);
                if rest == 0 { 0.0 } else { 1.0 - own as f64 / rest as f64 }
            }
        }
    }
}

impl fmt::Display for Prune {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Prune::Fraction(x) => write!(f, "{x}"),
            Prune::Rule(PruneRule::ByTasks) => f.write_str("by-tasks"),
        }
    }
}

impl FromStr for Prune {
    type Err = Error;

    /// `by-tasks` or a fraction in [0, 1).
    fn from_str(s: &str) -> Result<Prune> {
        if s == "by-tasks" {
            return Ok(Prune::Rule(PruneRule::ByTasks));
        }
        match s.parse::<f64>() {
            Ok(v) if (0.0..1.0).contains(&v) => Ok(Prune::Fraction(v)),
            _ => Err(Error::InvalidArgument(format!(
                "`{s}` is neither `by-tasks` nor a prune fraction in [0, 1)"
            ))),
        }
    }
}

/// PackNet's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PackNetConfig {
    /// How much of a stage's free entries is pruned after the stage.
    pub prune: Prune,
    /// Re-training steps of the kept entries after each pruning.
    pub retrain: usize,
    /// Peak learning rate of the re-training (`None`: the stage's fine-tuning rate).
    #[serde(default)]
    pub retrain_lr: Option<f64>,
    /// Test trials per task of the stage's own tasks before pruning, after it and after
    /// re-training ([`super::PruneCheck`]; 0: not measured).
    pub check_trials: usize,
}

/// Every setting a continual-learning run depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContinualConfig {
    /// The suite.
    pub suite: Suite,
    /// Tasks per stage.
    pub plan: StagePlan,
    /// Train-split demonstrations per task (the new task's data, ER's pool, EWC's Fisher data).
    pub demos_per_task: usize,
    /// The stage recipe.
    pub finetune: FinetuneConfig,
    /// Replay.
    pub replay: ReplayConfig,
    /// Evaluation after every stage.
    pub eval: StageEvalConfig,
    /// Generation settings of the generative methods (`regen`, `regen-dagger` keep these;
    /// `regen-chunk` takes [`GenerateConfig::recommended`]'s loop and sampling on top).
    pub generate: GenerateConfig,
    /// Online EWC.
    pub ewc: EwcConfig,
    /// LoRA adapters.
    pub lora: LoraConfig,
    /// PackNet.
    pub packnet: PackNetConfig,
    /// Base seed (data order, flow noise, evaluation, generation).
    pub seed: u64,
}

/// The stage recipe of the `paper` preset: 1,200 steps x 32 at peak lr 6e-4. Calibrated with Seq-FT
/// on goal stage 2 at the base model's own evaluation settings (temperature 0; `docs/continual.md`,
/// "The stage recipe"): task 6 reaches 82% (50 trials; 86% at temperature 0.5). The paper's 1e-4
/// reached 26% in 1,600 steps, 3e-4 58% in 1,200 and 68% in 1,600, 1e-3 70% in 800: a task learnt
/// in one short stage is only reliable at temperature 0 once it is learnt fast enough.
pub const PAPER_FINETUNE: FinetuneConfig =
    FinetuneConfig { iters: 1200, batch: 32, lr: 6e-4, lora_lr: 1e-3, aug_copies: 2 };

/// The replay fraction of every batch in both presets: half of every batch is replay, so the new
/// task keeps half of the gradient whatever the number of previous tasks, and ER, RAR and the
/// generative methods weigh their replay alike although their episodes hold different numbers of
/// samples (the chunk loop's pseudo-trajectories hold one sample per 16 steps).
pub const DEFAULT_REPLAY_FRACTION: f64 = 0.5;

impl ContinualConfig {
    /// The preset for `suite`, evaluated at the inference settings of the base model `base`.
    pub fn preset(preset: Preset, suite: Suite, base: &WamConfig) -> ContinualConfig {
        let all = StagePlan::paper(suite).len();
        let (stages, demos, trials, finetune, per_task, t_max, fisher, (retrain, check)) = match preset {
            Preset::Quick => (
                all.min(3),
                10,
                4,
                FinetuneConfig { iters: 120, batch: 16, lr: 1e-3, lora_lr: 1e-3, aug_copies: 0 },
                2,
                64,
                16,
                (8, 0),
            ),
            Preset::Paper => (all, 50, 50, PAPER_FINETUNE, 10, 200, 64, (200, 10)),
        };
        let plan = StagePlan::first_stages(suite, stages).unwrap_or_else(|_| StagePlan::paper(suite));
        ContinualConfig {
            suite,
            plan,
            demos_per_task: demos,
            finetune,
            replay: ReplayConfig {
                per_task,
                mix: ReplayMix::Fraction(DEFAULT_REPLAY_FRACTION),
                rar_success_only: false,
                seed_phases: 1,
                max_residual: None,
            },
            eval: StageEvalConfig::for_model(trials, base),
            generate: GenerateConfig {
                t_max,
                predict: PredictOptions { seed: 0, ..PredictOptions::default() },
                ..GenerateConfig::default()
            },
            ewc: EwcConfig { fisher_samples: fisher, ..EwcConfig::default() },
            lora: LoraConfig::default(),
            packnet: PackNetConfig {
                prune: Prune::Rule(PruneRule::ByTasks),
                retrain,
                retrain_lr: None,
                check_trials: check,
            },
            seed: 0,
        }
    }

    /// Checks every setting: positive counts, finite rates, a fraction in [0, 1], a horizon in
    /// 1..=16, a valid generator.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidArgument(m));
        let f = &self.finetune;
        if f.iters == 0 || f.batch == 0 {
            return bad("fine-tuning needs positive steps and batch".into());
        }
        if !(f.lr.is_finite() && f.lr > 0.0 && f.lora_lr.is_finite() && f.lora_lr > 0.0) {
            return bad(format!("learning rates must be positive (lr {}, LoRA lr {})", f.lr, f.lora_lr));
        }
        if self.replay.per_task == 0 {
            return bad("replays per previous task must be positive".into());
        }
        crate::regen::check_seed_phases(self.replay.seed_phases)?;
        if self.replay.max_residual.is_some_and(|m| !(m.is_finite() && m > 0.0)) {
            return bad(format!("the residual tolerance {:?} must be positive", self.replay.max_residual));
        }
        if let ReplayMix::Fraction(x) = self.replay.mix
            && !(0.0..=1.0).contains(&x)
        {
            return bad(format!("the replay fraction {x} must be in [0, 1]"));
        }
        if self.demos_per_task == 0 || self.demos_per_task > TRAIN_INITS {
            return bad(format!("demonstrations per task must be in 1..={TRAIN_INITS}"));
        }
        let e = &self.eval;
        if e.trials == 0 || e.batch == 0 || e.flow_steps == 0 {
            return bad("evaluation needs positive trials, batch and flow steps".into());
        }
        crate::wam::InferenceDefaults { exec_horizon: e.exec_horizon, temperature: e.temperature }
            .validate()?;
        if self.packnet.retrain_lr.is_some_and(|lr| !(lr.is_finite() && lr > 0.0)) {
            return bad(format!(
                "the PackNet re-training rate {:?} must be positive",
                self.packnet.retrain_lr
            ));
        }
        if matches!(self.packnet.prune, Prune::Fraction(f) if !(0.0..1.0).contains(&f)) {
            return bad(format!("the PackNet prune fraction {} must be in [0, 1)", self.packnet.prune));
        }
        if self.plan.suite != self.suite {
            return bad("the plan is of another suite".into());
        }
        self.generate.validate()
    }

    /// The evaluation after stage `stage` of `tasks`: test split, [`Self::eval`]'s settings, one
    /// seed for all methods and stages.
    pub fn eval_config(&self, tasks: Vec<usize>, stage: usize) -> EvalConfig {
        let mut cfg = EvalConfig::new(self.suite, tasks);
        cfg.trials = self.eval.trials;
        cfg.max_batch = self.eval.batch;
        cfg.step_budget = self.eval.step_budget;
        cfg.exec_horizon = self.eval.exec_horizon;
        cfg.predict = PredictOptions {
            steps: self.eval.flow_steps,
            seed: self.seed,
            temperature: self.eval.temperature,
        };
        cfg.stage = stage as u32;
        cfg
    }

    /// Optimiser settings of `steps` steps at peak `lr`: 10% warm-up, and the last weights
    /// evaluated (stages train a few hundred steps: no EMA).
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
        let aug = AugmentConfig { copies: self.finetune.aug_copies, ..AugmentConfig::default() };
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
