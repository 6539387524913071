//! World Action Models (`docs/architecture.md` §7): the [`WorldActionModel`] trait that ReGen,
//! evaluation and the continual-learning strategies use, and the default compact candle model.
//!
//! The trait speaks plain Rust types ([`Observation`], instructions as text) so that any model — the
//! default candle WAM, a larger port, a remote server — can stand behind it.

pub(crate) mod augment;
pub mod checkpoint;
pub(crate) mod config;
pub(crate) mod dit;
pub(crate) mod ema;
pub(crate) mod fixed;
pub(crate) mod fused;
#[cfg(feature = "native")]
pub mod load;
pub(crate) mod lora;
pub(crate) mod model;
pub(crate) mod ops;
pub(crate) mod optim;
pub(crate) mod policy;
pub(crate) mod samples;
pub(crate) mod scenes;
#[cfg(test)]
pub(crate) mod tests_model;
#[cfg(test)]
mod tests_tokenizer;
pub(crate) mod text;
pub mod tokenizer;
pub(crate) mod value;

pub use augment::AugmentConfig;
pub use checkpoint::CheckpointConfig;
pub use config::{FutureTarget, InferenceDefaults, LossWeights, TimeSampling, TrainConfig, WamConfig};
pub use dit::Condition;
pub use ema::{Ema, EmaConfig};
pub use fixed::{FixedOutput, FixedPrediction};
pub use fused::{wasm_relaxed_simd, wasm_simd_gemm};
#[cfg(feature = "native")]
pub use load::{RUN_MODEL, load_config, model_files};
pub use lora::LoraConfig;
pub use model::{CandleWam, FlowBatch, LossParts, TrainHook, Trainer};
pub use ops::seeded_var_builder;
pub use policy::{ActionChunk, Policy, act_by_predicting};
pub use samples::{Batch, BatchSampler, FailureTargets, SampleSet};
pub use scenes::render_random_scenes;

use serde::{Deserialize, Serialize};

use crate::data::Observation;
use crate::error::Result;

/// Action-chunk length H (as the paper's Cosmos-Policy).
pub const CHUNK: usize = 16;
/// Action dimension.
pub const ACTION_DIM: usize = 7;
/// Proprio dimension.
pub const PROPRIO_DIM: usize = 9;

/// How to sample a prediction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PredictOptions {
    /// Denoising (flow-integration) steps.
    pub steps: usize,
    /// Seed of the initial noise.
    pub seed: u64,
    /// Scale of the initial noise (1 = the training distribution, 0 = the mean prediction).
    pub temperature: f32,
}

impl Default for PredictOptions {
    fn default() -> Self {
        PredictOptions { steps: 5, seed: 0, temperature: 1.0 }
    }
}

/// One prediction of a WAM for one observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// The action chunk, `CHUNK` actions in the simulator's action space ([-1, 1]^7).
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// The predicted observation `CHUNK` steps ahead (both cameras and proprio).
    pub future: Observation,
    /// Predicted value (task progress) in [0, 1].
    pub value: f32,
}

/// A policy that also imagines the future: from (cameras, proprio, instruction) it predicts an action
/// chunk, the observation a chunk ahead and a value.
pub trait WorldActionModel: Policy {
    /// Batched prediction: one [`Prediction`] per (observation, instruction) pair.
    fn predict(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
    ) -> Result<Vec<Prediction>>;

    /// Batched prediction where row `i`'s noise is drawn from `seeds[i]` alone (`opts.seed` is
    /// ignored), so a row's prediction does not depend on what else is in the batch: ReGen's
    /// block-wise generation and any batch size give the same numbers as one call per row. The default
    /// makes one [`Self::predict`] call per row; batched models override it.
    fn predict_rows(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<Prediction>> {
        check_rows(obs.len(), instructions.len(), seeds.len())?;
        let mut out = Vec::with_capacity(obs.len());
        for ((o, i), &seed) in obs.iter().zip(instructions).zip(seeds) {
            let one = self.predict(std::slice::from_ref(o), &[i], &PredictOptions { seed, ..*opts })?;
            out.extend(one);
        }
        Ok(out)
    }
}

/// Checks that a batch has as many instructions and seeds as observations.
pub(crate) fn check_rows(obs: usize, instructions: usize, seeds: usize) -> Result<()> {
    if obs != instructions || obs != seeds {
        return Err(crate::error::Error::InvalidArgument(format!(
            "{obs} observations, {instructions} instructions and {seeds} seeds: they must match"
        )));
    }
    Ok(())
}
