//! Recording scripted demonstrations: run the expert without cameras (cheap), keep the state of
//! every step, then render only successful runs, many frames per renderer call.

use crate::data::{Episode, EpisodeMeta, Image, Observation, Source, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::render::{CameraPair, Renderer, observe, render_pairs};
use crate::rng::{gaussian, splitmix64};
use crate::sim::{SimState, World};

use super::{InitState, Task};

/// One expert run: the state and action of every step, and whether the goal was reached.
#[derive(Clone, Debug)]
pub struct ExpertRun {
    /// The init state it started from.
    pub init: InitState,
    /// State before each action.
    pub states: Vec<SimState>,
    /// The actions.
    pub actions: Vec<[f32; 7]>,
    /// Whether the goal held at the end.
    pub success: bool,
}

/// DART-style perturbation of an expert run (Laskey et al., 2017): every `hold` steps a fresh random
/// offset is drawn (with probability 1/2, otherwise zero) and added to the *executed* translation and
/// rotation commands, while the *recorded* action stays the expert's own. The state drifts off the
/// nominal path and the labels show how the expert steers back: recovery data that plain
/// demonstrations lack. The gripper command is never perturbed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Perturbation {
    /// Standard deviation of the translation offset, in action units (1 = [`crate::sim::POS_SCALE`]
    /// metres per step); rotation gets a third of it. 0 disables the perturbation.
    pub scale: f32,
    /// Steps each offset is held (at least 1).
    pub hold: u32,
}

impl Perturbation {
    /// No perturbation: executed = recorded.
    pub const NONE: Perturbation = Perturbation { scale: 0.0, hold: 1 };

    fn active(&self) -> bool {
        self.scale > 0.0
    }
}

/// Runs the task's scripted expert from `init` for at most `max_steps` steps, stopping when the goal
/// holds. `noise` scales the expert's randomness (0 = deterministic); `seed` seeds it.
pub fn run_expert(task: &Task, init: InitState, max_steps: u32, noise: f32, seed: u64) -> ExpertRun {
    run_expert_perturbed(task, init, max_steps, noise, seed, Perturbation::NONE)
}

/// [`run_expert`] with the executed actions perturbed as `perturb` says (seeded by `seed` too); the
/// recorded actions are the expert's unperturbed commands.
pub fn run_expert_perturbed(
    task: &Task,
    init: InitState,
    max_steps: u32,
    noise: f32,
    seed: u64,
    perturb: Perturbation,
) -> ExpertRun {
    run_on(task, init, task.build_world(init), max_steps, noise, seed, perturb)
}

/// The expert of `task` taking over from `start`, a state reached from `init` (by a policy's
/// rollout, say): a fresh plan from that state, run until the goal holds or `max_steps`. Recording
/// such runs from the states a policy visits is DAgger-style relabelling (Ross et al., 2011): it
/// shows how to finish the task from where the policy goes, not only from where the expert goes.
/// The run's first state is `start`.
pub fn run_expert_from(
    task: &Task,
    init: InitState,
    start: &SimState,
    max_steps: u32,
    noise: f32,
    seed: u64,
) -> ExpertRun {
    let mut world = task.build_world(init);
    world.set_state(start);
    run_on(task, init, world, max_steps, noise, seed, Perturbation::NONE)
}

fn run_on(
    task: &Task,
    init: InitState,
    mut world: World,
    max_steps: u32,
    noise: f32,
    seed: u64,
    perturb: Perturbation,
) -> ExpertRun {
    let mut expert = task.expert(&world, seed, noise);
    let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ 0xDA27_0000_0000_0001));
    let mut offset = [0.0f32; 6];
    let mut states = Vec::new();
    let mut actions = Vec::new();
    let mut success = false;
    for step in 0..max_steps {
        let action = expert.act(&world);
        states.push(world.state());
        actions.push(action.0);
        let mut executed = action;
        if perturb.active() {
            if step % perturb.hold.max(1) == 0 {
                let on = rng.random_bool(0.5);
                let g = gaussian(&mut rng, 6, perturb.scale);
                for (i, o) in offset.iter_mut().enumerate() {
                    *o = if on { g[i] * if i < 3 { 1.0 } else { 1.0 / 3.0 } } else { 0.0 };
                }
            }
            for (a, o) in executed.0.iter_mut().zip(offset) {
                *a += o;
            }
        }
        world.step(&executed);
        if task.success(&world) {
            success = true;
            break;
        }
        if expert.done() {
            break;
        }
    }
    ExpertRun { init, states, actions, success }
}

impl ExpertRun {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether the run has no step.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Renders both cameras at every step and assembles the episode (`source` = demo, stage 0).
    pub async fn into_episode(self, task: &Task, renderer: &mut Renderer) -> Result<Episode> {
        let mut world = task.build_world(self.init);
        let frames = render_states(&mut world, &self.states, renderer).await?;
        let mut steps = Vec::with_capacity(self.states.len());
        for ((state, action), (agentview, wrist)) in self.states.iter().zip(&self.actions).zip(frames) {
            world.set_state(state);
            steps.push(Step {
                obs: Observation { agentview, wrist, proprio: world.proprio() },
                action: *action,
                value: None,
                state: Some(state.clone()),
            });
        }
        let meta = EpisodeMeta {
            instruction: task.instruction.to_string(),
            suite: task.suite.name().to_string(),
            task: task.id,
            init_id: Some(self.init.index as u64),
            source: Source::Demo,
            stage: 0,
            success: self.success,
            control_hz: task.suite.control_hz(),
            frame_stride: 1,
        };
        Ok(Episode { meta, init_state: self.states.first().cloned(), steps })
    }
}

/// Renders (agentview, wrist) for each state of `world`'s task, in batches as large as the renderer
/// allows. `world` is left in the last state.
pub async fn render_states(
    world: &mut World,
    states: &[SimState],
    renderer: &mut Renderer,
) -> Result<Vec<(Image, Image)>> {
    let per_call = (renderer.max_batch() / 2).max(1);
    let mut out = Vec::with_capacity(states.len());
    for chunk in states.chunks(per_call) {
        let pairs: Vec<CameraPair> = chunk
            .iter()
            .map(|s| {
                world.set_state(s);
                CameraPair::of(world)
            })
            .collect();
        out.extend(render_pairs(&pairs, renderer).await?);
    }
    Ok(out)
}

/// Both cameras of a world's current state.
pub async fn render_world(world: &World, renderer: &mut Renderer) -> Result<(Image, Image)> {
    match observe(&[world], renderer).await?.pop() {
        Some(pair) => Ok(pair),
        None => Err(crate::error::Error::Render("renderer returned too few images".into())),
    }
}
