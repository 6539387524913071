//! The default World Action Model: a frozen tokenizer and text encoder around the flow-matching
//! transformer ([`super::dit`]), its rectified-flow loss and its sampler.
//!
//! Rectified flow: with data `x1` (the flat target vector), noise `x0 ~ N(0, I)` and `t ~ U(0, 1)`,
//! `x_t = t x1 + (1 - t) x0`; the transformer regresses the velocity `x1 - x0` (weighted MSE,
//! [`super::config::LossWeights`]). Sampling integrates `dx/dt = v(x, t)` from `t = 0` (noise scaled by
//! the temperature) to `t = 1` with Euler steps. The value is trained as `2 v - 1` so that every target
//! lives in [-1, 1].

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{FutureTarget, TrainConfig, WamConfig};
use super::dit::{Condition, Dit, patchify, unpatchify};
use super::ema::Ema;
use super::fused::sum_squares;
use super::lora::{LoraAdapter, LoraConfig};
use super::ops::seeded_var_builder;
use super::optim::{AdamW, AdamWParams};
use super::samples::{Batch, SampleSet};
use super::text::TextEncoder;
use super::tokenizer::{ImageTokenizer, images_to_tensor, tensor_to_images};
use super::{ACTION_DIM, ActionChunk, PROPRIO_DIM, Policy, PredictOptions, Prediction, WorldActionModel};
use crate::data::{Episode, NormStats, Observation};
use crate::error::{Error, Result};
use crate::rng::gaussian;

/// The default candle WAM (see the module docs). Not `Clone`: its variables are shared handles, so use
/// [`CandleWam::deep_clone`] for an independent copy.
pub struct CandleWam {
    config: WamConfig,
    device: Device,
    varmap: VarMap,
    dit: Dit,
    tokenizer: ImageTokenizer,
    tokenizer_tensors: HashMap<String, Tensor>,
    text: TextEncoder,
    stats: NormStats,
}

impl std::fmt::Debug for CandleWam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CandleWam")
            .field("config", &self.config)
            .field("device", &self.device)
            .finish_non_exhaustive()
    }
}

fn lock_err() -> Error {
    Error::Model("variable map lock poisoned".into())
}

