//! Training samples for the WAM, built from [`Episode`]s.
//!
//! Sample `t` of an episode of `T` steps (every step, or with a `frame_stride` of `s` every step
//! `t % s == 0`, whose frame is its own): the current observation (both cameras, proprio), the action
//! chunk `a_t .. a_{t+H-1}` (past the end, the last action repeats), the observation at the future frame
//! `min(t + H, T - 1)` and the value target ([`super::value`]). Actions and proprio are normalised to
//! [-1, 1] with the model's [`NormStats`].
//!
//! The image tokenizer and the text encoder are frozen, so a [`SampleSet`] encodes every frame and
//! every instruction once, up front, and keeps the latents on the model's device; a mini-batch is then
//! a few `index_select`s plus small host-to-device copies. [`BatchSampler`] draws seeded, epoch-shuffled
//! mini-batches.

use candle_core::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::augment::AugmentConfig;
use super::text::TextEncoder;
use super::tokenizer::{ImageTokenizer, images_to_tensor};
use super::value::{GAMMA, future_index, value_target};
use super::{ACTION_DIM, CHUNK, PROPRIO_DIM};
use crate::data::{Episode, Image, NormStats};
use crate::error::{Error, Result};

/// Frames encoded per tokenizer call.
const ENCODE_CHUNK: usize = 64;

/// One mini-batch, on the model's device (all f32).
#[derive(Clone, Debug)]
pub struct Batch {
    /// Current tokenizer latents `[B, 2, C, L, L]` (agentview, wrist).
    pub latents: Tensor,
    /// Current normalised proprio `[B, 9]`.
    pub proprio: Tensor,
    /// Frozen text features of the instructions `[B, text_dim]`.
    pub text: Tensor,
    /// Normalised action chunks `[B, H, 7]`.
    pub actions: Tensor,
    /// Future tokenizer latents `[B, 2, C, L, L]` (the same augmented variant as `latents`).
    pub future_latents: Tensor,
    /// Future normalised proprio `[B, 9]`.
    pub future_proprio: Tensor,
    /// Value targets in [0, 1], `[B, 1]`.
    pub value: Tensor,
    /// Weight of each sample's action loss `[B, 1]` (0: a failure whose actions are not imitated,
    /// see [`FailureTargets`]; `None`: 1 for every sample).
    pub action_weight: Option<Tensor>,
    /// Weight of each sample's world-model loss (future latents and proprio) `[B, 1]` (`None`: 1).
    pub dynamics_weight: Option<Tensor>,
    /// Seed of the flow-matching noise and times drawn for this batch.
    pub seed: u64,
}

impl Batch {
    /// Batch size.
    pub fn len(&self) -> usize {
        self.proprio.dims().first().copied().unwrap_or(0)
    }

    /// Whether the batch holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Clone, Debug)]
struct Sample {
    frame: u32,
    future: u32,
    instruction: u32,
    actions: [[f32; ACTION_DIM]; CHUNK],
    value: f32,
    /// Whether the episode failed (what it teaches: [`FailureTargets`]).
    failed: bool,
    /// Index of the sample's episode among the set's non-empty episodes, in the order given.
    episode: u32,
}

/// Every sample of a set of episodes with the frozen encodings precomputed (see the module docs).
#[derive(Clone, Debug)]
pub struct SampleSet {
    /// Latents of every frame `[(1 + copies) * frames, 2, C, L, L]`: the clean frames, then each
    /// augmented copy of all of them.
    frames: Tensor,
    copies: usize,
    text: Tensor,
    proprio: Vec<[f32; PROPRIO_DIM]>,
    samples: Vec<Sample>,
    instructions: Vec<String>,
    failures: FailureTargets,
}

/// What the samples of failed episodes teach (their value target is 0 in every case).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureTargets {
    /// Everything, as any episode: actions, world model, value.
    #[default]
    All,
    /// The value and the world model (their dynamics are real), not their actions.
    ValueAndDynamics,
    /// The value alone.
    Value,
}

impl std::str::FromStr for FailureTargets {
    type Err = Error;

    fn from_str(s: &str) -> Result<FailureTargets> {
        match s {
            "all" => Ok(FailureTargets::All),
            "value+dynamics" => Ok(FailureTargets::ValueAndDynamics),
            "value" => Ok(FailureTargets::Value),
            _ => Err(Error::InvalidArgument(format!(
                "unknown failure targets `{s}` (expected all, value+dynamics or value)"
            ))),
        }
    }
}

fn check_finite(values: &[f32], what: &str) -> Result<()> {
    if values.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!("episode holds a non-finite {what}")))
    }
}

impl SampleSet {
    /// Encodes every step of `episodes` (empty episodes are skipped) with the frozen `tokenizer` and
    /// `text` encoder on `device`. Fails when there is no step, an image does not have the tokenizer's
    /// resolution, or an action or proprio is not finite.
    pub fn build(
        episodes: &[&Episode],
        stats: &NormStats,
        tokenizer: &ImageTokenizer,
        text: &TextEncoder,
        device: &Device,
    ) -> Result<SampleSet> {
        SampleSet::build_augmented(episodes, stats, tokenizer, text, device, &AugmentConfig::none(), 0)
    }

