//! PackNet as a plugin: train only free weights, prune and re-train after each stage, answer each
//! task with the weights of the stages up to its own.

use std::collections::HashMap;

use candle_core::Tensor;

use super::super::plan::StagePlan;
use super::super::plugin::{BaseOutcome, ContinualStrategy};
use super::super::runner::{StageContext, TrainRecord};
use super::super::{PackNet, PruneReport, Strategy};
use crate::error::Result;
use crate::wam::{CandleWam, TrainHook, Trainer};

/// PackNet ([`PackNet`] holds the per-entry owners).
pub struct PackNetMethod {
    net: PackNet,
}

impl PackNetMethod {
    /// The plugin around `net`'s state.
    pub fn new(net: PackNet) -> PackNetMethod {
        PackNetMethod { net }
    }

    /// The owners.
    pub fn net(&self) -> &PackNet {
        &self.net
    }

    /// Re-trains the entries stage `ctx.stage` kept on the stage's own demonstrations
    /// (`packnet_retrain` steps; none with 0).
    fn retrain(
        &self,
        model: CandleWam,
        ctx: &mut StageContext<'_>,
    ) -> Result<(CandleWam, Option<TrainRecord>)> {
        let owner = (ctx.stage - 1) as u8;
        let c = ctx.config;
        if c.packnet_retrain == 0 {
            return Ok((model, None));
        }
        let tasks = ctx.introduced().to_vec();
        let own = ctx.demos_of(&tasks);
        let set = c.sample_set(&model, &own, ctx.stage)?;
        let hook = self.net.retrain_hook(&model, owner)?;
        let mut trainer = Trainer::new(model, c.train_config(c.packnet_retrain, c.lr))?;
        trainer.set_hook(Box::new(hook));
        let rec = ctx.train(&mut trainer, &set, c.packnet_retrain)?;
        Ok((trainer.into_model(), Some(rec)))
    }
}

impl ContinualStrategy for PackNetMethod {
    fn kind(&self) -> Strategy {
        Strategy::PackNet
    }

    fn base_stage(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<BaseOutcome> {
        let prune = self.net.prune_stage(&model, 0)?;
        (ctx.log)(&format!("packnet stage 1: pruned {:?}", Some(&prune)));
        let (model, train) = self.retrain(model, ctx)?;
        Ok(BaseOutcome { model, changed: true, train, prune: Some(prune) })
    }

    fn hook(&self, model: &CandleWam, ctx: &mut StageContext<'_>) -> Result<Option<Box<dyn TrainHook>>> {
        Ok(Some(Box::new(self.net.hook(model, (ctx.stage - 1) as u8)?)))
    }

    fn end_stage(
        &mut self,
        model: CandleWam,
        ctx: &mut StageContext<'_>,
    ) -> Result<(CandleWam, Option<PruneReport>)> {
        let prune = self.net.prune_stage(&model, (ctx.stage - 1) as u8)?;
        let (model, _) = self.retrain(model, ctx)?;
        Ok((model, Some(prune)))
    }

    fn model_for_stage(&self, model: &CandleWam, stage: usize) -> Result<Option<CandleWam>> {
        Ok(Some(self.net.masked_for_stage(model, (stage - 1) as u8)?))
    }

    /// One group per stage: each task under the mask of the stage that introduced it.
    fn eval_groups(&self, plan: &StagePlan, stage: usize) -> Vec<(usize, Vec<usize>)> {
        (1..=stage).map(|s| (s, plan.stages[s - 1].clone())).collect()
    }

    fn state_tensors(&self) -> Result<Option<HashMap<String, Tensor>>> {
        Ok(Some(self.net.to_tensors()?))
    }
}
