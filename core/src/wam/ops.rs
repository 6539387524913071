//! Differentiable building blocks made only of candle ops that have backward passes.
//!
//! candle 0.11's `candle_nn::LayerNorm`, `candle_nn::ops::softmax_last_dim` and `rms_norm` are fused
//! custom ops whose backward passes give no gradient to their inputs or affine parameters, so the
//! WAM uses the compositions here instead (the affine scale and shift are applied by the callers). [`seeded_var_builder`] makes parameter initialisation
//! reproducible (candle's CPU random generator cannot be seeded), and [`vars_without_grad`] checks
//! that every trainable tensor receives a gradient.

use std::collections::HashMap;

use candle_core::{D, DType, Device, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// Layer normalisation over the last dimension, without affine parameters.
pub fn layer_norm(x: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    Ok(xc.broadcast_div(&(var + eps)?.sqrt()?)?)
}

/// Softmax over the last dimension: `exp(x - max) / sum(exp(x - max))` (the max is detached; it
/// cancels in the gradient).
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let e = x.broadcast_sub(&max)?.exp()?;
    let sum = e.sum_keepdim(D::Minus1)?;
    Ok(e.broadcast_div(&sum)?)
}

/// SiLU (`x * sigmoid(x)`), candle's native unary op, which has a backward pass.
pub fn silu(x: &Tensor) -> Result<Tensor> {
    Ok(x.silu()?)
}

/// Sub-pixel upsampling (depth to space): `[B, C*r*r, H, W]` -> `[B, C, H*r, W*r]`, with output
/// pixel `(y*r + i, x*r + j)` of channel `c` taken from input channel `c*r*r + i*r + j`.
pub fn pixel_shuffle(x: &Tensor, r: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if r == 0 || c % (r * r) != 0 {
        return Err(Error::Model(format!("pixel_shuffle: {c} channels not divisible by {r}x{r}")));
    }
    let c_out = c / (r * r);
    Ok(x.reshape((b, c_out, r, r, h, w))?.permute((0, 1, 4, 2, 5, 3))?.reshape((b, c_out, h * r, w * r))?)
}

/// The inverse of [`pixel_shuffle`] (space to depth): `[B, C, H*r, W*r]` -> `[B, C*r*r, H, W]`.
pub fn pixel_unshuffle(x: &Tensor, r: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if r == 0 || h % r != 0 || w % r != 0 {
        return Err(Error::Model(format!("pixel_unshuffle: {h}x{w} not divisible by {r}")));
    }
    let (ho, wo) = (h / r, w / r);
    Ok(x.reshape((b, c, ho, r, wo, r))?.permute((0, 1, 3, 5, 2, 4))?.reshape((b, c * r * r, ho, wo))?)
}

/// Mean squared error between two tensors of the same shape (a scalar tensor).
pub fn mse(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    Ok((a - b)?.sqr()?.mean_all()?)
}

/// A [`VarBuilder`] whose new variables go into `varmap` (as `VarBuilder::from_varmap`), but are
/// initialised from a generator seeded by `seed` and the variable's full name, so initial weights
/// are reproducible and independent of creation order. Existing variables of `varmap` are reused.
pub fn seeded_var_builder(varmap: &VarMap, seed: u64, dtype: DType, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_backend(Box::new(SeededInit { varmap: varmap.clone(), seed }), dtype, device.clone())
}

/// Names of the variables of `varmap` that `grads` holds no gradient for, or only a zero gradient.
#[cfg(test)]
pub(crate) fn vars_without_grad(
    varmap: &VarMap,
    grads: &candle_core::backprop::GradStore,
) -> Result<Vec<String>> {
    let data = varmap.data().lock().map_err(|_| Error::Model("variable map lock poisoned".into()))?;
    let mut missing = Vec::new();
    for (name, var) in data.iter() {
        let nonzero = match grads.get(var.as_tensor()) {
            Some(g) => g.abs()?.sum_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()? > 0.0,
            None => false,
        };
        if !nonzero {
            missing.push(name.clone());
        }
    }
    missing.sort();
    Ok(missing)
}

