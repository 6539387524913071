//! PackNet (Mallya & Lazebnik 2018): iterative pruning with per-stage weight ownership.
//!
//! Every weight matrix of the transformer (`*.weight`) has an owner per entry: the stage that kept it,
//! or [`FREE`]. At the end of stage `s`, in every matrix, among the entries still free (the ones stage
//! `s` trained), the `prune` fraction with the smallest magnitude is zeroed and stays free; the rest become owned by `s`
//! and are frozen from then on. Later stages train only free entries ([`PackNet::hook`] masks their
//! gradients and restores frozen values after every update, so weight decay cannot move them).
//! Biases, the position embedding and the other non-matrix parameters train in the base stage only.
//! At inference, a task introduced at stage `s` runs the model with only the entries owned by stages
//! `<= s` ([`PackNet::masked_for_stage`]) — exactly the network stage `s` ended with.

use std::collections::{BTreeMap, HashMap};

use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::wam::{CandleWam, TrainHook};

/// Owner value of an entry no stage has kept yet.
pub const FREE: u8 = u8::MAX;

/// What one pruning step did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PruneReport {
    /// The stage that now owns the kept entries.
    pub stage: u8,
    /// Entries that were free before pruning.
    pub free_before: usize,
    /// Entries kept (now owned by `stage`).
    pub kept: usize,
    /// Entries zeroed (still free).
    pub pruned: usize,
}

/// PackNet's pruning of one stage and what it cost that stage's own tasks: their mean success
/// before pruning, right after it (the kept entries alone) and after re-training the kept entries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PruneCheck {
    /// The pruning.
    pub report: PruneReport,
    /// Test trials per task of the three evaluations (0: not measured).
    pub trials: usize,
    /// Mean success rate (0..1) of the stage's tasks before pruning.
    pub before: Option<f64>,
    /// ... after pruning, before re-training.
    pub pruned: Option<f64>,
    /// ... after re-training.
    pub retrained: Option<f64>,
    /// Training loss on a fixed batch of the stage's own samples before pruning, after it and
    /// after re-training (available without a simulator: the recovery on any model).
    pub loss: [f32; 3],
}

/// The per-entry owners of every prunable matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct PackNet {
    owners: BTreeMap<String, Vec<u8>>,
}

/// Whether a variable gets an owner map (the weight matrices).
pub fn is_prunable(name: &str) -> bool {
    name.ends_with(".weight") && !name.starts_with("lora.")
}

fn values(var: &Var) -> Result<Vec<f32>> {
    Ok(var.as_tensor().flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)
}

impl PackNet {
    /// Every entry of every prunable matrix of `model` free.
    pub fn new(model: &CandleWam) -> Result<PackNet> {
        let owners = model
            .named_trainable_vars()?
            .into_iter()
            .filter(|(k, _)| is_prunable(k))
            .map(|(k, v)| (k, vec![FREE; v.elem_count()]))
            .collect();
        Ok(PackNet { owners })
    }

    /// Prunes after stage `stage`, layer by layer (as PackNet does): in every matrix, the `prune`
    /// fraction (in [0, 1)) of its free entries with the smallest magnitude is zeroed in `model`; the
    /// rest become owned by `stage`. Per-layer quotas keep every layer alive (a global threshold
    /// would empty the small-magnitude layers, e.g. the adaLN modulation).
    pub fn prune_stage(&mut self, model: &CandleWam, stage: u8, prune: f64) -> Result<PruneReport> {
        if stage == FREE {
            return Err(Error::InvalidArgument("stage number too large for PackNet".into()));
        }
        if !(0.0..1.0).contains(&prune) {
            return Err(Error::InvalidArgument(format!(
                "the PackNet prune fraction must be in [0, 1), got {prune}"
            )));
        }
        let vars: HashMap<String, Var> = model.named_trainable_vars()?.into_iter().collect();
        let (mut free_before, mut kept, mut pruned) = (0, 0, 0);
        for (name, owners) in &mut self.owners {
            let var = vars.get(name).ok_or_else(|| Error::Model(format!("PackNet: model lacks `{name}`")))?;
            let mut w = values(var)?;
            // Free entries of this layer, smallest magnitude first (ties by position).
            let mut free: Vec<usize> = (0..w.len()).filter(|&i| owners[i] == FREE).collect();
            free.sort_by(|&a, &b| w[a].abs().total_cmp(&w[b].abs()).then(a.cmp(&b)));
            let cut = ((free.len() as f64) * prune).round() as usize;
            for (k, &i) in free.iter().enumerate() {
                if k < cut {
                    w[i] = 0.0;
                } else {
                    owners[i] = stage;
                }
            }
            free_before += free.len();
            pruned += cut;
            kept += free.len() - cut;
            var.set(&Tensor::from_vec(w, var.dims(), var.device())?)?;
        }
        Ok(PruneReport { stage, free_before, kept, pruned })
    }

