//! AdamW with decoupled weight decay whose state (step count and both moments) can be saved and
//! restored, so that a killed training run resumes to the same result (candle-nn's `AdamW` keeps its
//! moments private). The update is the same as candle-nn's and PyTorch's `AdamW`; on the CPU it is
//! one fused in-place pass per variable ([`super::fused::adamw`]).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};

use super::fused::{AdamWStep, adamw};
use crate::error::{Error, Result};

/// AdamW hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWParams {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        AdamWParams { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01 }
    }
}

/// The two moments of one variable: host vectors updated in place by the fused CPU kernel, or
/// tensors on another device (the composed update).
enum Moments {
    Host { m: Vec<f32>, v: Vec<f32> },
    Device { m: Tensor, v: Tensor },
}

/// AdamW over named variables.
pub struct AdamW {
    slots: Vec<Slot>,
    step: usize,
    /// Hyper-parameters (the learning rate may be changed between steps).
    pub params: AdamWParams,
}

struct Slot {
    name: String,
    var: Var,
    moments: Moments,
}

impl Slot {
    fn new(name: String, var: Var) -> Result<Slot> {
        let t = var.as_tensor();
        let moments = if t.device().is_cpu() && t.dtype() == DType::F32 && t.is_contiguous() {
            Moments::Host { m: vec![0.0; t.elem_count()], v: vec![0.0; t.elem_count()] }
        } else {
            Moments::Device { m: t.zeros_like()?, v: t.zeros_like()? }
        };
        Ok(Slot { name, var, moments })
    }
}

impl AdamW {
    /// An optimiser of `vars` (name, variable), moments at zero.
    pub fn new(vars: Vec<(String, Var)>, params: AdamWParams) -> Result<AdamW> {
        let slots = vars.into_iter().map(|(name, var)| Slot::new(name, var)).collect::<Result<Vec<_>>>()?;
        Ok(AdamW { slots, step: 0, params })
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// One update from `grads` multiplied by `grad_scale` (global-norm clipping folds in here, so
    /// the gradients are not rewritten first); variables without a gradient are left alone.
    pub fn step_scaled(&mut self, grads: &GradStore, grad_scale: f64) -> Result<()> {
        self.step += 1;
        let p = self.params;
        let scale_m = 1.0 / (1.0 - p.beta1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - p.beta2.powi(self.step as i32));
        let fused = AdamWStep {
            lr: p.lr as f32,
            beta1: p.beta1 as f32,
            beta2: p.beta2 as f32,
            eps: p.eps as f32,
            weight_decay: p.weight_decay as f32,
            scale_m: scale_m as f32,
            scale_v: scale_v as f32,
            grad_scale: grad_scale as f32,
        };
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else { continue };
            match &mut slot.moments {
                Moments::Host { m, v } => adamw(slot.var.as_tensor(), g, m, v, fused)?,
                Moments::Device { m, v } => {
                    let g = if grad_scale == 1.0 { g.clone() } else { (g * grad_scale)? };
                    let new_m = ((m.clone() * p.beta1)? + (&g * (1.0 - p.beta1))?)?;
                    let new_v = ((v.clone() * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
                    let update = ((&new_m * scale_m)? / ((&new_v * scale_v)?.sqrt()? + p.eps)?)?;
                    (*m, *v) = (new_m, new_v);
                    let theta = ((slot.var.as_tensor() * (1.0 - p.lr * p.weight_decay))? - (update * p.lr)?)?;
                    slot.var.set(&theta)?;
                }
            }
        }
        Ok(())
    }

    /// The state as named tensors: `m.<name>`, `v.<name>` and `step` (a one-element f64 tensor).
    pub fn state(&self) -> Result<Vec<(String, Tensor)>> {
        let dev = self.slots.first().map(|s| s.var.device().clone()).unwrap_or(candle_core::Device::Cpu);
        let mut out = vec![("step".to_string(), Tensor::new(&[self.step as f64], &dev)?)];
        for s in &self.slots {
            let (m, v) = match &s.moments {
                Moments::Host { m, v } => {
                    let shape = s.var.dims();
                    (Tensor::from_slice(m, shape, &dev)?, Tensor::from_slice(v, shape, &dev)?)
                }
                Moments::Device { m, v } => (m.clone(), v.clone()),
            };
            out.push((format!("m.{}", s.name), m));
            out.push((format!("v.{}", s.name), v));
        }
        Ok(out)
    }

    /// Restores a state written by [`Self::state`] for the same variables.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let get = |k: &str| state.get(k).ok_or_else(|| Error::Model(format!("optimiser state lacks `{k}`")));
        let step = get("step")?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?;
        let step = *step.first().ok_or_else(|| Error::Model("empty optimiser step".into()))?;
        for s in &mut self.slots {
            let dims = s.var.dims().to_vec();
            let load = |key: &str| -> Result<Tensor> {
                let t = get(&format!("{key}.{}", s.name))?;
                if t.dims() != dims.as_slice() {
                    return Err(Error::Model(format!(
                        "optimiser state `{key}.{}` has shape {:?}, expected {dims:?}",
                        s.name,
                        t.dims()
                    )));
                }
                Ok(t.to_device(s.var.device())?.to_dtype(s.var.dtype())?)
            };
            let (m, v) = (load("m")?, load("v")?);
            s.moments = match s.moments {
                Moments::Host { .. } => Moments::Host {
                    m: m.flatten_all()?.to_vec1::<f32>()?,
                    v: v.flatten_all()?.to_vec1::<f32>()?,
                },
                Moments::Device { .. } => Moments::Device { m, v },
            };
        }
        self.step = step as usize;
        Ok(())
    }
}
