//! The paper's continual-learning metrics (`docs/architecture.md` §7): FWT, NBT and AUC.
//!
//! With `r[p][n]` the success of unit `n` after training stage `p` (1-based, `N` units, one per stage):
//!
//! - `FWT = 1/N Σ_n r[n][n]`
//! - `NBT = 1/(N-1) Σ_{n<N} NBT_n`, `NBT_n = 1/(N-n) Σ_{p=n+1..N} (r[n][n] - r[p][n]) / r[n][n]`
//! - `AUC = 1/N Σ_n (r[n][n] + Σ_{p>n} r[p][n]) / (N-n+1)`
//!
//! A [`SuccessMatrix`] holds the measured per-task success rates after every stage run so far; units
//! are formed in two ways:
//!
//! - [`SuccessMatrix::by_stage`]: one unit per stage, `r[p][n]` = the mean success over the tasks stage
//!   `n` introduced (stage 1 = the base tasks), measured after stage `p`; exactly the paper's formulas.
//! - [`SuccessMatrix::by_task`]: one unit per task. A task introduced at stage `s` with `S` stages run
//!   contributes `r[s]` to FWT, `NBT_u = 1/(S-s) Σ_{p=s+1..S} (r[s] - r[p]) / r[s]` (no term when
//!   `s = S`) and `AUC_u = (r[s] + Σ_{p>s} r[p]) / (S-s+1)`; each metric is the mean over the units
//!   (NBT over the units that have a term).
//!
//! `NBT_n` divides by `r[n][n]`: a unit with `r[n][n] = 0` is skipped and listed in
//! [`ClMetrics::skipped_nbt`]; NBT is `None` when no term remains. A partial matrix (fewer stages run
//! than planned) gives the metrics over the stages present. All reported numbers are percentages
//! (×100), as in the paper.
//!
//! ```
//! use std::collections::BTreeMap;
//! use regen_core::eval::metrics::SuccessMatrix;
//!
//! let mut m = SuccessMatrix::new(vec![vec![0, 1], vec![2]]);
//! m.push_stage(BTreeMap::from([(0, 0.8), (1, 0.6)])).unwrap();
//! m.push_stage(BTreeMap::from([(0, 0.4), (1, 0.3), (2, 0.9)])).unwrap();
//! let cl = m.by_stage().unwrap();
//! assert!((cl.fwt - 80.0).abs() < 1e-9); // (0.7 + 0.9) / 2
//! assert!((cl.nbt.unwrap() - 50.0).abs() < 1e-9); // (0.7 - 0.35) / 0.7
//! ```

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Measured success rates of a continual-learning run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuccessMatrix {
    /// The tasks each planned stage introduces, in order (stage 0 = the base tasks).
    pub stage_tasks: Vec<Vec<usize>>,
    /// `rates[p][task]`: success rate in `[0, 1]` of `task` measured after stage `p` (0-based), for
    /// the stages run so far (at most `stage_tasks.len()`). Each holds at least every task introduced
    /// up to stage `p`; rates of tasks not yet introduced are allowed and ignored.
    pub rates: Vec<BTreeMap<usize, f64>>,
}

/// FWT, NBT and AUC over a set of units (stages or tasks), all in percent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClMetrics {
    /// Forward transfer: mean of each unit's success right after its own stage.
    pub fwt: f64,
    /// Negative backward transfer: mean of the units' NBT terms; `None` when no unit has one.
    pub nbt: Option<f64>,
    /// Area under the success curve.
    pub auc: f64,
    /// Each unit's NBT term; `None` for a unit with no later stage or one skipped (`r_nn = 0`).
    pub nbt_terms: Vec<Option<f64>>,
    /// Each unit's AUC term.
    pub auc_terms: Vec<f64>,
    /// Each unit's success right after its own stage (`r_nn`, the FWT terms).
    pub fwt_terms: Vec<f64>,
    /// Indices (into [`ClMetrics::units`]) of the units with a later stage whose NBT term was skipped
    /// because `r_nn = 0`.
    pub skipped_nbt: Vec<usize>,
    /// Unit labels: `stage 1`, `stage 2`, ... or `task 0`, `task 7`, ...
    pub units: Vec<String>,
    /// The stage (0-based) that introduced each unit.
    pub unit_stage: Vec<usize>,
    /// Stages the metrics were computed over (the stages run).
    pub stages: usize,
}

