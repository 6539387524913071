//! One whole transformer block as a single custom op with a hand-written backward pass.
//!
//! candle's backward pass costs every graph node a zero-filled gradient buffer plus an addition into
//! it, on top of the node's own work; a block composed of ~20 nodes pays that ~20 times per
//! activation-sized tensor. Here the block is one node: the forward pass runs the fused kernels of
//! this module over flat `[B*S, width]` buffers (the linear layers as single multi-threaded GEMMs
//! over all `B*S` rows, attention and the element-wise steps parallel over samples) and keeps the
//! activations the backward pass needs; the backward pass walks them in reverse and returns the
//! gradients of the input, of the block's adaLN rows and of its packed parameters.
//!
//! Parameters travel packed into one flat tensor (see [`Packing`]: `qkv`, `proj`, `fc1`, `fc2`,
//! each weight `[out, in]` then bias), built by a differentiable `cat` of the block's variables, so
//! their gradients flow back to each variable through candle.

use std::ops::Range;
use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::attention::{self, Dims};
use super::pointwise::{bias_gated, bias_silu, gated_bwd, silu_bwd_in_place};
use super::scratch::{give, take};
use super::strided::{View, matmul_parallel};
use super::{Host, cpu_tensor, norm, slice};
use crate::error::{Error, Result};

/// Widths of a block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockShape {
    /// Model width `d`.
    pub d: usize,
    /// Attention heads (divides `d`).
    pub heads: usize,
    /// MLP hidden width.
    pub mlp: usize,
}

/// Where each parameter lies in the packed vector.
#[derive(Clone, Debug)]
pub struct Packing {
    qkv: Range<usize>,
    qkv_b: Range<usize>,
    proj: Range<usize>,
    proj_b: Range<usize>,
    fc1: Range<usize>,
    fc1_b: Range<usize>,
    fc2: Range<usize>,
    fc2_b: Range<usize>,
}

impl Packing {
    /// The packing of a block of `shape`.
    pub fn new(shape: BlockShape) -> Packing {
        let (d, m) = (shape.d, shape.mlp);
        let mut at = 0;
        let mut next = |n: usize| {
            at += n;
            at - n..at
        };
        Packing {
            qkv: next(3 * d * d),
            qkv_b: next(3 * d),
            proj: next(d * d),
            proj_b: next(d),
            fc1: next(m * d),
            fc1_b: next(m),
            fc2: next(d * m),
            fc2_b: next(d),
        }
    }

    /// Length of the packed vector.
    pub fn len(&self) -> usize {
        self.fc2_b.end
    }
}

/// The activations the backward pass reads (`probs`: every head's attention probabilities, or
/// empty when the forward pass did not keep them), handed back to [`super::scratch`] when dropped.
struct Saved {
    y1: Vec<f32>,
    qkv: Vec<f32>,
    probs: Vec<f32>,
    att: Vec<f32>,
    p: Vec<f32>,
    x2: Vec<f32>,
    y2: Vec<f32>,
    h: Vec<f32>,
    u: Vec<f32>,
    o: Vec<f32>,
}

impl Drop for Saved {
    fn drop(&mut self) {
        let Saved { y1, qkv, probs, att, p, x2, y2, h, u, o } = self;
        for v in [y1, qkv, probs, att, p, x2, y2, h, u, o] {
            give(std::mem::take(v));
        }
    }
}

struct BlockOp {
    shape: BlockShape,
    eps: f32,
    save: bool,
    saved: Mutex<Option<Saved>>,
}