    /// Entries owned by `stage` (all matrices).
    pub fn owned_by(&self, stage: u8) -> usize {
        self.owners.values().flatten().filter(|&&o| o == stage).count()
    }

    /// The training hook of stage `stage` (0 = base: every free entry and every non-matrix parameter
    /// trains; later: only free entries). Frozen values are snapshotted now, from `model`.
    pub fn hook(&self, model: &CandleWam, stage: u8) -> Result<PackNetHook> {
        self.hook_where(model, stage, |o| o == FREE)
    }

    /// The hook of the short re-training after pruning stage `stage`: only the entries `stage` kept
    /// train (plus the non-matrix parameters in the base stage); pruned entries stay zero.
    pub fn retrain_hook(&self, model: &CandleWam, stage: u8) -> Result<PackNetHook> {
        self.hook_where(model, stage, |o| o == stage)
    }

    fn hook_where(&self, model: &CandleWam, stage: u8, trains: impl Fn(u8) -> bool) -> Result<PackNetHook> {
        let mut slots = Vec::new();
        for (name, var) in model.named_trainable_vars()? {
            let mask = match self.owners.get(&name) {
                Some(owners) => {
                    let m: Vec<f32> = owners.iter().map(|&o| if trains(o) { 1.0 } else { 0.0 }).collect();
                    Tensor::from_vec(m, var.dims(), var.device())?
                }
                None if stage == 0 => continue,
                None => var.as_tensor().zeros_like()?,
            };
            let snapshot = var.as_tensor().copy()?.detach();
            slots.push(HookSlot { var, mask, snapshot });
        }
        Ok(PackNetHook { slots })
    }

    /// An independent copy of `model` with every entry not owned by a stage `<= stage` zeroed: the
    /// network a task introduced at `stage` is evaluated with.
    pub fn masked_for_stage(&self, model: &CandleWam, stage: u8) -> Result<CandleWam> {
        let copy = model.deep_clone()?;
        let vars: HashMap<String, Var> = copy.named_trainable_vars()?.into_iter().collect();
        for (name, owners) in &self.owners {
            let var = vars.get(name).ok_or_else(|| Error::Model(format!("PackNet: model lacks `{name}`")))?;
            let mut w = values(var)?;
            for (o, x) in owners.iter().zip(w.iter_mut()) {
                if *o == FREE || *o > stage {
                    *x = 0.0;
                }
            }
            var.set(&Tensor::from_vec(w, var.dims(), var.device())?)?;
        }
        Ok(copy)
    }

    /// The owner maps as `u8` tensors named `owner.<name>`, to save between stages.
    pub fn to_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let dev = candle_core::Device::Cpu;
        let mut out = HashMap::new();
        for (k, v) in &self.owners {
            out.insert(format!("owner.{k}"), Tensor::from_vec(v.clone(), v.len(), &dev)?);
        }
        Ok(out)
    }

    /// Restores [`Self::to_tensors`] for `model` (every prunable matrix needs an owner map of its
    /// size; other entries, such as the `prune` scalar older states carry, are ignored).
    pub fn from_tensors(model: &CandleWam, tensors: &HashMap<String, Tensor>) -> Result<PackNet> {
        let mut net = PackNet::new(model)?;
        for (name, owners) in &mut net.owners {
            let t = tensors
                .get(&format!("owner.{name}"))
                .ok_or_else(|| Error::Model(format!("PackNet state lacks `owner.{name}`")))?;
            let v = t.to_dtype(DType::U8)?.to_vec1::<u8>()?;
            if v.len() != owners.len() {
                return Err(Error::Model(format!(
                    "PackNet owner map of `{name}` has {} entries, expected {}",
                    v.len(),
                    owners.len()
                )));
            }
            *owners = v;
        }
        Ok(net)
    }
}

struct HookSlot {
    var: Var,
    /// 1 where the entry trains, 0 where it is frozen.
    mask: Tensor,
    snapshot: Tensor,
}

/// [`TrainHook`] of a PackNet stage: masks gradients, restores frozen entries after each update.
pub struct PackNetHook {
    slots: Vec<HookSlot>,
}

impl TrainHook for PackNetHook {
    fn filter_grads(
        &self,
        _vars: &[(String, Var)],
        grads: &mut candle_core::backprop::GradStore,
    ) -> Result<()> {
        for s in &self.slots {
            if let Some(g) = grads.remove(s.var.as_tensor()) {
                grads.insert(s.var.as_tensor(), g.mul(&s.mask)?);
            }
        }
        Ok(())
    }

    fn after_update(&self) -> Result<()> {
        for s in &self.slots {
            let keep = (1.0 - &s.mask)?;
            let restored = (s.var.as_tensor().mul(&s.mask)? + s.snapshot.mul(&keep)?)?;
            s.var.set(&restored)?;
        }
        Ok(())
    }
}
