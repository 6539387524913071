//! Kinematic consistency of a chunk-loop pseudo-trajectory, without the simulator.
//!
//! An action's translation is a commanded end-effector displacement ([`POS_SCALE`] metres per
//! step at ±1, the action contract), so block `b`'s H recorded actions command the hand from the
//! position its frame's proprio shows to that position plus `POS_SCALE * sum(clamp(a_t))`. The
//! frame the WAM imagined for block `b + 1` is its prediction of where the hand went. Their
//! horizontal (x, y) distance, the block's *residual*, is how far the imagined outcome contradicts
//! the imagined actions: millimetres when the world model follows its own actions, centimetres
//! when the imagination has left them. The vertical axis is left out: the table and the objects
//! stop a descending hand, which a faithful world model imagines and the command overshoots (on
//! object, 67% of the chunk replays have a vertical residual above 5 cm, grounded or not). It
//! needs only the trajectory, so a replay can be screened where no simulator exists; the grounded
//! check ([`super::ground`]) is the simulator's version of the same question.

use serde::{Deserialize, Serialize};

use super::trajectory::PseudoTrajectory;
use crate::sim::POS_SCALE;

/// Residual (m) past which [`Consistency::screen`]'s default keeps a trajectory out of the replay
/// (the grounded check's divergence distance, [`super::DIVERGE_M`]).
pub const DEFAULT_MAX_RESIDUAL: f32 = super::grounded::DIVERGE_M;

/// The horizontal residual of every block of `tr` whose outcome frame is in the trajectory (block `b` at
/// steps `bH .. bH + H - 1`, outcome at step `(b + 1)H`), in order; `None` for a trajectory of the
/// paper's loop (frame stride 1), whose fed-back frames are the outcomes of chunks it did not
/// record.
pub fn block_residuals(tr: &PseudoTrajectory) -> Option<Vec<f32>> {
    let h = tr.frame_stride;
    if h <= 1 {
        return None;
    }
    let mut out = Vec::new();
    let mut b = 0;
    while (b + 1) * h < tr.steps.len() {
        let start = &tr.steps[b * h].obs.proprio;
        let end = &tr.steps[(b + 1) * h].obs.proprio;
        let mut d2 = 0.0f32;
        for axis in 0..2 {
            let moved: f32 =
                tr.steps[b * h..(b + 1) * h].iter().map(|s| s.action[axis].clamp(-1.0, 1.0)).sum();
            let commanded = start[axis] + POS_SCALE * moved;
            d2 += (end[axis] - commanded).powi(2);
        }
        out.push(d2.sqrt());
        b += 1;
    }
    Some(out)
}

/// One trajectory's screening.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScreenedTrajectory {
    /// Previous task id.
    pub task: usize,
    /// Replay index.
    pub replay: usize,
    /// The largest block residual, m (`null`: no block to check).
    pub max_residual: Option<f32>,
    /// Kept in the replay.
    pub kept: bool,
}

/// What screening did to a generated replay.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Consistency {
    /// The tolerance, m.
    pub max_residual: f32,
    /// Trajectories kept.
    pub kept: usize,
    /// Trajectories dropped.
    pub dropped: usize,
    /// Per trajectory, in generation order.
    pub trajectories: Vec<ScreenedTrajectory>,
}

impl Consistency {
    /// Screens `trajs`: a trajectory is kept when none of its block residuals exceeds
    /// `max_residual` (a trajectory without a checkable block is kept).
    pub fn screen(trajs: &[PseudoTrajectory], max_residual: f32) -> Consistency {
        let trajectories: Vec<ScreenedTrajectory> = trajs
            .iter()
            .map(|tr| {
                let worst = block_residuals(tr).and_then(|r| r.into_iter().reduce(f32::max));
                ScreenedTrajectory {
                    task: tr.task,
                    replay: tr.replay,
                    max_residual: worst,
                    kept: worst.is_none_or(|r| r <= max_residual),
                }
            })
            .collect();
        let kept = trajectories.iter().filter(|t| t.kept).count();
        Consistency { max_residual, kept, dropped: trajectories.len() - kept, trajectories }
    }

    /// Whether trajectory `i` (generation order) is kept.
    pub fn is_kept(&self, i: usize) -> bool {
        self.trajectories.get(i).is_some_and(|t| t.kept)
    }
}
