//! Sequential fine-tuning: of every weight (Seq-FT, the lower bound) or of low-rank adapters merged
//! after each stage (Seq-LoRA).

use super::super::Strategy;
use super::super::analyses::Analyses;
use super::super::context::StageContext;
use super::super::plugin::ContinualStrategy;
use crate::error::Result;
use crate::wam::{CandleWam, Trainer};

/// Seq-FT: the runner's defaults, nothing added.
pub struct SeqFt;

impl ContinualStrategy for SeqFt {
    fn kind(&self) -> Strategy {
        Strategy::SeqFt
    }
}

/// Seq-LoRA: adapters on every linear layer train at `lora_lr`, then merge into the weights.
pub struct SeqLora;

impl ContinualStrategy for SeqLora {
    fn kind(&self) -> Strategy {
        Strategy::SeqLora
    }

    fn trainer(&mut self, mut model: CandleWam, ctx: &mut StageContext<'_>) -> Result<Trainer> {
        let c = ctx.config;
        let mut lora = c.lora;
        lora.seed = c.seed.wrapping_add(ctx.stage as u64);
        let vars = model.attach_lora(&lora)?;
        Trainer::with_vars(model, c.train_config(c.finetune.iters, c.finetune.lora_lr), vars)
    }

    fn end_stage(
        &mut self,
        mut model: CandleWam,
        _ctx: &mut StageContext<'_>,
    ) -> Result<(CandleWam, Analyses)> {
        model.merge_lora()?;
        Ok((model, Analyses::new()))
    }
}