/// One unit: its label, own stage and successes `r[s..S]` from its own stage on.
struct Unit {
    label: String,
    stage: usize,
    curve: Vec<f64>,
}

impl SuccessMatrix {
    /// An empty matrix (no stage run yet) for the planned `stage_tasks`.
    pub fn new(stage_tasks: Vec<Vec<usize>>) -> SuccessMatrix {
        SuccessMatrix { stage_tasks, rates: Vec::new() }
    }

    /// The usual plan: stage 0 introduces `base`, then one stage per task of `rest`.
    pub fn base_then_single(base: Vec<usize>, rest: &[usize]) -> SuccessMatrix {
        let mut stage_tasks = vec![base];
        stage_tasks.extend(rest.iter().map(|&t| vec![t]));
        SuccessMatrix::new(stage_tasks)
    }

    /// Stages run so far.
    pub fn stages_run(&self) -> usize {
        self.rates.len()
    }

    /// Appends the rates measured after the next stage, checking the whole matrix; on error the
    /// matrix is left unchanged.
    pub fn push_stage(&mut self, rates: BTreeMap<usize, f64>) -> Result<()> {
        self.rates.push(rates);
        let checked = self.validate();
        if checked.is_err() {
            self.rates.pop();
        }
        checked
    }

    /// Checks the matrix: at least one planned stage, every stage introduces at least one task and no
    /// task is introduced twice, no more stages run than planned, every rate is finite and in
    /// `[0, 1]`, and the rates after stage `p` hold every task introduced up to stage `p`.
    pub fn validate(&self) -> Result<()> {
        if self.stage_tasks.is_empty() {
            return Err(Error::InvalidArgument("the success matrix plans no stage".into()));
        }
        let mut seen = BTreeSet::new();
        for (s, tasks) in self.stage_tasks.iter().enumerate() {
            if tasks.is_empty() {
                return Err(Error::InvalidArgument(format!("stage {} introduces no task", s + 1)));
            }
            for &t in tasks {
                if !seen.insert(t) {
                    return Err(Error::InvalidArgument(format!(
                        "task {t} is introduced twice (again at stage {})",
                        s + 1
                    )));
                }
            }
        }
        if self.rates.len() > self.stage_tasks.len() {
            return Err(Error::InvalidArgument(format!(
                "{} stages of rates but only {} planned",
                self.rates.len(),
                self.stage_tasks.len()
            )));
        }
        for (p, rates) in self.rates.iter().enumerate() {
            for (&t, &r) in rates {
                if !r.is_finite() || !(0.0..=1.0).contains(&r) {
                    return Err(Error::InvalidArgument(format!(
                        "success rate {r} of task {t} after stage {} is not in [0, 1]",
                        p + 1
                    )));
                }
            }
            for tasks in &self.stage_tasks[..=p] {
                if let Some(t) = tasks.iter().find(|t| !rates.contains_key(t)) {
                    return Err(Error::InvalidArgument(format!(
                        "no success rate of task {t} after stage {}",
                        p + 1
                    )));
                }
            }
        }
        Ok(())
    }

    /// Mean success over the tasks stage `n` introduced, measured after stage `p` (0-based); `None`
    /// where `n > p`, either stage is out of range or a rate is missing.
    fn stage_rate(&self, p: usize, n: usize) -> Option<f64> {
        if n > p {
            return None;
        }
        let rates = self.rates.get(p)?;
        let tasks = self.stage_tasks.get(n).filter(|t| !t.is_empty())?;
        let mut sum = 0.0;
        for t in tasks {
            sum += rates.get(t)?;
        }
        Some(sum / tasks.len() as f64)
    }

