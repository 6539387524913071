//! Recording episodes through the bridge: a [`Demonstrator`] (the kitchen suite's scripted expert,
//! or [keyboard teleoperation](super::teleop::KeyboardTeleop)) drives a controller (the simulated
//! one, or a real arm) through the same loop, safety layer and watchdog as a policy, and every
//! 15 Hz tick becomes a [`Step`] of an [`Episode`] in the demonstrations' MCAP schema
//! ([`episode_to_bytes`](regen_core::data::episode_to_bytes)).
//!
//! With a local scene (as for [`SimCameras`](super::camera::SimCameras)) the objects live in a
//! [`World`] that follows the arm ([`follow`]); the expert plans from it, the step records the
//! action the scene applied and its state, and the task's predicate decides success. Without one
//! (real cameras) a step records the executed action and no state, and success is what the
//! operator says at the end (Enter or `x`).

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::AtomicBool;

use regen_core::data::{Episode, EpisodeMeta, Observation, Source, Step};
use regen_core::sim::Action;
use regen_core::sim::world::World;
use regen_core::suites::{Expert, Task};
use regen_core::wam::{ActionChunk, Policy, PredictOptions};

use super::bridge::{self, BridgeConfig, BridgeReport, CameraSource, TickFlow};
use super::camera::follow;
use super::client::XarmClient;

/// The scripted expert as a [`Policy`]: one action per call (so the
/// bridge re-plans every tick), planned on the shared local world.
pub struct ExpertPolicy {
    world: Rc<RefCell<World>>,
    expert: RefCell<Expert>,
    resolution: u32,
}

impl ExpertPolicy {
    /// The expert of `task` for `world` (seeded, `noise` 0 = deterministic), observing at
    /// `resolution`.
    pub fn new(
        task: &Task,
        world: Rc<RefCell<World>>,
        seed: u64,
        noise: f32,
        resolution: u32,
    ) -> ExpertPolicy {
        let expert = task.expert(&world.borrow(), seed, noise);
        ExpertPolicy { world, expert: RefCell::new(expert), resolution }
    }

    /// Whether the expert has run its whole plan.
    pub fn done(&self) -> bool {
        self.expert.borrow().done()
    }
}

impl Policy for ExpertPolicy {
    fn resolution(&self) -> u32 {
        self.resolution
    }

    fn act(
        &self,
        obs: &[Observation],
        _instructions: &[&str],
        _opts: &PredictOptions,
        _seeds: &[u64],
    ) -> regen_core::Result<Vec<ActionChunk>> {
        let world = self.world.borrow();
        let mut expert = self.expert.borrow_mut();
        Ok(obs.iter().map(|_| ActionChunk { actions: vec![expert.act(&world).0], value: None }).collect())
    }
}

/// Who drives the arm while recording.
pub trait Demonstrator: Policy {
    /// `Some(success as the demonstrator sees it)` once it is done; the episode then ends.
    fn finished(&self) -> Option<bool>;
}

impl Demonstrator for ExpertPolicy {
    /// The expert does not judge: done means its plan ran out (a scene's predicate decides).
    fn finished(&self) -> Option<bool> {
        self.done().then_some(false)
    }
}

impl Demonstrator for super::teleop::KeyboardTeleop {
    fn finished(&self) -> Option<bool> {
        super::teleop::KeyboardTeleop::finished(self)
    }
}

/// One recorded episode and the loop's report.
pub struct Recording {
    /// The episode (suite "kitchen", source demo, 15 Hz).
    pub episode: Episode,
    /// The bridge's report.
    pub report: BridgeReport,
}

/// Records one episode: `demonstrator` drives the prepared arm (see [`bridge::prepare`]) until it
/// is done, the task succeeds in `scene` (when there is one), or `cfg.max_steps`.
#[allow(clippy::too_many_arguments)]
pub fn record_episode(
    client: &XarmClient,
    task: &Task,
    scene: Option<Rc<RefCell<World>>>,
    init_id: Option<u64>,
    cameras: &mut dyn CameraSource,
    cfg: &BridgeConfig,
    demonstrator: &dyn Demonstrator,
    stop: &AtomicBool,
) -> Recording {
    let init_state = scene.as_ref().map(|w| w.borrow().state());
    let mut steps = Vec::new();
    let mut success = false;
    let report = bridge::run(client, demonstrator, cameras, task.instruction, cfg, stop, |tick| {
        let mut flow = TickFlow::Continue;
        let (action, state) = match &scene {
            // The episode records what the scene executed (the action after the safety layer).
            Some(w) => {
                let mut w = w.borrow_mut();
                let state = w.state();
                let (applied, f) = follow(&mut w, tick);
                success = task.success(&w);
                flow = f;
                (applied, Some(state))
            }
            None => (Action(tick.executed).clamped(), None),
        };
        steps.push(Step { obs: tick.obs.clone(), action, value: None, state });
        match demonstrator.finished() {
            Some(claim) => {
                if scene.is_none() {
                    success = claim;
                }
                TickFlow::Stop
            }
            None if success => TickFlow::Stop,
            None => flow,
        }
    });
    let meta = EpisodeMeta {
        instruction: task.instruction.to_string(),
        suite: task.suite.name().to_string(),
        task: task.id,
        init_id,
        source: Source::Demo,
        stage: 0,
        success,
        control_hz: cfg.hz,
        frame_stride: 1,
    };
    Recording { episode: Episode { meta, init_state, steps }, report }
}
