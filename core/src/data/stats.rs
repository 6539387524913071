//! Per-dimension normalisation statistics of actions and proprio.
//!
//! [`NormStats::normalize_action`] and friends map each dimension affinely to [-1, 1]. Two modes
//! ([`NormMode`]):
//! - [`NormMode::MinMax`] (what [`NormStats::from_episodes`] computes, as LeRobot's MIN_MAX): the
//!   dimension's minimum goes to -1 and its maximum to +1, without clipping, so every action of the
//!   training data keeps its value. A near-constant dimension (half-range below
//!   [`MIN_HALF_RANGE`]) gets the fixed half-range [`MIN_HALF_RANGE`] around its centre instead,
//!   so jitter is not stretched into a large target.
//! - [`NormMode::Quantile`] (checkpoints written before min/max existed): the 1st percentile goes
//!   to -1 and the 99th to +1, clamped to [-1, 1]; a dimension whose q01 and q99 coincide
//!   normalises to 0. Rare large commands are cut, which is why it is no longer the default.
//!
//! [`NormStats::denormalize_action`] is the inverse of each mode: in [`NormMode::MinMax`] it is
//! the exact affine inverse everywhere, so a model fine-tuned on a later task whose actions fall
//! outside the base data's range (normalised targets beyond ±1) gets those actions back; in
//! [`NormMode::Quantile`] inputs are clamped to [-1, 1] first, as the mode clamps on the way in.
//! Either way `denormalize(normalize(x)) == x` for every `x` inside the normalised range. Physical
//! limits are not this module's business: [`crate::sim::Action`] clamps commands when applied.

use serde::{Deserialize, Serialize};

use super::episode::{Episode, Step};
use crate::error::{Error, Result};

/// Number of action dimensions.
pub const ACTION_DIM: usize = 7;
/// Number of proprio dimensions.
pub const PROPRIO_DIM: usize = 9;

/// Smallest half-range of a [`NormMode::MinMax`] dimension, in the dimension's units.
pub const MIN_HALF_RANGE: f32 = 1e-2;

/// How [`DimStats`] maps a dimension to [-1, 1] (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormMode {
    /// q01 -> -1, q99 -> +1, clamped (statistics files without a `mode` read back as this).
    #[default]
    Quantile,
    /// min -> -1, max -> +1, not clamped, with a floor on the half-range.
    MinMax,
}

/// Statistics of one vector quantity, one entry per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DimStats {
    /// How [`Self::normalize`] maps each dimension.
    #[serde(default)]
    pub mode: NormMode,
    /// Minimum.
    pub min: Vec<f32>,
    /// Maximum.
    pub max: Vec<f32>,
    /// Mean.
    pub mean: Vec<f32>,
    /// Population standard deviation (divides by n).
    pub std: Vec<f32>,
    /// 1st percentile (linear interpolation between order statistics, as numpy's default).
    pub q01: Vec<f32>,
    /// 99th percentile.
    pub q99: Vec<f32>,
}

/// Quantile `q` in [0, 1] of sorted `v` (non-empty), linearly interpolated.
fn quantile(sorted: &[f32], q: f64) -> f32 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let (a, b) = (f64::from(sorted[lo]), f64::from(sorted[hi]));
    (a + (b - a) * (pos - lo as f64)) as f32
}

impl DimStats {
    /// Statistics of the columns of `columns` (one `Vec` of samples per dimension, each
    /// non-empty and finite).
    fn from_columns(columns: &mut [Vec<f32>]) -> DimStats {
        let d = columns.len();
        let mut s = DimStats {
            mode: NormMode::MinMax,
            min: Vec::with_capacity(d),
            max: Vec::with_capacity(d),
            mean: Vec::with_capacity(d),
            std: Vec::with_capacity(d),
            q01: Vec::with_capacity(d),
            q99: Vec::with_capacity(d),
        };
        for col in columns.iter_mut() {
            col.sort_by(f32::total_cmp);
            let n = col.len() as f64;
            let mean = col.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
            let var = col.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / n;
            s.min.push(col[0]);
            s.max.push(col[col.len() - 1]);
            s.mean.push(mean as f32);
            s.std.push(var.sqrt() as f32);
            s.q01.push(quantile(col, 0.01));
            s.q99.push(quantile(col, 0.99));
        }
        s
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.q01.len()
    }

