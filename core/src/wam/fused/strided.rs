//! A bounds-checked, safe entry to the `gemm` crate's f32 kernel for strided matrices (in a wasm
//! build with simd128, to the packed kernel of [`super::packed`] instead).
//!
//! The fused attention multiplies per-head views of a `[S, 3d]` QKV block (row stride `3d`) without
//! copying them out, so it needs general row/column strides, which candle's `matmul` does not take;
//! the fused block multiplies `[rows, in]` activations by transposed weights the same way. Every
//! call here checks that each element the kernel can touch lies inside its slice before it hands
//! raw pointers to `gemm`.

#![allow(unsafe_code)]

/// A read-only strided `rows x cols` view into a slice: element `(i, j)` is
/// `data[offset + i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct View<'a> {
    pub data: &'a [f32],
    pub offset: usize,
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> View<'a> {
    /// A row-major view with row stride `rs` (columns contiguous).
    pub(crate) fn rows(data: &'a [f32], offset: usize, rows: usize, cols: usize, rs: usize) -> View<'a> {
        View { data, offset, rows, cols, rs, cs: 1 }
    }

    /// The transpose of this view (no data moves).
    pub(crate) fn t(self) -> View<'a> {
        View { rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs, ..self }
    }

    /// Index of the last element plus one (0 for an empty view).
    fn end(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            return self.offset;
        }
        self.offset + (self.rows - 1) * self.rs + (self.cols - 1) * self.cs + 1
    }
}

/// `dst[offset + i * dst_rs + j] (+)= alpha * sum_k lhs[i, k] rhs[k, j]` for the `lhs.rows x
/// rhs.cols` block at `dst_offset` (row stride `dst_rs`, contiguous columns); with `accumulate` the
/// product is added to what `dst` holds, otherwise it overwrites it.
///
/// Single-threaded: the callers parallelise over samples.
///
/// Panics (a programming error, not bad input) if the shapes disagree or a view leaves its slice.
pub(crate) fn matmul(
    dst: &mut [f32],
    dst_offset: usize,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    alpha: f32,
    accumulate: bool,
) {
    product(dst, dst_offset, dst_rs, lhs, rhs, alpha, accumulate, gemm::Parallelism::None);
}

/// Whether candle's GEMM runs gemm's wasm SIMD (simd128) micro-kernels: true only in a wasm32
/// module built with simd128 whose gemm dispatches to them (candle-core's wasm build turns gemm's
/// `wasm-simd128-enable` on; the browser test asserts this stays so). The fused kernels' own
/// products run [`super::packed`] there.
pub fn wasm_simd_gemm() -> bool {
    cfg!(all(target_arch = "wasm32", target_feature = "simd128")) && gemm::get_wasm_simd128()
}

/// Whether this is the relaxed-SIMD wasm module, whose fused products run fused multiply-adds
/// (`f32x4.relaxed_madd`, [`super::lanes::madd`]).
pub fn wasm_relaxed_simd() -> bool {
    cfg!(all(target_arch = "wasm32", target_feature = "simd128", feature = "wasm-relaxed-simd"))
}

/// [`matmul`] of a large product, split by `gemm` over the threads of the current rayon pool.
pub(crate) fn matmul_parallel(
    dst: &mut [f32],
    dst_offset: usize,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    alpha: f32,
    accumulate: bool,
) {
    let threads = rayon::current_num_threads();
    let par = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    product(dst, dst_offset, dst_rs, lhs, rhs, alpha, accumulate, par);
}

fn product(
    dst: &mut [f32],
    dst_offset: usize,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    alpha: f32,
    accumulate: bool,
    parallelism: gemm::Parallelism,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert_eq!(rhs.rows, k, "matmul: inner dimensions differ");
    assert!(lhs.end() <= lhs.data.len() && rhs.end() <= rhs.data.len(), "matmul: operand out of bounds");
    if m == 0 || n == 0 {
        return;
    }
    let dst_end = dst_offset + (m - 1) * dst_rs + n;
    assert!(
        dst_end <= dst.len() && (m == 1 || dst_rs >= n),
        "matmul: destination out of bounds or overlapping"
    );
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                dst[dst_offset + i * dst_rs..][..n].fill(0.0);
            }
        }
        return;
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    {
        // One thread in the browser; the packed kernel's FMA where the module has relaxed SIMD.
        let _ = parallelism;
        super::packed::product(dst, dst_offset, dst_rs, lhs, rhs, alpha, accumulate);
    }
    #[cfg(not(all(target_arch = "wasm32", target_feature = "simd128")))]
    // SAFETY: the asserts above prove that every element `gemm` reads, `lhs.offset + i*rs + j*cs`
    // for i < rows, j < cols (and the same for `rhs`), lies inside its slice, and every element it
    // writes, `dst_offset + i*dst_rs + j` for i < m, j < n, lies inside `dst`; distinct (i, j) map to
    // distinct destination elements because `dst_rs >= n`. `dst` is borrowed mutably, so no operand
    // aliases it. Strides fit in `isize` because they index into live slices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr().add(dst_offset),
            1,
            dst_rs as isize,
            accumulate,
            lhs.data.as_ptr().add(lhs.offset),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr().add(rhs.offset),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            alpha,
            false,
            false,
            false,
            parallelism,
        );
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        (0..m * n).map(|ij| (0..k).map(|p| a[(ij / n) * k + p] * b[p * n + ij % n]).sum()).collect()
    }

    #[test]
    fn strided_products_match_a_naive_loop() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
        let want = naive(&a, &b, m, k, n);
        let mut dst = vec![0.0; m * n];
        matmul(&mut dst, 0, n, View::rows(&a, 0, m, k, k), View::rows(&b, 0, k, n, n), 1.0, false);
        for (x, y) in dst.iter().zip(&want) {
            assert!((x - y).abs() < 1e-5);
        }
        // Transposed operands: (b^T a^T)^T = a b, into a strided destination, accumulated twice.
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        let mut wide = vec![0.0; m * 10];
        for _ in 0..2 {
            let lhs = View::rows(&a, 0, m, k, k);
            let rhs = View::rows(&bt, 0, n, k, k).t();
            matmul(&mut wide, 2, 10, lhs, rhs, 0.5, true);
        }
        for i in 0..m {
            for j in 0..n {
                assert!((wide[2 + i * 10 + j] - want[i * n + j]).abs() < 1e-5);
            }
        }
    }

    #[test]
    #[should_panic(expected = "out of bounds")]
    fn a_view_past_its_slice_is_refused() {
        let a = vec![0.0; 6];
        let mut dst = vec![0.0; 9];
        matmul(&mut dst, 0, 3, View::rows(&a, 0, 3, 3, 3), View::rows(&a, 0, 3, 3, 3), 1.0, false);
    }
}
