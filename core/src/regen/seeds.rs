//! What a chain starts from ([`Seed`]), which chains run ([`plan_chains`]) and the noise schedule
//! ([`step_seed`]).

use serde::{Deserialize, Serialize};

use crate::data::{Episode, Observation};
use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::rng::splitmix64 as mix;
use crate::sim::SimState;
use crate::suites::{InitState, Split, Suite, TRAIN_INITS, TaskId, render_world};
use crate::wam::CHUNK;

/// Where a seed came from: enough to rebuild its scene for the grounded check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedOrigin {
    /// The task whose scene the seed frames show (the current task for ReGen, the previous task for
    /// ReGen-dagger).
    pub task: usize,
    /// The init state the scene was built from, when known (demos record their train index).
    pub init: Option<InitState>,
    /// The simulator state at the seed's first frame, when recorded.
    pub state: Option<SimState>,
    /// The episode's init id (train index or test seed), as [`crate::data::EpisodeMeta::init_id`].
    pub init_id: Option<u64>,
}

/// The start of a chain: the first H = [`CHUNK`] real observations (steps `t < H` of Algorithm 1)
/// and where they came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Seed {
    /// Exactly [`CHUNK`] observations.
    pub frames: Vec<Observation>,
    /// Where they came from.
    pub origin: SeedOrigin,
}

impl Seed {
    /// The first H observations of a demonstration (padded with its last frame when shorter), its
    /// init state (train split, `meta.init_id`, when the suite and index are valid) and its recorded
    /// initial simulator state. An episode without steps is an [`Error::InvalidArgument`].
    pub fn from_episode(ep: &Episode) -> Result<Seed> {
        Seed::from_episode_at(ep, 0)
    }

    /// The H observations of a demonstration from step `offset` on (padded with its last frame;
    /// an offset past the end starts at the last step), its init state as [`Self::from_episode`]
    /// and the simulator state recorded at step `offset` (the episode's initial state for offset
    /// 0; `None` when the step holds no state), which is where re-executing a chain seeded here
    /// starts. A chain of the chunk loop reads the seed's first frame only, so seeds at offsets
    /// 0 and H/2 of one demonstration start its chains half a chunk apart
    /// ([`phase_seeds`]). An episode without steps is an [`Error::InvalidArgument`].
    pub fn from_episode_at(ep: &Episode, offset: usize) -> Result<Seed> {
        let Some(last) = ep.steps.last() else {
            return Err(Error::InvalidArgument(format!(
                "the {} episode of task {} has no step to seed from",
                ep.meta.suite, ep.meta.task
            )));
        };
        let start = offset.min(ep.steps.len() - 1);
        let frames: Vec<Observation> =
            (start..start + CHUNK).map(|t| ep.steps.get(t).unwrap_or(last).obs.clone()).collect();
        let init = match (ep.meta.suite.parse::<Suite>(), ep.meta.init_id) {
            (Ok(suite), Some(id)) if (id as usize) < TRAIN_INITS => {
                suite.init_state(TaskId(ep.meta.task), Split::Train, id as usize).ok()
            }
            _ => None,
        };
        let state = if start == 0 {
            ep.init_state.clone().or_else(|| ep.steps[0].state.clone())
        } else {
            ep.steps[start].state.clone()
        };
        Ok(Seed { frames, origin: SeedOrigin { task: ep.meta.task, init, state, init_id: ep.meta.init_id } })
    }

    /// A seed whose H frames all are `obs` (a still scene).
    pub fn still(obs: Observation, origin: SeedOrigin) -> Seed {
        Seed { frames: vec![obs; CHUNK], origin }
    }

    /// Checks that the seed holds exactly [`CHUNK`] frames of `res` x `res` pixels.
    pub fn check(&self, res: u32) -> Result<()> {
        if self.frames.len() != CHUNK {
            return Err(Error::InvalidArgument(format!(
                "a seed holds {} frames, {CHUNK} expected",
                self.frames.len()
            )));
        }
        if let Some(o) = self
            .frames
            .iter()
            .find(|o| [&o.agentview, &o.wrist].iter().any(|i| i.width != res || i.height != res))
        {
            return Err(Error::InvalidArgument(format!(
                "seed frames of {}x{} pixels but the model expects {res}x{res}",
                o.agentview.width, o.agentview.height
            )));
        }
        Ok(())
    }
}

/// The seeds of `episodes` at `phases` start phases each: for every episode in order, the seeds at
/// steps `0, H/phases, 2H/phases, ...` ([`Seed::from_episode_at`]), so under
/// [`SeedPolicy::Shared`] consecutive chains cycle through the phases. One phase is
/// [`Seed::from_episode`] of every episode. Errors: `phases` 0 or above H, an episode without steps.
pub fn phase_seeds(episodes: &[&Episode], phases: usize) -> Result<Vec<Seed>> {
    check_seed_phases(phases)?;
    let mut out = Vec::with_capacity(episodes.len() * phases);
    for ep in episodes {
        for k in 0..phases {
            out.push(Seed::from_episode_at(ep, k * CHUNK / phases)?);
        }
    }
    Ok(out)
}

