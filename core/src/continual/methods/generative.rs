//! Recurrent generative replay: the previous stage's model imagines the previous tasks, seeded by
//! the new task's real frames (ReGen) or by the previous tasks' rendered initial scenes
//! (ReGen-dagger), with the paper's loop or the chunk-consistent one (ReGen-chunk); the imagined actions are also re-executed in the simulator (grounding) to
//! measure how real the replay is.

use super::super::Strategy;
use super::super::analyses::{Analyses, CONSISTENCY, GROUNDED, XY, XyPaths};
use super::super::context::StageContext;
use super::super::plugin::{ContinualStrategy, Replay};
use crate::data::Episode;
use crate::error::Result;
use crate::regen::{
    Consistency, FeedbackLoop, GenerateConfig, PseudoTrajectory, SeedPolicy, dagger_seeds_blocking, generate,
    ground_blocking, phase_seeds, plan_chains,
};
use crate::wam::CandleWam;

/// ReGen (`dagger: false`, the paper's loop), ReGen-dagger (`dagger: true`) or ReGen-chunk
/// (`dagger: false`, [`FeedbackLoop::Chunk`]).
pub struct GenerativeReplay {
    /// Seed from the previous tasks' own initial scenes instead of the new task's demonstrations.
    pub dagger: bool,
    /// The generation loop: [`FeedbackLoop::Paper`] keeps the stage config's sampling,
    /// [`FeedbackLoop::Chunk`] takes [`GenerateConfig::recommended`]'s.
    pub feedback: FeedbackLoop,
}

impl ContinualStrategy for GenerativeReplay {
    fn kind(&self) -> Strategy {
        match (self.dagger, self.feedback) {
            (true, _) => Strategy::RegenDagger,
            (false, FeedbackLoop::Paper) => Strategy::Regen,
            (false, FeedbackLoop::Chunk) => Strategy::RegenChunk,
        }
    }

    fn replay(&mut self, model: &CandleWam, ctx: &mut StageContext<'_>) -> Result<Replay> {
        let c = ctx.config;
        let previous = ctx.previous();
        let (seeds, policy) = if self.dagger {
            let mut seeds = Vec::new();
            let indices: Vec<usize> = (0..c.replay.per_task).collect();
            for &t in &previous {
                seeds.extend(dagger_seeds_blocking(c.suite, t, &indices, ctx.renderer)?);
            }
            (seeds, SeedPolicy::OwnTask)
        } else {
            let introduced = ctx.introduced().to_vec();
            (phase_seeds(&ctx.demos_of(&introduced), c.replay.seed_phases)?, SeedPolicy::Shared)
        };
        let chains = plan_chains(c.suite, &previous, c.replay.per_task, &seeds, policy)?;
        let name = self.kind();
        (ctx.log)(&format!("{name} stage {}: generating {} pseudo-trajectories", ctx.stage, chains.len()));
        let mut gen_cfg = c.generate;
        gen_cfg.predict.seed = c.seed.wrapping_add(ctx.stage as u64);
        // ReGen and ReGen-dagger keep the protocol's sampling and the paper's loop; ReGen-chunk is
        // the recommended generator (the chunk loop and its sampling).
        let gen_cfg = match self.feedback {
            FeedbackLoop::Paper => GenerateConfig { feedback: FeedbackLoop::Paper, ..gen_cfg },
            FeedbackLoop::Chunk => gen_cfg.with_recommended_generator(),
        };
        let trajectories = generate(model, &gen_cfg, &seeds, &chains, &mut |_| {})?;
        (ctx.log)(&format!("{name} stage {}: grounding", ctx.stage));
        let grounded = ground_blocking(c.suite, &trajectories, ctx.renderer, &mut |_, _| {})?;
        let mut analyses = Analyses::new();
        analyses.insert(GROUNDED, &grounded)?;
        // Every trajectory is grounded (the analysis); the screen decides which are replayed.
        let screen = match (c.replay.max_residual, gen_cfg.feedback) {
            (Some(tol), FeedbackLoop::Chunk) => {
                let s = Consistency::screen(&trajectories, tol);
                (ctx.log)(&format!(
                    "{name} stage {}: {} of {} pseudo-trajectories within {tol} m of their actions",
                    ctx.stage,
                    s.kept,
                    trajectories.len()
                ));
                analyses.insert(CONSISTENCY, &s)?;
                Some(s)
            }
            _ => None,
        };
        let kept: Vec<&PseudoTrajectory> = trajectories
            .iter()
            .enumerate()
            .filter(|(i, _)| screen.as_ref().is_none_or(|s| s.is_kept(*i)))
            .map(|(_, t)| t)
            .collect();
        let successes = kept.iter().filter(|t| t.stopped_by_value).count();
        let episodes = kept.iter().map(|t| t.to_episode(c.suite, ctx.stage as u32)).collect();
        if let Some(xy) = xy_paths(ctx.demos, &trajectories) {
            analyses.insert(XY, &xy)?;
        }
        Ok(Replay { episodes, successes, analyses })
    }
}

/// The first pseudo-trajectory of the first previous task against that task's first
/// demonstration in `demos`.
pub fn xy_paths(demos: &[Episode], trajs: &[PseudoTrajectory]) -> Option<XyPaths> {
    let tr = trajs.first()?;
    let demo = demos.iter().find(|e| e.meta.task == tr.task)?;
    let xy = |p: &[f32; 9]| (f64::from(p[0]), f64::from(p[1]));
    Some(XyPaths {
        task: tr.task,
        imagined: tr.steps.iter().map(|s| xy(&s.obs.proprio)).collect(),
        demonstrated: demo.steps.iter().map(|s| xy(&s.obs.proprio)).collect(),
    })
}