    /// [`Self::build`], plus `aug.copies` augmented variants of every frame (drawn from a generator
    /// seeded by `seed`) that mini-batches use as inputs (see [`super::augment`]).
    pub fn build_augmented(
        episodes: &[&Episode],
        stats: &NormStats,
        tokenizer: &ImageTokenizer,
        text: &TextEncoder,
        device: &Device,
        aug: &AugmentConfig,
        seed: u64,
    ) -> Result<SampleSet> {
        let mut instructions: Vec<String> = Vec::new();
        let mut proprio = Vec::new();
        let mut samples = Vec::new();
        let mut frames = Vec::new();
        let mut pending: Vec<Image> = Vec::with_capacity(2 * ENCODE_CHUNK);
        let flush = |pending: &mut Vec<Image>, frames: &mut Vec<Tensor>| -> Result<()> {
            if !pending.is_empty() {
                let z = tokenizer.encode(&images_to_tensor(pending, device)?)?;
                let (n, c, h, w) = z.dims4()?;
                frames.push(z.reshape((n / 2, 2, c, h, w))?);
                pending.clear();
            }
            Ok(())
        };
        for (ep_index, ep) in episodes.iter().filter(|e| !e.steps.is_empty()).enumerate() {
            let instruction = match instructions.iter().position(|i| *i == ep.meta.instruction) {
                Some(i) => i,
                None => {
                    instructions.push(ep.meta.instruction.clone());
                    instructions.len() - 1
                }
            };
            let base = proprio.len();
            let len = ep.steps.len();
            let actions: Vec<[f32; ACTION_DIM]> = ep
                .steps
                .iter()
                .map(|s| check_finite(&s.action, "action").map(|()| stats.normalize_action(&s.action)))
                .collect::<Result<_>>()?;
            let stride = ep.meta.frame_stride.max(1) as usize;
            for (t, step) in ep.steps.iter().enumerate() {
                check_finite(&step.obs.proprio, "proprio")?;
                proprio.push(stats.normalize_proprio(&step.obs.proprio));
                let chunk = std::array::from_fn(|k| actions[(t + k).min(len - 1)]);
                // A step between two distinct frames repeats the last one: its frame does not show
                // the state its actions start from, so only the frames' own steps become samples.
                if t % stride == 0 {
                    samples.push(Sample {
                        frame: (base + t) as u32,
                        future: (base + future_index(t, len, CHUNK)) as u32,
                        instruction: instruction as u32,
                        actions: chunk,
                        value: value_target(t, len, ep.meta.success, CHUNK, GAMMA),
                        failed: !ep.meta.success,
                        episode: ep_index as u32,
                    });
                }
                pending.push(step.obs.agentview.clone());
                pending.push(step.obs.wrist.clone());
                if pending.len() >= 2 * ENCODE_CHUNK {
                    flush(&mut pending, &mut frames)?;
                }
            }
        }
        flush(&mut pending, &mut frames)?;
        if samples.is_empty() {
            return Err(Error::InvalidArgument("a sample set needs at least one step".into()));
        }
        let mut augmented = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4155_474D_454E_5400);
        for _ in 0..aug.copies {
            for ep in episodes.iter().filter(|e| !e.steps.is_empty()) {
                // One draw per episode, copy and camera: a sample's current and future frames of a
                // copy are augmented alike.
                let (front, wrist) = (aug.draw(&mut rng), aug.draw(&mut rng));
                for step in &ep.steps {
                    pending.push(front.apply(&step.obs.agentview));
                    pending.push(wrist.apply(&step.obs.wrist));
                    if pending.len() >= 2 * ENCODE_CHUNK {
                        flush(&mut pending, &mut augmented)?;
                    }
                }
            }
            flush(&mut pending, &mut augmented)?;
        }
        let names: Vec<&str> = instructions.iter().map(String::as_str).collect();
        Ok(SampleSet {
            frames: Tensor::cat(&[frames, augmented].concat(), 0)?,
            copies: aug.copies,
            text: text.encode_batch(&names, device)?,
            proprio,
            samples,
            instructions,
            failures: FailureTargets::All,
        })
    }

    /// What the samples of failed episodes teach ([`FailureTargets::All`] by default): a value head
    /// that knows failure learns from failed rollouts without imitating their actions.
    pub fn set_failure_targets(&mut self, targets: FailureTargets) {
        self.failures = targets;
    }

    /// Samples of failed episodes.
    pub fn failed_samples(&self) -> usize {
        self.samples.iter().filter(|s| s.failed).count()
    }

    /// Number of samples (steps).
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Index of sample `i`'s episode among the non-empty episodes the set was built from, in their
    /// order (samples follow their episodes' order).
    pub fn episode_of(&self, i: usize) -> usize {
        self.samples[i].episode as usize
    }

    /// Whether the set is empty (never, once built).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The distinct instructions, in order of first appearance.
    pub fn instructions(&self) -> &[String] {
        &self.instructions
    }

    /// The clean frame latents `[frames, 2, C, L, L]` (agentview, wrist).
    pub fn frame_latents(&self) -> Result<Tensor> {
        Ok(self.frames.narrow(0, 0, self.proprio.len())?)
    }

    /// Augmented variants per frame.
    pub fn augment_copies(&self) -> usize {
        self.copies
    }

    /// The samples at `indices` as a [`Batch`] whose flow noise is seeded by `seed`.
    pub fn batch(&self, indices: &[usize], seed: u64) -> Result<Batch> {
        if indices.is_empty() {
            return Err(Error::InvalidArgument("empty batch".into()));
        }
        let picked: Vec<&Sample> = indices
            .iter()
            .map(|&i| {
                self.samples.get(i).ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "sample {i} out of range ({} samples)",
                        self.samples.len()
                    ))
                })
            })
            .collect::<Result<_>>()?;
        let b = picked.len();
        let device = self.frames.device();
        let n_frames = self.proprio.len() as u32;
        // Per sample, the clean frames (variant 0) or one augmented copy, the same for the input and
        // the future frame.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5649_4557_0000_0000);
        let variants: Vec<u32> = picked
            .iter()
            .map(|_| match self.copies {
                0 => 0,
                c => n_frames * rng.random_range(0..=c as u32),
            })
            .collect();
        let inputs: Vec<u32> = picked.iter().zip(&variants).map(|(s, v)| s.frame + v).collect();
        let futures: Vec<u32> = picked.iter().zip(&variants).map(|(s, v)| s.future + v).collect();
        let index =
            |f: &dyn Fn(&Sample) -> u32| Tensor::from_vec(picked.iter().map(|s| f(s)).collect(), b, device);
        let proprio_of = |frame: u32| self.proprio[frame as usize];
        let host = |v: Vec<f32>, shape: &[usize]| Tensor::from_vec(v, shape, device);
        let actions: Vec<f32> = picked.iter().flat_map(|s| s.actions.iter().flatten().copied()).collect();
        // 0 for the samples of failed episodes, 1 for the others.
        let mask = || host(picked.iter().map(|s| if s.failed { 0.0 } else { 1.0 }).collect(), &[b, 1]);
        Ok(Batch {
            latents: self.frames.index_select(&Tensor::from_vec(inputs, b, device)?, 0)?,
            proprio: host(picked.iter().flat_map(|s| proprio_of(s.frame)).collect(), &[b, PROPRIO_DIM])?,
            text: self.text.index_select(&index(&|s| s.instruction)?, 0)?,
            actions: host(actions, &[b, CHUNK, ACTION_DIM])?,
            future_latents: self.frames.index_select(&Tensor::from_vec(futures, b, device)?, 0)?,
            future_proprio: host(
                picked.iter().flat_map(|s| proprio_of(s.future)).collect(),
                &[b, PROPRIO_DIM],
            )?,
            value: host(picked.iter().map(|s| s.value).collect(), &[b, 1])?,
            action_weight: match self.failures {
                FailureTargets::All => None,
                _ => Some(mask()?),
            },
            dynamics_weight: match self.failures {
                FailureTargets::Value => Some(mask()?),
                _ => None,
            },
            seed,
        })
    }

    /// A seeded sampler of mini-batches of `batch_size` over this set.
    pub fn sampler(&self, batch_size: usize, seed: u64) -> Result<BatchSampler> {
        BatchSampler::new(self.len(), batch_size, seed)
    }
}

