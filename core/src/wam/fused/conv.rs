//! The tokenizer's 3x3 convolution (padding 1, stride 1 or 2) for inference: per image, an
//! im2col copy built row by row, then one GEMM into the bias-filled NCHW output.
//!
//! candle's CPU convolution gathers its im2col tiles one scalar at a time and copies the GEMM's
//! result out one scalar at a time; at the tokenizer's sizes (16x16 and 8x8 maps, 16-128 channels)
//! that bookkeeping cost more than the GEMMs, about 9% of a whole prediction. Here a patch row of
//! channel `c`, tap `(kh, kw)` is the input plane shifted by the tap: for stride 1, each output row
//! is one contiguous copy; the product `W [O, 9C] x col [9C, HW]` lands directly in the output, on
//! top of the bias. Forward only: the tokenizer's callers use it where nothing needs a gradient.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape};
use rayon::prelude::*;

use super::slice;
use super::strided::{View, matmul};

/// The op: 3x3 kernel, padding 1, `stride` 1 or 2; operands `x [B, C, H, W]`, `w [O, C, 3, 3]`,
/// `b [O]`.
pub(super) struct Conv3x3 {
    pub stride: usize,
}

/// Output side of a 3x3, padding-1 convolution.
pub(super) fn out_side(side: usize, stride: usize) -> usize {
    (side - 1) / stride + 1
}

/// Fills `col [9C, Ho*Wo]` with the patches of one `[C, H, W]` image.
fn im2col(x: &[f32], c: usize, h: usize, w: usize, stride: usize, col: &mut [f32]) {
    let (ho, wo) = (out_side(h, stride), out_side(w, stride));
    let p = ho * wo;
    for ch in 0..c {
        let plane = &x[ch * h * w..][..h * w];
        for kh in 0..3 {
            for kw in 0..3 {
                let row = &mut col[((ch * 3 + kh) * 3 + kw) * p..][..p];
                for oy in 0..ho {
                    let out = &mut row[oy * wo..][..wo];
                    let iy = (oy * stride + kh) as isize - 1;
                    if iy < 0 || iy >= h as isize {
                        out.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * w..][..w];
                    // Output columns whose input column `ox * stride + kw - 1` is inside the row.
                    let first = usize::from(kw == 0);
                    // Exclusive end: ox * stride + kw - 1 <= w - 1.
                    let last = if w >= kw { ((w - kw) / stride + 1).min(wo) } else { 0 }.max(first);
                    out[..first].fill(0.0);
                    out[last..].fill(0.0);
                    if stride == 1 {
                        let s = first + kw - 1;
                        out[first..last].copy_from_slice(&src[s..s + (last - first)]);
                    } else {
                        for (ox, o) in out.iter_mut().enumerate().take(last).skip(first) {
                            *o = src[ox * stride + kw - 1];
                        }
                    }
                }
            }
        }
    }
}

impl CustomOp3 for Conv3x3 {
    fn name(&self) -> &'static str {
        "conv3x3"
    }

    fn cpu_fwd(
        &self,
        xs: &CpuStorage,
        xl: &Layout,
        ws: &CpuStorage,
        wl: &Layout,
        bs: &CpuStorage,
        bl: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, c, h, w) = xl.shape().dims4()?;
        let (o, wc, k1, k2) = wl.shape().dims4()?;
        if wc != c || k1 != 3 || k2 != 3 || bl.shape().dims() != [o] || !(1..=2).contains(&self.stride) {
            candle_core::bail!("conv3x3: x {:?}, w {:?}, b {:?}", xl.shape(), wl.shape(), bl.shape());
        }
        let (x, wt, b) = (slice(xs, xl, "conv3x3")?, slice(ws, wl, "conv3x3")?, slice(bs, bl, "conv3x3")?);
        let (ho, wo) = (out_side(h, self.stride), out_side(w, self.stride));
        let (p, k) = (ho * wo, 9 * c);
        let mut out = vec![0f32; n * o * p];
        out.par_chunks_mut(o * p).zip(x.par_chunks(c * h * w)).for_each_init(
            || vec![0f32; k * p],
            |col, (dst, img)| {
                im2col(img, c, h, w, self.stride, col);
                for (row, bias) in dst.chunks_exact_mut(p).zip(b) {
                    row.fill(*bias);
                }
                matmul(dst, 0, p, View::rows(wt, 0, o, k, k), View::rows(col, 0, k, p, p), 1.0, true);
            },
        );
        Ok((CpuStorage::F32(out), Shape::from((n, o, ho, wo))))
    }
}