/// FNV-1a, 64-bit.
pub(crate) fn fnv1a(bytes: &[u8], basis: u64) -> u64 {
    let mut h = basis;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// The standard FNV-1a offset basis.
pub(crate) const FNV_BASIS: u64 = 0xcbf2_9ce4_8422_2325;

struct SeededInit {
    varmap: VarMap,
    seed: u64,
}

fn init_values(shape: &Shape, init: Init, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = shape.elem_count();
    let normal = |rng: &mut ChaCha8Rng, std: f64| -> f32 {
        // Box-Muller.
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random();
        (std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    };
    match init {
        Init::Const(c) => vec![c as f32; n],
        Init::Uniform { lo, up } => (0..n).map(|_| rng.random_range(lo..=up) as f32).collect(),
        Init::Randn { mean, stdev } => (0..n).map(|_| mean as f32 + normal(rng, stdev)).collect(),
        Init::Kaiming { dist, fan, non_linearity } => {
            let std = non_linearity.gain() / (fan.for_shape(shape).max(1) as f64).sqrt();
            match dist {
                candle_nn::init::NormalOrUniform::Uniform => {
                    let b = 3f64.sqrt() * std;
                    (0..n).map(|_| rng.random_range(-b..=b) as f32).collect()
                }
                candle_nn::init::NormalOrUniform::Normal => (0..n).map(|_| normal(rng, std)).collect(),
            }
        }
    }
}

impl SimpleBackend for SeededInit {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut data: std::sync::MutexGuard<'_, HashMap<String, Var>> = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("variable map lock poisoned".into()))?;
        if let Some(v) = data.get(name) {
            let t = v.as_tensor();
            if t.shape() != &s {
                candle_core::bail!("variable `{name}`: shape {:?}, expected {s:?}", t.shape());
            }
            return t.to_dtype(dtype);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(fnv1a(name.as_bytes(), FNV_BASIS ^ self.seed));
        let values = init_values(&s, h, &mut rng);
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let t = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        let data = self.varmap.data().lock().map_err(|_| candle_core::Error::Msg("lock poisoned".into()))?;
        match data.get(name) {
            Some(v) => v.as_tensor().to_dtype(dtype),
            None => candle_core::bail!("no variable `{name}`"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().map(|d| d.contains_key(name)).unwrap_or(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Tensor, b: &Tensor, tol: f32) -> bool {
        let d: f32 = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        d < tol
    }

    fn input(dev: &Device) -> Tensor {
        Tensor::new(&[[0.3f32, -1.2, 2.0, 0.5, 0.0], [4.0, 1.0, -3.0, 0.2, 0.7]], dev).unwrap()
    }

    #[test]
    fn forward_matches_candle_references() {
        let dev = Device::Cpu;
        let x = input(&dev);
        let w = Tensor::new(&[1.5f32, 0.5, -1.0, 2.0, 1.0], &dev).unwrap();
        let b = Tensor::new(&[0.1f32, 0.2, 0.3, 0.4, 0.5], &dev).unwrap();
        let ours = layer_norm(&x, 1e-5).unwrap().broadcast_mul(&w).unwrap().broadcast_add(&b).unwrap();
        let theirs = candle_nn::ops::layer_norm(&x, &w, &b, 1e-5).unwrap();
        assert!(close(&ours, &theirs, 1e-4));
        assert!(close(&softmax_last_dim(&x).unwrap(), &candle_nn::ops::softmax_last_dim(&x).unwrap(), 1e-6));
        let s = silu(&x).unwrap().to_vec2::<f32>().unwrap();
        assert!((s[0][2] - 2.0 / (1.0 + (-2.0f32).exp())).abs() < 1e-5);
        let m: f32 = mse(&x, &x.zeros_like().unwrap()).unwrap().to_scalar().unwrap();
        assert!((m - x.sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap()).abs() < 1e-6);
    }

    #[test]
    fn every_op_passes_gradients_to_inputs_and_parameters() {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, 3, DType::F32, &dev);
        let w = vb.get_with_hints(5, "ln.weight", Init::Const(1.0)).unwrap();
        let b = vb.get_with_hints(5, "ln.bias", Init::Const(0.0)).unwrap();
        let x = Var::from_tensor(&input(&dev)).unwrap();
        let target = Tensor::new(&[[1f32, 0., 0., 2., 1.], [0., 1., 3., 0., -1.]], &dev).unwrap();
        let y =
            layer_norm(x.as_tensor(), 1e-5).unwrap().broadcast_mul(&w).unwrap().broadcast_add(&b).unwrap();
        let y = softmax_last_dim(&y).unwrap();
        let y = (silu(&y).unwrap() + layer_norm(x.as_tensor(), 1e-5).unwrap()).unwrap();
        let grads = mse(&y, &target).unwrap().backward().unwrap();
        assert!(vars_without_grad(&varmap, &grads).unwrap().is_empty());
        let gx = grads.get(x.as_tensor()).unwrap();
        assert!(gx.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
        // A fresh variable nobody used is reported.
        let _unused = vb.get_with_hints(3, "unused", Init::Const(0.5)).unwrap();
        assert_eq!(vars_without_grad(&varmap, &grads).unwrap(), vec!["unused".to_string()]);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let dev = Device::Cpu;
        let x0: Vec<f64> = vec![0.3, -1.2, 2.0, 0.5, 0.1, 4.0, 1.0, -3.0];
        let t = Tensor::new(&[0.2f64, -0.7, 1.1, 0.4, 0.9, -0.3, 0.05, 0.6], &dev)
            .unwrap()
            .reshape((2, 4))
            .unwrap();
        let f = |x: &Tensor| -> Tensor {
            let y = (softmax_last_dim(x).unwrap() * 3.0).unwrap();
            let y = layer_norm(&(y + x).unwrap(), 1e-5).unwrap();
            (silu(&y).unwrap() * &t).unwrap().sum_all().unwrap()
        };
        let x = Var::from_tensor(&Tensor::from_vec(x0.clone(), (2, 4), &dev).unwrap()).unwrap();
        let g = f(x.as_tensor()).backward().unwrap().get(x.as_tensor()).unwrap().flatten_all().unwrap();
        let g = g.to_vec1::<f64>().unwrap();
        for i in 0..x0.len() {
            let eval = |d: f64| {
                let mut v = x0.clone();
                v[i] += d;
                f(&Tensor::from_vec(v, (2, 4), &dev).unwrap()).to_scalar::<f64>().unwrap()
            };
            let num = (eval(1e-5) - eval(-1e-5)) / 2e-5;
            assert!((num - g[i]).abs() < 1e-5 * (1.0 + num.abs()), "d/dx{i}: {num} vs {}", g[i]);
        }
    }

    #[test]
    fn pixel_shuffle_layout_and_gradient() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::arange(0f32, 16., &dev).unwrap().reshape((1, 8, 1, 2)).unwrap())
            .unwrap();
        let y = pixel_shuffle(x.as_tensor(), 2).unwrap();
        assert_eq!(y.dims(), &[1, 2, 2, 4]);
        // Channel c*4 + i*2 + j goes to (i, x*2 + j); input value = channel*2 + x.
        let v = y.squeeze(0).unwrap().to_vec3::<f32>().unwrap();
        assert_eq!(v[0][0], vec![0., 2., 1., 3.]);
        assert_eq!(v[1][1], vec![12., 14., 13., 15.]);
        let g = (y.sqr().unwrap().sum_all().unwrap()).backward().unwrap();
        assert_eq!(g.get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()[5], 10.0);
        assert!(pixel_shuffle(x.as_tensor(), 3).is_err());
        let back = pixel_unshuffle(&y, 2).unwrap();
        assert_eq!(
            back.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            (0..16).map(|v| v as f32).collect::<Vec<_>>()
        );
        assert!(pixel_unshuffle(&y, 3).is_err());
    }

    #[test]
    fn seeded_init_is_reproducible_and_reuses_variables() {
        let dev = Device::Cpu;
        let make = |seed| {
            let vm = VarMap::new();
            let vb = seeded_var_builder(&vm, seed, DType::F32, &dev);
            let l = candle_nn::linear(4, 3, vb.pp("l")).unwrap();
            (vm, l.weight().flatten_all().unwrap().to_vec1::<f32>().unwrap())
        };
        let (vm, a) = make(1);
        assert_eq!(a, make(1).1);
        assert_ne!(a, make(2).1);
        let again = seeded_var_builder(&vm, 9, DType::F32, &dev).pp("l").get((3, 4), "weight").unwrap();
        assert_eq!(again.flatten_all().unwrap().to_vec1::<f32>().unwrap(), a);
        assert!(seeded_var_builder(&vm, 9, DType::F32, &dev).pp("l").get((4, 4), "weight").is_err());
    }
}
