//! The literal loop of paper Algorithm 1: one chain at a time, one step at a time (the reference
//! that [`super::generate`] must equal).

use super::config::{FeedbackLoop, GenerateConfig};
use super::generate::{
    GenerateProgress, best, check_inputs, predict, record, record_block, start, step_rows,
};
use super::seeds::{Chain, Seed};
use super::trajectory::PseudoTrajectory;
use crate::data::Observation;
use crate::error::Result;
use crate::wam::{CHUNK, WorldActionModel};

/// Generates one pseudo-trajectory per chain with the step-by-step loop of Algorithm 1:
///
/// ```text
/// t = 0; V_win = []
/// while t < T_max and not TERMINATE(V_win):
///     o_in = o_t (seed frame) if t < H else õ_t (predicted at step t - H)
///     (ã_t:t+H, õ_t+H, ṽ_t) ~ π(· | o_in, l_i)
///     τ ∪= (o_in, ã_t); V_win.append(ṽ_t); t += 1
/// ```
///
/// and with [`FeedbackLoop::Chunk`] the chunk-consistent loop:
///
/// ```text
/// t = 0; V_win = []; o_in = o_0 (the seed's first frame)
/// loop:
///     (ã_t:t+H, õ_t+H, ṽ_t) ~ π(· | o_in, l_i)
///     τ ∪= (o_in, ã_t .. ã_t+H-1); V_win.append(ṽ_t); t += H
///     if TERMINATE(V_win) or t + H + 1 > T_max: τ ∪= (õ_t, hold); stop
///     o_in = õ_t
/// ```
///
/// Same inputs, noise schedule and result as [`super::generate`]; `on_progress` follows the chains.
pub fn generate_naive(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    seeds: &[Seed],
    chains: &[Chain],
    on_progress: &mut dyn FnMut(&GenerateProgress),
) -> Result<Vec<PseudoTrajectory>> {
    check_inputs(model, cfg, seeds, chains)?;
    let mut progress = GenerateProgress { finished: 0, total: chains.len(), steps: 0, rows: 0 };
    let mut out = Vec::with_capacity(chains.len());
    for chain in chains {
        let seed = &seeds[chain.seed];
        let mut traj = start(cfg, chain, seeds);
        let mut values = Vec::new();
        if cfg.feedback == FeedbackLoop::Chunk {
            let mut o_in = seed.frames[0].clone();
            let mut t = 0;
            loop {
                let samples = predict(model, cfg, &step_rows(cfg, chain, t, &o_in))?;
                progress.rows += samples.len();
                let before = traj.steps.len();
                let next = record_block(cfg, &mut traj, &mut values, o_in, best(samples));
                progress.steps += traj.steps.len() - before;
                t += CHUNK;
                match next {
                    Some(o) => o_in = o,
                    None => break,
                }
            }
            out.push(traj);
            progress.finished += 1;
            on_progress(&progress);
            continue;
        }
        // predicted[t % H] holds õ_t: written at step t - H, read (and replaced) at step t.
        let mut predicted: Vec<Option<Observation>> = vec![None; CHUNK];
        let mut t = 0;
        loop {
            let o_in = if t < CHUNK {
                seed.frames[t].clone()
            } else {
                predicted[t % CHUNK].take().expect("õ_t was predicted at step t - H")
            };
            let samples = predict(model, cfg, &step_rows(cfg, chain, t, &o_in))?;
            progress.rows += samples.len();
            let (future, stop) = record(cfg, &mut traj, &mut values, o_in, best(samples));
            predicted[t % CHUNK] = Some(future);
            progress.steps += 1;
            t += 1;
            if stop {
                break;
            }
        }
        out.push(traj);
        progress.finished += 1;
        on_progress(&progress);
    }
    Ok(out)
}