impl CandleWam {
    /// A fresh transformer (weights seeded by `config.seed`) around a trained tokenizer (`tokenizer`
    /// holds its variables, e.g. from [`super::tokenizer::train_tokenizer`]; they are copied and
    /// frozen), with the dataset's normalisation `stats`, on `device`.
    pub fn new(
        config: WamConfig,
        tokenizer: &VarMap,
        stats: NormStats,
        device: &Device,
    ) -> Result<CandleWam> {
        let data = tokenizer.data().lock().map_err(|_| lock_err())?;
        let tensors = data
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?.detach())))
            .collect::<Result<HashMap<_, _>>>()?;
        drop(data);
        CandleWam::from_parts(config, tensors, stats, None, device)
    }

    /// A fresh transformer around a trained tokenizer given as tensors (see
    /// [`super::checkpoint::tokenizer_from_bytes`]).
    pub fn with_tokenizer_tensors(
        config: WamConfig,
        tokenizer: HashMap<String, Tensor>,
        stats: NormStats,
        device: &Device,
    ) -> Result<CandleWam> {
        CandleWam::from_parts(config, tokenizer, stats, None, device)
    }

    /// Builds the model from its parts; `dit` (when given) replaces the fresh transformer weights and
    /// must hold every one of them with the right shape.
    pub(crate) fn from_parts(
        config: WamConfig,
        tokenizer_tensors: HashMap<String, Tensor>,
        stats: NormStats,
        dit: Option<&HashMap<String, Tensor>>,
        device: &Device,
    ) -> Result<CandleWam> {
        config.validate()?;
        stats.validate()?;
        let tokenizer_tensors = tokenizer_tensors
            .into_iter()
            .map(|(k, t)| Ok((k, t.to_device(device)?.to_dtype(DType::F32)?)))
            .collect::<Result<HashMap<_, _>>>()?;
        let vb = VarBuilder::from_tensors(tokenizer_tensors.clone(), DType::F32, device);
        let tokenizer = ImageTokenizer::new(config.tokenizer.clone(), vb)
            .map_err(|e| Error::Model(format!("tokenizer weights do not match the config: {e}")))?
            .frozen();
        let varmap = VarMap::new();
        let model = Dit::new(&config, seeded_var_builder(&varmap, config.seed, DType::F32, device))?;
        if let Some(weights) = dit {
            let data = varmap.data().lock().map_err(|_| lock_err())?;
            for (name, var) in data.iter() {
                let t =
                    weights.get(name).ok_or_else(|| Error::Model(format!("missing tensor `dit.{name}`")))?;
                if t.dims() != var.dims() {
                    return Err(Error::Model(format!(
                        "tensor `dit.{name}` has shape {:?}, the config needs {:?}",
                        t.dims(),
                        var.dims()
                    )));
                }
                var.set(&t.to_device(device)?.to_dtype(DType::F32)?)?;
            }
        }
        let text = TextEncoder::new(config.text.clone())?;
        Ok(CandleWam {
            config,
            device: device.clone(),
            varmap,
            dit: model,
            tokenizer,
            tokenizer_tensors,
            text,
            stats,
        })
    }

    /// An independent copy (weights copied, not shared), e.g. to keep the previous stage's model while
    /// training the next one.
    pub fn deep_clone(&self) -> Result<CandleWam> {
        let data = self.varmap.data().lock().map_err(|_| lock_err())?;
        let dit = data
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?.detach())))
            .collect::<Result<HashMap<_, _>>>()?;
        drop(data);
        let tok = self.tokenizer_tensors.clone();
        CandleWam::from_parts(self.config.clone(), tok, self.stats.clone(), Some(&dit), &self.device)
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &WamConfig {
        &self.config
    }

    /// Records that the model has now been trained on `tasks` as well (appended in order, without
    /// repeats; saved with the checkpoint as [`WamConfig::trained_tasks`]).
    pub fn add_trained_tasks(&mut self, tasks: &[usize]) {
        for &t in tasks {
            if !self.config.trained_tasks.contains(&t) {
                self.config.trained_tasks.push(t);
            }
        }
    }

    /// Sets the inference settings saved with the model ([`WamConfig::inference`]).
    pub fn set_inference(&mut self, inference: super::config::InferenceDefaults) -> Result<()> {
        inference.validate()?;
        self.config.inference = inference;
        Ok(())
    }

    /// Normalisation statistics of actions and proprio.
    pub fn stats(&self) -> &NormStats {
        &self.stats
    }

    /// The device the model runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The frozen image tokenizer.
    pub fn tokenizer(&self) -> &ImageTokenizer {
        &self.tokenizer
    }

    /// The frozen tokenizer's weights by name.
    pub fn tokenizer_tensors(&self) -> &HashMap<String, Tensor> {
        &self.tokenizer_tensors
    }

    /// The frozen instruction encoder.
    pub fn text_encoder(&self) -> &TextEncoder {
        &self.text
    }

    /// The transformer's variables (everything that trains).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// The trainable variables (the transformer; the tokenizer is frozen), sorted by name.
    pub fn trainable_vars(&self) -> Result<Vec<Var>> {
        Ok(self.named_trainable_vars()?.into_iter().map(|(_, v)| v).collect())
    }

    /// The trainable variables with their names, sorted by name.
    pub fn named_trainable_vars(&self) -> Result<Vec<(String, Var)>> {
        let data = self.varmap.data().lock().map_err(|_| lock_err())?;
        let mut named: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(named)
    }

    /// Attaches fresh low-rank adapters to every linear layer of the transformer (replacing any
    /// attached before) and returns their variables (`lora.<layer>.a` / `.b`, sorted) — train only
    /// these for the `seq-lora` baseline, then [`Self::merge_lora`].
    pub fn attach_lora(&mut self, cfg: &LoraConfig) -> Result<Vec<(String, Var)>> {
        cfg.validate()?;
        let device = self.device.clone();
        let mut vars = Vec::new();
        for (i, lin) in self.dit.linears_mut().into_iter().enumerate() {
            let (out, inp) = lin.dims()?;
            let adapter = LoraAdapter::new(cfg, out, inp, i as u64, &device)?;
            vars.push((format!("lora.{}.a", lin.name), adapter.a.clone()));
            vars.push((format!("lora.{}.b", lin.name), adapter.b.clone()));
            lin.lora = Some(adapter);
        }
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(vars)
    }

    /// Folds every attached adapter into its layer's weight (`W += scale B A`) and drops the adapters;
    /// returns how many were merged. The model computes the same function before and after.
    pub fn merge_lora(&mut self) -> Result<usize> {
        let data = self.varmap.data().lock().map_err(|_| lock_err())?;
        let mut merged = 0;
        for lin in self.dit.linears_mut() {
            let Some(adapter) = lin.lora.take() else { continue };
            let name = format!("{}.weight", lin.name);
            let var = data.get(&name).ok_or_else(|| Error::Model(format!("no variable `{name}`")))?;
            var.set(&(var.as_tensor() + adapter.weight_delta()?)?)?;
            merged += 1;
        }
        Ok(merged)
    }

    /// Mean final-layer features of the action tokens, one `d_model` vector per observation: the
    /// transformer's representation of the action it is about to denoise, taken at flow time 0 from
    /// noise seeded by `seed` (row `i` from `seed + i`), so two models compare on the same input.
    pub fn action_features(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        seed: u64,
    ) -> Result<Vec<Vec<f32>>> {
        super::check_rows(obs.len(), instructions.len(), obs.len())?;
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let b = obs.len();
        let cond = self.condition(obs, instructions)?;
        let f = self.dit.layout().len();
        let noise: Vec<f32> = (0..b as u64)
            .flat_map(|i| gaussian(&mut ChaCha8Rng::seed_from_u64(seed.wrapping_add(i)), f, 1.0))
            .collect();
        let x = Tensor::from_vec(noise, (b, f), &self.device)?;
        let t = Tensor::zeros(b, DType::F32, &self.device)?;
        Ok(self.dit.action_features(&cond, &x, &t)?.mean(1)?.to_vec2::<f32>()?)
    }

    /// The transformer's condition for a batch of observations and instructions.
    fn condition(&self, obs: &[Observation], instructions: &[&str]) -> Result<Condition> {
        let b = obs.len();
        let images: Vec<_> = obs.iter().flat_map(|o| [o.agentview.clone(), o.wrist.clone()]).collect();
        let proprio: Vec<f32> = obs.iter().flat_map(|o| self.stats.normalize_proprio(&o.proprio)).collect();
        self.condition_of_tensors(
            &images_to_tensor(&images, &self.device)?,
            Tensor::from_vec(proprio, (b, PROPRIO_DIM), &self.device)?,
            self.text.encode_batch(instructions, &self.device)?,
        )
    }

    /// The transformer's condition from tensors: `images` `[2B, 3, R, R]` in [0, 1] (agentview,
    /// wrist per row) are encoded by the tokenizer; `proprio` `[B, 9]` is already normalised and
    /// `text` `[B, text_dim]` holds the frozen instruction features.
    pub fn condition_of_tensors(&self, images: &Tensor, proprio: Tensor, text: Tensor) -> Result<Condition> {
        let b = proprio.dims2()?.0;
        let r = self.config.resolution();
        if images.dims() != [2 * b, 3, r, r] || text.dims2()?.0 != b {
            return Err(Error::InvalidArgument(format!(
                "condition tensors: images {:?}, text {:?} for {b} proprio rows (want images [{}, 3, {r}, {r}])",
                images.dims(),
                text.dims(),
                2 * b
            )));
        }
        let z = self.tokenizer.encode(images)?;
        let (_, c, l, _) = z.dims4()?;
        Ok(Condition { latents: self.tokens(&z.reshape((b, 2, c, l, l))?)?, proprio, text })
    }

    /// Number of trainable parameters.
    pub fn num_params(&self) -> Result<usize> {
        Ok(self.trainable_vars()?.iter().map(|v| v.elem_count()).sum())
    }

    /// Precomputes the training samples of `episodes` with this model's frozen encoders and stats.
    pub fn sample_set(&self, episodes: &[&Episode]) -> Result<SampleSet> {
        SampleSet::build(episodes, &self.stats, &self.tokenizer, &self.text, &self.device)
    }

    /// Latents `[B, 2, C, L, L]` to tokens `[B, 2n, C p p]`.
    fn tokens(&self, latents: &Tensor) -> Result<Tensor> {
        let (b, two, c, l, _) = latents.dims5()?;
        let tok = patchify(&latents.reshape((b * two, c, l, l))?, self.config.patch)?;
        Ok(tok.reshape((b, two * self.config.tokens_per_camera(), self.config.token_dim()))?)
    }

    /// The flat target vectors `[B, F]` of a batch (future latents as [`FutureTarget`] says).
    fn targets(&self, batch: &Batch) -> Result<Tensor> {
        let future = self.tokens(&batch.future_latents)?;
        let future = match self.config.future_target {
            FutureTarget::Absolute => future,
            FutureTarget::Residual { scale } => {
                ((future - self.tokens(&batch.latents)?)? * (1.0 / f64::from(scale)))?
            }
        };
        let parts = [
            batch.actions.flatten_from(1)?,
            future.flatten_from(1)?,
            batch.future_proprio.clone(),
            batch.value.affine(2.0, -1.0)?,
        ];
        Ok(Tensor::cat(&parts, 1)?)
    }

    /// The inputs of the rectified-flow loss of a batch: condition, targets, noise and times (noise
    /// and times seeded by `batch.seed`, times drawn as [`WamConfig::time_sampling`] says).
    pub fn flow_batch(&self, batch: &Batch) -> Result<FlowBatch> {
        let x1 = self.targets(batch)?;
        let (b, f) = x1.dims2()?;
        let mut rng = ChaCha8Rng::seed_from_u64(batch.seed);
        let x0 = Tensor::from_vec(gaussian(&mut rng, b * f, 1.0), (b, f), &self.device)?;
        let sampling = self.config.time_sampling;
        let t: Vec<f32> = (0..b).map(|_| sampling.time(rng.random::<f32>())).collect();
        let t = Tensor::from_vec(t, b, &self.device)?;
        let cond = Condition {
            latents: self.tokens(&batch.latents)?,
            proprio: batch.proprio.clone(),
            text: batch.text.clone(),
        };
        Ok(FlowBatch {
            cond,
            x1,
            x0,
            t,
            action_weight: batch.action_weight.clone(),
            dynamics_weight: batch.dynamics_weight.clone(),
        })
    }

    /// The weighted rectified-flow loss (a scalar) of explicit inputs.
    pub fn flow_loss(&self, fb: &FlowBatch) -> Result<Tensor> {
        Ok(self.flow_loss_parts(fb)?.0)
    }

    /// [`Self::flow_loss`] and its parts: the unweighted velocity MSE of each part of the target,
    /// whose weighted mean ([`LossParts::total`]) is the loss.
    pub fn flow_loss_parts(&self, fb: &FlowBatch) -> Result<(Tensor, LossParts)> {
        let (b, f) = fb.x1.dims2()?;
        let tc = fb.t.reshape((b, 1))?;
        let xt = (fb.x1.broadcast_mul(&tc)? + fb.x0.broadcast_mul(&(1.0 - &tc)?)?)?;
        let v = self.dit.forward(&fb.cond, &xt, &fb.t)?;
        let w = Tensor::from_vec(self.config.loss_entry_weights(b), (1, f), &self.device)?;
        let err = (v - (&fb.x1 - &fb.x0)?)?.sqr()?;
        let weighted = err.broadcast_mul(&w)?;
        let loss = match (&fb.action_weight, &fb.dynamics_weight) {
            (None, None) => weighted.sum_all()?,
            (aw, dw) => {
                // Actions | future latents and proprio | value, the first two scaled per row.
                let l = self.dit.layout();
                let (a, d) = (l.action_len(), l.value_offset() - l.action_len());
                let part = |from: usize, len: usize, w: &Option<Tensor>| -> Result<Tensor> {
                    let x = weighted.narrow(1, from, len)?;
                    Ok(match w {
                        Some(w) => x.broadcast_mul(w)?.sum_all()?,
                        None => x.sum_all()?,
                    })
                };
                ((part(0, a, aw)? + part(a, d, dw)?)? + part(a + d, f - a - d, &None)?)?
            }
        };
        let sums = err.detach().sum(0)?.to_vec1::<f32>()?;
        let l = self.dit.layout();
        let mean = |from: usize, len: usize| {
            sums[from..from + len].iter().map(|&x| f64::from(x)).sum::<f64>() / (len * b) as f64
        };
        let parts = LossParts {
            action: mean(0, l.action_len()) as f32,
            latent: mean(l.action_len(), l.latent_len()) as f32,
            proprio: mean(l.proprio_offset(), PROPRIO_DIM) as f32,
            value: mean(l.value_offset(), 1) as f32,
        };
        Ok((loss, parts))
    }

    /// Rectified-flow loss of a batch (a scalar; noise and times seeded by `batch.seed`).
    pub fn loss(&self, batch: &Batch) -> Result<Tensor> {
        self.flow_loss(&self.flow_batch(batch)?)
    }

    /// [`Self::loss`] and its parts ([`Self::flow_loss_parts`]).
    pub fn loss_parts(&self, batch: &Batch) -> Result<(Tensor, LossParts)> {
        self.flow_loss_parts(&self.flow_batch(batch)?)
    }

    /// The transformer's condition for a batch of observations and instructions (tokenizer encode of
    /// both cameras, normalised proprio, text features).
    pub fn condition_of(&self, obs: &[Observation], instructions: &[&str]) -> Result<Condition> {
        super::check_rows(obs.len(), instructions.len(), obs.len())?;
        self.condition(obs, instructions)
    }

    /// Integrates the flow with `steps` Euler steps from the given noise `[B, F]`: flat predictions
    /// `[B, F]`.
    pub fn integrate(&self, cond: &Condition, noise: Tensor, steps: usize) -> Result<Tensor> {
        let b = noise.dims2()?.0;
        let mut x = noise;
        let dt = 1.0 / steps.max(1) as f64;
        for k in 0..steps.max(1) {
            let t = Tensor::full((k as f64 * dt) as f32, b, &self.device)?;
            // Detached: no gradient flows through sampling, and the graph of earlier steps is freed.
            x = (&x + (self.dit.velocity(cond, &x, &t, false)? * dt)?)?.detach();
        }
        Ok(x)
    }

    /// The predicted future latent tokens `[B, 2n, token_dim]` of flat predictions `[B, F]` made
    /// under `cond` (a residual prediction is added to the current tokens), clamped to [-1, 1].
    pub fn future_tokens(&self, cond: &Condition, x: &Tensor) -> Result<Tensor> {
        let layout = self.dit.layout();
        let b = x.dims2()?.0;
        let lat = x.narrow(1, layout.action_len(), layout.latent_len())?;
        let lat = lat.reshape((b, 2 * layout.tokens, layout.token_dim))?;
        let lat = match self.config.future_target {
            FutureTarget::Absolute => lat,
            FutureTarget::Residual { scale } => (&cond.latents + (lat * f64::from(scale))?)?,
        };
        Ok(lat.clamp(-1f32, 1f32)?)
    }

    /// The future frames of flat predictions `[B, F]` made under `cond`: latents
    /// ([`Self::future_tokens`]) decoded, `[2B, 3, R, R]` in (0, 1) (agentview, wrist per row).
    pub fn decode_sample(&self, cond: &Condition, x: &Tensor) -> Result<Tensor> {
        let (c, l) = (self.config.tokenizer.latent_channels, self.config.latent_side());
        let layout = self.dit.layout();
        let b = x.dims2()?.0;
        let lat = self.future_tokens(cond, x)?.reshape((2 * b, layout.tokens, layout.token_dim))?;
        self.tokenizer.decode(&unpatchify(&lat, self.config.patch, c, l)?)
    }

    /// The flow-matching transformer.
    pub fn dit(&self) -> &Dit {
        &self.dit
    }

    /// Runs the transformer's blocks and the tokenizer's convolutions on the fused CPU kernels
    /// (`true`, the default) or on their composed candle forms (see [`Dit::set_fused`] and
    /// [`ImageTokenizer::set_fused`]).
    pub fn set_fused_kernels(&mut self, fused: bool) {
        self.dit.set_fused(fused);
        self.tokenizer.set_fused(fused);
    }

    /// Integrates the flow from seeded noise: flat predictions `[B, F]`. The noise comes from
    /// `opts.seed` for the whole batch, or from `seeds[i]` for row `i` when given.
    fn sample(&self, cond: &Condition, opts: &PredictOptions, seeds: Option<&[u64]>) -> Result<Tensor> {
        let b = cond.proprio.dims2()?.0;
        let f = self.dit.layout().len();
        let steps = if opts.steps == 0 { self.config.flow_steps } else { opts.steps };
        let noise = match seeds {
            None => gaussian(&mut ChaCha8Rng::seed_from_u64(opts.seed), b * f, opts.temperature),
            Some(seeds) => seeds
                .iter()
                .flat_map(|&s| gaussian(&mut ChaCha8Rng::seed_from_u64(s), f, opts.temperature))
                .collect(),
        };
        self.integrate(cond, Tensor::from_vec(noise, (b, f), &self.device)?, steps)
    }
}