    /// Checks that every field has `dim` finite entries and `q01 <= q99`.
    pub fn validate(&self, dim: usize, what: &str) -> Result<()> {
        let fields = [&self.min, &self.max, &self.mean, &self.std, &self.q01, &self.q99];
        if fields.iter().any(|f| f.len() != dim) {
            return Err(Error::InvalidArgument(format!("{what} stats must have {dim} entries per field")));
        }
        if fields.iter().any(|f| f.iter().any(|x| !x.is_finite())) {
            return Err(Error::InvalidArgument(format!("{what} stats hold a non-finite number")));
        }
        if self.q01.iter().zip(&self.q99).any(|(lo, hi)| lo > hi) {
            return Err(Error::InvalidArgument(format!("{what} stats have q01 > q99")));
        }
        Ok(())
    }

    /// The values of dimension `d` that map to -1 and +1.
    pub fn bounds(&self, d: usize) -> (f32, f32) {
        match self.mode {
            NormMode::Quantile => (self.q01[d], self.q99[d]),
            NormMode::MinMax => {
                let centre = 0.5 * (self.min[d] + self.max[d]);
                let half = (0.5 * (self.max[d] - self.min[d])).max(MIN_HALF_RANGE);
                (centre - half, centre + half)
            }
        }
    }

    /// Maps `x` (in place) to [-1, 1] per dimension (see the module docs for each mode).
    pub fn normalize(&self, x: &mut [f32]) {
        for (d, v) in x.iter_mut().enumerate().take(self.dim()) {
            let (lo, hi) = self.bounds(d);
            let range = hi - lo;
            *v = match self.mode {
                NormMode::MinMax => 2.0 * (*v - lo) / range - 1.0,
                NormMode::Quantile if range > f32::EPSILON * lo.abs().max(hi.abs()).max(1.0) => {
                    (2.0 * (*v - lo) / range - 1.0).clamp(-1.0, 1.0)
                }
                NormMode::Quantile => 0.0,
            };
        }
    }

    /// Inverse of [`Self::normalize`] (in place): the affine map back to the dimension's units,
    /// unclamped in [`NormMode::MinMax`] (as `normalize` is), with `y` clamped to [-1, 1] first
    /// in [`NormMode::Quantile`].
    pub fn denormalize(&self, y: &mut [f32]) {
        for (d, v) in y.iter_mut().enumerate().take(self.dim()) {
            let (lo, hi) = self.bounds(d);
            let y = match self.mode {
                NormMode::MinMax => *v,
                NormMode::Quantile => v.clamp(-1.0, 1.0),
            };
            let t = (y + 1.0) * 0.5;
            *v = lo + t * (hi - lo);
        }
    }
}

/// Normalisation statistics of a dataset: actions and proprio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    /// Action statistics (7 dimensions).
    pub action: DimStats,
    /// Proprio statistics (9 dimensions).
    pub proprio: DimStats,
}

impl NormStats {
    /// Statistics over every step of `episodes`. Fails when there is no step or a value is not
    /// finite.
    pub fn from_episodes(episodes: &[&Episode]) -> Result<NormStats> {
        let mut acc = StatsAccumulator::new();
        for ep in episodes {
            acc.push_episode(ep);
        }
        acc.finish()
    }

    /// Checks dimensions and finiteness (e.g. after [`Self::from_json`]).
    pub fn validate(&self) -> Result<()> {
        self.action.validate(ACTION_DIM, "action")?;
        self.proprio.validate(PROPRIO_DIM, "proprio")
    }

