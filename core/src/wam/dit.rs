//! The flow-matching (rectified-flow) transformer of the default WAM.
//!
//! One sequence per sample: `[condition tokens ; noisy target tokens]`.
//!
//! * condition: current latents of both cameras (patchified, `n` tokens each), current proprio (1),
//!   the instruction (1, a learned projection of the frozen text features);
//! * target: the action chunk (`H` tokens, one per action), future latents of both cameras (`2n`),
//!   future proprio (1), value (1).
//!
//! Targets travel as one flat `[B, F]` tensor ([`TargetLayout`] gives the offsets), so the flow
//! arithmetic (interpolation, Euler steps, the weighted loss) is a handful of large ops. The flow time
//! `t` (sinusoidal embedding) and the instruction modulate every pre-norm block adaLN-style (shift,
//! scale, gate for attention and MLP); all blocks' modulations come from one matmul. Blocks use joint
//! self-attention over the whole sequence and SiLU MLPs. The output is the velocity of every target
//! entry, `[B, F]`.

use candle_core::{Module, Tensor};
use candle_nn::{Init, Linear, VarBuilder};

use super::config::{TargetLayout, WamConfig};
use super::fused::{self, composed};
use super::lora::LoraAdapter;
use super::ops;
use super::{ACTION_DIM, PROPRIO_DIM};
use crate::error::{Error, Result};

/// What the transformer is conditioned on (all on the model's device, f32).
#[derive(Clone, Debug)]
pub struct Condition {
    /// Current latent tokens of both cameras, agentview first: `[B, 2n, token_dim]`.
    pub latents: Tensor,
    /// Current normalised proprio `[B, 9]`.
    pub proprio: Tensor,
    /// Frozen text features `[B, text_dim]`.
    pub text: Tensor,
}

/// Patchifies latents `[B, C, L, L]` into tokens `[B, (L/p)^2, C p p]`.
pub fn patchify(x: &Tensor, p: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if p == 0 || !h.is_multiple_of(p) || !w.is_multiple_of(p) {
        return Err(Error::Model(format!("latent side {h}x{w} is not divisible by the patch {p}")));
    }
    let x = x.reshape((b, c, h / p, p, w / p, p))?.permute((0, 2, 4, 1, 3, 5))?;
    Ok(x.reshape((b, (h / p) * (w / p), c * p * p))?)
}

/// Inverse of [`patchify`]: tokens `[B, (L/p)^2, C p p]` back to `[B, C, L, L]`.
pub fn unpatchify(x: &Tensor, p: usize, channels: usize, side: usize) -> Result<Tensor> {
    let (b, _, _) = x.dims3()?;
    if p == 0 || !side.is_multiple_of(p) {
        return Err(Error::Model(format!("latent side {side} is not divisible by the patch {p}")));
    }
    let g = side / p;
    let x = x.reshape((b, g, g, channels, p, p))?.permute((0, 3, 1, 4, 2, 5))?;
    Ok(x.reshape((b, channels, side, side))?)
}

/// A linear layer of the transformer, with an optional low-rank adapter (see [`super::lora`]).
#[derive(Clone, Debug)]
pub(crate) struct Lin {
    /// Variable-name prefix (`blocks.0.qkv`, ...).
    pub(crate) name: String,
    pub(crate) inner: Linear,
    pub(crate) lora: Option<LoraAdapter>,
}

impl Lin {
    /// `x W^T + b` over the last dimension. Inputs of rank 3 and more are flattened to one
    /// `[rows, in]` matrix first, so the forward pass and both backward products (input and weight
    /// gradients) are single large GEMMs, instead of one per sample plus a reduction of per-sample
    /// weight gradients.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims();
        if dims.len() > 2 {
            let rows = dims[..dims.len() - 1].iter().product::<usize>();
            let y = self.forward(&x.reshape((rows, dims[dims.len() - 1]))?)?;
            let mut out = dims.to_vec();
            out[dims.len() - 1] = y.dim(1)?;
            return Ok(y.reshape(out)?);
        }
        let y = self.inner.forward(x)?;
        match &self.lora {
            None => Ok(y),
            Some(l) => Ok((y + l.delta(x)?)?),
        }
    }

    /// `(out, in)` features.
    pub(crate) fn dims(&self) -> Result<(usize, usize)> {
        Ok(self.inner.weight().dims2()?)
    }
}