/// The parts of a rectified-flow loss: the unweighted mean squared velocity error of each part of
/// the target ([`CandleWam::flow_loss_parts`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossParts {
    /// Action chunk.
    pub action: f32,
    /// Future latents of both cameras.
    pub latent: f32,
    /// Future proprio.
    pub proprio: f32,
    /// Value.
    pub value: f32,
}

impl LossParts {
    /// The loss these parts make under `weights`: their weighted mean.
    pub fn total(&self, weights: &super::LossWeights) -> f32 {
        let w = weights;
        let sum = w.action + w.latent + w.proprio + w.value;
        (w.action * self.action + w.latent * self.latent + w.proprio * self.proprio + w.value * self.value)
            / sum.max(f32::MIN_POSITIVE)
    }

    /// `self * a + other * b`, part by part (running means).
    pub fn mix(&self, a: f32, other: &LossParts, b: f32) -> LossParts {
        LossParts {
            action: self.action * a + other.action * b,
            latent: self.latent * a + other.latent * b,
            proprio: self.proprio * a + other.proprio * b,
            value: self.value * a + other.value * b,
        }
    }
}

/// The inputs of one rectified-flow loss evaluation ([`CandleWam::flow_batch`]).
#[derive(Clone, Debug)]
pub struct FlowBatch {
    /// What the transformer is conditioned on.
    pub cond: Condition,
    /// Flat targets (data) `[B, F]`.
    pub x1: Tensor,
    /// Noise `[B, F]`.
    pub x0: Tensor,
    /// Flow times `[B]` in [0, 1).
    pub t: Tensor,
    /// Per-row weight of the action entries' loss `[B, 1]` (`None`: 1).
    pub action_weight: Option<Tensor>,
    /// Per-row weight of the future latents' and proprio's loss `[B, 1]` (`None`: 1).
    pub dynamics_weight: Option<Tensor>,
}