/// The pre-norm block: with `m` = the block's six adaLN rows `[B, 6, d]` (shift, scale, gate of
/// attention, then of the MLP),
/// `x2 = x + attn(ln(x) * (1 + scale1) + shift1) * gate1` and
/// `out = x2 + mlp(ln(x2) * (1 + scale2) + shift2) * gate2`, for `x` `[B, S, d]` and `params`
/// packed as [`Packing`] says. `save` keeps the activations for a backward pass (without it a
/// backward pass recomputes them).
pub fn block(
    x: &Tensor,
    m: &Tensor,
    params: &Tensor,
    shape: BlockShape,
    eps: f32,
    save: bool,
) -> Result<Tensor> {
    let (b, _, d) = x.dims3()?;
    let packing = Packing::new(shape);
    if d != shape.d || shape.heads == 0 || d % shape.heads != 0 {
        return Err(Error::Model(format!("block: width {d} does not fit {shape:?}")));
    }
    if m.dims() != [b, 6, d] || params.dims() != [packing.len()] {
        return Err(Error::Model(format!(
            "block: modulation {:?} (expected [{b}, 6, {d}]) or parameters {:?} (expected [{}])",
            m.dims(),
            params.dims(),
            packing.len()
        )));
    }
    let op = BlockOp { shape, eps, save, saved: Mutex::new(None) };
    Ok(x.contiguous()?.apply_op3(&m.contiguous()?, &params.contiguous()?, op)?)
}

/// `out[R, n] = x[R, k] W[n, k]^T (+ bias[n])` (one GEMM over all rows). Without a bias the
/// caller adds it in the next element-wise pass ([`bias_gated`], [`bias_silu`]).
fn linear(x: &[f32], k: usize, w: &[f32], n: usize, bias: Option<&[f32]>) -> Vec<f32> {
    let rows = x.len() / k;
    let mut out = take(rows * n);
    if let Some(bias) = bias {
        out.chunks_exact_mut(n).for_each(|row| row.copy_from_slice(bias));
    }
    let (xv, wv) = (View::rows(x, 0, rows, k, k), View::rows(w, 0, n, k, k).t());
    matmul_parallel(&mut out, 0, n, xv, wv, 1.0, bias.is_some());
    out
}

/// The backward pass of [`linear`] for output gradient `g` `[R, n]`: returns `dx = g W`, writes
/// `dw = g^T x` and `dbias = colsum(g)` into `dwb` (the weight's then the bias's gradient; its
/// previous contents do not matter).
fn linear_bwd(x: &[f32], k: usize, w: &[f32], g: &[f32], n: usize, dwb: &mut [f32]) -> Vec<f32> {
    let rows = x.len() / k;
    let (dw, db) = dwb.split_at_mut(n * k);
    let gv = View::rows(g, 0, rows, n, n);
    let mut dx = take(rows * k);
    matmul_parallel(&mut dx, 0, k, gv, View::rows(w, 0, n, k, k), 1.0, false);
    matmul_parallel(dw, 0, k, gv.t(), View::rows(x, 0, rows, k, k), 1.0, false);
    db.fill(0.0);
    for row in g.chunks_exact(n) {
        for (o, v) in db.iter_mut().zip(row) {
            *o += v;
        }
    }
    dx
}

/// Row `r` of sample `b`'s six adaLN rows.
fn mrow(m: &[f32], d: usize, b: usize, r: usize) -> &[f32] {
    &m[(b * 6 + r) * d..][..d]
}

