//! Open-loop imagination quality on held-out demonstrations.
//!
//! For a sample of steps `t` of each episode (every `every`-th step; when there are more than
//! `max_samples`, an evenly spaced subset of them), the model predicts from the real observation
//! `o_t` and the episode's instruction, and its prediction is compared with the real episode at the
//! future frame `f = min(t + H, T - 1)`:
//!
//! - PSNR (dB) of the predicted agentview and wrist frames against the real frames at `f`, per camera
//!   and over both; for reference, the same PSNR of the "nothing moves" guess `o_t` (`psnr_copy`);
//! - proprio error: L2 distance of the predicted end-effector position to the real one at `f`, metres;
//! - action error: MSE of the first predicted action against the demonstrated action `a_t`, both
//!   normalised to [-1, 1] with the given [`NormStats`] (and the same over the whole chunk, the last
//!   action repeating past the end as in training);
//! - value error: absolute difference to the training target ([`crate::wam::value`]).
//!
//! Samples are predicted in batches of `max_batch`; batch `b` uses the seed
//! [`call_seed`]`(predict.seed, b)`.

use serde::{Deserialize, Serialize};

use super::call_seed;
use crate::data::{Episode, NormStats, Observation, psnr};
use crate::error::{Error, Result};
use crate::wam::value::{GAMMA, future_index, value_target};
use crate::wam::{ACTION_DIM, CHUNK, PredictOptions, Prediction, WorldActionModel};

/// How to sample and predict.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagineConfig {
    /// Stride between sampled steps of an episode.
    pub every: usize,
    /// Most samples in all (an evenly spaced subset is kept beyond it).
    pub max_samples: usize,
    /// Sampling options; `predict.seed` is the base seed of every batch.
    pub predict: PredictOptions,
    /// Samples per model call.
    pub max_batch: usize,
}

impl Default for ImagineConfig {
    fn default() -> Self {
        ImagineConfig { every: 8, max_samples: 512, predict: PredictOptions::default(), max_batch: 32 }
    }
}

/// Mean errors over a set of samples (`NaN` without a sample).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagineMetrics {
    /// Samples measured.
    pub samples: usize,
    /// Mean PSNR of the predicted agentview frame, dB.
    pub psnr_agentview: f64,
    /// Mean PSNR of the predicted wrist frame, dB.
    pub psnr_wrist: f64,
    /// Mean PSNR over both cameras, dB.
    pub psnr: f64,
    /// Mean PSNR over both cameras of the current frame taken as the prediction, dB (a baseline).
    pub psnr_copy: f64,
    /// Mean L2 error of the predicted end-effector position, metres.
    pub proprio_error_m: f64,
    /// MSE of the first predicted action, normalised units.
    pub action_mse: f64,
    /// MSE of the whole predicted chunk, normalised units.
    pub action_mse_chunk: f64,
    /// Mean absolute error of the predicted value.
    pub value_mae: f64,
}

/// Metrics of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskImagine {
    /// Task id.
    pub task: usize,
    /// Its instruction (as recorded in the episodes).
    pub instruction: String,
    /// Episodes of this task.
    pub episodes: usize,
    /// The task's metrics.
    #[serde(flatten)]
    pub metrics: ImagineMetrics,
}

/// The result of [`imagine`]: overall metrics (flattened into the top level in JSON) and per task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagineReport {
    /// Suite of the episodes (that of the first one).
    pub suite: String,
    /// Episodes read.
    pub episodes: usize,
    /// The configuration.
    pub config: ImagineConfig,
    /// Over every sample.
    #[serde(flatten)]
    pub metrics: ImagineMetrics,
    /// Per task, by task id.
    pub tasks: Vec<TaskImagine>,
}

/// Sums of per-sample errors.
#[derive(Clone, Copy, Default)]
struct Sums {
    n: usize,
    psnr_a: f64,
    psnr_w: f64,
    psnr_copy: f64,
    pos: f64,
    action: f64,
    chunk: f64,
    value: f64,
}

impl Sums {
    fn add(&mut self, o: &Sums) {
        self.n += o.n;
        self.psnr_a += o.psnr_a;
        self.psnr_w += o.psnr_w;
        self.psnr_copy += o.psnr_copy;
        self.pos += o.pos;
        self.action += o.action;
        self.chunk += o.chunk;
        self.value += o.value;
    }

    fn metrics(&self) -> ImagineMetrics {
        let n = self.n as f64;
        let m = |s: f64| if self.n == 0 { f64::NAN } else { s / n };
        ImagineMetrics {
            samples: self.n,
            psnr_agentview: m(self.psnr_a),
            psnr_wrist: m(self.psnr_w),
            psnr: m(0.5 * (self.psnr_a + self.psnr_w)),
            psnr_copy: m(self.psnr_copy),
            proprio_error_m: m(self.pos),
            action_mse: m(self.action),
            action_mse_chunk: m(self.chunk),
            value_mae: m(self.value),
        }
    }
}

/// The sampled (episode, step) pairs: every `every`-th step, evenly thinned to `max_samples`.
pub fn sample_steps(episodes: &[Episode], every: usize, max_samples: usize) -> Vec<(usize, usize)> {
    let every = every.max(1);
    let all: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.steps.len()).step_by(every).map(move |t| (e, t)))
        .collect();
    if all.len() <= max_samples {
        return all;
    }
    (0..max_samples).map(|i| all[i * all.len() / max_samples]).collect()
}

