//! Action-representation drift: how far a fine-tuned model's internal representation of the actions
//! of the base tasks moved from the base model's.
//!
//! For a fixed set of base-task observations, [`task_centroids`] averages the transformer's
//! final-layer action-token features ([`CandleWam::action_features`], same seeded noise for every
//! model) per task; [`action_drift`] is the mean over tasks of the L2 distance between a model's
//! centroid and the base model's.

use std::collections::BTreeMap;

use crate::data::Observation;
use crate::error::{Error, Result};
use crate::wam::CandleWam;

/// Probe observations of one task.
#[derive(Clone, Debug)]
pub struct Probe<'a> {
    /// Task id.
    pub task: usize,
    /// Its instruction.
    pub instruction: &'a str,
    /// Observations (e.g. demonstration frames).
    pub obs: Vec<Observation>,
}

/// Centroid of the action-token features per task (noise seeded by `seed`).
pub fn task_centroids(
    model: &CandleWam,
    probes: &[Probe<'_>],
    seed: u64,
) -> Result<BTreeMap<usize, Vec<f32>>> {
    let mut out = BTreeMap::new();
    for p in probes {
        if p.obs.is_empty() {
            continue;
        }
        let instr = vec![p.instruction; p.obs.len()];
        let feats = model.action_features(&p.obs, &instr, seed)?;
        let d = feats[0].len();
        let mut c = vec![0f32; d];
        for f in &feats {
            for (a, b) in c.iter_mut().zip(f) {
                *a += b / feats.len() as f32;
            }
        }
        out.insert(p.task, c);
    }
    Ok(out)
}

/// Mean L2 distance between matching centroids (tasks present in both).
pub fn action_drift(base: &BTreeMap<usize, Vec<f32>>, other: &BTreeMap<usize, Vec<f32>>) -> Result<f64> {
    let mut sum = 0.0;
    let mut n = 0;
    for (task, b) in base {
        let Some(o) = other.get(task) else { continue };
        if o.len() != b.len() {
            return Err(Error::InvalidArgument(format!("centroids of task {task} differ in size")));
        }
        sum += b.iter().zip(o).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>().sqrt();
        n += 1;
    }
    if n == 0 {
        return Err(Error::InvalidArgument("no task in common to measure drift on".into()));
    }
    Ok(sum / n as f64)
}

/// The drift analysis's fixed probes: every 10th frame of the first 2 demonstrations of each base
/// task, owned (one set serves every stage of a run).
#[derive(Clone, Debug, Default)]
pub struct ProbeSet {
    tasks: Vec<(usize, String, Vec<Observation>)>,
}

impl ProbeSet {
    /// Probes of `tasks` from `demos`; a task without a demonstration gets none.
    pub fn from_demos(demos: &[crate::data::Episode], tasks: &[usize]) -> ProbeSet {
        let mut out = Vec::new();
        for &t in tasks {
            let eps: Vec<_> = demos.iter().filter(|e| e.meta.task == t).take(2).collect();
            let Some(first) = eps.first() else { continue };
            let obs = eps.iter().flat_map(|e| e.steps.iter().step_by(10).map(|s| s.obs.clone())).collect();
            out.push((t, first.meta.instruction.clone(), obs));
        }
        ProbeSet { tasks: out }
    }

    /// The probes, borrowed.
    pub fn probes(&self) -> Vec<Probe<'_>> {
        self.tasks.iter().map(|(t, i, o)| Probe { task: *t, instruction: i, obs: o.clone() }).collect()
    }

    /// [`task_centroids`] of `model` on these probes.
    pub fn centroids(&self, model: &CandleWam, seed: u64) -> Result<BTreeMap<usize, Vec<f32>>> {
        task_centroids(model, &self.probes(), seed)
    }
}