/// Seeded, epoch-shuffled mini-batch indices: every sample appears once per epoch (a batch larger
/// than the set spans epochs).
#[derive(Clone, Debug)]
pub struct BatchSampler {
    len: usize,
    batch_size: usize,
    rng: ChaCha8Rng,
    order: Vec<usize>,
    pos: usize,
}

impl BatchSampler {
    /// A sampler over `len` samples; fails when either count is zero.
    pub fn new(len: usize, batch_size: usize, seed: u64) -> Result<BatchSampler> {
        if len == 0 || batch_size == 0 {
            return Err(Error::InvalidArgument("a sampler needs samples and a positive batch size".into()));
        }
        let rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5741_4D53_414D_504C);
        Ok(BatchSampler { len, batch_size, rng, order: (0..len).collect(), pos: len })
    }

    /// Samples per batch.
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// The next batch of indices.
    pub fn next_indices(&mut self) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.batch_size);
        while out.len() < self.batch_size {
            if self.pos == self.len {
                self.order.shuffle(&mut self.rng);
                self.pos = 0;
            }
            let take = (self.batch_size - out.len()).min(self.len - self.pos);
            out.extend_from_slice(&self.order[self.pos..self.pos + take]);
            self.pos += take;
        }
        out
    }

    /// Advances past `batches` batches without building them (a resumed run replays the data order).
    pub fn skip(&mut self, batches: usize) {
        for _ in 0..batches {
            self.next_indices();
            self.rng.random::<u64>();
        }
    }

    /// The next batch of `set` (indices and noise seed from this sampler).
    pub fn next_batch(&mut self, set: &SampleSet) -> Result<Batch> {
        let indices = self.next_indices();
        let seed = self.rng.random::<u64>();
        set.batch(&indices, seed)
    }
}