/// A linear layer with normal(0, `std`) weights and zero bias.
fn linear(vb: &VarBuilder, din: usize, dout: usize, std: f64, name: &str) -> Result<Lin> {
    let full = if vb.prefix().is_empty() { name.to_string() } else { format!("{}.{name}", vb.prefix()) };
    let vb = vb.pp(name);
    let w = vb.get_with_hints((dout, din), "weight", Init::Randn { mean: 0.0, stdev: std })?;
    let b = vb.get_with_hints(dout, "bias", Init::Const(0.0))?;
    Ok(Lin { name: full, inner: Linear::new(w, Some(b)), lora: None })
}

fn xavier(din: usize) -> f64 {
    1.0 / (din as f64).sqrt()
}

/// One pre-norm transformer block (adaLN modulation supplied by the caller).
#[derive(Clone, Debug)]
struct Block {
    qkv: Lin,
    proj: Lin,
    fc1: Lin,
    fc2: Lin,
    heads: usize,
}

impl Block {
    fn new(vb: &VarBuilder, d: usize, heads: usize, mlp: usize) -> Result<Block> {
        Ok(Block {
            qkv: linear(vb, d, 3 * d, xavier(d), "qkv")?,
            proj: linear(vb, d, d, xavier(d) * 0.5, "proj")?,
            fc1: linear(vb, d, mlp, xavier(d), "fc1")?,
            fc2: linear(vb, mlp, d, xavier(mlp) * 0.5, "fc2")?,
            heads,
        })
    }

    /// `m` = `[B, 6, d]`: shift, scale, gate of attention then of the MLP. `fused` picks the fused
    /// CPU kernels ([`super::fused`]) over their composed candle forms (same function).
    fn forward(&self, x: &Tensor, m: &Tensor, fused: bool, save: bool) -> Result<Tensor> {
        let part = |i: usize| m.narrow(1, i, 1);
        let adapted = self.linears().iter().any(|l| l.lora.is_some());
        if fused && !adapted && x.device().is_cpu() {
            let shape = fused::BlockShape { d: x.dim(2)?, heads: self.heads, mlp: self.fc1.dims()?.0 };
            return fused::block(x, m, &self.packed()?, shape, LN_EPS, save);
        }
        if fused {
            let y = fused::ln_modulate(x, &part(0)?, &part(1)?, LN_EPS)?;
            let y = fused::attention(&self.qkv.forward(&y)?, self.heads)?;
            let x = fused::gated_add(x, &self.proj.forward(&y)?, &part(2)?)?;
            let y = fused::ln_modulate(&x, &part(3)?, &part(4)?, LN_EPS)?;
            let y = self.fc2.forward(&fused::silu(&self.fc1.forward(&y)?)?)?;
            return fused::gated_add(&x, &y, &part(5)?);
        }
        let y = composed::ln_modulate(x, &part(0)?, &part(1)?, LN_EPS)?;
        let y = composed::attention(&self.qkv.forward(&y)?, self.heads)?;
        let x = composed::gated_add(x, &self.proj.forward(&y)?, &part(2)?)?;
        let y = composed::ln_modulate(&x, &part(3)?, &part(4)?, LN_EPS)?;
        let y = self.fc2.forward(&ops::silu(&self.fc1.forward(&y)?)?)?;
        composed::gated_add(&x, &y, &part(5)?)
    }
}

