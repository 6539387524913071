//! Low-rank adapters (LoRA, Hu et al. 2022) on the transformer's linear layers, for the `seq-lora`
//! continual-learning baseline.
//!
//! An adapted layer computes `W x + b + (alpha / r) B A x` with `A` `[r, in]` (normal, std `1/sqrt(in)`)
//! and `B` `[out, r]` (zeros), so a freshly attached adapter leaves the model unchanged. Only `A` and
//! `B` train; [`super::CandleWam::merge_lora`] folds `(alpha / r) B A` into `W` and drops the adapters,
//! so a checkpoint never holds them and the next stage starts a fresh adapter on the merged weights.

use candle_core::{DType, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rng::gaussian;

/// Adapter hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoraConfig {
    /// Rank `r` (capped at each layer's smaller dimension).
    pub rank: usize,
    /// Scale numerator: the update is `(alpha / r) B A`.
    pub alpha: f64,
    /// Seed of the `A` initialisation.
    pub seed: u64,
}

impl Default for LoraConfig {
    fn default() -> Self {
        LoraConfig { rank: 8, alpha: 16.0, seed: 0 }
    }
}

impl LoraConfig {
    /// Checks rank >= 1 and a finite positive alpha.
    pub fn validate(&self) -> Result<()> {
        if self.rank == 0 || !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "LoRA needs rank >= 1 and alpha > 0 (got rank {}, alpha {})",
                self.rank, self.alpha
            )));
        }
        Ok(())
    }
}

/// The adapter of one layer.
#[derive(Clone, Debug)]
pub struct LoraAdapter {
    /// Down projection `[r, in]`.
    pub a: Var,
    /// Up projection `[out, r]`.
    pub b: Var,
    /// `alpha / r`.
    pub scale: f64,
}

impl LoraAdapter {
    /// A fresh adapter of a `[out, in]` layer; `index` decorrelates the layers' initialisations.
    pub fn new(
        cfg: &LoraConfig,
        out: usize,
        inp: usize,
        index: u64,
        dev: &candle_core::Device,
    ) -> Result<Self> {
        let r = cfg.rank.min(out).min(inp).max(1);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (index.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
        let a = gaussian(&mut rng, r * inp, (1.0 / (inp as f64).sqrt()) as f32);
        let a = Var::from_tensor(&Tensor::from_vec(a, (r, inp), dev)?)?;
        let b = Var::from_tensor(&Tensor::zeros((out, r), DType::F32, dev)?)?;
        Ok(LoraAdapter { a, b, scale: cfg.alpha / r as f64 })
    }

    /// `scale * x A^T B^T` for `x` `[..., in]`.
    pub fn delta(&self, x: &Tensor) -> Result<Tensor> {
        let down = x.broadcast_matmul(&self.a.as_tensor().t()?)?;
        Ok((down.broadcast_matmul(&self.b.as_tensor().t()?)? * self.scale)?)
    }

    /// The weight update `scale * B A` `[out, in]`.
    pub fn weight_delta(&self) -> Result<Tensor> {
        Ok((self.b.as_tensor().matmul(self.a.as_tensor())? * self.scale)?)
    }
}