    /// `r[p][n]` for the stages run (rows `p`) and the stages present (columns `n`), in `[0, 1]`:
    /// the mean success over the tasks stage `n` introduced after stage `p`; `None` where `n > p` (or
    /// a rate is missing).
    pub fn stage_matrix(&self) -> Vec<Vec<Option<f64>>> {
        let s = self.rates.len().min(self.stage_tasks.len());
        (0..s).map(|p| (0..s).map(|n| self.stage_rate(p, n)).collect()).collect()
    }

    /// The tasks of the stages run, in the order they were introduced.
    pub fn tasks_run(&self) -> Vec<usize> {
        let s = self.rates.len().min(self.stage_tasks.len());
        self.stage_tasks[..s].iter().flatten().copied().collect()
    }

    /// `r[p][j]` for the stages run (rows `p`) and the tasks of [`SuccessMatrix::tasks_run`]
    /// (columns), in `[0, 1]`; `None` before the stage that introduced the task (or where a rate is
    /// missing).
    pub fn task_matrix(&self) -> Vec<Vec<Option<f64>>> {
        let s = self.rates.len().min(self.stage_tasks.len());
        let own: Vec<(usize, usize)> = self.stage_tasks[..s]
            .iter()
            .enumerate()
            .flat_map(|(stage, tasks)| tasks.iter().map(move |&t| (t, stage)))
            .collect();
        (0..s)
            .map(|p| {
                own.iter()
                    .map(|&(t, stage)| if stage > p { None } else { self.rates[p].get(&t).copied() })
                    .collect()
            })
            .collect()
    }

    /// The metrics with one unit per stage (the paper's protocol), over the stages run.
    pub fn by_stage(&self) -> Result<ClMetrics> {
        self.check_run()?;
        let s = self.rates.len();
        let units = (0..s)
            .map(|n| {
                let curve = (n..s).map(|p| self.stage_rate(p, n)).collect::<Option<Vec<f64>>>();
                curve
                    .map(|curve| Unit { label: format!("stage {}", n + 1), stage: n, curve })
                    .ok_or_else(|| Error::InvalidArgument(format!("missing rates of stage {}", n + 1)))
            })
            .collect::<Result<Vec<Unit>>>()?;
        Ok(metrics(units, s))
    }

    /// The metrics with one unit per task (each task's own stage is the one that introduced it), over
    /// the stages run.
    pub fn by_task(&self) -> Result<ClMetrics> {
        self.check_run()?;
        let s = self.rates.len();
        let mut units = Vec::new();
        for (n, tasks) in self.stage_tasks[..s].iter().enumerate() {
            for &t in tasks {
                let curve = (n..s).map(|p| self.rates[p].get(&t).copied()).collect::<Option<Vec<f64>>>();
                let curve =
                    curve.ok_or_else(|| Error::InvalidArgument(format!("missing rates of task {t}")))?;
                units.push(Unit { label: format!("task {t}"), stage: n, curve });
            }
        }
        Ok(metrics(units, s))
    }

    /// Validates and requires at least one stage run.
    fn check_run(&self) -> Result<()> {
        self.validate()?;
        if self.rates.is_empty() {
            return Err(Error::InvalidArgument("no stage has been run yet".into()));
        }
        Ok(())
    }
}

