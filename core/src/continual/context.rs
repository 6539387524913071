//! What a stage hands its strategy ([`StageContext`]) and how a stage's data is drawn into batches
//! ([`StageData`], [`MixedSampler`]): the floor under both the strategy trait and the runner.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::{ContinualConfig, ReplayMix};
use crate::data::Episode;
use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::wam::{Batch, BatchSampler, CandleWam, SampleSet, Trainer};

/// What a stage hands its strategy: the settings, the stage, the demonstrations, a renderer, a log.
pub struct StageContext<'a> {
    /// The run's settings.
    pub config: &'a ContinualConfig,
    /// 1-based stage number (1 = the base tasks).
    pub stage: usize,
    /// Every train-split demonstration available (the new task's data, ER's pool, EWC's data).
    pub demos: &'a [Episode],
    /// The renderer (rollouts, grounding, evaluation).
    pub renderer: &'a mut Renderer,
    /// One line per step of the work.
    pub log: &'a mut dyn FnMut(&str),
}

impl StageContext<'_> {
    /// Tasks this stage introduces.
    pub fn introduced(&self) -> &[usize] {
        &self.config.plan.stages[self.stage - 1]
    }

    /// Tasks of the earlier stages (what a replay covers).
    pub fn previous(&self) -> Vec<usize> {
        self.config.plan.previous(self.stage - 1)
    }

    /// The demonstrations of `tasks`.
    pub fn demos_of(&self, tasks: &[usize]) -> Vec<&Episode> {
        self.demos.iter().filter(|e| tasks.contains(&e.meta.task)).collect()
    }

    /// The samples of `new` episodes and of `replay` episodes, encoded by `model` for this stage.
    pub fn stage_data(&self, model: &CandleWam, new: &[&Episode], replay: &[&Episode]) -> Result<StageData> {
        let mut all: Vec<&Episode> = new.iter().copied().filter(|e| !e.steps.is_empty()).collect();
        let n_new_eps = all.len();
        all.extend(replay.iter().copied().filter(|e| !e.steps.is_empty()));
        let set = self.config.sample_set(model, &all, self.stage)?;
        let new_samples = (0..set.len()).filter(|&i| set.episode_of(i) < n_new_eps).count();
        Ok(StageData { set, new_samples })
    }

    /// Trains `trainer` for `steps` steps on `data` with the stage's data order and the run's
    /// replay mix.
    pub fn train(&mut self, trainer: &mut Trainer, data: &StageData, steps: usize) -> Result<TrainRecord> {
        let clock = Clock::start();
        let c = self.config;
        let mut sampler =
            MixedSampler::new(data, c.finetune.batch, c.replay.mix, c.seed.wrapping_add(self.stage as u64))?;
        let mut rec = TrainRecord {
            samples: data.set.len(),
            replay_samples: data.replay_samples(),
            replay_per_batch: sampler.replay_per_batch(),
            ..TrainRecord::default()
        };
        for i in 0..steps {
            let loss = trainer.step(&sampler.next_batch(&data.set)?)?;
            if i == 0 {
                rec.first_loss = loss;
            }
            rec.last_loss = loss;
            if (i + 1) % 25 == 0 {
                (self.log)(&format!(
                    "  step {}/{steps} loss {loss:.4} penalty {:.4}",
                    i + 1,
                    trainer.last_penalty()
                ));
            }
        }
        rec.steps = steps;
        rec.last_penalty = trainer.last_penalty();
        rec.seconds = clock.seconds();
        Ok(rec)
    }
}

/// A stage's samples: the new task's first, then the replay's.
pub struct StageData {
    /// Every sample.
    pub set: SampleSet,
    /// How many of them (the first ones) are the new task's.
    pub new_samples: usize,
}

impl StageData {
    /// How many samples are replay.
    pub fn replay_samples(&self) -> usize {
        self.set.len() - self.new_samples
    }
}

/// Mini-batches with a fixed number of replay samples each ([`ReplayMix`]): two seeded,
/// epoch-shuffled samplers, one over the new task's samples and one over the replay's.
pub struct MixedSampler {
    new: Option<BatchSampler>,
    replay: Option<BatchSampler>,
    offset: usize,
    rng: ChaCha8Rng,
}

impl MixedSampler {
    /// A sampler of batches of `batch` over `data`, `mix` deciding the replay's share.
    pub fn new(data: &StageData, batch: usize, mix: ReplayMix, seed: u64) -> Result<MixedSampler> {
        let (n_new, n_rep) = (data.new_samples, data.replay_samples());
        if n_new + n_rep == 0 || batch == 0 {
            return Err(Error::InvalidArgument("a stage needs samples and a positive batch".into()));
        }
        let k = mix.replay_per_batch(batch, n_new, n_rep);
        let new = (batch > k).then(|| BatchSampler::new(n_new, batch - k, seed)).transpose()?;
        let replay = (k > 0).then(|| BatchSampler::new(n_rep, k, seed ^ 0x5245_504C)).transpose()?;
        Ok(MixedSampler { new, replay, offset: n_new, rng: ChaCha8Rng::seed_from_u64(seed ^ 0x004D_4958) })
    }

    /// Replay samples per batch.
    pub fn replay_per_batch(&self) -> usize {
        self.replay.as_ref().map_or(0, BatchSampler::batch_size)
    }

    /// Sample indices of the next batch: the new task's, then the replay's.
    pub fn next_indices(&mut self) -> Vec<usize> {
        let mut out = self.new.as_mut().map(BatchSampler::next_indices).unwrap_or_default();
        if let Some(r) = self.replay.as_mut() {
            out.extend(r.next_indices().into_iter().map(|i| i + self.offset));
        }
        out
    }

    /// The next batch of `set`.
    pub fn next_batch(&mut self, set: &SampleSet) -> Result<Batch> {
        let indices = self.next_indices();
        set.batch(&indices, self.rng.random::<u64>())
    }
}

/// Fine-tuning figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    /// Optimiser steps.
    pub steps: usize,
    /// Training samples.
    pub samples: usize,
    /// Of which replay.
    #[serde(default)]
    pub replay_samples: usize,
    /// Replay samples in every batch.
    #[serde(default)]
    pub replay_per_batch: usize,
    /// Demonstrations of the new task(s).
    pub new_task_episodes: usize,
    /// Replay episodes mixed in.
    pub replay_episodes: usize,
    /// Loss of the first step.
    pub first_loss: f32,
    /// Loss of the last step.
    pub last_loss: f32,
    /// The strategy's penalty at the last step (EWC), 0 otherwise.
    pub last_penalty: f32,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Wall time of a step of the work.
pub(crate) struct Clock(std::time::Instant);

impl Clock {
    pub(crate) fn start() -> Clock {
        Clock(std::time::Instant::now())
    }

    pub(crate) fn seconds(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}
