//! AdamW with decoupled weight decay whose state (step count and both moments) can be saved and
//! restored, so that a killed training run resumes to the same result (candle-nn's `AdamW` keeps its
//! moments private). The update is the same as candle-nn's and PyTorch's `AdamW`.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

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

struct Slot {
    name: String,
    var: Var,
    m: Tensor,
    v: Tensor,
}

/// AdamW over named variables.
pub struct AdamW {
    slots: Vec<Slot>,
    step: usize,
    /// Hyper-parameters (the learning rate may be changed between steps).
    pub params: AdamWParams,
}

impl AdamW {
    /// An optimiser of `vars` (name, variable), moments at zero.
    pub fn new(vars: Vec<(String, Var)>, params: AdamWParams) -> Result<AdamW> {
        let slots = vars
            .into_iter()
            .map(|(name, var)| {
                let m = var.as_tensor().zeros_like()?;
                let v = var.as_tensor().zeros_like()?;
                Ok(Slot { name, var, m, v })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamW { slots, step: 0, params })
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// One update from `grads`; variables without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let p = self.params;
        let scale_m = 1.0 / (1.0 - p.beta1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - p.beta2.powi(self.step as i32));
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else { continue };
            slot.m = ((&slot.m * p.beta1)? + (g * (1.0 - p.beta1))?)?;
            slot.v = ((&slot.v * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let update = ((&slot.m * scale_m)? / ((&slot.v * scale_v)?.sqrt()? + p.eps)?)?;
            let theta = ((slot.var.as_tensor() * (1.0 - p.lr * p.weight_decay))? - (update * p.lr)?)?;
            slot.var.set(&theta)?;
        }
        Ok(())
    }

    /// The state as named tensors: `m.<name>`, `v.<name>` and `step` (a one-element f64 tensor).
    pub fn state(&self) -> Result<Vec<(String, Tensor)>> {
        let dev = self.slots.first().map(|s| s.m.device().clone()).unwrap_or(candle_core::Device::Cpu);
        let mut out = vec![("step".to_string(), Tensor::new(&[self.step as f64], &dev)?)];
        for s in &self.slots {
            out.push((format!("m.{}", s.name), s.m.clone()));
            out.push((format!("v.{}", s.name), s.v.clone()));
        }
        Ok(out)
    }

    /// Restores a state written by [`Self::state`] for the same variables.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let get = |k: &str| state.get(k).ok_or_else(|| Error::Model(format!("optimiser state lacks `{k}`")));
        let step = get("step")?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?;
        let step = *step.first().ok_or_else(|| Error::Model("empty optimiser step".into()))?;
        for s in &mut self.slots {
            for (key, slot) in [("m", &mut s.m), ("v", &mut s.v)] {
                let t = get(&format!("{key}.{}", s.name))?;
                if t.dims() != slot.dims() {
                    return Err(Error::Model(format!(
                        "optimiser state `{key}.{}` has shape {:?}, expected {:?}",
                        s.name,
                        t.dims(),
                        slot.dims()
                    )));
                }
                *slot = t.to_device(slot.device())?.to_dtype(slot.dtype())?;
            }
        }
        self.step = step as usize;
        Ok(())
    }
}
