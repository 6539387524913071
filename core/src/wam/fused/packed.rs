//! A packed f32 GEMM on four-lane vectors ([`super::lanes`]): the product of the wasm build, where
//! it replaces the `gemm` crate's simd128 micro-kernels (which multiply, then add) so that a module
//! built with relaxed SIMD runs fused multiply-adds (`web/build.sh` builds both modules).
//!
//! Both operands are packed once per call, the left one into [`MR`]-row panels and the right one
//! into [`NR`]-column panels, each `k` deep and zero-padded at the edges. The micro-kernel then
//! keeps an `MR x NR` block of the product in `MR * NR / 4` vector accumulators while it walks the
//! two panels. Packing costs `m k + n k` copies against the `m n k` multiply-adds of the product.
//! The shapes that dominate a prediction are `84 x 256 x 768` and its kin. There a packed column
//! panel (`k * NR` floats, at most 32 KiB for `k = 1024`) stays in L1 while every row panel passes
//! over it.

use super::lanes::{self, F32x4};
use super::strided::View;

/// Rows of the micro-kernel's block.
pub(crate) const MR: usize = 6;
/// Columns of the micro-kernel's block (two vectors).
pub(crate) const NR: usize = 8;

/// `dst[offset + i * dst_rs + j] (+)= alpha * sum_p lhs[i, p] rhs[p, j]`, as
/// [`super::strided::matmul`] (which checks shapes and bounds before it calls this).
pub(crate) fn product(
    dst: &mut [f32],
    dst_offset: usize,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    alpha: f32,
    accumulate: bool,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    if lhs.cs == 1 && rhs.rs == 1 {
        return dots(dst, dst_offset, dst_rs, lhs, rhs, alpha, accumulate);
    }
    let pa = pack_rows(lhs);
    let mut pb = vec![0f32; k * NR];
    for j0 in (0..n).step_by(NR) {
        let nr = NR.min(n - j0);
        pack_cols(rhs, j0, nr, &mut pb);
        for (ib, a) in pa.chunks_exact(k * MR).enumerate() {
            let block = kernel(a, &pb);
            let i0 = ib * MR;
            for (i, row) in block.iter().enumerate().take(MR.min(m - i0)) {
                let out = &mut dst[dst_offset + (i0 + i) * dst_rs + j0..][..nr];
                if accumulate {
                    out.iter_mut().zip(row).for_each(|(o, v)| *o += alpha * v);
                } else {
                    out.iter_mut().zip(row).for_each(|(o, v)| *o = alpha * v);
                }
            }
        }
    }
}

/// Rows of the dot-product kernel's block.
const DR: usize = 2;
/// Columns of the dot-product kernel's block.
const DC: usize = 4;

/// [`product`] when both operands are contiguous along the depth (`x W^T`, `Q K^T`): dot products
/// of `DR` left rows with `DC` right columns at a time, four depths per vector, no packing; each
/// row's `DC` sums leave the kernel as one vector and are stored as one.
#[cfg_attr(
    all(target_arch = "wasm32", feature = "wasm-relaxed-simd"),
    target_feature(enable = "relaxed-simd")
)]
fn dots(
    dst: &mut [f32],
    dst_offset: usize,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    alpha: f32,
    accumulate: bool,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    let row = |i: usize| &lhs.data[lhs.offset + i * lhs.rs..][..k];
    let col = |j: usize| &rhs.data[rhs.offset + j * rhs.cs..][..k];
    let va = lanes::splat(alpha);
    let mut put = |i: usize, j0: usize, nc: usize, v: F32x4| {
        let out = &mut dst[dst_offset + i * dst_rs + j0..][..nc];
        if nc == DC {
            let v = lanes::mul(va, v);
            lanes::store(out, if accumulate { lanes::add(lanes::load(out), v) } else { v });
        } else {
            for (o, x) in out.iter_mut().zip(lanes::lanes(v)) {
                *o = if accumulate { *o + alpha * x } else { alpha * x };
            }
        }
    };
    for j0 in (0..n).step_by(DC) {
        let cols: [&[f32]; DC] = std::array::from_fn(|c| col((j0 + c).min(n - 1)));
        let nc = DC.min(n - j0);
        let mut i0 = 0;
        while i0 + DR <= m {
            let block = dot_block::<DR>(std::array::from_fn(|r| row(i0 + r)), cols);
            for (r, v) in block.into_iter().enumerate() {
                put(i0 + r, j0, nc, v);
            }
            i0 += DR;
        }
        for i in i0..m {
            put(i, j0, nc, dot_block::<1>([row(i)], cols)[0]);
        }
    }
}

/// The `R x DC` dot products of `R` rows and `DC` (= 4) columns of the same length, one vector of
/// `DC` sums per row.
#[cfg_attr(
    all(target_arch = "wasm32", feature = "wasm-relaxed-simd"),
    target_feature(enable = "relaxed-simd"),
    inline
)]
#[cfg_attr(not(all(target_arch = "wasm32", feature = "wasm-relaxed-simd")), inline(always))]
fn dot_block<const R: usize>(rows: [&[f32]; R], cols: [&[f32]; DC]) -> [F32x4; R] {
    let k = cols[0].len();
    let k4 = k - k % 4;
    let mut acc = [[lanes::zero(); DC]; R];
    let mut p = 0;
    while p < k4 {
        let b: [F32x4; DC] = std::array::from_fn(|c| lanes::load(&cols[c][p..p + 4]));
        for (acc, row) in acc.iter_mut().zip(&rows) {
            let a = lanes::load(&row[p..p + 4]);
            for (acc, b) in acc.iter_mut().zip(&b) {
                *acc = lanes::madd(a, *b, *acc);
            }
        }
        p += 4;
    }
    std::array::from_fn(|r| {
        let sums = lanes::sums4(acc[r]);
        if k4 == k {
            return sums;
        }
        let tail: [f32; DC] = std::array::from_fn(|c| (k4..k).map(|q| rows[r][q] * cols[c][q]).sum());
        lanes::add(sums, lanes::load(&tail))
    })
}

