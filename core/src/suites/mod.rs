//! LIBERO-like suites (`object`, `goal`, `spatial`) and the paper's real-world `kitchen` tasks:
//! scenes, instructions (verbatim, in the paper's task order: 0-5 base, 6-9 continual), goal
//! predicates, seeded init states and scripted experts.

pub mod assets;
pub mod demo;
pub mod expert;
mod goal;
mod init;
mod kitchen;
mod object;
pub mod predicates;
mod scene;
mod spatial;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

pub use demo::{
    ExpertRun, Perturbation, render_states, render_world, run_expert, run_expert_from, run_expert_perturbed,
};
pub use expert::{Expert, GraspMode, Skill};
pub use init::{InitState, Split, TRAIN_INITS};
pub use predicates::{Place, Predicate};
pub use scene::Scene;

use crate::error::{Error, Result};
use crate::sim::World;

/// A task index within a suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TaskId(pub usize);

/// The four suites.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Suite {
    /// LIBERO-Object: pick a grocery item and place it in the basket (floor scene).
    Object,
    /// LIBERO-Goal: one scene, ten goals.
    Goal,
    /// LIBERO-Spatial: pick the right black bowl and place it on the plate.
    Spatial,
    /// The paper's real-world xArm7 tasks (15 Hz).
    Kitchen,
}

impl Suite {
    /// Every suite.
    pub const ALL: [Suite; 4] = [Suite::Object, Suite::Goal, Suite::Spatial, Suite::Kitchen];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Suite::Object => "object",
            Suite::Goal => "goal",
            Suite::Spatial => "spatial",
            Suite::Kitchen => "kitchen",
        }
    }

    /// The instructions, in task order.
    pub fn instructions(self) -> &'static [&'static str] {
        match self {
            Suite::Object => &object::INSTRUCTIONS,
            Suite::Goal => &goal::INSTRUCTIONS,
            Suite::Spatial => &spatial::INSTRUCTIONS,
            Suite::Kitchen => &kitchen::INSTRUCTIONS,
        }
    }

    /// Number of tasks.
    pub fn num_tasks(self) -> usize {
        self.instructions().len()
    }

    /// Number of base-stage tasks (the rest arrive one per continual stage).
    pub fn num_base_tasks(self) -> usize {
        match self {
            Suite::Kitchen => 1,
            _ => 6,
        }
    }

    /// Control rate, Hz.
    pub fn control_hz(self) -> f32 {
        match self {
            Suite::Kitchen => 15.0,
            _ => 20.0,
        }
    }

    /// Closed-loop evaluation step budget (VLA-standard; kitchen 300).
    pub fn step_budget(self) -> u32 {
        match self {
            Suite::Spatial => 220,
            Suite::Object => 280,
            Suite::Goal | Suite::Kitchen => 300,
        }
    }

    /// A task, or [`Error::TaskOutOfRange`].
    pub fn task(self, id: TaskId) -> Result<Task> {
        let count = self.num_tasks();
        if id.0 >= count {
            return Err(Error::TaskOutOfRange { suite: self.name().into(), task: id.0, count });
        }
        Ok(Task { suite: self, id: id.0, instruction: self.instructions()[id.0] })
    }

    /// The init state `index` of a task in a split (train: 0..50; test: any index).
    pub fn init_state(self, id: TaskId, split: Split, index: usize) -> Result<InitState> {
        self.task(id)?;
        InitState::new(self, id.0, split, index)
    }
}

impl fmt::Display for Suite {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Suite {
    type Err = Error;
    fn from_str(s: &str) -> Result<Suite> {
        match s.to_ascii_lowercase().as_str() {
            "object" | "libero_object" => Ok(Suite::Object),
            "goal" | "libero_goal" => Ok(Suite::Goal),
            "spatial" | "libero_spatial" => Ok(Suite::Spatial),
            "kitchen" | "real" => Ok(Suite::Kitchen),
            _ => Err(Error::UnknownSuite(s.to_string())),
        }
    }
}

/// One task of a suite.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// Its suite.
    pub suite: Suite,
    /// Its index.
    pub id: usize,
    /// The instruction, verbatim from the paper.
    pub instruction: &'static str,
}

impl Task {
    /// The goal: a conjunction of predicates.
    pub fn goal(&self) -> Vec<Predicate> {
        match self.suite {
            Suite::Object => object::goal(self.id),
            Suite::Goal => goal::goal(self.id),
            Suite::Spatial => spatial::goal(self.id),
            Suite::Kitchen => kitchen::goal(self.id),
        }
    }

    /// The scene (bodies, robot and camera) of an init state, before settling.
    pub fn scene(&self, init: &InitState) -> Scene {
        let mut rng = init.rng();
        match self.suite {
            Suite::Object => object::scene(self.id, &mut rng),
            Suite::Goal => goal::scene(self.id, &mut rng),
            Suite::Spatial => spatial::scene(self.id, &mut rng),
            Suite::Kitchen => kitchen::scene(self.id, &mut rng),
        }
    }

    /// Builds the world of an init state: deterministic in the init state's seed, objects settled.
    pub fn build_world(&self, init: InitState) -> World {
        let mut rng = init.rng();
        let scene = self.scene(&init);
        let joints = init::perturbed_ready(&mut rng, scene.joint_noise);
        let mut w = World::new(scene.spec(self.suite.control_hz()), joints, crate::sim::hand::GRIPPER_OPEN);
        w.settle_all();
        w
    }

    /// Whether every goal term holds.
    pub fn success(&self, world: &World) -> bool {
        self.goal().iter().all(|p| p.holds(world))
    }

    /// A scripted expert for a world of this task (`noise` 0 = deterministic, 1 = default).
    pub fn expert(&self, world: &World, seed: u64, noise: f32) -> Expert {
        let skills = match self.suite {
            Suite::Object => object::plan(self.id, world),
            Suite::Goal => goal::plan(self.id, world),
            Suite::Spatial => spatial::plan(self.id, world),
            Suite::Kitchen => kitchen::plan(self.id, world),
        };
        Expert::new(skills, seed, noise)
    }
}