fn mse(a: &[f32; ACTION_DIM], b: &[f32; ACTION_DIM]) -> f64 {
    a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>() / ACTION_DIM as f64
}

/// The errors of one prediction made at step `t` of `ep`.
fn score(ep: &Episode, t: usize, pred: &Prediction, stats: &NormStats) -> Sums {
    let len = ep.steps.len();
    let f = future_index(t, len, CHUNK);
    let (now, future) = (&ep.steps[t].obs, &ep.steps[f].obs);
    let psnr_a = f64::from(psnr(&pred.future.agentview, &future.agentview));
    let psnr_w = f64::from(psnr(&pred.future.wrist, &future.wrist));
    let psnr_copy =
        0.5 * f64::from(psnr(&now.agentview, &future.agentview) + psnr(&now.wrist, &future.wrist));
    let pos =
        (0..3).map(|k| f64::from(pred.future.proprio[k] - future.proprio[k]).powi(2)).sum::<f64>().sqrt();
    let norm = |a: &[f32; ACTION_DIM]| stats.normalize_action(a);
    let action = mse(&norm(&pred.actions[0]), &norm(&ep.steps[t].action));
    let horizon = pred.actions.len().min(CHUNK);
    let chunk = (0..horizon)
        .map(|h| mse(&norm(&pred.actions[h]), &norm(&ep.steps[(t + h).min(len - 1)].action)))
        .sum::<f64>()
        / horizon as f64;
    let target = value_target(t, len, ep.meta.success, CHUNK, GAMMA);
    let value = f64::from((pred.value - target).abs());
    Sums { n: 1, psnr_a, psnr_w, psnr_copy, pos, action, chunk, value }
}

/// Measures `model`'s open-loop predictions on `episodes` (see the [module docs](self)); `stats`
/// normalises the actions (use the model's). `on_progress(done, total)` follows the samples.
pub fn imagine(
    model: &dyn WorldActionModel,
    episodes: &[Episode],
    stats: &NormStats,
    cfg: &ImagineConfig,
    on_progress: &mut dyn FnMut(usize, usize),
) -> Result<ImagineReport> {
    if cfg.max_batch == 0 || cfg.every == 0 || cfg.max_samples == 0 {
        return Err(Error::InvalidArgument("stride, sample count and batch size must be at least 1".into()));
    }
    if episodes.iter().all(|e| e.steps.is_empty()) {
        return Err(Error::InvalidArgument("no episode step to measure".into()));
    }
    let res = model.resolution();
    if let Some(s) = episodes.iter().flat_map(|e| e.steps.first()).find(|s| {
        let (a, w) = (&s.obs.agentview, &s.obs.wrist);
        a.width != res || a.height != res || w.width != res || w.height != res
    }) {
        return Err(Error::InvalidArgument(format!(
            "the episodes hold {}x{} frames but the model expects {res}x{res}",
            s.obs.agentview.width, s.obs.agentview.height
        )));
    }
    let samples = sample_steps(episodes, cfg.every, cfg.max_samples);
    let mut per_episode = vec![Sums::default(); episodes.len()];
    let mut done = 0;
    for (b, batch) in samples.chunks(cfg.max_batch).enumerate() {
        let obs: Vec<Observation> = batch.iter().map(|&(e, t)| episodes[e].steps[t].obs.clone()).collect();
        let instructions: Vec<&str> =
            batch.iter().map(|&(e, _)| episodes[e].meta.instruction.as_str()).collect();
        let opts = PredictOptions { seed: call_seed(cfg.predict.seed, b), ..cfg.predict };
        let preds = model.predict(&obs, &instructions, &opts)?;
        if preds.len() != batch.len() || preds.iter().any(|p| p.actions.is_empty()) {
            return Err(Error::Model(format!(
                "the model returned {} predictions (or an empty chunk) for {} observations",
                preds.len(),
                batch.len()
            )));
        }
        for (&(e, t), pred) in batch.iter().zip(&preds) {
            per_episode[e].add(&score(&episodes[e], t, pred, stats));
        }
        done += batch.len();
        on_progress(done, samples.len());
    }

    let mut all = Sums::default();
    let mut tasks: Vec<(usize, String, usize, Sums)> = Vec::new();
    for (ep, sums) in episodes.iter().zip(&per_episode) {
        all.add(sums);
        match tasks.iter_mut().find(|(id, ..)| *id == ep.meta.task) {
            Some((_, _, n, s)) => {
                *n += 1;
                s.add(sums);
            }
            None => tasks.push((ep.meta.task, ep.meta.instruction.clone(), 1, *sums)),
        }
    }
    tasks.sort_by_key(|(id, ..)| *id);
    Ok(ImagineReport {
        suite: episodes.first().map(|e| e.meta.suite.clone()).unwrap_or_default(),
        episodes: episodes.len(),
        config: *cfg,
        metrics: all.metrics(),
        tasks: tasks
            .into_iter()
            .map(|(task, instruction, episodes, s)| TaskImagine {
                task,
                instruction,
                episodes,
                metrics: s.metrics(),
            })
            .collect(),
    })
}
