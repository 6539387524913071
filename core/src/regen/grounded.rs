//! The grounded check (`docs/architecture.md` §7): re-execute each pseudo-trajectory's actions in
//! the simulator and compare what the WAM imagined with what happens.
//!
//! World: the previous task's predicates are checked in a world whose scene is the seed's. When the
//! seed's scene (built with the seed task's layout from its init state, then set to the seed's
//! recorded simulator state) holds the same bodies as the previous task's scene, that is the world
//! (`seeded_from: seed`): for ReGen-dagger seeds (the previous task's own scenes) and for suites
//! whose tasks share one scene (Goal). Otherwise (Object: each task has its own distractors) the
//! previous task's scene cannot be built from the seed, and its own train init state with the
//! seed's index is used instead (`seeded_from: previous_task_init`; the imagined frames then show
//! another scene, which the PSNR reflects). A seed with a simulator state but no init state, whose
//! objects match the previous task's, is restored into the previous task's init state 0
//! (`seeded_from: seed_state`). Predicates name bodies, so in Spatial the "same" bowl is the one
//! with the same name, whatever its place.
//!
//! Per trajectory: grounded success (the previous task's goal held after some step), imagined
//! success (the value rule stopped it), and the PSNR of the imagined frames (the inputs o_in_t for
//! `t >= H`; with a frame stride, only the steps that hold a frame of their own) against the frames
//! rendered at the same steps of the re-execution (both cameras). The diagnosis adds, for every
//! frame step (seed frames included), each camera's PSNR and the distance between the end-effector
//! position the frame's proprio says and the re-executed one ([`StepCheck`]), the first imagined
//! step at which that distance exceeds [`DIVERGE_M`], and the per-step means over trajectories
//! ([`CurvePoint`]).

use serde::{Deserialize, Serialize};

use super::seeds::SeedOrigin;
use super::trajectory::PseudoTrajectory;
use crate::data::psnr;
use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::sim::{Action, SimState, World};
use crate::suites::{Split, Suite, TRAIN_INITS, Task, TaskId, render_states};
use crate::wam::CHUNK;

/// Which world a trajectory was re-executed in (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SeededFrom {
    /// The seed's own scene and state.
    Seed,
    /// The seed's simulator state restored into the previous task's train init state 0.
    SeedState,
    /// The previous task's own train init state `index` (its scene differs from the seed's).
    PreviousTaskInit {
        /// Train init-state index.
        index: usize,
    },
}

/// End-effector distance (m) past which an imagined step counts as having left the re-execution.
pub const DIVERGE_M: f32 = 0.05;

/// One frame step of a grounded trajectory: how far the frame the WAM was fed (a seed frame for
/// `t < H` in the paper's loop, its own prediction afterwards) is from the re-execution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepCheck {
    /// Step index.
    pub t: usize,
    /// Agentview PSNR against the re-execution's render of the state before step `t`, dB.
    pub psnr_agentview: f32,
    /// Wrist PSNR, dB.
    pub psnr_wrist: f32,
    /// Distance between the frame's end-effector position (its proprio) and the re-executed one, m.
    pub ee_error: f32,
}

/// The mean of every trajectory's [`StepCheck`] at one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Step index.
    pub t: usize,
    /// Trajectories that have a frame at this step.
    pub count: usize,
    /// Mean agentview PSNR, dB.
    pub psnr_agentview: f64,
    /// Mean wrist PSNR, dB.
    pub psnr_wrist: f64,
    /// Mean end-effector distance, m.
    pub ee_error: f64,
}

/// The grounded check of one pseudo-trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundedTrajectory {
    /// Previous task id.
    pub task: usize,
    /// Replay index.
    pub replay: usize,
    /// Steps re-executed.
    pub steps: usize,
    /// The world it was re-executed in.
    pub seeded_from: SeededFrom,
    /// The value rule stopped it.
    pub imagined_success: bool,
    /// The previous task's goal held after some step.
    pub grounded_success: bool,
    /// The first step after which the goal held.
    pub grounded_step: Option<usize>,
    /// Mean PSNR of the imagined agentview frames (t >= H) against the re-execution's, dB.
    pub psnr_agentview: Option<f64>,
    /// Same for the wrist camera.
    pub psnr_wrist: Option<f64>,
    /// Mean over both cameras (`null` when the trajectory has no step `t >= H`).
    pub psnr: Option<f64>,
    /// The first imagined step (`t >= H`) whose end-effector distance exceeds [`DIVERGE_M`].
    pub diverged_at: Option<usize>,
    /// Every frame step, in order.
    pub per_step: Vec<StepCheck>,
}

