//! Online EWC as a plugin: consolidate after every stage, penalise drift from the anchor while
//! training.

use std::collections::HashMap;

use candle_core::Tensor;

use super::super::analyses::Analyses;
use super::super::context::StageContext;
use super::super::plugin::{BaseOutcome, ContinualStrategy};
use super::super::{Ewc, Strategy};
use crate::error::Result;
use crate::wam::{CandleWam, TrainHook};

/// EWC: the Fisher of each stage's own data, accumulated online ([`Ewc`]).
pub struct EwcMethod {
    ewc: Ewc,
}

impl EwcMethod {
    /// The plugin around `ewc`'s state.
    pub fn new(ewc: Ewc) -> EwcMethod {
        EwcMethod { ewc }
    }

    /// The consolidated state.
    pub fn ewc(&self) -> &Ewc {
        &self.ewc
    }

    fn consolidate_on(
        &mut self,
        model: &CandleWam,
        tasks: &[usize],
        ctx: &mut StageContext<'_>,
    ) -> Result<()> {
        let c = ctx.config;
        let own = ctx.demos_of(tasks);
        let set = c.sample_set(model, &own, ctx.stage)?;
        let seed = if ctx.stage == 1 { c.seed } else { c.seed.wrapping_add(ctx.stage as u64) };
        let f = self.ewc.estimate_fisher(model, &set, seed)?;
        self.ewc.consolidate(model, f)
    }
}

impl ContinualStrategy for EwcMethod {
    fn kind(&self) -> Strategy {
        Strategy::Ewc
    }

    fn base_stage(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<BaseOutcome> {
        (ctx.log)("ewc stage 1: Fisher of the base model on the base demos");
        let base = ctx.introduced().to_vec();
        self.consolidate_on(&model, &base, ctx)?;
        Ok(BaseOutcome::unchanged(model))
    }

    fn hook(&self, model: &CandleWam, _ctx: &mut StageContext<'_>) -> Result<Option<Box<dyn TrainHook>>> {
        Ok(Some(Box::new(self.ewc.hook(model)?)))
    }

    fn end_stage(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<(CandleWam, Analyses)> {
        let tasks = ctx.introduced().to_vec();
        self.consolidate_on(&model, &tasks, ctx)?;
        Ok((model, Analyses::new()))
    }

    fn state_tensors(&self) -> Result<Option<HashMap<String, Tensor>>> {
        Ok(Some(self.ewc.to_tensors()))
    }
}
