//! The episode contract (`docs/architecture.md` §5): what the simulator, the xArm bridge and ReGen
//! all record.

use serde::{Deserialize, Serialize};

use super::image::Image;
use crate::sim::SimState;

/// Where an episode came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A scripted-expert (or teleoperated) demonstration.
    Demo,
    /// A closed-loop rollout of a policy.
    Rollout,
    /// A ReGen pseudo-trajectory imagined by a WAM.
    Pseudo,
}

/// One observation: two cameras and proprio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Front (third-person) camera.
    pub agentview: Image,
    /// Wrist (eye-in-hand) camera.
    pub wrist: Image,
    /// End-effector position (3, m, robot base frame), orientation quaternion (4, xyzw), gripper
    /// finger positions (2, m).
    pub proprio: [f32; 9],
}

/// One control step: the observation seen, the action taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Observation before the action.
    pub obs: Observation,
    /// Action in [-1,1]^7 (see [`crate::sim::Action`]).
    pub action: [f32; 7],
    /// Predicted value (task progress), for rollouts and pseudo-trajectories.
    pub value: Option<f32>,
    /// Simulator state before the action, when recorded in simulation.
    pub state: Option<SimState>,
}

/// Episode-level metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Natural-language instruction.
    pub instruction: String,
    /// Suite name (`object`, `goal`, `spatial`, `kitchen`, or `xarm` for the real robot).
    pub suite: String,
    /// Task id within the suite.
    pub task: usize,
    /// Init-state index (train split) or seed (test split), if from simulation.
    pub init_id: Option<u64>,
    /// Where it came from.
    pub source: Source,
    /// Continual-learning stage that produced it (0 for demonstrations).
    pub stage: u32,
    /// Whether the task succeeded.
    pub success: bool,
    /// Control rate, Hz.
    pub control_hz: f32,
    /// Steps per distinct frame: step `t` holds its own observation where `t % frame_stride == 0`
    /// and repeats that one otherwise (ReGen's chunk-consistent loop imagines one frame per H-step
    /// chunk, [`crate::regen::FeedbackLoop::Chunk`]). Training draws samples only at those steps.
    /// 1 (every step its own frame) when absent.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub frame_stride: u32,
}

fn one() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

/// A whole episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Metadata.
    pub meta: EpisodeMeta,
    /// Simulator state at the start (enough to re-execute the actions).
    pub init_state: Option<SimState>,
    /// The steps.
    pub steps: Vec<Step>,
}