impl Block {
    fn linears_mut(&mut self) -> [&mut Lin; 4] {
        [&mut self.qkv, &mut self.proj, &mut self.fc1, &mut self.fc2]
    }

    fn linears(&self) -> [&Lin; 4] {
        [&self.qkv, &self.proj, &self.fc1, &self.fc2]
    }

    /// The block's parameters packed as [`fused::Packing`] lays them out (a differentiable
    /// concatenation, so gradients reach every variable).
    fn packed(&self) -> Result<Tensor> {
        let mut parts = Vec::with_capacity(8);
        for l in self.linears() {
            parts.push(l.inner.weight().flatten_all()?);
            let b = l.inner.bias().ok_or_else(|| Error::Model(format!("{} has no bias", l.name)))?;
            parts.push(b.clone());
        }
        Ok(Tensor::cat(&parts, 0)?)
    }
}

/// The epsilon of every layer norm of the transformer.
const LN_EPS: f32 = 1e-6;

/// The flow-matching transformer (see the module docs).
#[derive(Clone, Debug)]
pub struct Dit {
    layout: TargetLayout,
    fused: bool,
    d: usize,
    freqs: Tensor,
    time1: Lin,
    time2: Lin,
    text: Lin,
    cond_latent: Lin,
    cond_proprio: Lin,
    in_action: Lin,
    in_latent: Lin,
    in_proprio: Lin,
    in_value: Lin,
    pos: Tensor,
    /// Fixed 2-D sin-cos embedding of the latent cells `[1, S, d]` ([`shared_cell_embedding`]), when
    /// the config asks for one.
    pos_fixed: Option<Tensor>,
    modulation: Lin,
    blocks: Vec<Block>,
    out_action: Lin,
    out_latent: Lin,
    out_proprio: Lin,
    out_value: Lin,
}

impl Dit {
    /// Builds (or loads, depending on `vb`) the transformer of `cfg`.
    pub fn new(cfg: &WamConfig, vb: VarBuilder) -> Result<Dit> {
        cfg.validate()?;
        let d = cfg.d_model;
        let layout = cfg.layout();
        let (pd, n) = (layout.token_dim, layout.tokens);
        let seq = 2 * n + 2 + cfg.chunk + 2 * n + 2;
        let half = cfg.time_freq_dim / 2;
        let freqs: Vec<f32> = (0..half).map(|i| (-(10_000f32.ln()) * i as f32 / half as f32).exp()).collect();
        let blocks = (0..cfg.layers)
            .map(|i| Block::new(&vb.pp(format!("blocks.{i}")), d, cfg.heads, d * cfg.mlp_ratio))
            .collect::<Result<Vec<_>>>()?;
        let out_std = 0.02;
        Ok(Dit {
            layout,
            fused: true,
            d,
            freqs: Tensor::from_vec(freqs, (1, half), vb.device())?,
            time1: linear(&vb, 2 * half, d, xavier(2 * half), "time1")?,
            time2: linear(&vb, d, d, xavier(d), "time2")?,
            text: linear(&vb, cfg.text.dim, d, xavier(cfg.text.dim), "text")?,
            cond_latent: linear(&vb, pd, d, xavier(pd), "cond_latent")?,
            cond_proprio: linear(&vb, PROPRIO_DIM, d, xavier(PROPRIO_DIM), "cond_proprio")?,
            in_action: linear(&vb, ACTION_DIM, d, xavier(ACTION_DIM), "in_action")?,
            in_latent: linear(&vb, pd, d, xavier(pd), "in_latent")?,
            in_proprio: linear(&vb, PROPRIO_DIM, d, xavier(PROPRIO_DIM), "in_proprio")?,
            in_value: linear(&vb, 1, d, 1.0, "in_value")?,
            pos: vb.get_with_hints((1, seq, d), "pos", Init::Randn { mean: 0.0, stdev: 0.02 })?,
            pos_fixed: if cfg.shared_pos_2d {
                let grid = cfg.latent_side() / cfg.patch;
                let e = shared_cell_embedding(grid, d, cfg.chunk);
                Some(Tensor::from_vec(e, (1, seq, d), vb.device())?)
            } else {
                None
            },
            modulation: linear(&vb, d, (6 * cfg.layers + 2) * d, 0.02, "modulation")?,
            blocks,
            out_action: linear(&vb, d, ACTION_DIM, out_std, "out_action")?,
            out_latent: linear(&vb, d, pd, out_std, "out_latent")?,
            out_proprio: linear(&vb, d, PROPRIO_DIM, out_std, "out_proprio")?,
            out_value: linear(&vb, d, 1, out_std, "out_value")?,
        })
    }