impl Policy for CandleWam {
    fn resolution(&self) -> u32 {
        CandleWam::resolution(self)
    }

    fn act(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<ActionChunk>> {
        self.act_batch(obs, instructions, opts, seeds)
    }
}

impl WorldActionModel for CandleWam {
    /// Predictions with `opts.steps` Euler steps (0 = the config's `flow_steps`).
    fn predict(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
    ) -> Result<Vec<Prediction>> {
        if obs.len() != instructions.len() {
            return Err(Error::InvalidArgument(format!(
                "{} observations but {} instructions",
                obs.len(),
                instructions.len()
            )));
        }
        self.predict_batch(obs, instructions, opts, None)
    }

    /// One batched call with per-row noise.
    fn predict_rows(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<Prediction>> {
        super::check_rows(obs.len(), instructions.len(), seeds.len())?;
        self.predict_batch(obs, instructions, opts, Some(seeds))
    }
}

impl CandleWam {
    /// Square image side the model expects (as [`Policy::resolution`], without the import).
    pub fn resolution(&self) -> u32 {
        self.config.resolution() as u32
    }

    fn predict_batch(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: Option<&[u64]>,
    ) -> Result<Vec<Prediction>> {
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let cond = self.condition(obs, instructions)?;
        let x = self.sample(&cond, opts, seeds)?;
        let frames = tensor_to_images(&self.decode_sample(&cond, &x)?)?;
        let rows = x.to_vec2::<f32>()?;
        let mut out = Vec::with_capacity(obs.len());
        for (row, pair) in rows.iter().zip(frames.chunks_exact(2)) {
            let (actions, proprio, value) = self.read_row(row);
            let future = Observation { agentview: pair[0].clone(), wrist: pair[1].clone(), proprio };
            out.push(Prediction { actions, future, value });
        }
        Ok(out)
    }

