//! Hyper-parameters of the default candle WAM ([`WamConfig`]) and its presets, and the optimiser
//! settings of its trainer ([`TrainConfig`]).
//!
//! | preset  | use              | image | latents   | patch | d   | layers | heads | params   |
//! |---------|------------------|-------|-----------|-------|-----|--------|-------|----------|
//! | `tiny`  | unit tests       | 32    | 8x8x8     | 2     | 32  | 2      | 2     | ~0.04 M  |
//! | `small` | CPU default      | 64    | 16x8x8    | 2     | 128 | 6      | 4     | ~1.9 M   |
//! | `base`  | GPU (`cuda`)     | 64    | 16x8x8    | 1     | 384 | 12     | 6     | ~32 M    |
//!
//! The tokenizer and text-encoder configurations are part of the WAM's so that one JSON file
//! describes everything a checkpoint needs.

use serde::{Deserialize, Serialize};

use super::text::TextEncoderConfig;
use super::tokenizer::TokenizerConfig;
use super::{ACTION_DIM, CHUNK, PROPRIO_DIM};
use crate::error::{Error, Result};

/// Weights of the parts of the flow-matching loss (each part's mean squared error is multiplied by
/// its weight; the sum is divided by the sum of weights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    /// Action chunk.
    pub action: f32,
    /// Future latents of both cameras.
    pub latent: f32,
    /// Future proprio.
    pub proprio: f32,
    /// Value.
    pub value: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights { action: 1.0, latent: 1.0, proprio: 0.5, value: 0.5 }
    }
}

/// What the future-latent part of the flow target is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FutureTarget {
    /// The future latents themselves (checkpoints written before residual targets read back so).
    #[default]
    Absolute,
    /// `(future - current) / scale`: zero is the copy-the-present answer, and `scale` brings the
    /// change of a chunk to about unit size.
    Residual {
        /// Divisor of the latent change.
        scale: f32,
    },
}

/// How the trainer draws flow times `t` (0 = noise, 1 = data).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeSampling {
    /// `t ~ U(0, 1)` (checkpoints written before this setting read back so).
    #[default]
    Uniform,
    /// `1 - t ~ Beta(alpha, 1)`: density `alpha (1 - t)^(alpha - 1)`, more weight on the noisy end
    /// for `alpha > 1` (pi0 draws its time from Beta(1.5, 1) the same way).
    NoisyBeta {
        /// Shape parameter (> 0; 1 is uniform).
        alpha: f32,
    },
}

impl TimeSampling {
    /// Maps a uniform draw `u` in [0, 1) to a flow time in [0, 1).
    pub fn time(&self, u: f32) -> f32 {
        match *self {
            TimeSampling::Uniform => u,
            TimeSampling::NoisyBeta { alpha } => {
                // Inverse CDF of Beta(alpha, 1) is u^(1/alpha); 1 - u is uniform on (0, 1].
                let t = 1.0 - (1.0 - u).powf(1.0 / alpha);
                t.clamp(0.0, 1.0 - f32::EPSILON)
            }
        }
    }
}

