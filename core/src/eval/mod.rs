//! Evaluation of a [`WorldActionModel`] (`docs/architecture.md` §7).
//!
//! - [`evaluate`] (closed loop, [`rollout`]): every task of an [`EvalConfig`] is tried from `trials`
//!   init states of a split (the test split by default) in the simulator. Many environments run at
//!   once: each re-planning round renders every live environment's two cameras in one batched
//!   [`Renderer::render`] call, queries the model once for the whole batch, and then executes *all*
//!   H actions of each chunk (an environment stops early when its task's goal holds or its step
//!   budget is spent). A trial succeeds when the goal held after any step. The result is an
//!   [`EvalReport`] (per-task success rates and their mean), optionally with every rollout as an
//!   [`crate::data::Episode`] (source `rollout`).
//! - [`imagine`] (open loop, [`imagine`](mod@imagine)): how well the model predicts the future of
//!   held-out demonstrations: PSNR of the imagined frames, proprio, action and value errors.
//!
//! Everything here is deterministic in its configuration: the noise seed of each model call derives
//! from the configured seed and the call's index ([`call_seed`]).
//!
//! [`Renderer::render`]: crate::render::Renderer::render

pub mod imagine;
pub mod metrics;
pub mod rollout;

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;
#[cfg(test)]
mod tests_imagine;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rng::splitmix64;
use crate::suites::{Split, Suite, TRAIN_INITS, TaskId};
use crate::wam::PredictOptions;

pub use imagine::{ImagineConfig, ImagineMetrics, ImagineReport, TaskImagine, imagine};
pub use metrics::{ClMetrics, SuccessMatrix};
#[cfg(not(target_arch = "wasm32"))]
pub use rollout::evaluate_blocking;
pub use rollout::{EvalProgress, TrialResult, evaluate, trial_seed};

/// Trials per task in the paper's protocol.
pub const DEFAULT_TRIALS: usize = 50;
/// Environments per model call by default.
pub const DEFAULT_MAX_BATCH: usize = 50;
/// Actions executed per predicted chunk by default before re-planning (see
/// [`EvalConfig::exec_horizon`]).
pub const DEFAULT_EXEC_HORIZON: usize = 8;

fn default_exec_horizon() -> usize {
    DEFAULT_EXEC_HORIZON
}

/// What to evaluate, and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// The suite.
    pub suite: Suite,
    /// Task ids, in the order they are reported.
    pub tasks: Vec<usize>,
    /// Trials per task: init states `first_init .. first_init + trials` of `split`.
    pub trials: usize,
    /// Init-state split (the test split in the paper's protocol).
    pub split: Split,
    /// Index of the first init state.
    pub first_init: usize,
    /// Sampling options of the model; `predict.seed` is the base seed of every call ([`call_seed`]).
    pub predict: PredictOptions,
    /// Most environments per model call (and per render call).
    pub max_batch: usize,
    /// Step budget per trial; `None` = the suite's ([`Suite::step_budget`]).
    pub step_budget: Option<u32>,
    /// Keep every rollout as an episode (rendered at every step; see [`EvalProgress::rollout`]).
    pub record: bool,
    /// Continual-learning stage written into recorded rollouts.
    pub stage: u32,
    /// Actions of each predicted chunk executed before the model is called again (1 ..= the chunk
    /// length; a longer horizon is cut to the chunk). Diffusion Policy and LeRobot execute 8 of 16.
    #[serde(default = "default_exec_horizon")]
    pub exec_horizon: usize,
}

impl EvalConfig {
    /// The paper's protocol for `tasks` of `suite`: 50 test-split trials per task from init state 0,
    /// the suite's step budget, default sampling, 50 environments per call, nothing recorded.
    pub fn new(suite: Suite, tasks: Vec<usize>) -> EvalConfig {
        EvalConfig {
            suite,
            tasks,
            trials: DEFAULT_TRIALS,
            split: Split::Test,
            first_init: 0,
            predict: PredictOptions::default(),
            max_batch: DEFAULT_MAX_BATCH,
            step_budget: None,
            record: false,
            stage: 0,
            exec_horizon: DEFAULT_EXEC_HORIZON,
        }
    }

    /// The step budget in force.
    pub fn budget(&self) -> u32 {
        self.step_budget.unwrap_or_else(|| self.suite.step_budget())
    }

    /// Checks the configuration: at least one task, all in range, at least one trial, init states
    /// available in the split, a positive batch and budget.
    pub fn validate(&self) -> Result<()> {
        if self.tasks.is_empty() {
            return Err(Error::InvalidArgument("no task to evaluate".into()));
        }
        for &t in &self.tasks {
            self.suite.task(TaskId(t))?;
        }
        if self.trials == 0 {
            return Err(Error::InvalidArgument("trials must be at least 1".into()));
        }
        if self.max_batch == 0 {
            return Err(Error::InvalidArgument("the batch size must be at least 1".into()));
        }
        if self.exec_horizon == 0 {
            return Err(Error::InvalidArgument("the execution horizon must be at least 1 action".into()));
        }
        if self.budget() == 0 {
            return Err(Error::InvalidArgument("the step budget must be at least 1".into()));
        }
        let last = self.first_init.checked_add(self.trials - 1);
        match (self.split, last) {
            (Split::Train, Some(last)) if last < TRAIN_INITS => Ok(()),
            (Split::Test, Some(_)) => Ok(()),
            (_, last) => Err(Error::InitOutOfRange { index: last.unwrap_or(usize::MAX), count: TRAIN_INITS }),
        }
    }
}

/// Outcome of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskEval {
    /// Task id.
    pub task: usize,
    /// Its instruction.
    pub instruction: String,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Successful trials.
    pub successes: usize,
    /// Trials run.
    pub trials: usize,
    /// Mean steps executed per trial (a failed trial counts the whole budget).
    pub mean_steps: f64,
    /// Mean steps of the successful trials (`null` without one).
    pub mean_success_steps: Option<f64>,
}

/// The result of [`evaluate`]; serialises as
/// `{"suite": "goal", ..., "tasks": [{"task": 0, "success_rate": 0.9, "trials": 50, ...}], "mean_success": 0.9}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// The suite.
    pub suite: Suite,
    /// Init-state split.
    pub split: Split,
    /// First init-state index.
    pub first_init: usize,
    /// Step budget per trial.
    pub step_budget: u32,
    /// Sampling options (the base seed).
    pub predict: PredictOptions,
    /// One entry per task, in the configured order.
    pub tasks: Vec<TaskEval>,
    /// Mean of the tasks' success rates.
    pub mean_success: f64,
}

/// Noise seed of model call `index` (re-planning round, or sample batch) under base seed `seed`.
pub fn call_seed(seed: u64, index: usize) -> u64 {
    splitmix64(seed ^ splitmix64(0x4556_414C_0000_0000 ^ index as u64))
}
