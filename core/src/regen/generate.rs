//! Block-wise, batched generation ([`generate`]) and what it shares with the literal loop.
//!
//! Steps `t .. t+H-1` (block `b`, `t = bH`) of a chain only read predictions made in block `b-1`
//! (the input of step `t >= H` is the observation predicted at `t - H`), so a whole block of every
//! live chain (all previous tasks x replays) is known before any of its predictions: it is sent to
//! the model in [`WorldActionModel::predict_rows`] calls of at most `max_batch` rows (chains x steps x
//! best-of samples). Each chain is then walked step by step and cut at its first satisfied
//! termination window (or at `t_max`); predictions past the cut are discarded and finished chains
//! drop out. Every row's noise comes from [`step_seed`] alone, so the result equals the literal loop
//! of [`super::generate_naive`].

use super::config::{GenerateConfig, clean_value};
use super::seeds::{Chain, Seed, step_seed};
use super::trajectory::{PseudoStep, PseudoTrajectory};
use crate::data::Observation;
use crate::error::{Error, Result};
use crate::wam::{CHUNK, Prediction, WorldActionModel};

/// Reported after every block (block-wise) or every finished chain (naive).
#[derive(Clone, Debug, PartialEq)]
pub struct GenerateProgress {
    /// Chains finished so far.
    pub finished: usize,
    /// Chains in all.
    pub total: usize,
    /// Steps recorded so far over all chains.
    pub steps: usize,
    /// Model rows predicted so far (including rows discarded past a cut, and best-of samples).
    pub rows: usize,
}

/// Checks the configuration, the chains' seed indices, the seeds' frames and their resolution.
pub(super) fn check_inputs(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    seeds: &[Seed],
    chains: &[Chain],
) -> Result<()> {
    cfg.validate()?;
    let res = model.resolution();
    for c in chains {
        let Some(seed) = seeds.get(c.seed) else {
            return Err(Error::InvalidArgument(format!(
                "chain of task {} replay {} names seed {} of {}",
                c.task,
                c.replay,
                c.seed,
                seeds.len()
            )));
        };
        seed.check(res)?;
    }
    Ok(())
}

/// One model row: the input, the prompt and the noise seed.
pub(super) struct Row<'a> {
    pub obs: &'a Observation,
    pub instruction: &'a str,
    pub seed: u64,
}

/// Predicts `rows` in calls of at most `max_batch` rows, checking the model's answers.
pub(super) fn predict(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    rows: &[Row<'_>],
) -> Result<Vec<Prediction>> {
    let mut out = Vec::with_capacity(rows.len());
    for batch in rows.chunks(cfg.max_batch) {
        let obs: Vec<Observation> = batch.iter().map(|r| r.obs.clone()).collect();
        let instructions: Vec<&str> = batch.iter().map(|r| r.instruction).collect();
        let seeds: Vec<u64> = batch.iter().map(|r| r.seed).collect();
        let preds = model.predict_rows(&obs, &instructions, &cfg.predict, &seeds)?;
        if preds.len() != batch.len() {
            return Err(Error::Model(format!(
                "the model returned {} predictions for {} observations",
                preds.len(),
                batch.len()
            )));
        }
        if preds.iter().any(|p| p.actions.is_empty()) {
            return Err(Error::Model("the model returned an empty action chunk".into()));
        }
        out.extend(preds);
    }
    Ok(out)
}

/// The rows of step `t` of `chain` (one per best-of sample) with input `obs`.
pub(super) fn step_rows<'a>(
    cfg: &GenerateConfig,
    chain: &'a Chain,
    t: usize,
    obs: &'a Observation,
) -> Vec<Row<'a>> {
    (0..cfg.best_of)
        .map(|k| Row {
            obs,
            instruction: &chain.instruction,
            seed: step_seed(cfg.predict.seed, chain.task, chain.replay, t, k),
        })
        .collect()
}

/// Of one step's best-of samples, the one with the highest (clean) value; the first on ties.
pub(super) fn best(samples: Vec<Prediction>) -> Prediction {
    let mut best: Option<Prediction> = None;
    for p in samples {
        if best.as_ref().is_none_or(|b| clean_value(p.value) > clean_value(b.value)) {
            best = Some(p);
        }
    }
    best.expect("best-of draws at least one sample (validated)")
}

