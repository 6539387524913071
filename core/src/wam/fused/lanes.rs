//! Four f32 lanes: wasm SIMD (`v128`) in a wasm32 build with simd128, an array elsewhere (where
//! only the tests use it, to check the packed GEMM of [`super::packed`] natively).
//!
//! [`madd`] is `a * b + c`. With the feature `wasm-relaxed-simd` (the browser's second module, see
//! `web/build.sh`) a wasm build computes it with `f32x4.relaxed_madd`, which engines lower to one
//! fused multiply-add where the CPU has one (one rounding instead of two); every other build
//! multiplies then adds. Only the functions that call it carry the `relaxed-simd` target feature
//! (`#[target_feature]`), so both modules share one build of the dependencies.

#![allow(unsafe_code)]

#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
mod imp {
    use core::arch::wasm32::*;

    /// Four lanes.
    pub(crate) type F32x4 = v128;

    /// Lanes `s[0..4]`.
    #[inline(always)]
    pub(crate) fn load(s: &[f32]) -> F32x4 {
        assert!(s.len() >= 4);
        // SAFETY: `s` holds at least four f32s (checked above); `v128_load` has no alignment
        // requirement.
        unsafe { v128_load(s.as_ptr().cast::<v128>()) }
    }

    /// `x` in every lane.
    #[inline(always)]
    pub(crate) fn splat(x: f32) -> F32x4 {
        f32x4_splat(x)
    }

    /// All lanes zero.
    #[inline(always)]
    pub(crate) fn zero() -> F32x4 {
        f32x4_splat(0.0)
    }

    /// `a * b + c`, fused where the module has relaxed SIMD and the CPU an FMA.
    #[cfg(feature = "wasm-relaxed-simd")]
    #[inline]
    #[target_feature(enable = "relaxed-simd")]
    pub(crate) fn madd(a: F32x4, b: F32x4, c: F32x4) -> F32x4 {
        f32x4_relaxed_madd(a, b, c)
    }

    /// `a * b + c` (multiply, then add).
    #[cfg(not(feature = "wasm-relaxed-simd"))]
    #[inline(always)]
    pub(crate) fn madd(a: F32x4, b: F32x4, c: F32x4) -> F32x4 {
        f32x4_add(f32x4_mul(a, b), c)
    }

    /// The four lanes.
    #[inline(always)]
    pub(crate) fn lanes(v: F32x4) -> [f32; 4] {
        [
            f32x4_extract_lane::<0>(v),
            f32x4_extract_lane::<1>(v),
            f32x4_extract_lane::<2>(v),
            f32x4_extract_lane::<3>(v),
        ]
    }

    /// `a + b`.
    #[inline(always)]
    pub(crate) fn add(a: F32x4, b: F32x4) -> F32x4 {
        f32x4_add(a, b)
    }

    /// `a * b`.
    #[inline(always)]
    pub(crate) fn mul(a: F32x4, b: F32x4) -> F32x4 {
        f32x4_mul(a, b)
    }

    /// Writes the lanes to `s[0..4]`.
    #[inline(always)]
    pub(crate) fn store(s: &mut [f32], v: F32x4) {
        assert!(s.len() >= 4);
        // SAFETY: `s` holds at least four f32s (checked above); `v128_store` has no alignment
        // requirement.
        unsafe { v128_store(s.as_mut_ptr().cast::<v128>(), v) }
    }

    /// The lane sums of four vectors, `[sum c0, sum c1, sum c2, sum c3]`, each as
    /// `(x0 + x2) + (x1 + x3)`: two rounds of shuffles and adds.
    #[inline(always)]
    pub(crate) fn sums4(c: [F32x4; 4]) -> F32x4 {
        let s01 = f32x4_add(i32x4_shuffle::<0, 4, 1, 5>(c[0], c[1]), i32x4_shuffle::<2, 6, 3, 7>(c[0], c[1]));
        let s23 = f32x4_add(i32x4_shuffle::<0, 4, 1, 5>(c[2], c[3]), i32x4_shuffle::<2, 6, 3, 7>(c[2], c[3]));
        f32x4_add(i32x4_shuffle::<0, 1, 4, 5>(s01, s23), i32x4_shuffle::<2, 3, 6, 7>(s01, s23))
    }
}

#[cfg(not(all(target_arch = "wasm32", target_feature = "simd128")))]
mod imp {
    /// Four lanes.
    pub(crate) type F32x4 = [f32; 4];

    /// Lanes `s[0..4]`.
    #[inline(always)]
    pub(crate) fn load(s: &[f32]) -> F32x4 {
        [s[0], s[1], s[2], s[3]]
    }

    /// `x` in every lane.
    #[inline(always)]
    pub(crate) fn splat(x: f32) -> F32x4 {
        [x; 4]
    }

    /// All lanes zero.
    #[inline(always)]
    pub(crate) fn zero() -> F32x4 {
        [0.0; 4]
    }

    /// `a * b + c` (multiply, then add).
    #[inline(always)]
    pub(crate) fn madd(a: F32x4, b: F32x4, c: F32x4) -> F32x4 {
        std::array::from_fn(|i| a[i] * b[i] + c[i])
    }

    /// The four lanes.
    #[inline(always)]
    pub(crate) fn lanes(v: F32x4) -> [f32; 4] {
        v
    }

    /// `a + b`.
    #[inline(always)]
    pub(crate) fn add(a: F32x4, b: F32x4) -> F32x4 {
        std::array::from_fn(|i| a[i] + b[i])
    }

    /// `a * b`.
    #[inline(always)]
    pub(crate) fn mul(a: F32x4, b: F32x4) -> F32x4 {
        std::array::from_fn(|i| a[i] * b[i])
    }

    /// Writes the lanes to `s[0..4]`.
    #[inline(always)]
    pub(crate) fn store(s: &mut [f32], v: F32x4) {
        s[..4].copy_from_slice(&v);
    }

    /// The lane sums of four vectors, each as `(x0 + x2) + (x1 + x3)` (the wasm order).
    #[inline(always)]
    pub(crate) fn sums4(c: [F32x4; 4]) -> F32x4 {
        c.map(|x| (x[0] + x[2]) + (x[1] + x[3]))
    }
}

pub(crate) use imp::*;