/// Aggregates of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskGrounded {
    /// Task id.
    pub task: usize,
    /// Trajectories.
    pub count: usize,
    /// Fraction the value rule stopped.
    pub imagined_success_rate: f64,
    /// Fraction whose re-execution reached the goal.
    pub grounded_success_rate: f64,
    /// Mean of the trajectories' PSNR (those that have one).
    pub psnr: Option<f64>,
    /// Mean agentview PSNR (t >= H), dB.
    pub psnr_agentview: Option<f64>,
    /// Mean wrist PSNR (t >= H), dB.
    pub psnr_wrist: Option<f64>,
}

/// The result of [`ground`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundedReport {
    /// The suite.
    pub suite: Suite,
    /// Trajectories checked.
    pub count: usize,
    /// Fraction the value rule stopped.
    pub imagined_success_rate: f64,
    /// Fraction whose re-execution reached the goal.
    pub grounded_success_rate: f64,
    /// Fraction where imagined and grounded success agree.
    pub agreement: f64,
    /// Fraction imagined successful but not grounded (false positives of the value rule).
    pub imagined_only_rate: f64,
    /// Mean of the trajectories' PSNR (those that have one), dB.
    pub psnr: Option<f64>,
    /// Mean agentview PSNR (t >= H), dB.
    pub psnr_agentview: Option<f64>,
    /// Mean wrist PSNR (t >= H), dB.
    pub psnr_wrist: Option<f64>,
    /// Fraction whose imagined end effector left the re-executed one by more than [`DIVERGE_M`].
    pub diverged_rate: f64,
    /// Median of the divergence steps of those that diverged.
    pub median_diverged_at: Option<usize>,
    /// Per-step means over the trajectories (every step that at least one trajectory has a frame at).
    pub curve: Vec<CurvePoint>,
    /// How many were re-executed in a fallback world (not the seed's scene).
    pub fallback_worlds: usize,
    /// Per task, by task id.
    pub tasks: Vec<TaskGrounded>,
    /// Per trajectory, in the given order.
    pub trajectories: Vec<GroundedTrajectory>,
}

/// Sorted names of every body of a world (what a scene holds).
fn body_names(w: &World) -> Vec<String> {
    let mut v: Vec<String> = w.bodies().iter().map(|b| b.name.clone()).collect();
    v.sort();
    v
}

/// Whether two worlds hold the same bodies (by name): the same scene, whatever its state. A task's
/// goal names bodies of its own scene, so it can only hold in a world of the same scene.
pub fn same_scene(a: &World, b: &World) -> bool {
    body_names(a) == body_names(b)
}

/// Sorted names of the free objects and articulations of a state.
fn state_names(s: &SimState) -> Vec<String> {
    let mut v: Vec<String> = s
        .objects
        .iter()
        .map(|(n, _)| n.clone())
        .chain(s.articulations.iter().map(|(n, _)| n.clone()))
        .collect();
    v.sort();
    v
}