/// Records step `t` (input `obs`, chosen prediction) and returns the predicted future and whether
/// the trajectory is complete (termination window satisfied, or `t_max` reached).
pub(super) fn record(
    cfg: &GenerateConfig,
    traj: &mut PseudoTrajectory,
    values: &mut Vec<f32>,
    obs: Observation,
    pred: Prediction,
) -> (Observation, bool) {
    let value = clean_value(pred.value);
    traj.steps.push(PseudoStep { obs, action: pred.actions[0], value });
    values.push(value);
    if cfg.terminates(values) {
        traj.stopped_by_value = true;
        return (pred.future, true);
    }
    (pred.future, traj.steps.len() >= cfg.t_max)
}

/// An empty trajectory for `chain`.
pub(super) fn start(chain: &Chain, seeds: &[Seed]) -> PseudoTrajectory {
    PseudoTrajectory {
        task: chain.task,
        instruction: chain.instruction.clone(),
        replay: chain.replay,
        seed_index: chain.seed,
        seed: seeds[chain.seed].origin.clone(),
        steps: Vec::new(),
        stopped_by_value: false,
    }
}

/// A chain being generated block by block.
struct Live {
    chain: usize,
    traj: PseudoTrajectory,
    values: Vec<f32>,
    /// The futures predicted in the previous block (inputs of this block once `t >= H`).
    futures: Vec<Observation>,
}

/// Generates one pseudo-trajectory per chain, block-wise and batched (see the [module
/// docs](self)); returned in chain order. `on_progress` follows the blocks.
pub fn generate(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    seeds: &[Seed],
    chains: &[Chain],
    on_progress: &mut dyn FnMut(&GenerateProgress),
) -> Result<Vec<PseudoTrajectory>> {
    check_inputs(model, cfg, seeds, chains)?;
    let mut done: Vec<Option<PseudoTrajectory>> = vec![None; chains.len()];
    let mut live: Vec<Live> = chains
        .iter()
        .enumerate()
        .map(|(i, c)| Live { chain: i, traj: start(c, seeds), values: Vec::new(), futures: Vec::new() })
        .collect();
    let mut progress = GenerateProgress { finished: 0, total: chains.len(), steps: 0, rows: 0 };
    let mut t0 = 0;
    while !live.is_empty() {
        let t1 = (t0 + CHUNK).min(cfg.t_max);
        // Inputs of the block: seed frames for t < H, else the prediction made at t - H.
        let inputs: Vec<Vec<Observation>> = live
            .iter_mut()
            .map(|l| {
                if t0 < CHUNK {
                    seeds[chains[l.chain].seed].frames[t0..t1].to_vec()
                } else {
                    let mut f = std::mem::take(&mut l.futures);
                    f.truncate(t1 - t0);
                    f
                }
            })
            .collect();
        let rows: Vec<Row<'_>> = live
            .iter()
            .zip(&inputs)
            .flat_map(|(l, obs)| {
                obs.iter().enumerate().flat_map(move |(j, o)| step_rows(cfg, &chains[l.chain], t0 + j, o))
            })
            .collect();
        let mut preds = predict(model, cfg, &rows)?.into_iter();
        progress.rows += rows.len();
        drop(rows);

        let mut still = Vec::with_capacity(live.len());
        for (mut l, obs) in live.into_iter().zip(inputs) {
            let mut finished = false;
            for o in obs {
                let samples: Vec<Prediction> = preds.by_ref().take(cfg.best_of).collect();
                if finished {
                    continue;
                }
                let (future, stop) = record(cfg, &mut l.traj, &mut l.values, o, best(samples));
                l.futures.push(future);
                progress.steps += 1;
                finished = stop;
            }
            if finished {
                progress.finished += 1;
                done[l.chain] = Some(l.traj);
            } else {
                still.push(l);
            }
        }
        live = still;
        on_progress(&progress);
        t0 = t1;
    }
    Ok(done.into_iter().map(|t| t.expect("every chain finishes by t_max")).collect())
}