impl BlockOp {
    /// The block's output, and with `train` the activations a backward pass needs (without it,
    /// every intermediate buffer goes back to [`super::scratch`] at the end).
    fn forward(&self, x: &[f32], m: &[f32], w: &[f32], train: bool) -> (Vec<f32>, Option<Saved>) {
        let BlockShape { d, heads, mlp } = self.shape;
        let pk = Packing::new(self.shape);
        let rows = x.len() / d;
        let s = rows / (m.len() / (6 * d));
        let (sd, eps) = (s * d, self.eps);
        let norm_into = |x: &[f32], r: usize, out: &mut [f32]| {
            out.par_chunks_mut(sd)
                .zip(x.par_chunks(sd))
                .enumerate()
                .for_each(|(b, (o, x))| norm::forward_rows(x, mrow(m, d, b, r), mrow(m, d, b, r + 1), eps, o))
        };
        // `y += bias`, then `out = x + y * gate` (gate: adaLN row `r`).
        let gate_into = |x: &[f32], bias: &[f32], r: usize, y: &mut [f32], out: &mut [f32]| {
            out.par_chunks_mut(sd)
                .zip(y.par_chunks_mut(sd).zip(x.par_chunks(sd)))
                .enumerate()
                .for_each(|(b, (o, (y, x)))| bias_gated(x, bias, mrow(m, d, b, r), y, o))
        };
        let mut y1 = take(rows * d);
        norm_into(x, 0, &mut y1);
        let qkv = linear(&y1, d, &w[pk.qkv], 3 * d, Some(&w[pk.qkv_b]));
        let dims = Dims::new(s, d, heads);
        let mut att = take(rows * d);
        let ss = heads * s * s;
        let mut probs = take(if train { rows / s * ss } else { 0 });
        if train {
            att.par_chunks_mut(sd)
                .zip(qkv.par_chunks(3 * sd).zip(probs.par_chunks_mut(ss)))
                .for_each(|(o, (q, p))| attention::forward_sample(dims, q, o, Some(p)));
        } else {
            att.par_chunks_mut(sd)
                .zip(qkv.par_chunks(3 * sd))
                .for_each(|(o, q)| attention::forward_sample(dims, q, o, None));
        }
        let mut p = linear(&att, d, &w[pk.proj], d, None);
        let mut x2 = take(rows * d);
        gate_into(x, &w[pk.proj_b], 2, &mut p, &mut x2);
        let mut y2 = take(rows * d);
        norm_into(&x2, 3, &mut y2);
        let mut h = linear(&y2, d, &w[pk.fc1], mlp, None);
        let mut u = take(rows * mlp);
        let fc1_b = &w[pk.fc1_b];
        u.par_chunks_mut(s * mlp).zip(h.par_chunks_mut(s * mlp)).for_each(|(u, h)| bias_silu(fc1_b, h, u));
        let mut o = linear(&u, mlp, &w[pk.fc2], d, None);
        let mut out = take(rows * d);
        gate_into(&x2, &w[pk.fc2_b], 5, &mut o, &mut out);
        // Dropped without `train`, the activations go back to the pool.
        let saved = Saved { y1, qkv, probs, att, p, x2, y2, h, u, o };
        (out, train.then_some(saved))
    }

