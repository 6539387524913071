//! Pseudo-trajectories, their episode form and summary statistics.

use serde::{Deserialize, Serialize};

use super::seeds::SeedOrigin;
use crate::data::{Episode, EpisodeMeta, Observation, Source, Step};
use crate::suites::Suite;

/// One step of a pseudo-trajectory: (o_in_t, first action of the chunk, predicted value).
#[derive(Clone, Debug, PartialEq)]
pub struct PseudoStep {
    /// The model's input o_in_t: a real seed frame for `t < H`, the observation predicted at step
    /// `t - H` afterwards.
    pub obs: Observation,
    /// The first action of the chunk predicted at step `t`.
    pub action: [f32; 7],
    /// The value predicted at step `t` (clamped to [0, 1]).
    pub value: f32,
}

/// A pseudo-demonstration of a previous task imagined by the WAM (paper Eq. (3)).
#[derive(Clone, Debug, PartialEq)]
pub struct PseudoTrajectory {
    /// The previous task's id.
    pub task: usize,
    /// Its instruction (the prompt).
    pub instruction: String,
    /// Replay index within the task.
    pub replay: usize,
    /// Index of the seed in the seed slice the generation was given.
    pub seed_index: usize,
    /// Where the seed came from (for the grounded check).
    pub seed: SeedOrigin,
    /// The steps, at most `t_max`.
    pub steps: Vec<PseudoStep>,
    /// Steps per imagined frame: step `t` holds an imagined (or seed) frame where `t % frame_stride
    /// == 0`, the others repeat it. 1 for the paper's loop; H for the chunk loop, whose last step is
    /// the terminal one (the last block's predicted outcome, a hold action).
    pub frame_stride: usize,
    /// Whether the value rule stopped it (rather than `t_max`).
    pub stopped_by_value: bool,
}

impl PseudoTrajectory {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Whether it has no step.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The episode form: source `pseudo`, the previous task's instruction and id, `stage` as given,
    /// success = stopped by the value rule, every step's value, no per-step simulator state. The
    /// `init_state` and `init_id` are the *seed's* (the scene the seed frames show, usually a
    /// current-task demonstration's), which is what re-executing the actions starts from.
    pub fn to_episode(&self, suite: Suite, stage: u32) -> Episode {
        let meta = EpisodeMeta {
            instruction: self.instruction.clone(),
            suite: suite.name().to_string(),
            task: self.task,
            init_id: self.seed.init_id,
            source: Source::Pseudo,
            stage,
            success: self.stopped_by_value,
            control_hz: suite.control_hz(),
            frame_stride: self.frame_stride as u32,
        };
        let steps = self
            .steps
            .iter()
            .map(|s| Step { obs: s.obs.clone(), action: s.action, value: Some(s.value), state: None })
            .collect();
        Episode { meta, init_state: self.seed.state.clone(), steps }
    }
}

/// Counts and lengths of one task's pseudo-trajectories.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskGenerated {
    /// Task id.
    pub task: usize,
    /// Its instruction.
    pub instruction: String,
    /// Trajectories generated.
    pub count: usize,
    /// How many the value rule stopped.
    pub stopped_by_value: usize,
    /// Mean length, steps.
    pub mean_length: f64,
    /// Every length, in replay order.
    pub lengths: Vec<usize>,
}

/// Summary of a generation run; serialises as
/// `{"trajectories": 12, "steps": 840, "stopped_by_value": 3, "tasks": [{"task": 0, ...}], ...}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerateSummary {
    /// Trajectories.
    pub trajectories: usize,
    /// Steps over all trajectories.
    pub steps: usize,
    /// How many the value rule stopped (the rest ran to `t_max`).
    pub stopped_by_value: usize,
    /// Mean length, steps (0 without a trajectory).
    pub mean_length: f64,
    /// Shortest length.
    pub min_length: usize,
    /// Longest length.
    pub max_length: usize,
    /// Per task, in order of first appearance.
    pub tasks: Vec<TaskGenerated>,
}

impl GenerateSummary {
    /// The summary of `trajectories`.
    pub fn of(trajectories: &[PseudoTrajectory]) -> GenerateSummary {
        let mut tasks: Vec<TaskGenerated> = Vec::new();
        for tr in trajectories {
            let i = match tasks.iter().position(|t| t.task == tr.task) {
                Some(i) => i,
                None => {
                    tasks.push(TaskGenerated {
                        task: tr.task,
                        instruction: tr.instruction.clone(),
                        count: 0,
                        stopped_by_value: 0,
                        mean_length: 0.0,
                        lengths: Vec::new(),
                    });
                    tasks.len() - 1
                }
            };
            let t = &mut tasks[i];
            t.count += 1;
            t.stopped_by_value += usize::from(tr.stopped_by_value);
            t.lengths.push(tr.len());
        }
        for t in &mut tasks {
            t.mean_length = t.lengths.iter().sum::<usize>() as f64 / t.count.max(1) as f64;
        }
        let steps: usize = trajectories.iter().map(PseudoTrajectory::len).sum();
        GenerateSummary {
            trajectories: trajectories.len(),
            steps,
            stopped_by_value: trajectories.iter().filter(|t| t.stopped_by_value).count(),
            mean_length: steps as f64 / trajectories.len().max(1) as f64,
            min_length: trajectories.iter().map(PseudoTrajectory::len).min().unwrap_or(0),
            max_length: trajectories.iter().map(PseudoTrajectory::len).max().unwrap_or(0),
            tasks,
        }
    }
}