/// FWT, NBT and AUC of `units` (non-empty, each curve non-empty) over `stages` stages, in percent.
fn metrics(units: Vec<Unit>, stages: usize) -> ClMetrics {
    let n = units.len().max(1) as f64;
    let mut fwt_terms = Vec::with_capacity(units.len());
    let mut auc_terms = Vec::with_capacity(units.len());
    let mut nbt_terms = Vec::with_capacity(units.len());
    let mut skipped_nbt = Vec::new();
    for (i, u) in units.iter().enumerate() {
        let own = u.curve.first().copied().unwrap_or(0.0);
        let later = &u.curve[1.min(u.curve.len())..];
        fwt_terms.push(100.0 * own);
        auc_terms.push(100.0 * u.curve.iter().sum::<f64>() / u.curve.len().max(1) as f64);
        nbt_terms.push(if later.is_empty() {
            None
        } else if own <= 0.0 {
            skipped_nbt.push(i);
            None
        } else {
            let sum: f64 = later.iter().map(|&r| (own - r) / own).sum();
            Some(100.0 * sum / later.len() as f64)
        });
    }
    let terms: Vec<f64> = nbt_terms.iter().flatten().copied().collect();
    ClMetrics {
        fwt: fwt_terms.iter().sum::<f64>() / n,
        nbt: (!terms.is_empty()).then(|| terms.iter().sum::<f64>() / terms.len() as f64),
        auc: auc_terms.iter().sum::<f64>() / n,
        nbt_terms,
        auc_terms,
        fwt_terms,
        skipped_nbt,
        units: units.iter().map(|u| u.label.clone()).collect(),
        unit_stage: units.iter().map(|u| u.stage).collect(),
        stages,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    /// A matrix planned as `stage_tasks` with the given rates per stage.
    fn matrix(stage_tasks: Vec<Vec<usize>>, rates: &[&[(usize, f64)]]) -> SuccessMatrix {
        SuccessMatrix { stage_tasks, rates: rates.iter().map(|r| r.iter().copied().collect()).collect() }
    }

    /// Four single-task stages with `r[p][n] = diag` on the diagonal and `off` below it.
    fn single(diag: f64, off: f64) -> SuccessMatrix {
        let plan = (0..4).map(|t| vec![t]).collect();
        let rates: Vec<Vec<(usize, f64)>> =
            (0..4).map(|p| (0..=p).map(|n| (n, if n == p { diag } else { off })).collect()).collect();
        let refs: Vec<&[(usize, f64)]> = rates.iter().map(|r| r.as_slice()).collect();
        matrix(plan, &refs)
    }

    #[test]
    fn complete_forgetting_gives_nbt_100() {
        let cl = single(0.8, 0.0).by_stage().unwrap();
        assert!(close(cl.fwt, 80.0));
        assert!(close(cl.nbt.unwrap(), 100.0));
        // AUC_n = 0.8 / (N - n + 1): 0.8/4, 0.8/3, 0.8/2, 0.8/1.
        let auc = 100.0 * 0.8 * (1.0 / 4.0 + 1.0 / 3.0 + 1.0 / 2.0 + 1.0) / 4.0;
        assert!(close(cl.auc, auc));
        assert_eq!(cl.nbt_terms, vec![Some(100.0), Some(100.0), Some(100.0), None]);
        assert!(cl.skipped_nbt.is_empty());
        assert_eq!(cl.units, vec!["stage 1", "stage 2", "stage 3", "stage 4"]);
        assert_eq!(cl.stages, 4);
    }

    #[test]
    fn no_forgetting_gives_nbt_0() {
        let cl = single(0.6, 0.6).by_stage().unwrap();
        assert!(close(cl.fwt, 60.0));
        assert!(close(cl.nbt.unwrap(), 0.0));
        assert!(close(cl.auc, 60.0));
        // Backward transfer beyond the own stage makes NBT negative.
        let cl = single(0.5, 1.0).by_stage().unwrap();
        assert!(close(cl.nbt.unwrap(), -100.0));
    }

    #[test]
    fn three_stage_example_by_hand() {
        // Stage 1 introduces tasks 0 and 1, stage 2 task 2, stage 3 task 3.
        let m = matrix(
            vec![vec![0, 1], vec![2], vec![3]],
            &[
                &[(0, 0.9), (1, 0.7)],
                &[(0, 0.5), (1, 0.3), (2, 0.6)],
                &[(0, 0.2), (1, 0.4), (2, 0.3), (3, 1.0)],
            ],
        );
        // r = [[0.8], [0.4, 0.6], [0.3, 0.3, 1.0]].
        let r = m.stage_matrix();
        assert_eq!(r.len(), 3);
        assert!(close(r[1][0].unwrap(), 0.4) && close(r[2][0].unwrap(), 0.3) && close(r[2][1].unwrap(), 0.3));
        assert_eq!((r[0][1], r[0][2], r[1][2]), (None, None, None));
        let cl = m.by_stage().unwrap();
        assert!(close(cl.fwt, 100.0 * (0.8 + 0.6 + 1.0) / 3.0));
        // NBT_1 = ((0.8-0.4)/0.8 + (0.8-0.3)/0.8) / 2 = 0.5625; NBT_2 = (0.6-0.3)/0.6 = 0.5.
        assert!(close(cl.nbt_terms[0].unwrap(), 56.25));
        assert!(close(cl.nbt_terms[1].unwrap(), 50.0));
        assert_eq!(cl.nbt_terms[2], None);
        assert!(close(cl.nbt.unwrap(), 53.125));
        // AUC_1 = (0.8+0.4+0.3)/3 = 0.5, AUC_2 = (0.6+0.3)/2 = 0.45, AUC_3 = 1.0.
        assert!(close(cl.auc, 100.0 * (0.5 + 0.45 + 1.0) / 3.0));
        assert_eq!(cl.unit_stage, vec![0, 1, 2]);
    }

    #[test]
    fn zero_diagonal_unit_is_skipped_and_reported() {
        let m = matrix(
            vec![vec![0], vec![1], vec![2]],
            &[&[(0, 0.0)], &[(0, 0.2), (1, 0.5)], &[(0, 0.0), (1, 0.25), (2, 0.0)]],
        );
        let cl = m.by_stage().unwrap();
        assert_eq!(cl.skipped_nbt, vec![0]);
        assert_eq!(cl.nbt_terms, vec![None, Some(50.0), None]);
        assert!(close(cl.nbt.unwrap(), 50.0));
        // The skipped unit still counts in FWT and AUC.
        assert!(close(cl.fwt, 100.0 * 0.5 / 3.0));
        assert!(close(cl.auc, 100.0 * (0.2 / 3.0 + 0.75 / 2.0 + 0.0) / 3.0));
        // Every term skipped: NBT is None.
        let m = matrix(vec![vec![0], vec![1]], &[&[(0, 0.0)], &[(0, 0.0), (1, 0.4)]]);
        let cl = m.by_stage().unwrap();
        assert_eq!(cl.nbt, None);
        assert_eq!(cl.skipped_nbt, vec![0]);
    }

    #[test]
    fn by_task_differs_from_by_stage() {
        let m = matrix(vec![vec![0, 1], vec![2]], &[&[(0, 1.0), (1, 0.0)], &[(0, 0.5), (1, 0.5), (2, 0.8)]]);
        let st = m.by_stage().unwrap();
        // Stage units: r = [[0.5], [0.5, 0.8]] -> no forgetting by stage.
        assert!(close(st.fwt, 65.0));
        assert!(close(st.nbt.unwrap(), 0.0));
        assert!(close(st.auc, 100.0 * (0.5 + 0.8) / 2.0));
        let tk = m.by_task().unwrap();
        assert_eq!(tk.units, vec!["task 0", "task 1", "task 2"]);
        assert_eq!(tk.unit_stage, vec![0, 0, 1]);
        assert!(close(tk.fwt, 100.0 * (1.0 + 0.0 + 0.8) / 3.0));
        // Task 0 forgets half; task 1 (r_nn = 0) is skipped; task 2 has no later stage.
        assert_eq!(tk.nbt_terms, vec![Some(50.0), None, None]);
        assert_eq!(tk.skipped_nbt, vec![1]);
        assert!(close(tk.nbt.unwrap(), 50.0));
        assert!(close(tk.auc, 100.0 * (0.75 + 0.25 + 0.8) / 3.0));
        assert_eq!(m.tasks_run(), vec![0, 1, 2]);
        let tm = m.task_matrix();
        assert_eq!(tm[0], vec![Some(1.0), Some(0.0), None]);
        assert_eq!(tm[1], vec![Some(0.5), Some(0.5), Some(0.8)]);
    }

    #[test]
    fn partial_matrix_uses_the_stages_present() {
        let mut m = SuccessMatrix::base_then_single(vec![0, 1], &[2, 3, 4]);
        assert!(m.by_stage().is_err(), "no stage run yet");
        assert!(m.stage_matrix().is_empty());
        m.push_stage(BTreeMap::from([(0, 0.8), (1, 0.6)])).unwrap();
        let cl = m.by_stage().unwrap();
        assert!(close(cl.fwt, 70.0) && close(cl.auc, 70.0));
        assert_eq!(cl.nbt, None);
        assert!(cl.skipped_nbt.is_empty());
        m.push_stage(BTreeMap::from([(0, 0.4), (1, 0.3), (2, 0.9), (3, 0.1)])).unwrap();
        let cl = m.by_stage().unwrap();
        assert_eq!(cl.stages, 2);
        assert_eq!(cl.units.len(), 2);
        assert!(close(cl.fwt, 80.0));
        assert!(close(cl.nbt.unwrap(), 50.0));
        assert_eq!(m.stage_matrix().len(), 2);
        // The rate of task 3 (not yet introduced) is ignored.
        assert_eq!(m.by_task().unwrap().units, vec!["task 0", "task 1", "task 2"]);
    }

    #[test]
    fn validation_errors() {
        let bad = |m: SuccessMatrix| {
            assert!(matches!(m.validate(), Err(Error::InvalidArgument(_))), "{m:?}");
            assert!(m.by_stage().is_err() && m.by_task().is_err());
        };
        bad(SuccessMatrix::new(vec![]));
        bad(matrix(vec![vec![0], vec![]], &[&[(0, 0.5)]]));
        bad(matrix(vec![vec![0, 1], vec![1]], &[&[(0, 0.5), (1, 0.5)]]));
        bad(matrix(vec![vec![0]], &[&[(0, 0.5)], &[(0, 0.5)]]));
        bad(matrix(vec![vec![0], vec![1]], &[&[(0, 1.5)]]));
        bad(matrix(vec![vec![0], vec![1]], &[&[(0, -0.1)]]));
        bad(matrix(vec![vec![0], vec![1]], &[&[(0, f64::NAN)]]));
        bad(matrix(vec![vec![0], vec![1]], &[&[(0, 0.5), (1, f64::INFINITY)]]));
        // A later stage misses an earlier task.
        bad(matrix(vec![vec![0], vec![1]], &[&[(0, 0.5)], &[(1, 0.5)]]));
        // A failed push leaves the matrix unchanged.
        let mut m = SuccessMatrix::new(vec![vec![0], vec![1]]);
        m.push_stage(BTreeMap::from([(0, 0.5)])).unwrap();
        assert!(m.push_stage(BTreeMap::from([(1, 0.5)])).is_err());
        assert_eq!(m.stages_run(), 1);
    }

    #[test]
    fn serde_round_trip() {
        let m = matrix(vec![vec![0], vec![1]], &[&[(0, 0.5)], &[(0, 0.25), (1, 1.0)]]);
        let json = serde_json::to_string(&m).unwrap();
        let back: SuccessMatrix = serde_json::from_str(&json).unwrap();
        assert_eq!(back, m);
        let cl = m.by_task().unwrap();
        let back: ClMetrics = serde_json::from_str(&serde_json::to_string(&cl).unwrap()).unwrap();
        assert_eq!(back, cl);
    }
}