    /// Gradients of the input, the adaLN rows and the packed parameters for output gradient `g`.
    fn backward(
        &self,
        x: &[f32],
        m: &[f32],
        w: &[f32],
        sv: &Saved,
        g: &[f32],
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let BlockShape { d, heads, mlp } = self.shape;
        let pk = Packing::new(self.shape);
        let rows = x.len() / d;
        let nb = m.len() / (6 * d);
        let s = rows / nb;
        let sd = s * d;
        let eps = self.eps;
        // Every part of `dw` is written whole by `linear_bwd`; `dm` accumulates over samples.
        let mut dw = take(pk.len());
        let mut dm = vec![0f32; m.len()];

        // out = x2 + o * gate2.
        let mut d_o = take(rows * d);
        d_o.par_chunks_mut(sd)
            .zip(dm.par_chunks_mut(6 * d))
            .zip(sv.o.par_chunks(sd).zip(g.par_chunks(sd)))
            .enumerate()
            .for_each(|(b, ((d_o, dm), (o, g)))| gated_bwd(o, mrow(m, d, b, 5), g, d_o, &mut dm[5 * d..]));
        let mut du = linear_bwd(&sv.u, mlp, &w[pk.fc2.clone()], &d_o, d, &mut dw[pk.fc2.start..pk.fc2_b.end]);
        give(d_o);
        // u = silu(h).
        du.par_chunks_mut(s * mlp).zip(sv.h.par_chunks(s * mlp)).for_each(|(du, h)| silu_bwd_in_place(h, du));
        let dy2 = linear_bwd(&sv.y2, d, &w[pk.fc1.clone()], &du, mlp, &mut dw[pk.fc1.start..pk.fc1_b.end]);
        give(du);
        // y2 = ln(x2) * (1 + scale2) + shift2; x2 also feeds the output directly.
        let mut dx2 = take(rows * d);
        dx2.par_chunks_mut(sd)
            .zip(dm.par_chunks_mut(6 * d))
            .zip(sv.x2.par_chunks(sd).zip(dy2.par_chunks(sd).zip(g.par_chunks(sd))))
            .enumerate()
            .for_each(|(b, ((dx2, dm), (x2, (dy2, g))))| {
                let (dsh, dsc) = dm[3 * d..5 * d].split_at_mut(d);
                norm::backward_rows(x2, mrow(m, d, b, 4), dy2, eps, dx2, dsh, dsc);
                for (a, g) in dx2.iter_mut().zip(g) {
                    *a += g;
                }
            });
        give(dy2);
        // x2 = x + p * gate1.
        let mut dp = take(rows * d);
        dp.par_chunks_mut(sd)
            .zip(dm.par_chunks_mut(6 * d))
            .zip(sv.p.par_chunks(sd).zip(dx2.par_chunks(sd)))
            .enumerate()
            .for_each(|(b, ((dp, dm), (p, g)))| gated_bwd(p, mrow(m, d, b, 2), g, dp, &mut dm[2 * d..3 * d]));
        let datt = linear_bwd(&sv.att, d, &w[pk.proj.clone()], &dp, d, &mut dw[pk.proj.start..pk.proj_b.end]);
        give(dp);
        let dims = Dims::new(s, d, heads);
        let mut dqkv = take(rows * 3 * d);
        let ss = heads * s * s;
        if sv.probs.is_empty() {
            dqkv.par_chunks_mut(3 * sd)
                .zip(sv.qkv.par_chunks(3 * sd).zip(datt.par_chunks(sd)))
                .for_each(|(dq, (q, ga))| attention::backward_sample(dims, q, ga, dq, None));
        } else {
            dqkv.par_chunks_mut(3 * sd)
                .zip(sv.qkv.par_chunks(3 * sd).zip(datt.par_chunks(sd)).zip(sv.probs.par_chunks(ss)))
                .for_each(|(dq, ((q, ga), p))| attention::backward_sample(dims, q, ga, dq, Some(p)));
        }
        give(datt);
        let dy1 =
            linear_bwd(&sv.y1, d, &w[pk.qkv.clone()], &dqkv, 3 * d, &mut dw[pk.qkv.start..pk.qkv_b.end]);
        give(dqkv);
        // y1 = ln(x) * (1 + scale1) + shift1; x also feeds x2 directly.
        let mut dx = take(rows * d);
        dx.par_chunks_mut(sd)
            .zip(dm.par_chunks_mut(6 * d))
            .zip(x.par_chunks(sd).zip(dy1.par_chunks(sd).zip(dx2.par_chunks(sd))))
            .enumerate()
            .for_each(|(b, ((dx, dm), (x, (dy1, dx2))))| {
                let (dsh, dsc) = dm[..2 * d].split_at_mut(d);
                norm::backward_rows(x, mrow(m, d, b, 1), dy1, eps, dx, dsh, dsc);
                for (a, g) in dx.iter_mut().zip(dx2) {
                    *a += g;
                }
            });
        give(dy1);
        give(dx2);
        (dx, dm, dw)
    }
}

impl CustomOp3 for BlockOp {
    fn name(&self) -> &'static str {
        "fused-block"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, m, w) =
            (slice(s1, l1, self.name())?, slice(s2, l2, self.name())?, slice(s3, l3, self.name())?);
        let (out, saved) = self.forward(x, m, w, self.save);
        if saved.is_some() {
            *self.saved.lock().map_err(|_| candle_core::Error::Msg("block: poisoned lock".into()))? = saved;
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        m: &Tensor,
        params: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let (hx, hm, hw, hg) = (Host::new(x), Host::new(m), Host::new(params), Host::new(&grad));
        let (xs, ms, ws, g) =
            (hx.slice(self.name())?, hm.slice(self.name())?, hw.slice(self.name())?, hg.slice(self.name())?);
        let saved =
            self.saved.lock().map_err(|_| candle_core::Error::Msg("block: poisoned lock".into()))?.take();
        let saved = match saved {
            Some(s) => s,
            None => match self.forward(xs, ms, ws, true).1 {
                Some(s) => s,
                None => candle_core::bail!("block: no activations for the backward pass"),
            },
        };
        let (dx, dm, dw) = self.backward(xs, ms, ws, &saved, g);
        Ok((
            Some(cpu_tensor(dx, x.dims())?),
            Some(cpu_tensor(dm, m.dims())?),
            Some(cpu_tensor(dw, params.dims())?),
        ))
    }
}