    /// Every linear layer, mutably (to attach or merge low-rank adapters).
    pub(crate) fn linears_mut(&mut self) -> Vec<&mut Lin> {
        let mut out: Vec<&mut Lin> = vec![
            &mut self.time1,
            &mut self.time2,
            &mut self.text,
            &mut self.cond_latent,
            &mut self.cond_proprio,
            &mut self.in_action,
            &mut self.in_latent,
            &mut self.in_proprio,
            &mut self.in_value,
            &mut self.modulation,
            &mut self.out_action,
            &mut self.out_latent,
            &mut self.out_proprio,
            &mut self.out_value,
        ];
        for b in &mut self.blocks {
            out.extend(b.linears_mut());
        }
        out
    }

    /// Whether the blocks run the fused CPU kernels ([`super::fused`], the default) or their
    /// composed candle forms; both compute the same function up to float rounding.
    pub fn set_fused(&mut self, fused: bool) {
        self.fused = fused;
    }

    /// Layout of the flat target vector.
    pub fn layout(&self) -> TargetLayout {
        self.layout
    }

    /// Velocity `[B, F]` of the noisy targets `x` `[B, F]` at flow times `t` `[B]` (0 = noise,
    /// 1 = data).
    pub fn forward(&self, cond: &Condition, x: &Tensor, t: &Tensor) -> Result<Tensor> {
        self.velocity(cond, x, t, true)
    }