/// Hyper-parameters of [`super::CandleWam`] (stored in checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WamConfig {
    /// Preset name this config started from (informative).
    pub preset: String,
    /// Transformer width.
    pub d_model: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads (divides `d_model`).
    pub heads: usize,
    /// MLP hidden width as a multiple of `d_model`.
    pub mlp_ratio: usize,
    /// Action-chunk length H (must be [`CHUNK`]).
    pub chunk: usize,
    /// Side of the square latent patch that becomes one token (divides the latent side).
    pub patch: usize,
    /// Size of the sinusoidal flow-time embedding (even).
    pub time_freq_dim: usize,
    /// Default number of flow-integration steps at inference.
    pub flow_steps: usize,
    /// Loss weights.
    pub loss_weights: LossWeights,
    /// What the future-latent target is.
    #[serde(default)]
    pub future_target: FutureTarget,
    /// How training draws flow times.
    #[serde(default)]
    pub time_sampling: TimeSampling,
    /// Adds a fixed 2-D sin-cos embedding of each latent cell, the same for a cell's current
    /// (condition) and future (target) tokens, to the learned position embedding.
    #[serde(default)]
    pub shared_pos_2d: bool,
    /// The frozen image tokenizer.
    pub tokenizer: TokenizerConfig,
    /// The frozen instruction encoder.
    pub text: TextEncoderConfig,
    /// Seed of the transformer's initial weights.
    pub seed: u64,
    /// The inference settings this model is meant to run with (its card's): evaluation, continual
    /// learning, the xArm bridge and the browser page use them unless told otherwise. A checkpoint
    /// written before this field existed reads [`InferenceDefaults::default`].
    #[serde(default)]
    pub inference: InferenceDefaults,
    /// The tasks the model has been trained on so far (every stage's, in order; empty: unknown, a
    /// checkpoint written before this field existed). `regen eval` evaluates these by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trained_tasks: Vec<usize>,
}

/// Inference settings that travel with a model (`WamConfig::inference`). The flow-step count is
/// [`WamConfig::flow_steps`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferenceDefaults {
    /// Actions of each predicted chunk executed before the model is queried again (1 ..= 16).
    pub exec_horizon: usize,
    /// Scale of the initial flow noise (0 = the mean prediction, 1 = as trained).
    pub temperature: f32,
}

impl Default for InferenceDefaults {
    /// Execute half a chunk, no noise: the settings every shipped base model was measured best with
    /// (`models/MODEL_CARD.md`: object / goal / spatial 95 / 88 / 82% at T 0 and horizon 8, against
    /// 80 / 68 / 76% at T 1).
    fn default() -> Self {
        InferenceDefaults { exec_horizon: CHUNK / 2, temperature: 0.0 }
    }
}

impl InferenceDefaults {
    /// Checks the horizon (1 ..= 16) and the temperature (finite, >= 0).
    pub fn validate(&self) -> Result<()> {
        if self.exec_horizon == 0 || self.exec_horizon > CHUNK {
            return Err(Error::InvalidArgument(format!(
                "the execution horizon {} must be in 1..={CHUNK}",
                self.exec_horizon
            )));
        }
        if !(self.temperature.is_finite() && self.temperature >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the temperature {} must be finite and non-negative",
                self.temperature
            )));
        }
        Ok(())
    }
}

/// A residual scale that brings a 16-step latent change of the `small` tokenizer to about unit
/// size (its RMS is about 0.6 on the object demonstrations). The presets predict absolute latents:
/// in the one-task ablation of `docs/wam-recipe.md` the residual target imagined 1.4 dB worse.
#[cfg(test)]
pub(crate) const RESIDUAL_SCALE: f32 = 0.5;

impl Default for WamConfig {
    fn default() -> Self {
        WamConfig::small()
    }
}

impl WamConfig {
    /// Unit tests: 32x32 images, a 2-block width-32 transformer that trains in seconds.
    pub fn tiny() -> WamConfig {
        WamConfig {
            preset: "tiny".into(),
            d_model: 32,
            layers: 2,
            heads: 2,
            mlp_ratio: 2,
            chunk: CHUNK,
            patch: 2,
            time_freq_dim: 32,
            flow_steps: 5,
            loss_weights: LossWeights::default(),
            future_target: FutureTarget::Absolute,
            time_sampling: TimeSampling::Uniform,
            shared_pos_2d: true,
            tokenizer: TokenizerConfig::tiny(),
            text: TextEncoderConfig { dim: 64, ..TextEncoderConfig::default() },
            seed: 0,
            inference: InferenceDefaults::default(),
            trained_tasks: Vec::new(),
        }
    }

