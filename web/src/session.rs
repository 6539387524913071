//! One imagined replay, as the page runs it: build the seed, imagine block by block, ground the
//! imagined actions in the simulator, export the trajectory as MCAP.
//!
//! Plain Rust over [`regen_core`], so `cargo test` runs it natively; the wasm bindings
//! (`wasm.rs`) only convert its results for JavaScript.

use regen_core::data::{Image, episode_to_bytes, psnr};
use regen_core::regen::{
    FeedbackLoop, GenerateConfig, Generator, PseudoTrajectory, Seed, SeedPolicy, SeededFrom, dagger_seeds,
    plan_chains, reexecute, reexecute_in, same_scene, seed_world,
};
use regen_core::render::Renderer;
use regen_core::suites::{Split, Suite, TRAIN_INITS, TaskId, render_states, run_expert};
use regen_core::wam::{CHUNK, PredictOptions, WorldActionModel};
use regen_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// What the chain's H seed frames show.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedKind {
    /// ReGen: the first H frames of a current-task run of its scripted expert.
    Regen,
    /// ReGen-dagger: the previous task's own rendered initial scene, held for H frames.
    Dagger,
}

/// The settings of one run (the page's pickers).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSettings {
    /// The suite.
    pub suite: Suite,
    /// The previous task to replay (its instruction prompts the WAM).
    pub task: usize,
    /// The current task whose expert makes the ReGen seed.
    pub current: usize,
    /// What the seed shows.
    pub seed: SeedKind,
    /// Train init-state index of the seed's scene.
    pub init: usize,
    /// Which loop imagines (as `regen generate --loop`; its default when absent).
    #[serde(default = "recommended_loop")]
    pub feedback: FeedbackLoop,
    /// Maximum horizon T_max.
    pub t_max: usize,
    /// Scale of the sampling noise.
    pub temperature: f32,
    /// Flow-integration steps per prediction.
    pub flow_steps: usize,
    /// Base seed of the sampling noise (as `regen generate --seed`).
    pub noise_seed: u64,
}

fn recommended_loop() -> FeedbackLoop {
    GenerateConfig::recommended().feedback
}

impl RunSettings {
    /// The page's defaults for `suite`: replay task 0 seeded by the first task a base model was not
    /// trained on, `regen generate`'s generator ([`GenerateConfig::recommended`]: the
    /// chunk-consistent loop, its temperature and flow steps), T_max 48, noise seed 0.
    pub fn defaults(suite: Suite) -> RunSettings {
        RunSettings {
            suite,
            task: 0,
            current: suite.num_base_tasks().min(suite.num_tasks() - 1),
            seed: SeedKind::Regen,
            init: 0,
            feedback: recommended_loop(),
            t_max: 48,
            temperature: GenerateConfig::recommended().predict.temperature,
            flow_steps: GenerateConfig::recommended().predict.steps,
            noise_seed: 0,
        }
    }

    /// The generation config these settings mean: one replay, the paper's termination rule.
    pub fn generate_config(&self) -> GenerateConfig {
        GenerateConfig {
            feedback: self.feedback,
            t_max: self.t_max,
            predict: PredictOptions {
                steps: self.flow_steps,
                seed: self.noise_seed,
                temperature: self.temperature,
            },
            max_batch: CHUNK,
            ..GenerateConfig::default()
        }
    }

    /// Checks the task indices, the init index and the generation config.
    pub fn validate(&self) -> Result<()> {
        let n = self.suite.num_tasks();
        for (what, t) in [("task", self.task), ("current task", self.current)] {
            if t >= n {
                return Err(Error::InvalidArgument(format!(
                    "{what} {t} of {} (it has {n} tasks)",
                    self.suite
                )));
            }
        }
        if self.init >= TRAIN_INITS {
            return Err(Error::InvalidArgument(format!("init index {} outside 0..{TRAIN_INITS}", self.init)));
        }
        self.generate_config().validate()
    }
}