    /// Only the action chunks and values of [`Self::predict_batch`] (the same samples): the
    /// predicted frames are never decoded, which closed-loop control does not need.
    fn act_batch(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<ActionChunk>> {
        super::check_rows(obs.len(), instructions.len(), seeds.len())?;
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let x = self.sample(&self.condition(obs, instructions)?, opts, Some(seeds))?;
        let rows = x.to_vec2::<f32>()?;
        Ok(rows
            .iter()
            .map(|row| {
                let (actions, _, value) = self.read_row(row);
                ActionChunk { actions, value: Some(value) }
            })
            .collect())
    }

    /// One flat prediction row: its denormalised actions, proprio and value in [0, 1].
    fn read_row(&self, row: &[f32]) -> (Vec<[f32; ACTION_DIM]>, [f32; PROPRIO_DIM], f32) {
        let layout = self.dit.layout();
        let actions = row[..layout.action_len()]
            .chunks_exact(ACTION_DIM)
            .map(|a| self.stats.denormalize_action(&std::array::from_fn(|k| a[k])))
            .collect();
        let p = &row[layout.proprio_offset()..layout.value_offset()];
        let proprio = self.stats.denormalize_proprio(&std::array::from_fn(|k| p[k]));
        let value = ((row[layout.value_offset()] + 1.0) * 0.5).clamp(0.0, 1.0);
        (actions, proprio, value)
    }
}

/// What a continual-learning strategy adds to a training step (see `core::continual`).
pub trait TrainHook {
    /// A scalar added to the loss before the backward pass (EWC's quadratic penalty), if any.
    fn penalty(&self) -> Result<Option<Tensor>> {
        Ok(None)
    }

