//! Scalar maths the fused kernels share, written so that the compiler vectorises the loops that call
//! it: a branch-free `exp` (Cephes' `expf` range reduction and polynomial, relative error ~2e-7),
//! the logistic function built on it, and lane-wise sums.

/// Lanes of the partial sums (a multiple of every SIMD width we target).
const LANES: usize = 16;

/// `e^x` for finite `x`, branch-free (arguments beyond +-87.3 saturate to `e^+-87.3`).
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 * 2^23: adding and subtracting it rounds to the nearest integer without a libm call.
    const ROUND: f32 = 12_582_912.0;
    // 2^23: a float in [2^23, 2^24) holds the integer part of its value in its mantissa bits.
    const MANTISSA: f32 = 8_388_608.0;
    let x = x.clamp(-87.3, 87.3);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.987_569_2e-4;
    let p = p * r + 1.398_2e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let p = p * r * r + r + 1.0;
    // 2^n from the bits of n + 127 (in [1, 254]) read out of a float's mantissa: no float-to-int
    // conversion, so the loops around it vectorise.
    let biased = (n + 127.0 + MANTISSA).to_bits() - MANTISSA.to_bits();
    p * f32::from_bits(biased << 23)
}

/// The logistic function `1 / (1 + e^-x)`.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `sum(a)`, accumulated in [`LANES`] partial sums.
#[inline(always)]
pub(crate) fn sum(a: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let chunks = a.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (s, v) in acc.iter_mut().zip(c) {
            *s += v;
        }
    }
    acc.iter().sum::<f32>() + rest.iter().sum::<f32>()
}

/// `sum(a * b)`, accumulated in [`LANES`] partial sums.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let rest: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for ((s, p), q) in acc.iter_mut().zip(x).zip(y) {
            *s += p * q;
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// `max(a)` (`-inf` for an empty slice; NaNs are skipped).
///
/// A comparison and a select rather than `f32::max`: `f32::max`'s signed-zero and NaN rules have
/// no wasm simd128 instruction, so a wasm build calls `fmaxf` per element, while `v > m ? v : m`
/// is one `maxps` on x86 and one `f32x4.pmax` in wasm.
#[inline(always)]
pub(crate) fn max(a: &[f32]) -> f32 {
    let pick = |m: f32, v: f32| if v > m { v } else { m };
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = a.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (s, v) in acc.iter_mut().zip(c) {
            *s = pick(*s, *v);
        }
    }
    acc.iter().chain(rest).fold(f32::NEG_INFINITY, |m, v| pick(m, *v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate_over_the_useful_range() {
        let mut worst = 0f64;
        for i in -8000..=8000 {
            let x = i as f32 * 0.0109;
            let want = f64::from(x).exp();
            worst = worst.max(((f64::from(exp(x)) - want) / want).abs());
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        assert!(exp(-1e4) >= 0.0 && exp(-1e4) < 1e-37 && exp(1e4).is_finite());
        assert!(
            (sigmoid(0.0) - 0.5).abs() < 1e-7
                && sigmoid(-200.0) < 1e-30
                && (sigmoid(200.0) - 1.0).abs() < 1e-7
        );
    }

    #[test]
    fn reductions_match_sequential_sums() {
        let a: Vec<f32> = (0..37).map(|i| (i as f32 * 0.7).sin()).collect();
        let b: Vec<f32> = (0..37).map(|i| (i as f32 * 0.3).cos()).collect();
        assert!((sum(&a) - a.iter().sum::<f32>()).abs() < 1e-5);
        assert!((dot(&a, &b) - a.iter().zip(&b).map(|(x, y)| x * y).sum::<f32>()).abs() < 1e-5);
        assert_eq!(max(&a), a.iter().cloned().fold(f32::NEG_INFINITY, f32::max));
        assert_eq!(max(&[]), f32::NEG_INFINITY);
    }
}