    /// CPU default: 64x64 images, 6 blocks of width 128 (about 1.9 M parameters).
    pub fn small() -> WamConfig {
        WamConfig {
            preset: "small".into(),
            d_model: 128,
            layers: 6,
            heads: 4,
            mlp_ratio: 4,
            chunk: CHUNK,
            patch: 2,
            time_freq_dim: 64,
            flow_steps: 5,
            loss_weights: LossWeights::default(),
            future_target: FutureTarget::Absolute,
            time_sampling: TimeSampling::Uniform,
            shared_pos_2d: true,
            tokenizer: TokenizerConfig::small(),
            text: TextEncoderConfig::default(),
            seed: 0,
            inference: InferenceDefaults::default(),
            trained_tasks: Vec::new(),
        }
    }

    /// GPU: the `small` tokenizer with one token per latent cell, 12 blocks of width 384 (~32 M
    /// parameters).
    pub fn base() -> WamConfig {
        WamConfig {
            preset: "base".into(),
            d_model: 384,
            layers: 12,
            heads: 6,
            patch: 1,
            time_freq_dim: 128,
            ..WamConfig::small()
        }
    }

    /// A preset by name (`tiny`, `small`, `base`).
    pub fn preset(name: &str) -> Result<WamConfig> {
        match name {
            "tiny" => Ok(WamConfig::tiny()),
            "small" => Ok(WamConfig::small()),
            "base" => Ok(WamConfig::base()),
            _ => Err(Error::InvalidArgument(format!(
                "unknown WAM preset `{name}` (expected tiny, small, base)"
            ))),
        }
    }

    /// Image side the model expects.
    pub fn resolution(&self) -> usize {
        self.tokenizer.res
    }

    /// Side of the latent grid.
    pub fn latent_side(&self) -> usize {
        self.tokenizer.latent_res()
    }

    /// Latent tokens per camera.
    pub fn tokens_per_camera(&self) -> usize {
        let g = self.latent_side() / self.patch.max(1);
        g * g
    }

    /// Features per latent token (`C * patch^2`).
    pub fn token_dim(&self) -> usize {
        self.tokenizer.latent_channels * self.patch * self.patch
    }

    /// Layout of the flat target vector.
    pub fn layout(&self) -> TargetLayout {
        TargetLayout { chunk: self.chunk, tokens: self.tokens_per_camera(), token_dim: self.token_dim() }
    }

    /// Sequence length of the transformer (condition + target tokens).
    pub fn sequence_len(&self) -> usize {
        let n = self.tokens_per_camera();
        (2 * n + 2) + (self.chunk + 2 * n + 2)
    }

    /// Floating-point operations (2 per multiply-add) of the transformer's matrix products for one
    /// sample and one forward pass: every linear layer and both attention products. Element-wise work
    /// is not counted (it is a few percent). A training step costs 3x this per sample (the backward
    /// pass computes two products per forward product).
    pub fn forward_flops(&self) -> f64 {
        let (d, s, m) =
            (self.d_model as f64, self.sequence_len() as f64, (self.d_model * self.mlp_ratio) as f64);
        let n = self.tokens_per_camera() as f64;
        let td = self.token_dim() as f64;
        let per_block = s * (d * 3.0 * d + d * d + 2.0 * d * m) + 2.0 * s * s * d;
        let time = (self.time_freq_dim as f64) * d + d * d;
        let cond = self.text.dim as f64 * d + d * (6 * self.layers + 2) as f64 * d;
        let embed = 2.0 * n * td * d * 2.0 + 2.0 * PROPRIO_DIM as f64 * d + self.chunk as f64 * 7.0 * d + d;
        let heads = self.chunk as f64 * d * 7.0 + 2.0 * n * d * td + d * PROPRIO_DIM as f64 + d;
        2.0 * (self.layers as f64 * per_block + time + cond + embed + heads)
    }

