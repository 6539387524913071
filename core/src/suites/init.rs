//! Seeded init states: 50 fixed `train` states per task (demonstrations) and a disjoint `test`
//! generator (evaluation).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::Suite;
use crate::error::{Error, Result};
use crate::rng::splitmix64;
use crate::sim::kinematics::READY_JOINTS;

/// Number of fixed train init states per task (as LIBERO's `.pruned_init` files).
pub const TRAIN_INITS: usize = 50;

/// Which init-state family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// The 50 fixed states used for demonstrations.
    Train,
    /// A disjoint generator for evaluation.
    Test,
}

/// Identifies one init state; the scene is a pure function of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct InitState {
    /// Suite.
    pub suite: Suite,
    /// Task id.
    pub task: usize,
    /// Split.
    pub split: Split,
    /// Index within the split.
    pub index: usize,
    /// The seed all random choices of the scene derive from.
    pub seed: u64,
}

impl InitState {
    /// The init state `index` of (suite, task, split). Train indices must be < [`TRAIN_INITS`].
    pub fn new(suite: Suite, task: usize, split: Split, index: usize) -> Result<InitState> {
        if split == Split::Train && index >= TRAIN_INITS {
            return Err(Error::InitOutOfRange { index, count: TRAIN_INITS });
        }
        let suite_tag = suite as u64 + 1;
        // Train and test seeds come from disjoint streams (the split tag is mixed in first).
        let split_tag: u64 = match split {
            Split::Train => 0x5452_4149_4E00_0000,
            Split::Test => 0x5445_5354_0000_0000,
        };
        let seed = splitmix64(splitmix64(split_tag ^ suite_tag) ^ ((task as u64) << 32 | index as u64));
        Ok(InitState { suite, task, split, index, seed })
    }

    /// A fresh generator for this state's random choices.
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed)
    }
}

/// A uniform sample in [-s, s].
pub(crate) fn jitter(rng: &mut ChaCha8Rng, s: f32) -> f32 {
    if s <= 0.0 { 0.0 } else { rng.random_range(-s..=s) }
}

/// The ready posture with each joint perturbed by up to ±`noise` radians.
pub(crate) fn perturbed_ready(rng: &mut ChaCha8Rng, noise: f32) -> [f32; 7] {
    let mut q = READY_JOINTS;
    for v in &mut q {
        *v += jitter(rng, noise);
    }
    q
}