/// Seed of the current-task expert's noise for init index `init` (the page and the tests agree).
pub fn expert_seed(task: usize, init: usize) -> u64 {
    regen_core::rng::splitmix64(((task as u64) << 32) ^ init as u64)
}

/// The seed of a run: for [`SeedKind::Regen`] the current task's scripted expert runs H steps from
/// train init `init` and both cameras are rendered at every step; for [`SeedKind::Dagger`] the
/// previous task's scene is rendered once.
pub async fn build_seed(settings: &RunSettings, renderer: &mut Renderer) -> Result<Seed> {
    settings.validate()?;
    let suite = settings.suite;
    match settings.seed {
        SeedKind::Regen => {
            let task = suite.task(TaskId(settings.current))?;
            let init = suite.init_state(TaskId(settings.current), Split::Train, settings.init)?;
            let seed = expert_seed(settings.current, settings.init);
            let run = run_expert(&task, init, CHUNK as u32, 1.0, seed);
            let episode = run.into_episode(&task, renderer).await?;
            Seed::from_episode(&episode)
        }
        SeedKind::Dagger => {
            let mut seeds = dagger_seeds(suite, settings.task, &[settings.init], renderer).await?;
            seeds.pop().ok_or_else(|| Error::Render("no seed frame was rendered".into()))
        }
    }
}

/// Why an imagined trajectory ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// The value rule (the window of values) stopped it.
    Value,
    /// It reached T_max.
    Tmax,
}

/// One run: the seed, the step-wise generator of its one chain.
pub struct Session {
    settings: RunSettings,
    generator: Generator,
}

impl Session {
    /// A run of `settings` from `seed`, checked against `model`.
    pub fn new(model: &dyn WorldActionModel, settings: RunSettings, seed: Seed) -> Result<Session> {
        settings.validate()?;
        let chains = plan_chains(
            settings.suite,
            &[settings.task],
            1,
            std::slice::from_ref(&seed),
            SeedPolicy::Shared,
        )?;
        let generator = Generator::new(model, settings.generate_config(), vec![seed], chains)?;
        Ok(Session { settings, generator })
    }

    /// The settings.
    pub fn settings(&self) -> &RunSettings {
        &self.settings
    }

    /// The seed frames.
    pub fn seed(&self) -> &Seed {
        &self.generator.seeds()[0]
    }

    /// Imagines the next block of H steps; `false` once the trajectory has ended.
    pub fn step_block(&mut self, model: &dyn WorldActionModel) -> Result<bool> {
        self.generator.step(model)
    }

    /// Whether the trajectory has ended.
    pub fn is_done(&self) -> bool {
        self.generator.is_done()
    }

    /// The trajectory so far.
    pub fn trajectory(&self) -> &PseudoTrajectory {
        self.generator.trajectory(0).expect("a session has one chain")
    }

    /// Why it ended (`None` while it runs).
    pub fn stop(&self) -> Option<Stop> {
        self.is_done().then(|| if self.trajectory().stopped_by_value { Stop::Value } else { Stop::Tmax })
    }

    /// The values so far.
    pub fn values(&self) -> Vec<f32> {
        self.trajectory().steps.iter().map(|s| s.value).collect()
    }

    /// The trajectory as a `pseudo` episode MCAP (stage 2, the first continual stage), with
    /// uncompressed chunks in the browser.
    pub fn episode_mcap(&self) -> Result<Vec<u8>> {
        episode_to_bytes(&self.trajectory().to_episode(self.settings.suite, 2))
    }

