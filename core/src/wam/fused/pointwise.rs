//! Element-wise fused ops: SiLU and the gated residual update.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::dispatch::avx2_dispatch;
use super::{Host, cpu_tensor, math, slice};
use crate::error::{Error, Result};

/// Elements per parallel task of the element-wise loops.
const CHUNK: usize = 1 << 14;

avx2_dispatch! {
    /// `y = x + y * gate` over rows of width `gate.len()`, in place.
    pub(super) fn gated_in_place(x: &[f32], gate: &[f32], y: &mut [f32]) {
        let d = gate.len();
        for (y, x) in y.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
            for ((y, x), g) in y.iter_mut().zip(x).zip(gate) {
                *y = x + *y * g;
            }
        }
    }
}

avx2_dispatch! {
    /// A linear layer's bias, then the gated residual, over rows of width `gate.len()`:
    /// `y += bias`, then `out = x + y * gate` (`y` keeps the biased output for a backward pass).
    pub(super) fn bias_gated(x: &[f32], bias: &[f32], gate: &[f32], y: &mut [f32], out: &mut [f32]) {
        let d = gate.len();
        for ((o, y), x) in out.chunks_exact_mut(d).zip(y.chunks_exact_mut(d)).zip(x.chunks_exact(d)) {
            for (((o, y), x), (b, g)) in o.iter_mut().zip(y.iter_mut()).zip(x).zip(bias.iter().zip(gate)) {
                let v = *y + b;
                *y = v;
                *o = x + v * g;
            }
        }
    }
}

avx2_dispatch! {
    /// A linear layer's bias, then SiLU, over rows of width `bias.len()`: `h += bias`, then
    /// `u = silu(h)` (`h` keeps the pre-activation for a backward pass).
    pub(super) fn bias_silu(bias: &[f32], h: &mut [f32], u: &mut [f32]) {
        let n = bias.len();
        for (u, h) in u.chunks_exact_mut(n).zip(h.chunks_exact_mut(n)) {
            for ((u, h), b) in u.iter_mut().zip(h.iter_mut()).zip(bias) {
                let v = *h + b;
                *h = v;
                *u = v * math::sigmoid(v);
            }
        }
    }
}

avx2_dispatch! {
    /// For `out = x + y * gate` with output gradient `g`: `dy = g * gate`,
    /// `dgate += sum_rows(g * y)`.
    pub(super) fn gated_bwd(y: &[f32], gate: &[f32], g: &[f32], dy: &mut [f32], dgate: &mut [f32]) {
        let d = gate.len();
        for ((dy, y), g) in dy.chunks_exact_mut(d).zip(y.chunks_exact(d)).zip(g.chunks_exact(d)) {
            for j in 0..d {
                dy[j] = g[j] * gate[j];
                dgate[j] += g[j] * y[j];
            }
        }
    }
}

avx2_dispatch! {
    /// `x = silu(x)`, in place.
    pub(super) fn silu_in_place(x: &mut [f32]) {
        for v in x.iter_mut() {
            *v *= math::sigmoid(*v);
        }
    }
}

avx2_dispatch! {
    /// For `silu(x)` with output gradient `g`: `g = g * silu'(x)`, in place.
    pub(super) fn silu_bwd_in_place(x: &[f32], g: &mut [f32]) {
        for (g, v) in g.iter_mut().zip(x) {
            let s = math::sigmoid(*v);
            *g *= s * (1.0 + v * (1.0 - s));
        }
    }
}

struct Silu;

pub(super) fn silu(x: &Tensor) -> Result<Tensor> {
    Ok(x.apply_op1(Silu)?)
}

impl CustomOp1 for Silu {
    fn name(&self) -> &'static str {
        "fused-silu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = slice(storage, layout, self.name())?;
        let mut out = x.to_vec();
        out.par_chunks_mut(CHUNK).for_each(silu_in_place);
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        let (hx, hg) = (Host::new(arg), Host::new(&grad));
        let (x, g) = (hx.slice(self.name())?, hg.slice(self.name())?);
        let mut dx = g.to_vec();
        dx.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(dx, x)| silu_bwd_in_place(x, dx));
        Ok(Some(cpu_tensor(dx, arg.dims())?))
    }
}

struct GatedAdd;

pub(super) fn gated_add(x: &Tensor, y: &Tensor, gate: &Tensor) -> Result<Tensor> {
    let (b, _, d) = x.dims3()?;
    if y.dims() != x.dims() || gate.dims() != [b, 1, d] {
        return Err(Error::Model(format!(
            "gated_add: x {:?}, y {:?}, gate {:?} do not fit",
            x.dims(),
            y.dims(),
            gate.dims()
        )));
    }
    Ok(x.apply_op3(y, gate, GatedAdd)?)
}

impl CustomOp3 for GatedAdd {
    fn name(&self) -> &'static str {
        "fused-gated-add"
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
        let (x, y, gate) =
            (slice(s1, l1, self.name())?, slice(s2, l2, self.name())?, slice(s3, l3, self.name())?);
        let dims = l1.shape().dims();
        let (s, d) = (dims[1], dims[2]);
        let mut out = y.to_vec();
        out.par_chunks_mut(s * d)
            .zip(x.par_chunks(s * d).zip(gate.par_chunks(d)))
            .for_each(|(o, (x, g))| gated_in_place(x, g, o));
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        y: &Tensor,
        gate: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let (hy, hgate, hg) = (Host::new(y), Host::new(gate), Host::new(&grad));
        let (ys, gs, g) = (hy.slice(self.name())?, hgate.slice(self.name())?, hg.slice(self.name())?);
        let (b, s, d) = y.dims3()?;
        let mut dy = vec![0f32; ys.len()];
        let mut dgate = vec![0f32; b * d];
        dy.par_chunks_mut(s * d)
            .zip(dgate.par_chunks_mut(d))
            .zip(ys.par_chunks(s * d).zip(g.par_chunks(s * d)).zip(gs.par_chunks(d)))
            .for_each(|((dy, dgt), ((y, g), gt))| gated_bwd(y, gt, g, dy, dgt));
        Ok((Some(grad.clone()), Some(cpu_tensor(dy, &[b, s, d])?), Some(cpu_tensor(dgate, &[b, 1, d])?)))
    }
}
