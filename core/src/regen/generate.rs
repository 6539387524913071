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

use super::config::{FeedbackLoop, GenerateConfig, clean_value};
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

/// The action of a chunk loop's terminal step: no motion, the gripper as last commanded.
pub(super) fn hold(last: &[f32; 7]) -> [f32; 7] {
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, last[6]]
}

/// Records one block of the chunk loop starting at step `t0` (input `obs`, chosen prediction): the
/// chunk's actions, all with the block's input frame and value. When the trajectory is complete
/// (termination window satisfied, or no room for another block and the terminal
/// step within `t_max`; every step of the block carries its value) the terminal step is appended (the predicted outcome frame, a hold action)
/// and `None` is returned; otherwise the predicted future, the next block's input.
pub(super) fn record_block(
    cfg: &GenerateConfig,
    traj: &mut PseudoTrajectory,
    values: &mut Vec<f32>,
    obs: Observation,
    pred: Prediction,
) -> Option<Observation> {
    let value = clean_value(pred.value);
    let last = *pred.actions.last().expect("non-empty chunk (checked by predict)");
    for j in 0..CHUNK {
        let action = pred.actions.get(j).copied().unwrap_or(last);
        traj.steps.push(PseudoStep { obs: obs.clone(), action, value });
    }
    values.extend(std::iter::repeat_n(value, CHUNK));
    traj.stopped_by_value = cfg.terminates(values);
    if traj.stopped_by_value || traj.steps.len() + CHUNK + 1 > cfg.t_max {
        traj.steps.push(PseudoStep { obs: pred.future, action: hold(&last), value });
        return None;
    }
    Some(pred.future)
}

/// An empty trajectory for `chain`.
pub(super) fn start(cfg: &GenerateConfig, chain: &Chain, seeds: &[Seed]) -> PseudoTrajectory {
    PseudoTrajectory {
        task: chain.task,
        instruction: chain.instruction.clone(),
        replay: chain.replay,
        seed_index: chain.seed,
        seed: seeds[chain.seed].origin.clone(),
        frame_stride: cfg.feedback.stride(),
        steps: Vec::new(),
        stopped_by_value: false,
    }
}

/// A chain being generated block by block.
struct ChainState {
    traj: PseudoTrajectory,
    values: Vec<f32>,
    /// The futures predicted in the previous block (inputs of this block once `t >= H`).
    futures: Vec<Observation>,
    finished: bool,
}

/// Step-wise generation: one block of H = [`CHUNK`] steps of every live chain per
/// [`Generator::step`] call, so a caller (the browser page) can stream the trajectories as they grow
/// and stop whenever it likes. [`generate`] is a loop over it. The generator owns its seeds and
/// chains; the model is lent to each call.
pub struct Generator {
    cfg: GenerateConfig,
    seeds: Vec<Seed>,
    chains: Vec<Chain>,
    states: Vec<ChainState>,
    progress: GenerateProgress,
    t0: usize,
}

impl Generator {
    /// A generator of one pseudo-trajectory per chain; checks the inputs against `model` as
    /// [`generate`] does.
    pub fn new(
        model: &dyn WorldActionModel,
        cfg: GenerateConfig,
        seeds: Vec<Seed>,
        chains: Vec<Chain>,
    ) -> Result<Generator> {
        check_inputs(model, &cfg, &seeds, &chains)?;
        let states = chains
            .iter()
            .map(|c| ChainState {
                traj: start(&cfg, c, &seeds),
                values: Vec::new(),
                futures: Vec::new(),
                finished: false,
            })
            .collect();
        let progress = GenerateProgress { finished: 0, total: chains.len(), steps: 0, rows: 0 };
        Ok(Generator { cfg, seeds, chains, states, progress, t0: 0 })
    }

    /// Whether every chain has finished.
    pub fn is_done(&self) -> bool {
        self.progress.finished == self.progress.total
    }

    /// The first step of the next block.
    pub fn next_step(&self) -> usize {
        self.t0
    }

    /// Where the generation stands.
    pub fn progress(&self) -> &GenerateProgress {
        &self.progress
    }

    /// The configuration.
    pub fn config(&self) -> &GenerateConfig {
        &self.cfg
    }

    /// The chains, in order.
    pub fn chains(&self) -> &[Chain] {
        &self.chains
    }

    /// The seeds.
    pub fn seeds(&self) -> &[Seed] {
        &self.seeds
    }

    /// Chain `i`'s trajectory so far (complete once the chain has finished).
    pub fn trajectory(&self, i: usize) -> Option<&PseudoTrajectory> {
        self.states.get(i).map(|s| &s.traj)
    }

