//! Recording episodes through the bridge: the kitchen suite's scripted expert drives a controller
//! (the simulated one, or a real arm) through the same loop, safety layer and watchdog as a
//! policy, and every 15 Hz tick becomes a [`Step`] of an [`Episode`] in the demonstrations' MCAP
//! schema ([`episode_to_bytes`](regen_core::data::episode_to_bytes)).
//!
//! As with [`SimCameras`](super::camera::SimCameras), the objects live in a local [`World`]
//! whose arm is snapped to the controller's reported joints before each observation; the expert
//! plans from that world and the world is advanced with each executed action.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::AtomicBool;

use regen_core::data::{Episode, EpisodeMeta, Observation, Source, Step};
use regen_core::sim::world::World;
use regen_core::suites::{Expert, Task};
use regen_core::wam::{PredictOptions, Prediction, WorldActionModel};

use super::bridge::{self, BridgeConfig, BridgeReport, CameraSource, TickFlow};
use super::camera::follow;
use super::client::XarmClient;

/// The scripted expert behind the [`WorldActionModel`] interface: one action per call (so the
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

impl WorldActionModel for ExpertPolicy {
    fn resolution(&self) -> u32 {
        self.resolution
    }

    fn predict(
        &self,
        obs: &[Observation],
        _instructions: &[&str],
        _opts: &PredictOptions,
    ) -> regen_core::Result<Vec<Prediction>> {
        let world = self.world.borrow();
        let mut expert = self.expert.borrow_mut();
        Ok(obs
            .iter()
            .map(|o| Prediction { actions: vec![expert.act(&world).0], future: o.clone(), value: 0.0 })
            .collect())
    }
}

/// One recorded episode and the loop's report.
pub struct Recording {
    /// The episode (suite "kitchen", source demo, 15 Hz).
    pub episode: Episode,
    /// The bridge's report.
    pub report: BridgeReport,
}

/// Records one episode: the expert of `task` on `world` drives the prepared arm (see
/// [`bridge::prepare`]) until the task succeeds, the expert is done, or `cfg.max_steps`.
#[allow(clippy::too_many_arguments)]
pub fn record_episode(
    client: &XarmClient,
    task: &Task,
    world: Rc<RefCell<World>>,
    init_id: Option<u64>,
    cameras: &mut dyn CameraSource,
    cfg: &BridgeConfig,
    expert: &ExpertPolicy,
    stop: &AtomicBool,
) -> Recording {
    let init_state = world.borrow().state();
    let mut steps = Vec::new();
    let mut success = false;
    let report = bridge::run(client, expert, cameras, task.instruction, cfg, stop, |tick| {
        // The episode records what the scene executed (the expert's action after the safety layer).
        let mut w = world.borrow_mut();
        let state = w.state();
        let (applied, flow) = follow(&mut w, tick);
        steps.push(Step { obs: tick.obs.clone(), action: applied, value: None, state: Some(state) });
        success = task.success(&w);
        if success || expert.done() { TickFlow::Stop } else { flow }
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
    };
    Recording { episode: Episode { meta, init_state: Some(init_state), steps }, report }
}
