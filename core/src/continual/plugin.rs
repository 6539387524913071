//! The strategy trait: what a continual-learning method adds to plain fine-tuning, as Avalanche's
//! plugins do (`training/plugins/{ewc,replay,generative_replay}.py`), in Rust form.
//!
//! A method hooks into four places of a stage (`super::runner::run_stage`): the base stage
//! ([`ContinualStrategy::base_stage`]), the replay mixed into the new task's data
//! ([`ContinualStrategy::replay`]), the trainer and its hook ([`ContinualStrategy::trainer`],
//! [`ContinualStrategy::hook`]) and the end-of-stage step ([`ContinualStrategy::end_stage`]); at
//! inference it may answer a task with its own copy of the model
//! ([`ContinualStrategy::model_for_stage`], PackNet's masks). Every hook has the plain
//! fine-tuning behaviour as its default, so Seq-FT is the empty implementation.

use std::collections::HashMap;

use candle_core::Tensor;

use super::Strategy;
use super::analyses::Analyses;
use super::context::{StageContext, TrainRecord};
use super::plan::StagePlan;
use crate::data::Episode;
use crate::error::Result;
use crate::wam::{CandleWam, TrainHook, Trainer};

/// The replay a strategy mixes into a stage's data.
#[derive(Default)]
pub struct Replay {
    /// Replay episodes (demonstrations, rollouts or pseudo-trajectories of previous tasks).
    pub episodes: Vec<Episode>,
    /// Successful rollouts (RAR) / trajectories the value rule stopped (ReGen) / successful demos
    /// (ER).
    pub successes: usize,
    /// The strategy's own figures of its replay (the generative methods' grounding and paths).
    pub analyses: Analyses,
}

/// What the base stage did.
pub struct BaseOutcome {
    /// The model after the base step.
    pub model: CandleWam,
    /// Whether the step changed the model's weights.
    pub changed: bool,
    /// Training figures of the step (PackNet's re-training).
    pub train: Option<TrainRecord>,
    /// The strategy's own figures of the step (PackNet's pruning).
    pub analyses: Analyses,
}

impl BaseOutcome {
    /// The model as it came.
    pub fn unchanged(model: CandleWam) -> BaseOutcome {
        BaseOutcome { model, changed: false, train: None, analyses: Analyses::new() }
    }
}

/// A continual-learning method, plugged into the stage runner.
pub trait ContinualStrategy {
    /// Which of the paper's methods this is.
    fn kind(&self) -> Strategy;

    /// Stage 1, on the model trained on the base tasks. Default: nothing.
    fn base_stage(&mut self, model: CandleWam, _ctx: &mut StageContext<'_>) -> Result<BaseOutcome> {
        Ok(BaseOutcome::unchanged(model))
    }

    /// The replay of the previous tasks for this stage, made with the previous stage's `model`.
    /// Default: none.
    fn replay(&mut self, _model: &CandleWam, _ctx: &mut StageContext<'_>) -> Result<Replay> {
        Ok(Replay::default())
    }

    /// The trainer of this stage. Default: full fine-tuning at the recipe's `lr`.
    fn trainer(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<Trainer> {
        let f = ctx.config.finetune;
        Trainer::new(model, ctx.config.train_config(f.iters, f.lr))
    }

    /// A hook on every training step (a penalty, gradient masks). Default: none.
    fn hook(&self, _model: &CandleWam, _ctx: &mut StageContext<'_>) -> Result<Option<Box<dyn TrainHook>>> {
        Ok(None)
    }

    /// After fine-tuning: merge, consolidate or prune, with the strategy's own figures of the step.
    /// Default: nothing.
    fn end_stage(&mut self, model: CandleWam, _ctx: &mut StageContext<'_>) -> Result<(CandleWam, Analyses)> {
        Ok((model, Analyses::new()))
    }

    /// The model that answers for the tasks stage `stage` introduced; `None` = `model` itself.
    fn model_for_stage(&self, _model: &CandleWam, _stage: usize) -> Result<Option<CandleWam>> {
        Ok(None)
    }

    /// Which tasks are evaluated together after stage `stage`, each group with
    /// [`Self::model_for_stage`] of its stage. Default: every task seen so far, one group.
    fn eval_groups(&self, plan: &StagePlan, stage: usize) -> Vec<(usize, Vec<usize>)> {
        vec![(stage, plan.seen_after(stage - 1))]
    }

    /// The state to keep between stages (EWC's Fisher and anchor, PackNet's owners); `None`: none.
    fn state_tensors(&self) -> Result<Option<HashMap<String, Tensor>>> {
        Ok(None)
    }
}
