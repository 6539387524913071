//! An exponential moving average (EMA) of the trained weights, as diffusion policies keep: the
//! average, not the last iterate, is what gets evaluated and shipped.
//!
//! After update `k` (0-based) the average moves toward the weights by `1 - decay(k)`, with the warm-up
//! `decay(k) = min(max_decay, 1 - (1 + k)^-power)` of Diffusion Policy's `EMAModel`: the first update
//! copies the weights, and the averaging window grows with training (about 0.3 k^0.75 steps).

use std::collections::HashMap;

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// EMA settings (part of [`super::TrainConfig`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EmaConfig {
    /// Warm-up power (0.75 in Diffusion Policy; 2/3 is also common).
    pub power: f64,
    /// Largest decay.
    pub max_decay: f64,
}

impl Default for EmaConfig {
    fn default() -> Self {
        EmaConfig { power: 0.75, max_decay: 0.9999 }
    }
}

impl EmaConfig {
    /// The decay of update `k` (0-based; see the module docs).
    pub fn decay(&self, k: usize) -> f64 {
        (1.0 - (1.0 + k as f64).powf(-self.power)).clamp(0.0, self.max_decay)
    }

    /// Checks that the power is positive and the largest decay is in [0, 1).
    pub fn validate(&self) -> Result<()> {
        if !(self.power.is_finite() && self.power > 0.0 && (0.0..1.0).contains(&self.max_decay)) {
            return Err(Error::InvalidArgument(format!(
                "EMA power {} must be positive and max decay {} in [0, 1)",
                self.power, self.max_decay
            )));
        }
        Ok(())
    }
}

/// The running average of a set of named variables.
pub struct Ema {
    cfg: EmaConfig,
    names: Vec<String>,
    shadow: Vec<Tensor>,
    updates: usize,
}

impl Ema {
    /// An average of `vars` that starts at their current values (the first update overwrites it).
    pub fn new(cfg: EmaConfig, vars: &[(String, Var)]) -> Result<Ema> {
        cfg.validate()?;
        let names = vars.iter().map(|(n, _)| n.clone()).collect();
        let shadow = vars.iter().map(|(_, v)| Ok(v.as_tensor().copy()?.detach())).collect::<Result<_>>()?;
        Ok(Ema { cfg, names, shadow, updates: 0 })
    }

    /// Updates done so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Moves the average toward the current values of `vars` (the same variables, in the same order,
    /// as at [`Self::new`]).
    pub fn update(&mut self, vars: &[(String, Var)]) -> Result<()> {
        if vars.len() != self.shadow.len() {
            return Err(Error::Model(format!(
                "EMA of {} variables updated with {}",
                self.shadow.len(),
                vars.len()
            )));
        }
        let d = self.cfg.decay(self.updates);
        for (s, (_, v)) in self.shadow.iter_mut().zip(vars) {
            let w = v.as_tensor().detach();
            *s = if d == 0.0 { w.copy()? } else { ((&*s * d)? + (w * (1.0 - d))?)? };
        }
        self.updates += 1;
        Ok(())
    }

    /// The averaged weights by variable name.
    pub fn weights(&self) -> HashMap<String, Tensor> {
        self.names.iter().cloned().zip(self.shadow.iter().cloned()).collect()
    }

    /// The state as named tensors, `ema.<name>` and `ema_updates` (joins the optimiser state of a
    /// checkpoint).
    pub fn state(&self) -> Result<Vec<(String, Tensor)>> {
        let dev = self.shadow.first().map(|t| t.device().clone()).unwrap_or(candle_core::Device::Cpu);
        let mut out = vec![("ema_updates".to_string(), Tensor::new(&[self.updates as f64], &dev)?)];
        out.extend(self.names.iter().zip(&self.shadow).map(|(n, t)| (format!("ema.{n}"), t.clone())));
        Ok(out)
    }

    /// Restores a state written by [`Self::state`]; fails with a one-line error naming what is
    /// missing or misshapen.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let get = |k: &str| {
            state.get(k).ok_or_else(|| Error::Model(format!("checkpoint lacks the EMA entry `{k}`")))
        };
        let updates = get("ema_updates")?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?;
        let updates = *updates.first().ok_or_else(|| Error::Model("empty EMA update count".into()))?;
        for (name, s) in self.names.iter().zip(self.shadow.iter_mut()) {
            let t = get(&format!("ema.{name}"))?;
            if t.dims() != s.dims() {
                return Err(Error::Model(format!(
                    "EMA entry `ema.{name}` has shape {:?}, expected {:?}",
                    t.dims(),
                    s.dims()
                )));
            }
            *s = t.to_device(s.device())?.to_dtype(s.dtype())?;
        }
        self.updates = updates as usize;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn decay_warms_up_and_update_is_the_running_average() {
        let cfg = EmaConfig::default();
        assert_eq!(cfg.decay(0), 0.0);
        assert!((cfg.decay(1) - (1.0 - 2f64.powf(-0.75))).abs() < 1e-12);
        assert!(cfg.decay(100) < cfg.decay(1000));
        assert_eq!(cfg.decay(usize::MAX / 2), 0.9999);
        let var = Var::from_vec(vec![1f32, 2.0], 2, &Device::Cpu).unwrap();
        let vars = vec![("w".to_string(), var.clone())];
        let mut ema = Ema::new(cfg, &vars).unwrap();
        // The first update copies; later ones mix with their decay, computed here by hand.
        var.set(&Tensor::new(&[3f32, 4.0], &Device::Cpu).unwrap()).unwrap();
        ema.update(&vars).unwrap();
        let mut expect = [3f64, 4.0];
        for (k, w) in [(1usize, [5f64, -2.0]), (2, [0.0, 10.0]), (3, [1.0, 1.0])] {
            var.set(&Tensor::new(&[w[0] as f32, w[1] as f32], &Device::Cpu).unwrap()).unwrap();
            ema.update(&vars).unwrap();
            let d = cfg.decay(k);
            expect = [d * expect[0] + (1.0 - d) * w[0], d * expect[1] + (1.0 - d) * w[1]];
        }
        let got = ema.weights()["w"].to_vec1::<f32>().unwrap();
        assert!((f64::from(got[0]) - expect[0]).abs() < 1e-5 && (f64::from(got[1]) - expect[1]).abs() < 1e-5);
        // State round trip, and a clear error for a state without the EMA.
        let state: HashMap<String, Tensor> = ema.state().unwrap().into_iter().collect();
        let mut other = Ema::new(cfg, &vars).unwrap();
        other.load_state(&state).unwrap();
        assert_eq!(other.updates(), 4);
        assert_eq!(other.weights()["w"].to_vec1::<f32>().unwrap(), got);
        let err = other.load_state(&HashMap::new()).unwrap_err().to_string();
        assert!(err.contains("ema_updates"), "{err}");
        assert!(EmaConfig { power: 0.75, max_decay: 1.0 }.validate().is_err());
    }
}