    /// Edits the gradients of the trained variables before clipping and the update (PackNet zeroes
    /// the gradients of weights that earlier tasks own).
    fn filter_grads(&self, _vars: &[(String, Var)], _grads: &mut GradStore) -> Result<()> {
        Ok(())
    }

    /// Called after every optimiser update (PackNet restores the frozen weights exactly, undoing
    /// weight decay on them).
    fn after_update(&self) -> Result<()> {
        Ok(())
    }
}

/// AdamW training of a [`CandleWam`] with warm-up + cosine decay and global gradient-norm clipping.
pub struct Trainer {
    model: CandleWam,
    named: Vec<(String, Var)>,
    vars: Vec<Var>,
    opt: AdamW,
    cfg: TrainConfig,
    step: usize,
    last_grad_norm: f32,
    last_penalty: f32,
    last_parts: LossParts,
    ema: Option<Ema>,
    hook: Option<Box<dyn TrainHook>>,
}

impl Trainer {
    /// A trainer of `model`'s transformer.
    pub fn new(model: CandleWam, cfg: TrainConfig) -> Result<Trainer> {
        let named = model.named_trainable_vars()?;
        Trainer::with_vars(model, cfg, named)
    }

    /// A trainer of only `vars` (name, variable) — e.g. the adapters of [`CandleWam::attach_lora`].
    pub fn with_vars(model: CandleWam, cfg: TrainConfig, named: Vec<(String, Var)>) -> Result<Trainer> {
        if named.is_empty() {
            return Err(Error::InvalidArgument("a trainer needs at least one variable".into()));
        }
        let vars = named.iter().map(|(_, v)| v.clone()).collect();
        let params = AdamWParams { lr: cfg.lr_at(0), weight_decay: cfg.weight_decay, ..Default::default() };
        let opt = AdamW::new(named.clone(), params)?;
        let ema = cfg.ema.map(|c| Ema::new(c, &named)).transpose()?;
        Ok(Trainer {
            model,
            named,
            vars,
            opt,
            cfg,
            step: 0,
            last_grad_norm: 0.0,
            last_penalty: 0.0,
            last_parts: LossParts::default(),
            ema,
            hook: None,
        })
    }

