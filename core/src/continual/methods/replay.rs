//! Replay of real previous-task experience: stored demonstrations (ER, privileged) or the current
//! policy's own simulator rollouts (RAR).

use super::super::Strategy;
use super::super::context::StageContext;
use super::super::plugin::{ContinualStrategy, Replay};
use super::super::select_real_replay;
use crate::error::Result;
use crate::eval::evaluate_blocking;
use crate::suites::Split;
use crate::wam::CandleWam;

/// ER: `replay.per_task` stored demonstrations of each previous task ([`select_real_replay`]).
pub struct ExperienceReplay;

impl ContinualStrategy for ExperienceReplay {
    fn kind(&self) -> Strategy {
        Strategy::Er
    }

    fn replay(&mut self, _model: &CandleWam, ctx: &mut StageContext<'_>) -> Result<Replay> {
        let previous = ctx.previous();
        let episodes: Vec<_> = select_real_replay(ctx.demos, &previous, ctx.config.replay.per_task)
            .into_iter()
            .cloned()
            .collect();
        let successes = episodes.iter().filter(|e| e.meta.success).count();
        Ok(Replay { episodes, successes, ..Replay::default() })
    }
}

/// RAR: `replay.per_task` recorded rollouts of the previous stage's model on each previous task,
/// from train-split init states; with `replay.rar_success_only`, only the successful ones.
pub struct RolloutReplay;

impl ContinualStrategy for RolloutReplay {
    fn kind(&self) -> Strategy {
        Strategy::Rar
    }

    fn replay(&mut self, model: &CandleWam, ctx: &mut StageContext<'_>) -> Result<Replay> {
        let previous = ctx.previous();
        (ctx.log)(&format!(
            "rar stage {}: rolling out the policy on {} previous tasks",
            ctx.stage,
            previous.len()
        ));
        let mut cfg = ctx.config.eval_config(previous, ctx.stage);
        cfg.split = Split::Train;
        cfg.trials = ctx.config.replay.per_task;
        cfg.record = true;
        let mut episodes = Vec::new();
        evaluate_blocking(model, ctx.renderer, &cfg, &mut |prog| {
            if let Some(ep) = prog.rollout {
                episodes.push(ep);
            }
            Ok(())
        })?;
        let successes = episodes.iter().filter(|e| e.meta.success).count();
        if ctx.config.replay.rar_success_only {
            episodes.retain(|e| e.meta.success);
        }
        Ok(Replay { episodes, successes, ..Replay::default() })
    }
}