    /// An action mapped to [-1, 1] per dimension (see the module docs).
    pub fn normalize_action(&self, a: &[f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
        let mut out = *a;
        self.action.normalize(&mut out);
        out
    }

    /// A normalised action mapped back to physical units.
    pub fn denormalize_action(&self, a: &[f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
        let mut out = *a;
        self.action.denormalize(&mut out);
        out
    }

    /// A proprio vector mapped to [-1, 1] per dimension.
    pub fn normalize_proprio(&self, p: &[f32; PROPRIO_DIM]) -> [f32; PROPRIO_DIM] {
        let mut out = *p;
        self.proprio.normalize(&mut out);
        out
    }

    /// A normalised proprio vector mapped back to physical units.
    pub fn denormalize_proprio(&self, p: &[f32; PROPRIO_DIM]) -> [f32; PROPRIO_DIM] {
        let mut out = *p;
        self.proprio.denormalize(&mut out);
        out
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Parses and [validates](Self::validate) JSON written by [`Self::to_json`].
    pub fn from_json(text: &str) -> Result<NormStats> {
        let stats: NormStats = serde_json::from_str(text)?;
        stats.validate()?;
        Ok(stats)
    }
}

/// Collects actions and proprio step by step (episodes need not stay in memory), then computes
/// [`NormStats`]. Quantiles are exact, so the samples themselves (16 floats per step) are kept.
#[derive(Clone, Debug)]
pub struct StatsAccumulator {
    action: Vec<Vec<f32>>,
    proprio: Vec<Vec<f32>>,
    non_finite: usize,
}

impl Default for StatsAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

impl StatsAccumulator {
    /// An empty accumulator.
    pub fn new() -> StatsAccumulator {
        StatsAccumulator {
            action: vec![Vec::new(); ACTION_DIM],
            proprio: vec![Vec::new(); PROPRIO_DIM],
            non_finite: 0,
        }
    }

    /// Adds one (action, proprio) sample. Samples with a non-finite entry are counted and make
    /// [`Self::finish`] fail.
    pub fn push(&mut self, action: &[f32; ACTION_DIM], proprio: &[f32; PROPRIO_DIM]) {
        if action.iter().chain(proprio).any(|x| !x.is_finite()) {
            self.non_finite += 1;
            return;
        }
        for (col, &x) in self.action.iter_mut().zip(action) {
            col.push(x);
        }
        for (col, &x) in self.proprio.iter_mut().zip(proprio) {
            col.push(x);
        }
    }

    /// Adds one step.
    pub fn push_step(&mut self, step: &Step) {
        self.push(&step.action, &step.obs.proprio);
    }

    /// Adds every step of an episode.
    pub fn push_episode(&mut self, ep: &Episode) {
        for step in &ep.steps {
            self.push_step(step);
        }
    }

    /// Number of samples added so far.
    pub fn len(&self) -> usize {
        self.action[0].len()
    }

    /// Whether no sample has been added.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The statistics. Fails without samples or when a non-finite sample was pushed.
    pub fn finish(mut self) -> Result<NormStats> {
        if self.non_finite > 0 {
            return Err(Error::InvalidArgument(format!(
                "{} steps have a non-finite action or proprio",
                self.non_finite
            )));
        }
        if self.is_empty() {
            return Err(Error::InvalidArgument("normalisation stats need at least one step".into()));
        }
        Ok(NormStats {
            action: DimStats::from_columns(&mut self.action),
            proprio: DimStats::from_columns(&mut self.proprio),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acc_of(n: usize, f: impl Fn(usize) -> ([f32; 7], [f32; 9])) -> StatsAccumulator {
        let mut acc = StatsAccumulator::new();
        for i in 0..n {
            let (a, p) = f(i);
            acc.push(&a, &p);
        }
        acc
    }

    #[test]
    fn known_data_exact() {
        // 0..=100 in every dimension (shuffled order): quantiles fall on integers.
        let acc = acc_of(101, |i| {
            let x = ((i * 37) % 101) as f32;
            ([x; 7], [x * 2.0; 9])
        });
        let s = acc.finish().expect("stats");
        for d in 0..7 {
            assert_eq!(s.action.min[d], 0.0);
            assert_eq!(s.action.max[d], 100.0);
            assert_eq!(s.action.mean[d], 50.0);
            assert_eq!(s.action.q01[d], 1.0);
            assert_eq!(s.action.q99[d], 99.0);
            // Population std of 0..=100 = sqrt((101^2 - 1) / 12).
            let expected = ((101.0f64 * 101.0 - 1.0) / 12.0).sqrt() as f32;
            assert!((s.action.std[d] - expected).abs() < 1e-4);
        }
        assert_eq!(s.proprio.q01[0], 2.0);
        assert_eq!(s.proprio.q99[8], 198.0);
        assert_eq!(s.proprio.max[4], 200.0);
    }

    #[test]
    fn interpolated_quantile() {
        // 0, 10, 20: q01 at position 0.02 -> 0.2, q99 at 1.98 -> 19.8.
        let acc = acc_of(3, |i| ([i as f32 * 10.0; 7], [0.0; 9]));
        let mut s = acc.finish().expect("stats");
        s.action.mode = NormMode::Quantile;
        s.proprio.mode = NormMode::Quantile;
        assert!((s.action.q01[0] - 0.2).abs() < 1e-6);
        assert!((s.action.q99[0] - 19.8).abs() < 1e-5);
        // Constant dimension.
        assert_eq!(s.proprio.std[0], 0.0);
        assert_eq!(s.normalize_proprio(&[0.0; 9]), [0.0; 9]);
        assert_eq!(s.denormalize_proprio(&[0.7; 9]), [0.0; 9]);
    }

    fn ramp_data(i: usize) -> ([f32; 7], [f32; 9]) {
        let t = i as f32 / 499.0;
        let a =
            [t * 2.0 - 1.0, t * 0.1, -t, t * t, 3.0 * t, 0.5, if i.is_multiple_of(2) { -1.0 } else { 1.0 }];
        let p = [t, t * 0.5 + 0.2, t - 0.3, 0.0, 0.0, 0.7 * t, 0.7, 0.04 * t, 0.04 * t];
        (a, p)
    }

    #[test]
    fn min_max_keeps_every_training_action() {
        // A rare large command (sample 0) that the 99th percentile would cut, and a near-constant
        // jittering dimension (index 3).
        let data = |i: usize| {
            let t = i as f32 / 499.0;
            let big = if i == 0 { 0.9 } else { 0.1 * t };
            let jitter = if i.is_multiple_of(2) { 0.003 } else { -0.003 };
            ([big, t - 0.5, -t, jitter, 0.0, 0.5, if i.is_multiple_of(3) { -1.0 } else { 1.0 }], [t; 9])
        };
        let s = acc_of(500, data).finish().expect("stats");
        assert_eq!(s.action.mode, NormMode::MinMax);
        for i in 0..500 {
            let (a, p) = data(i);
            let n = s.normalize_action(&a);
            assert!(n.iter().all(|v| (-1.0 - 1e-6..=1.0 + 1e-6).contains(v)), "{n:?}");
            let back = s.denormalize_action(&n);
            for (x, y) in a.iter().zip(&back) {
                assert!((x - y).abs() < 1e-5, "sample {i}: {a:?} vs {back:?}");
            }
            let back = s.denormalize_proprio(&s.normalize_proprio(&p));
            assert!(p.iter().zip(&back).all(|(x, y)| (x - y).abs() < 1e-5));
        }
        // The rare command keeps its value (the quantile mode cut it to q99).
        assert_eq!(s.normalize_action(&data(0).0)[0], 1.0);
        let mut q = s.clone();
        q.action.mode = NormMode::Quantile;
        assert!(q.denormalize_action(&q.normalize_action(&data(0).0))[0] < 0.2);
        // Near-constant dimensions keep the fixed half-range: jitter stays small, constants map to 0.
        assert!((s.normalize_action(&data(0).0)[3] - 0.003 / MIN_HALF_RANGE).abs() < 1e-4);
        assert_eq!(s.normalize_action(&data(0).0)[4], 0.0);
        assert_eq!(s.denormalize_action(&[0.0; 7])[4], 0.0);
        // Beyond the data range nothing is clamped on the way in.
        assert!(s.normalize_action(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.5, 1.0])[0] > 1.0);
    }

    #[test]
    fn min_max_denormalize_is_not_clamped() {
        // A later task's actions beyond the base data's range (normalised targets past ±1) come
        // back exactly: clamping them sent every such command to the base range's edge.
        let s = acc_of(500, ramp_data).finish().expect("stats");
        assert_eq!(s.action.mode, NormMode::MinMax);
        let far = [-3.0, 0.4, 0.8, -0.7, 4.5, 0.5, 1.0];
        let n = s.normalize_action(&far);
        assert!(n[0] < -1.5 && n[1] > 1.5 && n[2] > 1.5 && n[4] > 1.5, "{n:?}");
        let back = s.denormalize_action(&n);
        for (x, y) in far.iter().zip(&back) {
            assert!((x - y).abs() < 1e-4, "{far:?} vs {back:?}");
        }
        // Dimension 2 spans [-1, 0], so normalised -2 is half a range below its minimum: -1.5.
        assert!((s.denormalize_action(&[-2.0; 7])[2] - -1.5).abs() < 1e-5);
        let p = [2.0, -1.0, 1.5, 0.0, 0.0, -0.5, 0.7, 0.1, -0.1];
        let back = s.denormalize_proprio(&s.normalize_proprio(&p));
        assert!(p.iter().zip(&back).all(|(x, y)| (x - y).abs() < 1e-4), "{p:?} vs {back:?}");
        // The quantile mode still clamps: the same input comes back at the range's edge.
        let mut q = s.clone();
        q.action.mode = NormMode::Quantile;
        assert_eq!(q.denormalize_action(&[-2.0; 7])[0], q.action.q01[0]);
    }

    #[test]
    fn stats_without_a_mode_read_back_as_quantile() {
        let s = acc_of(10, |i| ([i as f32; 7], [-(i as f32); 9])).finish().expect("stats");
        let mut v: serde_json::Value = serde_json::from_str(&s.to_json().expect("json")).expect("value");
        v["action"].as_object_mut().expect("object").remove("mode");
        let old = NormStats::from_json(&v.to_string()).expect("old stats");
        assert_eq!(old.action.mode, NormMode::Quantile);
        assert_eq!(old.proprio.mode, NormMode::MinMax);
    }

    #[test]
    fn normalize_round_trip_and_clamp() {
        let mut s = acc_of(500, ramp_data).finish().expect("stats");
        s.action.mode = NormMode::Quantile;
        s.proprio.mode = NormMode::Quantile;
        let a = [0.1, 0.05, -0.5, 0.3, 1.5, 0.5, 1.0];
        let n = s.normalize_action(&a);
        assert!(n.iter().all(|v| (-1.0..=1.0).contains(v)));
        let back = s.denormalize_action(&n);
        for (x, y) in a.iter().zip(&back) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {back:?}");
        }
        assert_eq!(s.normalize_action(&[100.0; 7])[0], 1.0);
        assert_eq!(s.normalize_action(&[-100.0; 7])[0], -1.0);
        // Gripper at exactly -1/1 stays -1/1.
        assert_eq!(s.normalize_action(&a)[6], 1.0);
        let p = [0.5, 0.4, 0.1, 0.0, 0.0, 0.3, 0.7, 0.02, 0.02];
        let back = s.denormalize_proprio(&s.normalize_proprio(&p));
        for (x, y) in p.iter().zip(&back) {
            assert!((x - y).abs() < 1e-5, "{p:?} vs {back:?}");
        }
    }

    #[test]
    fn json_round_trip_and_validation() {
        let s = acc_of(10, |i| ([i as f32; 7], [-(i as f32); 9])).finish().expect("stats");
        let text = s.to_json().expect("json");
        assert_eq!(NormStats::from_json(&text).expect("parse"), s);
        let mut bad = s.clone();
        bad.action.q99.pop();
        assert!(NormStats::from_json(&bad.to_json().expect("json")).is_err());
        assert!(NormStats::from_json("{").is_err());
    }

    #[test]
    fn empty_and_non_finite_fail() {
        assert!(StatsAccumulator::new().finish().is_err());
        assert!(NormStats::from_episodes(&[]).is_err());
        let mut acc = acc_of(5, |i| ([i as f32; 7], [0.0; 9]));
        acc.push(&[f32::NAN; 7], &[0.0; 9]);
        assert!(acc.finish().is_err());
    }
}