    /// Installs a strategy's hook (replacing any earlier one).
    pub fn set_hook(&mut self, hook: Box<dyn TrainHook>) {
        self.hook = Some(hook);
    }

    /// The penalty of the last step (0 without a hook that adds one).
    pub fn last_penalty(&self) -> f32 {
        self.last_penalty
    }

    /// The optimiser state (see [`AdamW::state`]) and, with an EMA, its state ([`Ema::state`]); with
    /// the model's weights it is all a resumed run needs besides the data order.
    pub fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut state = self.opt.state()?;
        if let Some(ema) = &self.ema {
            state.extend(ema.state()?);
        }
        Ok(state)
    }

    /// Restores a state saved by [`Self::optimizer_state`]; the step count follows it.
    pub fn load_optimizer_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        self.opt.load_state(state)?;
        if let Some(ema) = &mut self.ema {
            ema.load_state(state)?;
        }
        self.step = self.opt.steps();
        Ok(())
    }

    /// The EMA of the trained weights, if the config keeps one.
    pub fn ema(&self) -> Option<&Ema> {
        self.ema.as_ref()
    }

    /// The model to evaluate: a copy with the EMA weights when the config keeps an EMA (variables it
    /// does not track keep their current values), else a copy of the trained model.
    pub fn eval_model(&self) -> Result<CandleWam> {
        let model = self.model.deep_clone()?;
        if let Some(ema) = &self.ema {
            let data = model.varmap.data().lock().map_err(|_| lock_err())?;
            for (name, w) in ema.weights() {
                if let Some(var) = data.get(&name) {
                    var.set(&w)?;
                }
            }
        }
        Ok(model)
    }

