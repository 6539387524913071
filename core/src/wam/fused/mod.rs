//! Fused CPU kernels for the transformer's hot paths, as candle custom ops with their own backward
//! passes: joint multi-head attention straight from the packed QKV projection ([`attention`]),
//! layer norm fused with the adaLN modulation ([`ln_modulate`]), the gated residual update
//! ([`gated_add`]) and SiLU ([`silu`]).
//!
//! Composed from candle's element-wise ops, each of these is 5-10 passes over memory, each pass
//! allocating a tensor and recording its own backward node; attention also runs one tiny
//! multi-threaded GEMM per (sample, head). Here each is one pass forward and one backward, written
//! over contiguous slices so the loops vectorise, and parallel over samples (rayon; each sample's
//! GEMMs single-threaded). Every kernel is checked against its composed form ([`composed`]) and
//! against finite differences, values and gradients, in the tests below.
//!
//! The fused forms run on the CPU only: on any other device every function here falls back to its
//! composed form, so the same model code runs everywhere. A model can also be switched to the
//! composed forms ([`super::dit::Dit::set_fused`]), which is how the tests compare the two end to
//! end.
//!
//! Activation-sized buffers of the fused block are recycled through [`scratch`] rather than
//! zero-filled afresh at every step.
//!
//! The only `unsafe` code is the bounds-checked GEMM entry in `strided.rs`, the AVX2 dispatch and
//! the vector load of `lanes.rs`.

mod adamw;
mod attention;
mod block;
pub(crate) mod composed;
mod conv;
mod dispatch;
#[cfg(any(test, all(target_arch = "wasm32", target_feature = "simd128")))]
mod lanes;
mod math;
mod norm;
#[cfg(any(test, all(target_arch = "wasm32", target_feature = "simd128")))]
mod packed;
mod pointwise;
mod scratch;
mod strided;

use candle_core::{CpuStorage, Layout, Storage, StorageRef, Tensor};

use crate::error::Result;

pub use adamw::{AdamWStep, adamw, sum_squares};
#[cfg(test)]
use block::Packing;
pub use block::{BlockShape, block};
pub use strided::{wasm_relaxed_simd, wasm_simd_gemm};

/// Joint multi-head softmax attention over the packed projection `qkv` `[B, S, 3d]` (queries, keys
/// then values; head `h` uses features `h*dh..(h+1)*dh` of each): `[B, S, d]`, heads concatenated,
/// queries scaled by `1/sqrt(dh)`.
pub fn attention(qkv: &Tensor, heads: usize) -> Result<Tensor> {
    if !qkv.device().is_cpu() {
        return composed::attention(qkv, heads);
    }
    attention::apply(&qkv.contiguous()?, heads)
}

/// Layer norm over the last dimension (no affine, `eps`) modulated per sample:
/// `norm(x) * (1 + scale) + shift`, with `x` `[B, S, d]` and `shift`, `scale` `[B, 1, d]`.
pub fn ln_modulate(x: &Tensor, shift: &Tensor, scale: &Tensor, eps: f32) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return composed::ln_modulate(x, shift, scale, eps);
    }
    norm::apply(&x.contiguous()?, &shift.contiguous()?, &scale.contiguous()?, eps)
}

/// `x + y * gate`, with `x`, `y` `[B, S, d]` and `gate` `[B, 1, d]` (the adaLN-gated residual).
pub fn gated_add(x: &Tensor, y: &Tensor, gate: &Tensor) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return composed::gated_add(x, y, gate);
    }
    pointwise::gated_add(&x.contiguous()?, &y.contiguous()?, &gate.contiguous()?)
}

/// SiLU, `x * sigmoid(x)`, element-wise.
pub fn silu(x: &Tensor) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return Ok(x.silu()?);
    }
    pointwise::silu(&x.contiguous()?)
}

/// A 3x3 convolution with padding 1 and `stride` (1 or 2) plus bias: `x [B, C, H, W]`, `w [O, C,
/// 3, 3]`, `b [O]`. On the CPU, where no operand takes part in a gradient (`track_op`), it runs
/// the fused im2col + GEMM kernel; otherwise candle's `conv2d` (same function).
pub fn conv3x3(x: &Tensor, w: &Tensor, b: &Tensor, stride: usize) -> Result<Tensor> {
    let tracked = x.track_op() || w.track_op() || b.track_op();
    if tracked || !x.device().is_cpu() || x.dtype() != candle_core::DType::F32 || !(1..=2).contains(&stride) {
        let y = x.conv2d(w, 1, stride, 1, 1)?;
        return Ok(y.broadcast_add(&b.reshape((1, b.elem_count(), 1, 1))?)?);
    }
    Ok(x.contiguous()?.apply_op3_no_bwd(&w.contiguous()?, &b.contiguous()?, &conv::Conv3x3 { stride })?)
}

/// The f32 elements of a contiguous CPU operand of a custom op's forward pass.
fn slice<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{op}: operand is not contiguous"),
    }
}

/// A read lock on a contiguous f32 CPU tensor's elements (for the backward passes, which receive
/// tensors rather than storages).
struct Host<'a> {
    storage: StorageRef<'a>,
    layout: &'a Layout,
}

impl<'a> Host<'a> {
    fn new(t: &'a Tensor) -> Host<'a> {
        let (storage, layout) = t.storage_and_layout();
        Host { storage, layout }
    }

    fn slice(&self, op: &str) -> candle_core::Result<&[f32]> {
        match &*self.storage {
            Storage::Cpu(s) => slice(s, self.layout, op),
            _ => candle_core::bail!("{op}: the fused backward pass runs on the CPU only"),
        }
    }
}

/// A CPU tensor of `shape` from `data`.
fn cpu_tensor(data: Vec<f32>, shape: &[usize]) -> candle_core::Result<Tensor> {
    Tensor::from_vec(data, shape, &candle_core::Device::Cpu)
}

#[cfg(test)]
mod tests;