/// The rows of `v` in panels of [`MR`]: panel `b`, depth `p`, row `i` at `(b k + p) MR + i`;
/// rows past the end are zero.
fn pack_rows(v: View<'_>) -> Vec<f32> {
    let (m, k) = (v.rows, v.cols);
    let mut out = vec![0f32; m.div_ceil(MR) * MR * k];
    for (b, panel) in out.chunks_exact_mut(k * MR).enumerate() {
        for i in 0..MR.min(m - b * MR) {
            let r = v.offset + (b * MR + i) * v.rs;
            let dst = panel.iter_mut().skip(i).step_by(MR);
            if v.cs == 1 {
                dst.zip(&v.data[r..r + k]).for_each(|(d, &x)| *d = x);
            } else {
                dst.enumerate().for_each(|(p, d)| *d = v.data[r + p * v.cs]);
            }
        }
    }
    out
}

/// Columns `j0..j0 + nr` of `v` into `out` (`k * NR`): depth `p`, column `j` at `p NR + j`;
/// columns past `nr` are zero.
fn pack_cols(v: View<'_>, j0: usize, nr: usize, out: &mut [f32]) {
    if nr < NR {
        out.fill(0.0);
    }
    if v.cs == 1 && v.rs != 1 {
        // Row-major: each depth's columns are contiguous; copy them as rows.
        for (p, d) in out.chunks_exact_mut(NR).enumerate() {
            d[..nr].copy_from_slice(&v.data[v.offset + p * v.rs + j0..][..nr]);
        }
        return;
    }
    let k = v.rows;
    for j in 0..nr {
        let c = v.offset + (j0 + j) * v.cs;
        let dst = out.iter_mut().skip(j).step_by(NR);
        if v.rs == 1 {
            dst.zip(&v.data[c..c + k]).for_each(|(d, &x)| *d = x);
        } else {
            dst.enumerate().for_each(|(p, d)| *d = v.data[c + p * v.rs]);
        }
    }
}

/// The `MR x NR` product of a packed row panel and a packed column panel of the same depth.
#[inline(never)]
#[cfg_attr(
    all(target_arch = "wasm32", feature = "wasm-relaxed-simd"),
    target_feature(enable = "relaxed-simd")
)]
fn kernel(a: &[f32], b: &[f32]) -> [[f32; NR]; MR] {
    let mut c: [[F32x4; 2]; MR] = [[lanes::zero(); 2]; MR];
    for (a, b) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        let (b0, b1) = (lanes::load(&b[..4]), lanes::load(&b[4..]));
        for (ci, &ai) in c.iter_mut().zip(a) {
            let ai = lanes::splat(ai);
            ci[0] = lanes::madd(ai, b0, ci[0]);
            ci[1] = lanes::madd(ai, b1, ci[1]);
        }
    }
    c.map(|[lo, hi]| {
        let (lo, hi) = (lanes::lanes(lo), lanes::lanes(hi));
        [lo[0], lo[1], lo[2], lo[3], hi[0], hi[1], hi[2], hi[3]]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: View<'_>, b: View<'_>) -> Vec<f32> {
        let at = |v: View<'_>, i: usize, j: usize| v.data[v.offset + i * v.rs + j * v.cs];
        let mut out = vec![0f32; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                out[i * b.cols + j] = (0..a.cols).map(|p| at(a, i, p) * at(b, p, j)).sum();
            }
        }
        out
    }

    #[test]
    fn packed_products_match_a_naive_loop_at_every_edge() {
        let data: Vec<f32> = (0..40_000).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
        // Edges in both dimensions (m, n not multiples of MR, NR), depth 1, strided and transposed
        // operands (a weight `[n, k]` read as `k x n`, as the fused block's linear layers do).
        let shapes = [(1, 1, 1), (5, 3, 7), (6, 8, 8), (13, 17, 19), (84, 32, 24), (7, 64, 9), (12, 5, 16)];
        for (case, &(m, k, n)) in shapes.iter().cycle().take(3 * shapes.len()).enumerate() {
            // Row-major lhs with a row stride, or a transposed one; rhs transposed, row-major, or
            // read through a transposed strided view.
            let (a, b) = match case / shapes.len() {
                0 => (View::rows(&data, 3, m, k, k + 2), View::rows(&data, 11, n, k, k).t()),
                1 => (View::rows(&data, 3, k, m, m).t(), View::rows(&data, 5, k, n, n + 1)),
                _ => (View::rows(&data, 7, m, k, k), View::rows(&data, 2, n, k, k + 3).t()),
            };
            let want = naive(a, b);
            let mut dst = vec![9.0f32; m * (n + 3) + 1];
            product(&mut dst, 1, n + 3, a, b, 1.0, false);
            for i in 0..m {
                for j in 0..n {
                    let got = dst[1 + i * (n + 3) + j];
                    assert!((got - want[i * n + j]).abs() < 1e-4, "({m},{k},{n}) at ({i},{j})");
                }
                // Columns past n keep what they held.
                assert!(dst[1 + i * (n + 3) + n..][..3].iter().all(|&x| x == 9.0));
            }
            // Accumulating half of the product twice gives it again.
            let mut acc = vec![0f32; m * n];
            for _ in 0..2 {
                product(&mut acc, 0, n, a, b, 0.5, true);
            }
            for (x, y) in acc.iter().zip(&want) {
                assert!((x - y).abs() < 1e-4);
            }
        }
    }
}