    /// Whether chain `i` has finished.
    pub fn finished(&self, i: usize) -> bool {
        self.states.get(i).is_some_and(|s| s.finished)
    }

    /// Generates the next block of every live chain; returns `false` (and does nothing) once every
    /// chain has finished.
    pub fn step(&mut self, model: &dyn WorldActionModel) -> Result<bool> {
        if self.is_done() {
            return Ok(false);
        }
        match self.cfg.feedback {
            FeedbackLoop::Paper => self.step_paper(model)?,
            FeedbackLoop::Chunk => self.step_chunk(model)?,
        }
        Ok(true)
    }

    /// One block of the chunk loop: one query per live chain.
    fn step_chunk(&mut self, model: &dyn WorldActionModel) -> Result<()> {
        let (cfg, t0, chains) = (&self.cfg, self.t0, &self.chains);
        let live: Vec<usize> = (0..self.states.len()).filter(|&i| !self.states[i].finished).collect();
        // Block 0 reads the seed's first frame (the scene the grounded re-execution starts from),
        // block b > 0 the outcome block b - 1 predicted.
        let inputs: Vec<Observation> = live
            .iter()
            .map(|&i| match self.states[i].futures.pop() {
                Some(f) if t0 > 0 => f,
                _ => self.seeds[chains[i].seed].frames[0].clone(),
            })
            .collect();
        let rows: Vec<Row<'_>> =
            live.iter().zip(&inputs).flat_map(|(&i, o)| step_rows(cfg, &chains[i], t0, o)).collect();
        let mut preds = predict(model, cfg, &rows)?.into_iter();
        self.progress.rows += rows.len();
        drop(rows);
        for (i, obs) in live.into_iter().zip(inputs) {
            let s = &mut self.states[i];
            let samples: Vec<Prediction> = preds.by_ref().take(self.cfg.best_of).collect();
            let before = s.traj.steps.len();
            match record_block(&self.cfg, &mut s.traj, &mut s.values, obs, best(samples)) {
                Some(future) => s.futures.push(future),
                None => {
                    s.finished = true;
                    self.progress.finished += 1;
                }
            }
            self.progress.steps += s.traj.steps.len() - before;
        }
        self.t0 = t0 + CHUNK;
        Ok(())
    }

    /// One block of H steps of the paper's loop.
    fn step_paper(&mut self, model: &dyn WorldActionModel) -> Result<()> {
        let (cfg, t0, chains) = (&self.cfg, self.t0, &self.chains);
        let t1 = (t0 + CHUNK).min(cfg.t_max);
        let live: Vec<usize> = (0..self.states.len()).filter(|&i| !self.states[i].finished).collect();
        // Inputs of the block: seed frames for t < H, else the prediction made at t - H.
        let inputs: Vec<Vec<Observation>> = live
            .iter()
            .map(|&i| {
                if t0 < CHUNK {
                    self.seeds[chains[i].seed].frames[t0..t1].to_vec()
                } else {
                    let mut f = std::mem::take(&mut self.states[i].futures);
                    f.truncate(t1 - t0);
                    f
                }
            })
            .collect();
        let rows: Vec<Row<'_>> = live
            .iter()
            .zip(&inputs)
            .flat_map(|(&i, obs)| {
                obs.iter().enumerate().flat_map(move |(j, o)| step_rows(cfg, &chains[i], t0 + j, o))
            })
            .collect();
        let mut preds = predict(model, cfg, &rows)?.into_iter();
        self.progress.rows += rows.len();
        drop(rows);

        for (i, obs) in live.into_iter().zip(inputs) {
            let s = &mut self.states[i];
            for o in obs {
                let samples: Vec<Prediction> = preds.by_ref().take(self.cfg.best_of).collect();
                if s.finished {
                    continue;
                }
                let (future, stop) = record(&self.cfg, &mut s.traj, &mut s.values, o, best(samples));
                s.futures.push(future);
                self.progress.steps += 1;
                s.finished = stop;
            }
            if s.finished {
                s.futures.clear();
                self.progress.finished += 1;
            }
        }
        self.t0 = t1;
        Ok(())
    }

    /// The trajectories, in chain order (unfinished chains as far as they got).
    pub fn into_trajectories(self) -> Vec<PseudoTrajectory> {
        self.states.into_iter().map(|s| s.traj).collect()
    }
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
    let mut g = Generator::new(model, *cfg, seeds.to_vec(), chains.to_vec())?;
    while g.step(model)? {
        on_progress(g.progress());
    }
    Ok(g.into_trajectories())
}
