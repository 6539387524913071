//! The rendered-feedback control: the generation loop of [`super::generate`] with the fed-back
//! observation replaced by the simulator's render of the actions recorded so far.
//!
//! Each chain runs in its grounding world ([`super::grounding_world`]). Where the loop would feed
//! back the WAM's own prediction, it is fed the world after every recorded action instead (both
//! cameras and the proprio); the seed frames the loop reads (`t < H` in the paper's loop, block 0 of
//! the chunk loop) stay as they are. A perfect world model would predict exactly these frames, so the
//! grounded success of these trajectories is the ceiling of the imagined loop with the same policy,
//! prompts, seeds, noise and termination rule. The chunk loop's terminal step is the render after the
//! last block. With [`super::FeedbackLoop::Chunk`] this is the closed-loop policy executing whole
//! chunks, with [`super::FeedbackLoop::Paper`] (from `t = H`) re-querying at every step.

use super::config::{FeedbackLoop, GenerateConfig};
use super::generate::{
    GenerateProgress, Row, best, check_inputs, predict, record, record_block, start, step_rows,
};
use super::grounded::grounding_world;
use super::seeds::{Chain, Seed};
use super::trajectory::PseudoTrajectory;
use crate::data::Observation;
use crate::error::Result;
use crate::render::{Renderer, observe};
use crate::sim::{Action, World};
use crate::suites::{Suite, TaskId};
use crate::wam::{CHUNK, Prediction, WorldActionModel};

struct Live {
    world: World,
    traj: PseudoTrajectory,
    values: Vec<f32>,
    finished: bool,
}

/// The observation of each world (both cameras rendered, proprio), in order (the renderer splits
/// its batches itself).
async fn render_all(worlds: &[&World], renderer: &mut Renderer) -> Result<Vec<Observation>> {
    let pairs = observe(worlds, renderer).await?;
    Ok(pairs
        .into_iter()
        .zip(worlds)
        .map(|((agentview, wrist), w)| Observation { agentview, wrist, proprio: w.proprio() })
        .collect())
}

/// Generates one trajectory per chain with rendered feedback (see the [module docs](self)), in
/// chain order; `renderer` must draw at the model's resolution. `on_progress` follows the queries.
pub async fn generate_rendered(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    suite: Suite,
    seeds: &[Seed],
    chains: &[Chain],
    renderer: &mut Renderer,
    on_progress: &mut dyn FnMut(&GenerateProgress),
) -> Result<Vec<PseudoTrajectory>> {
    check_inputs(model, cfg, seeds, chains)?;
    let mut states = Vec::with_capacity(chains.len());
    for c in chains {
        let prev = suite.task(TaskId(c.task))?;
        let traj = start(cfg, c, seeds);
        let (world, _) = grounding_world(suite, &prev, &traj.seed)?;
        states.push(Live { world, traj, values: Vec::new(), finished: false });
    }
    let mut progress = GenerateProgress { finished: 0, total: chains.len(), steps: 0, rows: 0 };
    let stride = cfg.feedback.stride();
    let mut t = 0;
    while progress.finished < progress.total {
        let live: Vec<usize> = (0..states.len()).filter(|&i| !states[i].finished).collect();
        let from_seed = match cfg.feedback {
            FeedbackLoop::Paper => t < CHUNK,
            FeedbackLoop::Chunk => t == 0,
        };
        let inputs: Vec<Observation> = if from_seed {
            live.iter().map(|&i| seeds[chains[i].seed].frames[t].clone()).collect()
        } else {
            let worlds: Vec<&World> = live.iter().map(|&i| &states[i].world).collect();
            render_all(&worlds, renderer).await?
        };
        let rows: Vec<Row<'_>> =
            live.iter().zip(&inputs).flat_map(|(&i, o)| step_rows(cfg, &chains[i], t, o)).collect();
        let mut preds = predict(model, cfg, &rows)?.into_iter();
        progress.rows += rows.len();
        drop(rows);
        let mut ended: Vec<usize> = Vec::new();
        for (&i, obs) in live.iter().zip(inputs) {
            let s = &mut states[i];
            let samples: Vec<Prediction> = preds.by_ref().take(cfg.best_of).collect();
            let before = s.traj.steps.len();
            match cfg.feedback {
                FeedbackLoop::Paper => {
                    let (_, stop) = record(cfg, &mut s.traj, &mut s.values, obs, best(samples));
                    let a = s.traj.steps[before].action;
                    s.world.step(&Action(a));
                    s.finished = stop;
                }
                FeedbackLoop::Chunk => {
                    let more = record_block(cfg, &mut s.traj, &mut s.values, obs, best(samples)).is_some();
                    let end = if more { s.traj.steps.len() } else { s.traj.steps.len() - 1 };
                    for k in before..end {
                        let a = s.traj.steps[k].action;
                        s.world.step(&Action(a));
                    }
                    if !more {
                        s.finished = true;
                        ended.push(i);
                    }
                }
            }
            progress.steps += s.traj.steps.len() - before;
            if s.finished {
                progress.finished += 1;
            }
        }
        // The chunk loop's terminal step shows the render after the last block, not a prediction.
        if !ended.is_empty() {
            let worlds: Vec<&World> = ended.iter().map(|&i| &states[i].world).collect();
            let frames = render_all(&worlds, renderer).await?;
            for (&i, o) in ended.iter().zip(frames) {
                if let Some(last) = states[i].traj.steps.last_mut() {
                    last.obs = o;
                }
            }
        }
        on_progress(&progress);
        t += stride;
    }
    Ok(states.into_iter().map(|s| s.traj).collect())
}

/// [`generate_rendered`], blocking the calling thread (pollster) until it is done.
#[cfg(not(target_arch = "wasm32"))]
pub fn generate_rendered_blocking(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    suite: Suite,
    seeds: &[Seed],
    chains: &[Chain],
    renderer: &mut Renderer,
    on_progress: &mut dyn FnMut(&GenerateProgress),
) -> Result<Vec<PseudoTrajectory>> {
    pollster::block_on(generate_rendered(model, cfg, suite, seeds, chains, renderer, on_progress))
}