    /// The per-part losses of the last step.
    pub fn last_parts(&self) -> LossParts {
        self.last_parts
    }

    /// One optimisation step on `batch`; returns the loss before the update. A non-finite loss is an
    /// error and leaves the weights untouched.
    pub fn step(&mut self, batch: &Batch) -> Result<f32> {
        self.opt.params.lr = self.cfg.lr_at(self.step);
        let (loss, parts) = self.model.loss_parts(batch)?;
        let value = loss.to_scalar::<f32>()?;
        if !value.is_finite() {
            return Err(Error::Model(format!("non-finite loss {value} at step {}", self.step)));
        }
        let penalty = match &self.hook {
            Some(h) => h.penalty()?,
            None => None,
        };
        let total = match &penalty {
            Some(p) => {
                self.last_penalty = p.to_scalar::<f32>()?;
                (&loss + p)?
            }
            None => loss,
        };
        let mut grads = total.backward()?;
        if let Some(h) = &self.hook {
            h.filter_grads(&self.named, &mut grads)?;
        }
        let mut squares = 0f64;
        for v in &self.vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                squares += sum_squares(g)?;
            }
        }
        let norm = squares.sqrt() as f32;
        self.last_grad_norm = norm;
        let scale = if self.cfg.grad_clip > 0.0 && f64::from(norm) > self.cfg.grad_clip {
            self.cfg.grad_clip / f64::from(norm)
        } else {
            1.0
        };
        self.opt.step_scaled(&grads, scale)?;
        if let Some(h) = &self.hook {
            h.after_update()?;
        }
        if let Some(ema) = &mut self.ema {
            ema.update(&self.named)?;
        }
        self.last_parts = parts;
        self.step += 1;
        Ok(value)
    }

    /// `steps` steps on batches from `sampler`, calling `on_step(step, loss)` after each; returns the
    /// last loss.
    pub fn train(
        &mut self,
        set: &SampleSet,
        sampler: &mut super::samples::BatchSampler,
        steps: usize,
        on_step: &mut dyn FnMut(usize, f32),
    ) -> Result<f32> {
        let mut last = f32::NAN;
        for _ in 0..steps {
            last = self.step(&sampler.next_batch(set)?)?;
            on_step(self.step, last);
        }
        Ok(last)
    }

    /// Steps done so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// Global gradient norm of the last step (before clipping).
    pub fn last_grad_norm(&self) -> f32 {
        self.last_grad_norm
    }

    /// Learning rate of the next step.
    pub fn learning_rate(&self) -> f64 {
        self.cfg.lr_at(self.step)
    }

    /// The model being trained.
    pub fn model(&self) -> &CandleWam {
        &self.model
    }

    /// The trained model.
    pub fn into_model(self) -> CandleWam {
        self.model
    }
}