    /// Re-executes the imagined actions in the simulator from the seed's state (the seed's own
    /// scene; `regen_core::regen::reexecute`'s fallback world when the seed has no recorded scene)
    /// and renders both cameras before every step. The previous task's goal is checked after every
    /// step; in a scene that lacks its objects (an Object-suite seed of another task) it cannot hold,
    /// which [`Grounded::same_scene`] tells.
    pub async fn ground(&self, renderer: &mut Renderer) -> Result<Grounded> {
        let tr = self.trajectory();
        let suite = self.settings.suite;
        let prev = suite.task(TaskId(tr.task))?;
        let prev_world = prev.build_world(suite.init_state(TaskId(tr.task), Split::Train, 0)?);
        let mut re = match seed_world(suite, &tr.seed)? {
            Some(world) => reexecute_in(world, SeededFrom::Seed, &prev, tr),
            None => reexecute(suite, tr)?,
        };
        let same_scene = same_scene(&re.world, &prev_world);
        let frames = render_states(&mut re.world, &re.states, renderer).await?;
        let psnr_per_step = tr
            .steps
            .iter()
            .zip(&frames)
            .map(|(s, (a, w))| 0.5 * (psnr(&s.obs.agentview, a) + psnr(&s.obs.wrist, w)))
            .collect();
        let first_frame_is_seed = frames.first().is_some_and(|(a, w)| {
            let seed = &self.seed().frames[0];
            *a == seed.agentview && *w == seed.wrist
        });
        Ok(Grounded {
            frame_stride: tr.frame_stride.max(1),
            frames,
            success_step: re.grounded_step,
            seeded_from: re.seeded_from,
            psnr_per_step,
            first_frame_is_seed,
            same_scene,
        })
    }
}

/// The grounded re-execution of a trajectory.
#[derive(Clone, Debug)]
pub struct Grounded {
    /// (agentview, wrist) before every step.
    pub frames: Vec<(Image, Image)>,
    /// The first step after which the previous task's goal held.
    pub success_step: Option<usize>,
    /// The world it ran in.
    pub seeded_from: SeededFrom,
    /// Per step, the PSNR (dB, mean of both cameras) of the imagined input frame against the
    /// rendered one (100 for identical frames).
    pub psnr_per_step: Vec<f32>,
    /// Steps per imagined frame of the trajectory (H for the chunk loop).
    pub frame_stride: usize,
    /// Whether the grounded frame 0 equals the seed's frame 0, pixel for pixel.
    pub first_frame_is_seed: bool,
    /// Whether the world holds the same bodies as the previous task's own scene (else its goal,
    /// which names objects of that scene, cannot be reached).
    pub same_scene: bool,
}

impl Grounded {
    /// Mean PSNR of the imagined frames (steps `t >= H` that hold a frame of their own, as
    /// `regen generate --ground` counts them), when there are any.
    pub fn imagined_psnr(&self) -> Option<f32> {
        let late: Vec<f32> =
            self.psnr_per_step.iter().copied().skip(CHUNK).step_by(self.frame_stride).collect();
        (!late.is_empty()).then(|| late.iter().sum::<f32>() / late.len() as f32)
    }
}

/// The RGB bytes of frame pairs, agentview then wrist per step: what the page draws.
pub fn frames_rgb<'a>(frames: impl Iterator<Item = (&'a Image, &'a Image)>) -> Vec<u8> {
    let mut out = Vec::new();
    for (a, w) in frames {
        out.extend_from_slice(&a.data);
        out.extend_from_slice(&w.data);
    }
    out
}

/// `from..to` clamped to `0..len` (empty when `from >= to`).
fn window(len: usize, from: usize, to: usize) -> std::ops::Range<usize> {
    let to = to.min(len);
    from.min(to)..to
}

/// The imagined input frames of steps `from..to` of a trajectory (see [`frames_rgb`]).
pub fn imagined_rgb(tr: &PseudoTrajectory, from: usize, to: usize) -> Vec<u8> {
    let steps = &tr.steps[window(tr.len(), from, to)];
    frames_rgb(steps.iter().map(|s| (&s.obs.agentview, &s.obs.wrist)))
}

/// The grounded frames of steps `from..to` (see [`frames_rgb`]).
pub fn grounded_rgb(g: &Grounded, from: usize, to: usize) -> Vec<u8> {
    frames_rgb(g.frames[window(g.frames.len(), from, to)].iter().map(|(a, w)| (a, w)))
}