    /// [`Self::forward`]; `train` false when no backward pass will follow (sampling), so the fused
    /// blocks keep no activations for one.
    pub fn velocity(&self, cond: &Condition, x: &Tensor, t: &Tensor, train: bool) -> Result<Tensor> {
        let l = self.layout;
        let h = self.hidden(cond, x, t, train)?;
        let start = 2 * l.tokens + 2;
        let v_actions = self.out_action.forward(&h.narrow(1, start, l.chunk)?)?;
        let v_latents = self.out_latent.forward(&h.narrow(1, start + l.chunk, 2 * l.tokens)?)?;
        let tail = h.narrow(1, start + l.chunk + 2 * l.tokens, 2)?;
        let v_proprio = self.out_proprio.forward(&tail.narrow(1, 0, 1)?)?;
        let v_value = self.out_value.forward(&tail.narrow(1, 1, 1)?)?;
        let parts = [v_actions, v_latents, v_proprio, v_value].map(|p| p.flatten_from(1));
        let parts = parts.into_iter().collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Tensor::cat(&parts, 1)?)
    }

    /// Final-layer features of the action tokens `[B, H, d]` (after the last norm and modulation, the
    /// input of the action head): what the action-representation drift analysis compares.
    pub fn action_features(&self, cond: &Condition, x: &Tensor, t: &Tensor) -> Result<Tensor> {
        let l = self.layout;
        Ok(self.hidden(cond, x, t, false)?.narrow(1, 2 * l.tokens + 2, l.chunk)?)
    }

    /// Final hidden states of the whole sequence `[B, S, d]`.
    fn hidden(&self, cond: &Condition, x: &Tensor, t: &Tensor, train: bool) -> Result<Tensor> {
        let l = self.layout;
        let (b, f) = x.dims2()?;
        if f != l.len() {
            return Err(Error::Model(format!("target has {f} entries, the model expects {}", l.len())));
        }
        // Conditioning vector: time + instruction.
        let args = t.reshape((b, 1))?.broadcast_mul(&(&self.freqs * 1000.0)?)?;
        let temb = Tensor::cat(&[args.sin()?, args.cos()?], 1)?;
        let temb = self.time2.forward(&ops::silu(&self.time1.forward(&temb)?)?)?;
        let text = self.text.forward(&cond.text)?;
        let c = ops::silu(&(temb + &text)?)?;
        let m = self.modulation.forward(&c)?.reshape((b, 6 * self.blocks.len() + 2, self.d))?;
        // Tokens.
        let actions = x.narrow(1, 0, l.action_len())?.reshape((b, l.chunk, ACTION_DIM))?;
        let latents = x.narrow(1, l.action_len(), l.latent_len())?.reshape((b, 2 * l.tokens, l.token_dim))?;
        let proprio = x.narrow(1, l.proprio_offset(), PROPRIO_DIM)?.unsqueeze(1)?;
        let value = x.narrow(1, l.value_offset(), 1)?.unsqueeze(1)?;
        let tokens = [
            self.cond_latent.forward(&cond.latents)?,
            self.cond_proprio.forward(&cond.proprio.unsqueeze(1)?)?,
            text.unsqueeze(1)?,
            self.in_action.forward(&actions)?,
            self.in_latent.forward(&latents)?,
            self.in_proprio.forward(&proprio)?,
            self.in_value.forward(&value)?,
        ];
        let mut h = Tensor::cat(&tokens, 1)?.broadcast_add(&self.pos)?;
        if let Some(fixed) = &self.pos_fixed {
            h = h.broadcast_add(fixed)?;
        }
        for (i, block) in self.blocks.iter().enumerate() {
            h = block.forward(&h, &m.narrow(1, 6 * i, 6)?, self.fused, train)?;
        }
        let last = 6 * self.blocks.len();
        let (shift, scale) = (m.narrow(1, last, 1)?, m.narrow(1, last + 1, 1)?);
        if self.fused {
            fused::ln_modulate(&h, &shift, &scale, LN_EPS)
        } else {
            composed::ln_modulate(&h, &shift, &scale, LN_EPS)
        }
    }
}

/// The fixed position embedding `[S * d]` (row-major `[S, d]`) of a sequence laid out as
/// [`Dit`]'s: every latent token of a `grid x grid` camera gets the 2-D sin-cos embedding of its cell
/// (first half of the features from the row, second half from the column, each half alternating
/// `sin` and `cos` of the position times geometric frequencies), the same for the current
/// (condition) and the future (target) token of that cell and for both cameras; the proprio, text,
/// action and value tokens get zeros.
pub fn shared_cell_embedding(grid: usize, d: usize, chunk: usize) -> Vec<f32> {
    let n = grid * grid;
    let seq = 2 * n + 2 + chunk + 2 * n + 2;
    let quarter = (d / 4).max(1);
    let cell = |r: usize, c: usize| -> Vec<f32> {
        let mut e = vec![0f32; d];
        for (half, pos) in [(0, r), (1, c)] {
            for k in 0..quarter {
                let freq = 1.0 / 100f32.powf(k as f32 / quarter as f32);
                let a = pos as f32 * freq;
                let base = half * (d / 2) + 2 * k;
                if base + 1 < d {
                    e[base] = a.sin();
                    e[base + 1] = a.cos();
                }
            }
        }
        e
    };
    let mut out = vec![0f32; seq * d];
    let target = 2 * n + 2 + chunk;
    for cam in 0..2 {
        for i in 0..n {
            let e = cell(i / grid, i % grid);
            for start in [cam * n + i, target + cam * n + i] {
                out[start * d..(start + 1) * d].copy_from_slice(&e);
            }
        }
    }
    out
}