/// The world to re-execute a trajectory seeded from `origin` in, for previous task `prev` (see the
/// [module docs](self)).
pub fn grounding_world(suite: Suite, prev: &Task, origin: &SeedOrigin) -> Result<(World, SeededFrom)> {
    let index = origin.init.map(|i| i.index % TRAIN_INITS).unwrap_or(0);
    let prev_world = prev.build_world(suite.init_state(TaskId(prev.id), Split::Train, index)?);
    if let Some(init) = origin.init {
        let seed_task = suite.task(TaskId(init.task))?;
        let mut world = seed_task.build_world(init);
        if init.task == prev.id || same_scene(&world, &prev_world) {
            if let Some(state) = &origin.state {
                world.set_state(state);
            }
            return Ok((world, SeededFrom::Seed));
        }
    } else if let Some(state) = &origin.state {
        let mut world = prev_world;
        if state_names(state) == state_names(&world.state()) {
            world.set_state(state);
            return Ok((world, SeededFrom::SeedState));
        }
        let init = suite.init_state(TaskId(prev.id), Split::Train, index)?;
        return Ok((prev.build_world(init), SeededFrom::PreviousTaskInit { index }));
    }
    Ok((prev_world, SeededFrom::PreviousTaskInit { index }))
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// A trajectory's actions re-executed in its grounding world: the world it ran in (left in the
/// last state), the state before each step (what the imagined frame of that step should show), and
/// the first step after which the previous task's goal held.
pub struct Reexecution {
    /// The world, in the state after the last action.
    pub world: World,
    /// Which world it is.
    pub seeded_from: SeededFrom,
    /// The state before each step, one per trajectory step.
    pub states: Vec<SimState>,
    /// The proprio before each step.
    pub proprio: Vec<[f32; 9]>,
    /// The first step after which the goal held.
    pub grounded_step: Option<usize>,
}

/// Re-executes `tr`'s actions in [`grounding_world`] without rendering.
pub fn reexecute(suite: Suite, tr: &PseudoTrajectory) -> Result<Reexecution> {
    let prev = suite.task(TaskId(tr.task))?;
    let (world, seeded_from) = grounding_world(suite, &prev, &tr.seed)?;
    Ok(reexecute_in(world, seeded_from, &prev, tr))
}

/// The seed's own world: the seed task's scene at its init state, set to the seed's recorded
/// simulator state (`None` when the seed does not record its init state).
pub fn seed_world(suite: Suite, origin: &super::SeedOrigin) -> Result<Option<World>> {
    let Some(init) = origin.init else { return Ok(None) };
    let mut world = suite.task(TaskId(init.task))?.build_world(init);
    if let Some(state) = &origin.state {
        world.set_state(state);
    }
    Ok(Some(world))
}

/// Re-executes `tr`'s actions in `world`, checking `prev`'s goal after every step.
pub fn reexecute_in(
    mut world: World,
    seeded_from: SeededFrom,
    prev: &Task,
    tr: &PseudoTrajectory,
) -> Reexecution {
    let mut states = Vec::with_capacity(tr.len());
    let mut proprio = Vec::with_capacity(tr.len());
    let mut grounded_step = None;
    for (t, s) in tr.steps.iter().enumerate() {
        states.push(world.state());
        proprio.push(world.proprio());
        world.step(&Action(s.action));
        if grounded_step.is_none() && prev.success(&world) {
            grounded_step = Some(t);
        }
    }
    Reexecution { world, seeded_from, states, proprio, grounded_step }
}

/// Re-executes one trajectory (see the [module docs](self)).
pub async fn ground_one(
    suite: Suite,
    tr: &PseudoTrajectory,
    renderer: &mut Renderer,
) -> Result<GroundedTrajectory> {
    if let Some(s) = tr.steps.iter().find(|s| s.obs.agentview.width != renderer.res()) {
        return Err(Error::InvalidArgument(format!(
            "imagined frames of {0}x{0} pixels but the renderer draws {1}x{1}",
            s.obs.agentview.width,
            renderer.res()
        )));
    }
    let Reexecution { mut world, seeded_from, states, proprio, grounded_step } = reexecute(suite, tr)?;
    let stride = tr.frame_stride.max(1);
    let picks: Vec<usize> = (0..tr.len()).step_by(stride).collect();
    let picked: Vec<SimState> = picks.iter().map(|&t| states[t].clone()).collect();
    let frames = render_states(&mut world, &picked, renderer).await?;
    let per_step: Vec<StepCheck> = picks
        .iter()
        .zip(&frames)
        .map(|(&t, (a, w))| {
            let s = &tr.steps[t];
            let (p, q) = (&s.obs.proprio, &proprio[t]);
            let ee_error = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            StepCheck {
                t,
                psnr_agentview: psnr(&s.obs.agentview, a),
                psnr_wrist: psnr(&s.obs.wrist, w),
                ee_error,
            }
        })
        .collect();
    let late = || per_step.iter().filter(|c| c.t >= CHUNK);
    let psnr_agentview = mean(late().map(|c| f64::from(c.psnr_agentview)));
    let psnr_wrist = mean(late().map(|c| f64::from(c.psnr_wrist)));
    let diverged_at = late().find(|c| c.ee_error > DIVERGE_M).map(|c| c.t);
    Ok(GroundedTrajectory {
        task: tr.task,
        replay: tr.replay,
        steps: tr.len(),
        seeded_from,
        imagined_success: tr.stopped_by_value,
        grounded_success: grounded_step.is_some(),
        grounded_step,
        psnr_agentview,
        psnr_wrist,
        psnr: psnr_agentview.zip(psnr_wrist).map(|(a, w)| 0.5 * (a + w)),
        diverged_at,
        per_step,
    })
}

/// Re-executes every trajectory of `suite` (see the [module docs](self)); `renderer` must draw at the
/// trajectories' resolution. `on_progress(done, total)` follows the trajectories.
pub async fn ground(
    suite: Suite,
    trajectories: &[PseudoTrajectory],
    renderer: &mut Renderer,
    on_progress: &mut dyn FnMut(usize, usize),
) -> Result<GroundedReport> {
    let mut per = Vec::with_capacity(trajectories.len());
    for (i, tr) in trajectories.iter().enumerate() {
        per.push(ground_one(suite, tr, renderer).await?);
        on_progress(i + 1, trajectories.len());
    }
    Ok(report(suite, per))
}

/// [`ground`], blocking the calling thread (pollster) until it is done.
#[cfg(not(target_arch = "wasm32"))]
pub fn ground_blocking(
    suite: Suite,
    trajectories: &[PseudoTrajectory],
    renderer: &mut Renderer,
    on_progress: &mut dyn FnMut(usize, usize),
) -> Result<GroundedReport> {
    pollster::block_on(ground(suite, trajectories, renderer, on_progress))
}

/// The per-step means of `trajectories`' checks (see [`CurvePoint`]).
fn curve(trajectories: &[GroundedTrajectory]) -> Vec<CurvePoint> {
    let len = trajectories.iter().filter_map(|t| t.per_step.last()).map(|c| c.t + 1).max().unwrap_or(0);
    let mut sums = vec![(0usize, 0.0f64, 0.0f64, 0.0f64); len];
    for c in trajectories.iter().flat_map(|t| &t.per_step) {
        let s = &mut sums[c.t];
        *s = (
            s.0 + 1,
            s.1 + f64::from(c.psnr_agentview),
            s.2 + f64::from(c.psnr_wrist),
            s.3 + f64::from(c.ee_error),
        );
    }
    sums.into_iter()
        .enumerate()
        .filter(|(_, s)| s.0 > 0)
        .map(|(t, (n, a, w, e))| {
            let n_f = n as f64;
            CurvePoint { t, count: n, psnr_agentview: a / n_f, psnr_wrist: w / n_f, ee_error: e / n_f }
        })
        .collect()
}

/// Aggregates per-trajectory checks.
pub fn report(suite: Suite, trajectories: Vec<GroundedTrajectory>) -> GroundedReport {
    let rate = |v: &[&GroundedTrajectory], f: &dyn Fn(&GroundedTrajectory) -> bool| {
        v.iter().filter(|t| f(t)).count() as f64 / v.len().max(1) as f64
    };
    let all: Vec<&GroundedTrajectory> = trajectories.iter().collect();
    let mut ids: Vec<usize> = trajectories.iter().map(|t| t.task).collect();
    ids.sort_unstable();
    ids.dedup();
    let tasks = ids
        .into_iter()
        .map(|task| {
            let v: Vec<&GroundedTrajectory> = all.iter().copied().filter(|t| t.task == task).collect();
            TaskGrounded {
                task,
                count: v.len(),
                imagined_success_rate: rate(&v, &|t| t.imagined_success),
                grounded_success_rate: rate(&v, &|t| t.grounded_success),
                psnr: mean(v.iter().filter_map(|t| t.psnr)),
                psnr_agentview: mean(v.iter().filter_map(|t| t.psnr_agentview)),
                psnr_wrist: mean(v.iter().filter_map(|t| t.psnr_wrist)),
            }
        })
        .collect();
    let mut diverged: Vec<usize> = all.iter().filter_map(|t| t.diverged_at).collect();
    diverged.sort_unstable();
    GroundedReport {
        suite,
        count: all.len(),
        imagined_success_rate: rate(&all, &|t| t.imagined_success),
        grounded_success_rate: rate(&all, &|t| t.grounded_success),
        agreement: rate(&all, &|t| t.imagined_success == t.grounded_success),
        imagined_only_rate: rate(&all, &|t| t.imagined_success && !t.grounded_success),
        psnr: mean(all.iter().filter_map(|t| t.psnr)),
        psnr_agentview: mean(all.iter().filter_map(|t| t.psnr_agentview)),
        psnr_wrist: mean(all.iter().filter_map(|t| t.psnr_wrist)),
        diverged_rate: rate(&all, &|t| t.diverged_at.is_some()),
        median_diverged_at: diverged.get(diverged.len() / 2).copied(),
        curve: curve(&trajectories),
        fallback_worlds: all.iter().filter(|t| t.seeded_from != SeededFrom::Seed).count(),
        tasks,
        trajectories,
    }
}