    /// Per-entry weights of the flat target vector such that `sum(w * err^2)` over a batch of `b`
    /// equals the weighted mean of the per-part mean squared errors.
    pub fn loss_entry_weights(&self, b: usize) -> Vec<f32> {
        let l = self.layout();
        let w = &self.loss_weights;
        let total = (w.action + w.latent + w.proprio + w.value).max(f32::MIN_POSITIVE) * b.max(1) as f32;
        let mut out = Vec::with_capacity(l.len());
        for (len, wt) in
            [(l.action_len(), w.action), (l.latent_len(), w.latent), (PROPRIO_DIM, w.proprio), (1, w.value)]
        {
            out.extend(std::iter::repeat_n(wt / (len as f32 * total), len));
        }
        out
    }

    /// Checks the configuration; [`Error::InvalidArgument`] names the first problem.
    pub fn validate(&self) -> Result<()> {
        self.tokenizer.validate()?;
        let bad = |m: String| Err(Error::InvalidArgument(format!("WAM config: {m}")));
        if self.d_model == 0 || self.heads == 0 || !self.d_model.is_multiple_of(self.heads) {
            return bad(format!(
                "d_model {} must be a positive multiple of heads {}",
                self.d_model, self.heads
            ));
        }
        if self.layers == 0 || self.mlp_ratio == 0 {
            return bad("layers and mlp_ratio must be positive".into());
        }
        if self.chunk != CHUNK {
            return bad(format!("chunk must be {CHUNK}, got {}", self.chunk));
        }
        if self.patch == 0 || !self.latent_side().is_multiple_of(self.patch) {
            return bad(format!("patch {} must divide the latent side {}", self.patch, self.latent_side()));
        }
        if self.time_freq_dim < 2 || !self.time_freq_dim.is_multiple_of(2) {
            return bad(format!("time_freq_dim {} must be even and >= 2", self.time_freq_dim));
        }
        if self.flow_steps == 0 || self.text.dim == 0 {
            return bad("flow_steps and text.dim must be positive".into());
        }
        if let Err(e) = self.inference.validate() {
            return bad(format!("inference: {e}"));
        }
        let w = &self.loss_weights;
        let ws = [w.action, w.latent, w.proprio, w.value];
        if ws.iter().any(|x| !x.is_finite() || *x < 0.0) || ws.iter().sum::<f32>() <= 0.0 {
            return bad("loss weights must be finite, non-negative and not all zero".into());
        }
        if let FutureTarget::Residual { scale } = self.future_target
            && !(scale.is_finite() && scale > 0.0)
        {
            return bad(format!("the residual scale {scale} must be positive"));
        }
        if let TimeSampling::NoisyBeta { alpha } = self.time_sampling
            && !(alpha.is_finite() && alpha > 0.0)
        {
            return bad(format!("the flow-time alpha {alpha} must be positive"));
        }
        Ok(())
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Parses and validates JSON written by [`Self::to_json`].
    pub fn from_json(text: &str) -> Result<WamConfig> {
        let cfg: WamConfig = serde_json::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Optimiser settings of [`super::Trainer`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps (from `lr / warmup_steps` to `lr`).
    pub warmup_steps: usize,
    /// Total steps of the schedule (cosine decay from the end of warm-up to here).
    pub total_steps: usize,
    /// Final learning rate as a fraction of `lr`.
    pub min_lr_ratio: f64,
    /// Maximum global gradient L2 norm (0 disables clipping).
    pub grad_clip: f64,
    /// EMA of the weights, kept by the trainer when set (run configs written before it read back
    /// without one).
    #[serde(default)]
    pub ema: Option<super::ema::EmaConfig>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            lr: 3e-4,
            weight_decay: 1e-4,
            warmup_steps: 200,
            total_steps: 10_000,
            min_lr_ratio: 0.1,
            grad_clip: 1.0,
            ema: Some(super::ema::EmaConfig::default()),
        }
    }
}

impl TrainConfig {
    /// Learning rate at step `step` (0-based): linear warm-up, then cosine decay to `min_lr_ratio * lr`
    /// at `total_steps`, constant afterwards.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1);
        let p = ((step - self.warmup_steps) as f64 / span as f64).min(1.0);
        let cos = 0.5 * (1.0 + (std::f64::consts::PI * p).cos());
        self.lr * (self.min_lr_ratio + (1.0 - self.min_lr_ratio) * cos)
    }
}

