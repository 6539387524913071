//! The action contract (`docs/architecture.md` §4) and its scale.

use serde::{Deserialize, Serialize};

/// Metres of end-effector translation per control step at action ±1 (as LIBERO's OSC_POSE).
pub const POS_SCALE: f32 = 0.05;
/// Radians of end-effector rotation per control step at action ±1 (as LIBERO's OSC_POSE).
pub const ROT_SCALE: f32 = 0.5;

/// A normalised 7-D action: translation delta (3), axis-angle rotation delta (3), both in the robot
/// base frame and scaled by [`POS_SCALE`] / [`ROT_SCALE`], and the gripper command (-1 open, +1 close).
/// Components are clamped to [-1, 1] when applied.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Action(pub [f32; 7]);

impl Action {
    /// No motion, gripper open.
    pub fn zero() -> Action {
        Action([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    }

    /// The clamped components.
    pub fn clamped(&self) -> [f32; 7] {
        let mut a = self.0;
        for v in &mut a {
            *v = if v.is_finite() { v.clamp(-1.0, 1.0) } else { 0.0 };
        }
        a
    }
}
