//! Value targets as in Cosmos-Policy (`docs/architecture.md` §7).
//!
//! The reward is sparse and terminal: 1 at the last step of a successful episode, 0 elsewhere. The value
//! target of step `t` is the discounted return seen from the *future* frame `min(t + H, T - 1)` that the
//! model also predicts:
//!
//! ```text
//! target(t) = success ? gamma^(T - 1 - min(t + H, T - 1)) : 0
//! ```
//!
//! so the last steps of a successful episode (every `t >= T - 1 - H`, whose future frame is the last
//! one) target exactly 1 and a failed episode targets 0 everywhere.

/// Discount factor of the value targets (Cosmos-Policy).
pub const GAMMA: f32 = 0.99;

/// Index of the future frame of step `t` in an episode of `len` steps with chunk `horizon`:
/// `min(t + horizon, len - 1)` (0 for an empty episode).
pub fn future_index(t: usize, len: usize, horizon: usize) -> usize {
    (t + horizon).min(len.saturating_sub(1))
}

/// Value target of step `t` of an episode of `len` steps (see the module docs).
pub fn value_target(t: usize, len: usize, success: bool, horizon: usize, gamma: f32) -> f32 {
    if !success || len == 0 {
        return 0.0;
    }
    let remaining = len - 1 - future_index(t, len, horizon);
    // `powi` takes an i32; episodes are far shorter than i32::MAX steps, but saturate anyway.
    gamma.powi(i32::try_from(remaining).unwrap_or(i32::MAX))
}

/// Value targets of every step of an episode of `len` steps.
#[cfg(test)]
pub(crate) fn value_targets(len: usize, success: bool, horizon: usize, gamma: f32) -> Vec<f32> {
    (0..len).map(|t| value_target(t, len, success, horizon, gamma)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_success() {
        // T = 6, H = 2: future frames min(t + 2, 5) = 2, 3, 4, 5, 5, 5 -> exponents 3, 2, 1, 0, 0, 0.
        let v = value_targets(6, true, 2, 0.5);
        assert_eq!(v, vec![0.125, 0.25, 0.5, 1.0, 1.0, 1.0]);
        // With gamma = 0.99 and H = 16, steps 23..40 of a 40-step success look at the last frame (39).
        let v = value_targets(40, true, 16, GAMMA);
        assert!(v[23..].iter().all(|&x| x == 1.0));
        assert!((v[22] - 0.99).abs() < 1e-7);
        assert!((v[0] - 0.99f32.powi(23)).abs() < 1e-6);
        assert!(v.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn failure_and_edge_cases() {
        assert!(value_targets(30, false, 16, GAMMA).iter().all(|&x| x == 0.0));
        assert!(value_targets(0, true, 16, GAMMA).is_empty());
        // Shorter than the horizon: every future frame is the last one.
        assert_eq!(value_targets(3, true, 16, GAMMA), vec![1.0; 3]);
        assert_eq!(future_index(2, 10, 16), 9);
        assert_eq!(future_index(2, 30, 16), 18);
    }
}
