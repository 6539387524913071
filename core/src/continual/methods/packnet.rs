//! PackNet as a plugin: train only free weights, prune and re-train after each stage, answer each
//! task with the weights of the stages up to its own.

use std::collections::HashMap;

use candle_core::Tensor;

use super::super::analyses::{Analyses, PRUNE};
use super::super::context::{StageContext, StageData, TrainRecord};
use super::super::plan::StagePlan;
use super::super::plugin::{BaseOutcome, ContinualStrategy};
use super::super::{PackNet, PruneCheck, Strategy};
use crate::error::Result;
use crate::eval::evaluate_blocking;
use crate::wam::{Batch, CandleWam, TrainHook, Trainer};

/// Samples of the fixed loss probe of [`PruneCheck::loss`].
const LOSS_PROBE: usize = 64;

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

    /// Re-trains the entries stage `ctx.stage` kept on `data`, the stage's own demonstrations
    /// (`packnet.retrain` steps; none with 0).
    fn retrain(
        &self,
        model: CandleWam,
        data: &StageData,
        ctx: &mut StageContext<'_>,
    ) -> Result<(CandleWam, Option<TrainRecord>)> {
        let owner = (ctx.stage - 1) as u8;
        let c = ctx.config;
        if c.packnet.retrain == 0 {
            return Ok((model, None));
        }
        let hook = self.net.retrain_hook(&model, owner)?;
        let lr = c.packnet.retrain_lr.unwrap_or(c.finetune.lr);
        let mut trainer = Trainer::new(model, c.train_config(c.packnet.retrain, lr))?;
        trainer.set_hook(Box::new(hook));
        let rec = ctx.train(&mut trainer, data, c.packnet.retrain)?;
        Ok((trainer.into_model(), Some(rec)))
    }

    /// Mean success of the stage's own tasks with `model` (`packnet.check_trials` per task; `None`
    /// with 0), under the stage's mask once the stage owns entries.
    fn own_success(
        &self,
        model: &CandleWam,
        masked: bool,
        ctx: &mut StageContext<'_>,
    ) -> Result<Option<f64>> {
        let c = ctx.config;
        if c.packnet.check_trials == 0 {
            return Ok(None);
        }
        let m = if masked { Some(self.net.masked_for_stage(model, (ctx.stage - 1) as u8)?) } else { None };
        let mut cfg = c.eval_config(ctx.introduced().to_vec(), ctx.stage);
        cfg.trials = c.packnet.check_trials;
        let report = evaluate_blocking(m.as_ref().unwrap_or(model), ctx.renderer, &cfg, &mut |_| Ok(()))?;
        let rates: Vec<f64> = report.tasks.iter().map(|t| t.success_rate).collect();
        Ok(Some(rates.iter().sum::<f64>() / rates.len().max(1) as f64))
    }

    /// The loss of `model` (under the stage's mask with `masked`) on `batch`.
    fn own_loss(&self, model: &CandleWam, masked: bool, batch: &Batch, stage: usize) -> Result<f32> {
        let m = if masked { Some(self.net.masked_for_stage(model, (stage - 1) as u8)?) } else { None };
        Ok(m.as_ref().unwrap_or(model).loss(batch)?.to_scalar::<f32>()?)
    }

    /// Prunes the stage, re-trains what it kept, and measures both on the stage's own tasks.
    fn prune_and_retrain(
        &mut self,
        model: CandleWam,
        ctx: &mut StageContext<'_>,
    ) -> Result<(CandleWam, Option<TrainRecord>, Analyses)> {
        let stage = ctx.stage;
        // The stage's own samples, encoded once (by the frozen tokenizer and text encoder, which
        // pruning does not touch) for the loss probe and the re-training.
        let data = ctx.stage_data(&model, &ctx.demos_of(ctx.introduced()), &[])?;
        let probe = {
            let set = &data.set;
            let n = set.len().min(LOSS_PROBE);
            let step = (set.len() / n.max(1)).max(1);
            set.batch(&(0..n).map(|i| i * step).collect::<Vec<_>>(), ctx.config.seed ^ 0x504B_4E54)?
        };
        let before = self.own_success(&model, false, ctx)?;
        let l0 = self.own_loss(&model, false, &probe, stage)?;
        let fraction = ctx.config.packnet.prune.fraction(&ctx.config.plan, stage);
        let report = self.net.prune_stage(&model, (stage - 1) as u8, fraction)?;
        let pruned = self.own_success(&model, true, ctx)?;
        let l1 = self.own_loss(&model, true, &probe, stage)?;
        let (model, train) = self.retrain(model, &data, ctx)?;
        let retrained = self.own_success(&model, true, ctx)?;
        let l2 = self.own_loss(&model, true, &probe, stage)?;
        let check = PruneCheck {
            report,
            trials: ctx.config.packnet.check_trials,
            before,
            pruned,
            retrained,
            loss: [l0, l1, l2],
        };
        (ctx.log)(&format!(
            "packnet stage {stage}: kept {} of {} free entries; own tasks {before:?} -> pruned {pruned:?} -> \
             re-trained {retrained:?}, loss {l0:.4} -> {l1:.4} -> {l2:.4}",
            check.report.kept, check.report.free_before
        ));
        let mut analyses = Analyses::new();
        analyses.insert(PRUNE, &check)?;
        Ok((model, train, analyses))
    }
}

impl ContinualStrategy for PackNetMethod {
    fn kind(&self) -> Strategy {
        Strategy::PackNet
    }

    fn base_stage(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<BaseOutcome> {
        let (model, train, analyses) = self.prune_and_retrain(model, ctx)?;
        Ok(BaseOutcome { model, changed: true, train, analyses })
    }

    fn hook(&self, model: &CandleWam, ctx: &mut StageContext<'_>) -> Result<Option<Box<dyn TrainHook>>> {
        Ok(Some(Box::new(self.net.hook(model, (ctx.stage - 1) as u8)?)))
    }

    fn end_stage(&mut self, model: CandleWam, ctx: &mut StageContext<'_>) -> Result<(CandleWam, Analyses)> {
        let (model, _, analyses) = self.prune_and_retrain(model, ctx)?;
        Ok((model, analyses))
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
