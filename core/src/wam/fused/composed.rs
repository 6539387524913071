//! The kernels of [`super`] written with candle's own differentiable ops: the fallback on non-CPU
//! devices and the reference the fused forms are tested against.

use candle_core::Tensor;

use crate::error::Result;
use crate::wam::ops;

/// See [`super::attention`].
pub fn attention(qkv: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, s, d3) = qkv.dims3()?;
    let d = d3 / 3;
    let dh = d / heads;
    let qkv = qkv.reshape((b, s, 3, heads, dh))?.permute((2, 0, 3, 1, 4))?;
    let q = (qkv.get(0)?.contiguous()? * (1.0 / (dh as f64).sqrt()))?;
    let k = qkv.get(1)?.contiguous()?;
    let v = qkv.get(2)?.contiguous()?;
    let att = ops::softmax_last_dim(&q.matmul(&k.t()?)?)?;
    Ok(att.matmul(&v)?.transpose(1, 2)?.reshape((b, s, d))?)
}

/// See [`super::ln_modulate`].
pub fn ln_modulate(x: &Tensor, shift: &Tensor, scale: &Tensor, eps: f32) -> Result<Tensor> {
    let y = ops::layer_norm(x, f64::from(eps))?;
    Ok(y.broadcast_mul(&(scale + 1.0)?)?.broadcast_add(shift)?)
}

/// See [`super::gated_add`].
pub fn gated_add(x: &Tensor, y: &Tensor, gate: &Tensor) -> Result<Tensor> {
    Ok((x + y.broadcast_mul(gate)?)?)
}
