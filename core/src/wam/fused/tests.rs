//! Every fused kernel against its composed form (values and gradients, the composed form in f64)
//! and against central finite differences of the fused form itself.

use candle_core::{DType, Device, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::composed;
use crate::rng::gaussian;

/// A kernel under test: its fused form and its composed form over the same inputs.
type Kernel = fn(&[Tensor]) -> crate::error::Result<Tensor>;

fn randn(shape: &[usize], std: f32, seed: u64) -> Tensor {
    let n = shape.iter().product();
    Tensor::from_vec(gaussian(&mut ChaCha8Rng::seed_from_u64(seed), n, std), shape, &Device::Cpu).unwrap()
}

fn max_abs(t: &Tensor) -> f32 {
    t.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_dtype(DType::F32).unwrap().to_scalar().unwrap()
}

/// A fixed random weighting of the output, so the loss `sum(w * f(x))` has non-trivial gradients.
fn loss(y: &Tensor, seed: u64) -> Tensor {
    let w = randn(y.dims(), 1.0, seed).to_dtype(y.dtype()).unwrap();
    (y * w).unwrap().sum_all().unwrap()
}

/// Checks values and gradients of `fused` against `composed` (in f64), and the fused gradients
/// against central finite differences on a few coordinates of every input.
fn check(fused: Kernel, composed: Kernel, inputs: &[Tensor], tol: f32) {
    let vars: Vec<Var> = inputs.iter().map(|t| Var::from_tensor(t).unwrap()).collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let y = fused(&ts).unwrap();
    let vars64: Vec<Var> =
        inputs.iter().map(|t| Var::from_tensor(&t.to_dtype(DType::F64).unwrap()).unwrap()).collect();
    let ts64: Vec<Tensor> = vars64.iter().map(|v| v.as_tensor().clone()).collect();
    let y64 = composed(&ts64).unwrap();
    let scale = max_abs(&y64).max(1.0);
    let err = max_abs(&(y64.to_dtype(DType::F32).unwrap() - &y).unwrap());
    assert!(err <= tol * scale, "forward: max error {err} (scale {scale})");

    let g = loss(&y, 99).backward().unwrap();
    let g64 = loss(&y64, 99).backward().unwrap();
    for (i, (v, v64)) in vars.iter().zip(&vars64).enumerate() {
        let a = g.get(v.as_tensor()).expect("fused gradient");
        let b = g64.get(v64.as_tensor()).expect("composed gradient").to_dtype(DType::F32).unwrap();
        assert_eq!(a.dims(), b.dims(), "input {i}: gradient shape");
        let scale = max_abs(&b).max(1e-3);
        let err = max_abs(&(a - &b).unwrap());
        assert!(err <= tol * scale, "input {i}: gradient error {err} (scale {scale})");

        // Finite differences of the fused form (f32, so a coarse step and tolerance).
        let flat = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let n = flat.len();
        for k in [0, n / 3, n / 2, n - 1] {
            let eval = |h: f32| -> f32 {
                let mut xs: Vec<Tensor> = inputs.to_vec();
                let mut data = xs[i].flatten_all().unwrap().to_vec1::<f32>().unwrap();
                data[k] += h;
                xs[i] = Tensor::from_vec(data, xs[i].dims(), &Device::Cpu).unwrap();
                loss(&fused(&xs).unwrap(), 99).to_scalar::<f32>().unwrap()
            };
            let h = 1e-2;
            let num = (eval(h) - eval(-h)) / (2.0 * h);
            assert!(
                (num - flat[k]).abs() <= 2e-2 * (1.0 + num.abs()),
                "input {i}[{k}]: numeric {num} vs {}",
                flat[k]
            );
        }
    }
}

#[test]
fn attention_matches_composed_and_finite_differences() {
    // 2 samples, 7 tokens, 3 heads of 4 features (d = 12).
    let qkv = randn(&[2, 7, 36], 1.0, 1);
    check(|t| super::attention(&t[0], 3), |t| composed::attention(&t[0], 3), &[qkv], 1e-5);
    // Shapes the SIMD chunks do not divide, one head.
    let qkv = randn(&[3, 19, 15], 2.0, 2);
    check(|t| super::attention(&t[0], 1), |t| composed::attention(&t[0], 1), &[qkv], 1e-5);
    assert!(super::attention(&randn(&[1, 2, 10], 1.0, 3), 3).is_err());
}

#[test]
fn ln_modulate_matches_composed_and_finite_differences() {
    let x = (randn(&[3, 5, 37], 1.5, 4) + 0.7).unwrap();
    let shift = randn(&[3, 1, 37], 0.5, 5);
    let scale = randn(&[3, 1, 37], 0.5, 6);
    check(
        |t| super::ln_modulate(&t[0], &t[1], &t[2], 1e-6),
        |t| composed::ln_modulate(&t[0], &t[1], &t[2], 1e-6),
        &[x, shift, scale],
        1e-5,
    );
    assert!(
        super::ln_modulate(
            &randn(&[2, 3, 4], 1.0, 0),
            &randn(&[2, 4], 1.0, 0),
            &randn(&[2, 1, 4], 1.0, 0),
            1e-6
        )
        .is_err()
    );
}

#[test]
fn gated_add_and_silu_match_composed_and_finite_differences() {
    let (x, y, gate) = (randn(&[2, 6, 21], 1.0, 7), randn(&[2, 6, 21], 1.0, 8), randn(&[2, 1, 21], 1.0, 9));
    check(
        |t| super::gated_add(&t[0], &t[1], &t[2]),
        |t| composed::gated_add(&t[0], &t[1], &t[2]),
        &[x, y, gate],
        1e-6,
    );
    let x = randn(&[5, 1000], 4.0, 10);
    check(|t| super::silu(&t[0]), |t| Ok(t[0].silu()?), &[x], 1e-6);
}

#[test]
fn non_contiguous_inputs_are_handled() {
    // A transposed view goes through `contiguous()` before the kernel.
    let x = randn(&[2, 21, 6], 1.0, 11).transpose(1, 2).unwrap();
    let want = x.silu().unwrap();
    let got = super::silu(&x).unwrap();
    assert!(max_abs(&(want - got).unwrap()) < 1e-6);
}

/// The block of [`super::block`] written with composed candle ops, parameters unpacked from the
/// packed vector (the reference of the fused block).
fn composed_block(
    x: &Tensor,
    m: &Tensor,
    params: &Tensor,
    shape: super::BlockShape,
) -> crate::error::Result<Tensor> {
    let (d, f) = (shape.d, shape.mlp);
    let mut at = 0;
    let mut take = |dims: &[usize]| -> crate::error::Result<Tensor> {
        let n: usize = dims.iter().product();
        at += n;
        Ok(params.narrow(0, at - n, n)?.reshape(dims)?)
    };
    let lin = |x: &Tensor, w: &Tensor, b: &Tensor| -> crate::error::Result<Tensor> {
        let (bs, s, k) = x.dims3()?;
        Ok(x.reshape((bs * s, k))?.matmul(&w.t()?)?.broadcast_add(b)?.reshape((bs, s, w.dim(0)?))?)
    };
    let (qw, qb, pw, pb) = (take(&[3 * d, d])?, take(&[3 * d])?, take(&[d, d])?, take(&[d])?);
    let (w1, b1, w2, b2) = (take(&[f, d])?, take(&[f])?, take(&[d, f])?, take(&[d])?);
    let part = |i: usize| m.narrow(1, i, 1);
    let y = composed::ln_modulate(x, &part(0)?, &part(1)?, 1e-6)?;
    let y = composed::attention(&lin(&y, &qw, &qb)?, shape.heads)?;
    let x = composed::gated_add(x, &lin(&y, &pw, &pb)?, &part(2)?)?;
    let y = composed::ln_modulate(&x, &part(3)?, &part(4)?, 1e-6)?;
    let y = lin(&lin(&y, &w1, &b1)?.silu()?, &w2, &b2)?;
    composed::gated_add(&x, &y, &part(5)?)
}

#[test]
fn fused_block_matches_composed_and_finite_differences() {
    let shape = super::BlockShape { d: 12, heads: 3, mlp: 20 };
    let n = super::Packing::new(shape).len();
    let x = randn(&[2, 5, 12], 1.0, 21);
    let m = randn(&[2, 6, 12], 0.3, 22);
    let params = randn(&[n], 0.3, 23);
    for save in [true, false] {
        let kernel: Kernel = if save {
            |t| super::block(&t[0], &t[1], &t[2], super::BlockShape { d: 12, heads: 3, mlp: 20 }, 1e-6, true)
        } else {
            |t| super::block(&t[0], &t[1], &t[2], super::BlockShape { d: 12, heads: 3, mlp: 20 }, 1e-6, false)
        };
        check(
            kernel,
            |t| composed_block(&t[0], &t[1], &t[2], super::BlockShape { d: 12, heads: 3, mlp: 20 }),
            &[x.clone(), m.clone(), params.clone()],
            2e-5,
        );
    }
    let bad = super::block(&x, &m.narrow(1, 0, 5).unwrap(), &params, shape, 1e-6, true);
    assert!(bad.is_err());
}

#[test]
fn the_fused_convolution_matches_candles_at_every_edge() {
    // Odd and even sides, non-square maps, one-pixel maps, both strides.
    for (i, &(n, c, o, h, w)) in
        [(2, 3, 4, 7, 7), (1, 5, 2, 8, 5), (3, 2, 3, 1, 1), (1, 4, 6, 2, 9)].iter().enumerate()
    {
        let seed = 10 * i as u64;
        let (x, wt, b) = (
            randn(&[n, c, h, w], 1.0, seed),
            randn(&[o, c, 3, 3], 0.5, seed + 1),
            randn(&[o], 1.0, seed + 2),
        );
        for stride in [1, 2] {
            let fused = x.apply_op3_no_bwd(&wt, &b, &super::conv::Conv3x3 { stride }).unwrap();
            let want = x
                .to_dtype(DType::F64)
                .unwrap()
                .conv2d(&wt.to_dtype(DType::F64).unwrap(), 1, stride, 1, 1)
                .unwrap();
            let want =
                want.broadcast_add(&b.to_dtype(DType::F64).unwrap().reshape((1, o, 1, 1)).unwrap()).unwrap();
            assert_eq!(fused.dims(), want.dims(), "case {i}, stride {stride}");
            let err = max_abs(&(want.to_dtype(DType::F32).unwrap() - &fused).unwrap());
            assert!(err < 1e-5 * max_abs(&want).max(1.0), "case {i}, stride {stride}: max error {err}");
            // The public entry takes the kernel for untracked operands and candle's for tracked ones.
            let entry = super::conv3x3(&x, &wt, &b, stride).unwrap();
            assert_eq!(max_abs(&(&entry - &fused).unwrap()), 0.0);
            let v = Var::from_tensor(&x).unwrap();
            let tracked = super::conv3x3(v.as_tensor(), &wt, &b, stride).unwrap();
            assert!(tracked.track_op(), "a tracked input keeps its gradient path");
            assert!(max_abs(&(&tracked - &fused).unwrap()) < 1e-5 * max_abs(&want).max(1.0));
        }
    }
}
