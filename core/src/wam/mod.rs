//! World Action Models (DESIGN.md §5): the [`WorldActionModel`] trait that ReGen, evaluation and the
//! continual-learning strategies use, and the default compact candle model.
//!
//! The trait speaks plain Rust types ([`Observation`], instructions as text) so that any model — the
//! default candle WAM, a larger port, a remote server — can stand behind it.

pub mod augment;
pub mod checkpoint;
pub mod config;
pub mod dit;
pub mod model;
pub mod ops;
pub mod optim;
pub mod samples;
pub mod scenes;
#[cfg(test)]
mod tests_measure;
#[cfg(test)]
mod tests_model;
#[cfg(test)]
mod tests_tokenizer;
pub mod text;
pub mod tokenizer;
pub mod value;

pub use checkpoint::CheckpointConfig;
pub use config::{LossWeights, TrainConfig, WamConfig};
pub use model::{CandleWam, Trainer};
pub use samples::{Batch, BatchSampler, SampleSet};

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
pub trait WorldActionModel {
    /// Square image side the model expects.
    fn resolution(&self) -> u32;

    /// Batched prediction: one [`Prediction`] per (observation, instruction) pair.
    fn predict(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
    ) -> Result<Vec<Prediction>>;
}