/// Offsets of the parts of the flat target vector `[actions | latents (agentview, wrist) | proprio |
/// value]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetLayout {
    /// Action-chunk length.
    pub chunk: usize,
    /// Latent tokens per camera.
    pub tokens: usize,
    /// Features per latent token.
    pub token_dim: usize,
}

impl TargetLayout {
    /// Number of action entries (`chunk * 7`).
    pub fn action_len(&self) -> usize {
        self.chunk * ACTION_DIM
    }
    /// Number of latent entries (both cameras).
    pub fn latent_len(&self) -> usize {
        2 * self.tokens * self.token_dim
    }
    /// Offset of the future proprio.
    pub fn proprio_offset(&self) -> usize {
        self.action_len() + self.latent_len()
    }
    /// Offset of the value entry.
    pub fn value_offset(&self) -> usize {
        self.proprio_offset() + PROPRIO_DIM
    }
    /// Length `F` of the flat target vector.
    pub fn len(&self) -> usize {
        self.value_offset() + 1
    }
    /// Always false (a layout holds at least the proprio and the value).
    pub fn is_empty(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flow_times_follow_their_distribution() {
        let grid: Vec<f32> = (0..10_000).map(|i| (i as f32 + 0.5) / 10_000.0).collect();
        let mean =
            |s: TimeSampling| grid.iter().map(|&u| f64::from(s.time(u))).sum::<f64>() / grid.len() as f64;
        assert_eq!(TimeSampling::Uniform.time(0.25), 0.25);
        // 1 - t ~ Beta(a, 1) has mean a / (a + 1), so E[t] = 1 / (a + 1): 0.4 for a = 1.5.
        let beta = TimeSampling::NoisyBeta { alpha: 1.5 };
        assert!((mean(beta) - 0.4).abs() < 1e-3, "{}", mean(beta));
        assert!(grid.iter().all(|&u| (0.0..1.0).contains(&beta.time(u))));
        assert!((mean(TimeSampling::NoisyBeta { alpha: 1.0 }) - 0.5).abs() < 1e-3);
        let mut cfg = WamConfig::tiny();
        cfg.time_sampling = TimeSampling::NoisyBeta { alpha: 0.0 };
        assert!(cfg.validate().is_err());
        cfg.time_sampling = TimeSampling::Uniform;
        cfg.future_target = FutureTarget::Residual { scale: -1.0 };
        assert!(cfg.validate().is_err());
    }

    #[test]
    fn presets_validate_and_round_trip() {
        for name in ["tiny", "small", "base"] {
            let cfg = WamConfig::preset(name).unwrap();
            cfg.validate().unwrap();
            assert_eq!(WamConfig::from_json(&cfg.to_json().unwrap()).unwrap(), cfg);
        }
        assert!(WamConfig::preset("huge").is_err());
        let t = WamConfig::tiny();
        assert_eq!((t.resolution(), t.latent_side(), t.tokens_per_camera(), t.token_dim()), (32, 8, 16, 32));
        assert_eq!(t.sequence_len(), 34 + 16 + 34);
        let w = t.loss_entry_weights(4);
        assert_eq!(w.len(), t.layout().len());
        assert!((w.iter().sum::<f32>() * 4.0 - 1.0).abs() < 1e-4);
        let mut bad = t.clone();
        bad.heads = 3;
        assert!(bad.validate().is_err());
        bad = t.clone();
        bad.patch = 3;
        assert!(bad.validate().is_err());
        bad = t;
        bad.chunk = 8;
        assert!(bad.validate().is_err());
    }
}
