//! Online elastic weight consolidation (Kirkpatrick et al. 2017; online form of Schwarz et al. 2018).
//!
//! After each stage, the diagonal empirical Fisher of that stage's data is estimated from per-sample
//! gradients of the WAM's loss, `F_new = mean_i (dL_i/dθ)^2`, and accumulated as
//! `F <- gamma F + F_new`; the anchor `θ*` becomes the stage's final weights. The next stage trains on
//! `L + (lambda / 2) Σ F (θ - θ*)^2`.

use std::collections::HashMap;

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::wam::{CandleWam, SampleSet, TrainHook};

/// EWC hyper-parameters (the paper's lambda 5e4, gamma 0.9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EwcConfig {
    /// Penalty weight lambda.
    pub lambda: f64,
    /// Decay of the accumulated Fisher per stage.
    pub gamma: f64,
    /// Samples whose squared gradients estimate the Fisher.
    pub fisher_samples: usize,
}

impl Default for EwcConfig {
    fn default() -> Self {
        EwcConfig { lambda: 5e4, gamma: 0.9, fisher_samples: 64 }
    }
}

/// The accumulated Fisher and the anchor weights.
#[derive(Clone, Debug)]
pub struct Ewc {
    /// Hyper-parameters.
    pub cfg: EwcConfig,
    fisher: HashMap<String, Tensor>,
    anchor: HashMap<String, Tensor>,
}

impl Ewc {
    /// No consolidated stage yet (no penalty).
    pub fn new(cfg: EwcConfig) -> Ewc {
        Ewc { cfg, fisher: HashMap::new(), anchor: HashMap::new() }
    }

    /// Diagonal empirical Fisher of `model` on `set`: the mean squared per-sample gradient over
    /// `cfg.fisher_samples` samples spread evenly over the set (noise seeded by `seed`).
    pub fn estimate_fisher(
        &self,
        model: &CandleWam,
        set: &SampleSet,
        seed: u64,
    ) -> Result<HashMap<String, Tensor>> {
        let n = self.cfg.fisher_samples.min(set.len()).max(1);
        let vars = model.named_trainable_vars()?;
        let mut acc: HashMap<String, Tensor> = HashMap::new();
        for k in 0..n {
            let index = k * set.len() / n;
            let batch = set.batch(&[index], seed.wrapping_add(k as u64))?;
            let grads = model.loss(&batch)?.backward()?;
            for (name, var) in &vars {
                let Some(g) = grads.get(var.as_tensor()) else { continue };
                let sq = g.sqr()?;
                let next = match acc.remove(name) {
                    Some(a) => (a + sq)?,
                    None => sq,
                };
                acc.insert(name.clone(), next);
            }
        }
        acc.into_iter().map(|(k, v)| Ok((k, (v / n as f64)?))).collect()
    }

    /// Ends a stage: `F <- gamma F + fisher`, anchor = `model`'s current weights.
    pub fn consolidate(&mut self, model: &CandleWam, fisher: HashMap<String, Tensor>) -> Result<()> {
        for (name, f) in fisher {
            let next = match self.fisher.remove(&name) {
                Some(old) => ((old * self.cfg.gamma)? + f)?,
                None => f,
            };
            self.fisher.insert(name, next);
        }
        self.anchor = model
            .named_trainable_vars()?
            .into_iter()
            .map(|(k, v)| Ok((k, v.as_tensor().copy()?.detach())))
            .collect::<Result<_>>()?;
        Ok(())
    }

    /// Whether a stage was consolidated (so the penalty is active).
    pub fn is_active(&self) -> bool {
        !self.fisher.is_empty()
    }

    /// Sum of all Fisher entries (a summary for logs and tests).
    pub fn fisher_total(&self) -> Result<f64> {
        let mut total = 0.0;
        for f in self.fisher.values() {
            total += f64::from(f.sum_all()?.to_scalar::<f32>()?);
        }
        Ok(total)
    }

    /// The penalty `(lambda / 2) Σ F (θ - θ*)^2` of `model`'s current weights (a scalar tensor with
    /// gradients; zero without a consolidated stage).
    pub fn penalty(&self, vars: &[(String, Var)]) -> Result<Tensor> {
        let mut terms = Vec::new();
        for (name, var) in vars {
            let (Some(f), Some(a)) = (self.fisher.get(name), self.anchor.get(name)) else { continue };
            terms.push(f.mul(&(var.as_tensor() - a)?.sqr()?)?.sum_all()?);
        }
        if terms.is_empty() {
            let dev = vars.first().map(|(_, v)| v.device().clone()).unwrap_or(candle_core::Device::Cpu);
            return Ok(Tensor::zeros((), candle_core::DType::F32, &dev)?);
        }
        Ok((Tensor::stack(&terms, 0)?.sum_all()? * (0.5 * self.cfg.lambda))?)
    }

    /// The training hook of the next stage on `model`.
    pub fn hook(&self, model: &CandleWam) -> Result<EwcHook> {
        Ok(EwcHook { ewc: self.clone(), vars: model.named_trainable_vars()? })
    }

    /// `fisher.<name>` and `anchor.<name>` tensors, to save between stages.
    pub fn to_tensors(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (k, v) in &self.fisher {
            out.insert(format!("fisher.{k}"), v.clone());
        }
        for (k, v) in &self.anchor {
            out.insert(format!("anchor.{k}"), v.clone());
        }
        out
    }

    /// Restores [`Self::to_tensors`]; every Fisher entry needs its anchor.
    pub fn from_tensors(cfg: EwcConfig, tensors: HashMap<String, Tensor>) -> Result<Ewc> {
        let mut ewc = Ewc::new(cfg);
        for (k, v) in tensors {
            if let Some(name) = k.strip_prefix("fisher.") {
                ewc.fisher.insert(name.to_string(), v);
            } else if let Some(name) = k.strip_prefix("anchor.") {
                ewc.anchor.insert(name.to_string(), v);
            } else {
                return Err(Error::Model(format!("unexpected EWC tensor `{k}`")));
            }
        }
        if let Some(k) = ewc.fisher.keys().find(|k| !ewc.anchor.contains_key(*k)) {
            return Err(Error::Model(format!("EWC state has a Fisher but no anchor for `{k}`")));
        }
        Ok(ewc)
    }
}

/// [`TrainHook`] adding the EWC penalty.
pub struct EwcHook {
    ewc: Ewc,
    vars: Vec<(String, Var)>,
}

impl TrainHook for EwcHook {
    fn penalty(&self) -> Result<Option<Tensor>> {
        if self.ewc.is_active() { Ok(Some(self.ewc.penalty(&self.vars)?)) } else { Ok(None) }
    }
}