/// Checks a number of seed phases for [`phase_seeds`]: 1 to H.
pub fn check_seed_phases(phases: usize) -> Result<()> {
    if phases == 0 || phases > CHUNK {
        return Err(Error::InvalidArgument(format!("seed phases must lie in 1..={CHUNK}, got {phases}")));
    }
    Ok(())
}

/// ReGen-dagger seeds: for each train init state `indices` of `task`, the rendered initial scene
/// (both cameras at the renderer's resolution, proprio of the settled world), repeated H times. The
/// repetition stands in for "the robot holds still for one chunk" (objects are settled when the
/// world is built, so holding still would render (nearly) the same frame H times) at the cost of one
/// render per seed.
pub async fn dagger_seeds(
    suite: Suite,
    task: usize,
    indices: &[usize],
    renderer: &mut Renderer,
) -> Result<Vec<Seed>> {
    let t = suite.task(TaskId(task))?;
    let mut out = Vec::with_capacity(indices.len());
    for &index in indices {
        let init = suite.init_state(TaskId(task), Split::Train, index)?;
        let world = t.build_world(init);
        let (agentview, wrist) = render_world(&world, renderer).await?;
        let obs = Observation { agentview, wrist, proprio: world.proprio() };
        let origin =
            SeedOrigin { task, init: Some(init), state: Some(world.state()), init_id: Some(index as u64) };
        out.push(Seed::still(obs, origin));
    }
    Ok(out)
}

/// [`dagger_seeds`], blocking the calling thread (pollster) until it is done.
#[cfg(not(target_arch = "wasm32"))]
pub fn dagger_seeds_blocking(
    suite: Suite,
    task: usize,
    indices: &[usize],
    renderer: &mut Renderer,
) -> Result<Vec<Seed>> {
    pollster::block_on(dagger_seeds(suite, task, indices, renderer))
}

/// Which seeds a previous task's chains draw from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedPolicy {
    /// ReGen: every chain draws from the whole pool (current-task demonstrations). Chain `c` (task
    /// position `p`, replay `n`, `c = p * N + n`) uses seed `c mod #seeds`, so the chains spread
    /// over all demonstrations in order.
    Shared,
    /// ReGen-dagger: the chains of task `i` draw only from seeds of task `i`'s own scenes; replay `n`
    /// uses the `n mod #own`-th of them.
    OwnTask,
}

/// One chain of Algorithm 1: previous task `task` (prompted with `instruction`), replay `replay`,
/// starting from seed `seed` (an index into the seed slice).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chain {
    /// The previous task's id.
    pub task: usize,
    /// Its instruction l_i.
    pub instruction: String,
    /// Replay index n within the task (0-based).
    pub replay: usize,
    /// Index of the seed in the seed slice.
    pub seed: usize,
}

/// The chains for `tasks` (previous tasks of `suite`) x `replays`, task by task, seeded per `policy`
/// (see [`SeedPolicy`]). Errors: a task out of range, no seed, or (`OwnTask`) no seed of a task.
pub fn plan_chains(
    suite: Suite,
    tasks: &[usize],
    replays: usize,
    seeds: &[Seed],
    policy: SeedPolicy,
) -> Result<Vec<Chain>> {
    if seeds.is_empty() {
        return Err(Error::InvalidArgument("no seed to start the pseudo-trajectories from".into()));
    }
    let mut chains = Vec::with_capacity(tasks.len() * replays);
    for (p, &task) in tasks.iter().enumerate() {
        let instruction = suite.task(TaskId(task))?.instruction.to_string();
        let own: Vec<usize> = match policy {
            SeedPolicy::Shared => Vec::new(),
            SeedPolicy::OwnTask => {
                let own: Vec<usize> = (0..seeds.len()).filter(|&s| seeds[s].origin.task == task).collect();
                if own.is_empty() {
                    return Err(Error::InvalidArgument(format!("no seed of task {task}'s own scenes")));
                }
                own
            }
        };
        for n in 0..replays {
            let seed = match policy {
                SeedPolicy::Shared => (p * replays + n) % seeds.len(),
                SeedPolicy::OwnTask => own[n % own.len()],
            };
            chains.push(Chain { task, instruction: instruction.clone(), replay: n, seed });
        }
    }
    Ok(chains)
}

/// The noise seed of sample `k` (best-of index) of step `t` of the chain (previous task `task`,
/// replay `replay`) under base seed `base`. It depends on nothing else, so block-wise batching,
/// the batch size and the other chains never change a chain's numbers.
pub fn step_seed(base: u64, task: usize, replay: usize, t: usize, k: usize) -> u64 {
    let mut h = mix(base ^ 0x5245_4745_4E00_0000);
    for x in [task as u64, replay as u64, t as u64, k as u64] {
        h = mix(h ^ mix(x));
    }
    h
}
