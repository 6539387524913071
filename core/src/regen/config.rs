//! The generation hyper-parameters and the paper's termination rule.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::wam::PredictOptions;

/// Maximum horizon T_max of a pseudo-trajectory (paper: 200).
pub const DEFAULT_T_MAX: usize = 200;
/// Length of the value window (paper: 3 consecutive steps).
pub const DEFAULT_WINDOW: usize = 3;
/// Every value of the window must exceed this (paper: 0.99).
pub const DEFAULT_THRESHOLD: f32 = 0.99;
/// At least one value of the window must reach this (paper: 1.0).
pub const DEFAULT_REACH: f32 = 1.0;
/// Replays per previous task N (paper: 10).
pub const DEFAULT_REPLAYS: usize = 10;
/// Rows per model call by default.
pub const DEFAULT_MAX_BATCH: usize = 64;

/// How pseudo-trajectories are generated (paper Algorithm 1 and its termination rule).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerateConfig {
    /// Maximum horizon T_max: a trajectory has at most this many steps.
    pub t_max: usize,
    /// Termination window: the last `window` values are examined.
    pub window: usize,
    /// Every value of the window must be strictly greater than this.
    pub threshold: f32,
    /// At least one value of the window must be `>= reach`.
    pub reach: f32,
    /// Samples per step; the one with the highest predicted value is kept (1 = plain sampling).
    pub best_of: usize,
    /// Replays N per previous task.
    pub replays: usize,
    /// Sampling options of the model; `predict.seed` is the base seed of every step's noise
    /// ([`super::step_seed`]).
    pub predict: PredictOptions,
    /// Most rows (chains x steps x samples) per model call.
    pub max_batch: usize,
}

impl Default for GenerateConfig {
    /// The paper's settings: T_max 200, window 3, threshold 0.99, reach 1.0, N = 10, no best-of.
    fn default() -> Self {
        GenerateConfig {
            t_max: DEFAULT_T_MAX,
            window: DEFAULT_WINDOW,
            threshold: DEFAULT_THRESHOLD,
            reach: DEFAULT_REACH,
            best_of: 1,
            replays: DEFAULT_REPLAYS,
            predict: PredictOptions::default(),
            max_batch: DEFAULT_MAX_BATCH,
        }
    }
}

impl GenerateConfig {
    /// Checks the configuration: positive horizon, window, best-of, replays and batch; a window no
    /// longer than the horizon; threshold and reach finite and within [0, 1]; a finite, non-negative
    /// temperature.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidArgument(m));
        if self.t_max == 0 {
            return bad("t_max must be at least 1 step".into());
        }
        if self.window == 0 {
            return bad("the termination window must hold at least 1 value".into());
        }
        if self.window > self.t_max {
            return bad(format!(
                "the termination window ({}) is longer than t_max ({}): no trajectory could stop early",
                self.window, self.t_max
            ));
        }
        for (name, v) in [("threshold", self.threshold), ("reach", self.reach)] {
            if !v.is_finite() || !(0.0..=1.0).contains(&v) {
                return bad(format!("the value {name} must lie in [0, 1], got {v}"));
            }
        }
        if self.best_of == 0 {
            return bad("best-of must draw at least 1 sample per step".into());
        }
        if self.replays == 0 {
            return bad("at least 1 replay per task is needed".into());
        }
        if self.max_batch == 0 {
            return bad("the batch size must be at least 1".into());
        }
        if !self.predict.temperature.is_finite() || self.predict.temperature < 0.0 {
            return bad(format!("the temperature must be finite and >= 0, got {}", self.predict.temperature));
        }
        Ok(())
    }

    /// The paper's TERMINATE on the values recorded so far: the last `window` values all
    /// `> threshold` and at least one of them `>= reach`. False while fewer than `window` values
    /// exist.
    pub fn terminates(&self, values: &[f32]) -> bool {
        terminates(values, self.window, self.threshold, self.reach)
    }
}

/// A predicted value made safe: clamped to [0, 1], non-finite values count as 0.
pub fn clean_value(v: f32) -> f32 {
    if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 }
}

/// TERMINATE(V_win, delta): the last `window` of `values` all exceed `threshold` and one reaches
/// `reach` (values are clamped to [0, 1] first). False when fewer than `window` values exist or
/// `window` is 0.
pub fn terminates(values: &[f32], window: usize, threshold: f32, reach: f32) -> bool {
    if window == 0 || values.len() < window {
        return false;
    }
    let win = values[values.len() - window..].iter().map(|&v| clean_value(v));
    let mut any_reach = false;
    for v in win {
        if v <= threshold {
            return false;
        }
        any_reach |= v >= reach;
    }
    any_reach
}
