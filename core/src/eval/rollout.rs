//! Closed-loop evaluation in the simulator (see the [module docs](super)).
//!
//! Scheduling: trials are queued task by task (trial order within a task); up to `max_batch` of them
//! are live at once, and a finished trial's slot goes to the next queued one at the next round, so
//! every model call is as full as the queue allows. Each row of a call draws its noise from its own
//! seed, [`trial_seed`]`(predict.seed, task, init, steps)` (through
//! [`WorldActionModel::predict_rows`]), so a trial's numbers depend only on the base seed, the task,
//! the init state and the model — not on `max_batch` or on which other tasks are evaluated with it
//! (a continual-learning stage that adds a task leaves the other tasks' trials as they were, up to
//! float rounding of different batch sizes).

use super::{EvalConfig, EvalReport, TaskEval, call_seed};

/// Noise seed of the model call a trial (task `task`, init state `init`) makes after `steps` steps,
/// under base seed `seed`.
pub fn trial_seed(seed: u64, task: usize, init: usize, steps: u32) -> u64 {
    call_seed(seed ^ call_seed(task as u64, init), steps as usize)
}
use crate::data::{Episode, EpisodeMeta, Observation, Source, Step};
use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::sim::{Action, SimState, World};
use crate::suites::{InitState, Split, Task, TaskId, render_states};
use crate::wam::{Prediction, WorldActionModel};

/// The outcome of one trial.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrialResult {
    /// Task id.
    pub task: usize,
    /// Trial number within the task (0-based).
    pub trial: usize,
    /// Init-state index within the split (`first_init + trial`).
    pub init: usize,
    /// Whether the goal held after some step.
    pub success: bool,
    /// Steps executed.
    pub steps: u32,
    /// Value predicted with the last chunk.
    pub last_value: f32,
}

/// Reported after every re-planning round (`trial` = `None`) and after every finished trial.
#[derive(Clone, Debug)]
pub struct EvalProgress {
    /// Trials finished so far.
    pub done: usize,
    /// Trials in the whole evaluation.
    pub total: usize,
    /// Successful trials so far.
    pub successes: usize,
    /// Trials running now.
    pub live: usize,
    /// Re-planning rounds (model calls) so far.
    pub rounds: usize,
    /// The trial that just finished, if this report is about one.
    pub trial: Option<TrialResult>,
    /// Its rollout, with [`EvalConfig::record`]: source `rollout`, every step's observation (both
    /// cameras at the model's resolution), executed (clamped) action, the value predicted with the
    /// step's chunk and the simulator state before the action; `init_id` is the init state's index
    /// (train split) or seed (test split), as [`EpisodeMeta::init_id`] documents.
    pub rollout: Option<Episode>,
}

/// One running trial.
struct Env {
    /// Position of its task in `cfg.tasks`.
    task_pos: usize,
    trial: usize,
    task: Task,
    init: InitState,
    world: World,
    steps: u32,
    success: bool,
    last_value: f32,
    /// With `record`: state, proprio, executed action and chunk value before each step.
    states: Vec<SimState>,
    proprio: Vec<[f32; 9]>,
    actions: Vec<[f32; 7]>,
    values: Vec<f32>,
}

impl Env {
    fn start(cfg: &EvalConfig, task_pos: usize, trial: usize) -> Result<Env> {
        let id = TaskId(cfg.tasks[task_pos]);
        let task = cfg.suite.task(id)?;
        let init = cfg.suite.init_state(id, cfg.split, cfg.first_init + trial)?;
        let world = task.build_world(init);
        Ok(Env {
            task_pos,
            trial,
            task,
            init,
            world,
            steps: 0,
            success: false,
            last_value: 0.0,
            states: Vec::new(),
            proprio: Vec::new(),
            actions: Vec::new(),
            values: Vec::new(),
        })
    }

    fn finished(&self, budget: u32) -> bool {
        self.success || self.steps >= budget
    }

    /// Executes the first `horizon` actions of the chunk, stopping at success or at the budget.
    fn run_chunk(&mut self, pred: &Prediction, horizon: usize, budget: u32, record: bool) {
        self.last_value = pred.value;
        for a in pred.actions.iter().take(horizon) {
            if self.finished(budget) {
                break;
            }
            let action = Action(Action(*a).clamped());
            if record {
                self.states.push(self.world.state());
                self.proprio.push(self.world.proprio());
                self.actions.push(action.0);
                self.values.push(pred.value);
            }
            self.world.step(&action);
            self.steps += 1;
            self.success = self.task.success(&self.world);
        }
    }

    fn result(&self, cfg: &EvalConfig) -> TrialResult {
        TrialResult {
            task: self.task.id,
            trial: self.trial,
            init: cfg.first_init + self.trial,
            success: self.success,
            steps: self.steps,
            last_value: self.last_value,
        }
    }

    /// Renders every recorded state and assembles the episode.
    async fn into_episode(mut self, cfg: &EvalConfig, renderer: &mut Renderer) -> Result<Episode> {
        let frames = render_states(&mut self.world, &self.states, renderer).await?;
        let steps = frames
            .into_iter()
            .zip(self.states.iter().zip(&self.proprio))
            .zip(self.actions.iter().zip(&self.values))
            .map(|(((agentview, wrist), (state, proprio)), (action, value))| Step {
                obs: Observation { agentview, wrist, proprio: *proprio },
                action: *action,
                value: Some(*value),
                state: Some(state.clone()),
            })
            .collect();
        let init_id = match self.init.split {
            Split::Train => self.init.index as u64,
            Split::Test => self.init.seed,
        };
        let meta = EpisodeMeta {
            instruction: self.task.instruction.to_string(),
            suite: self.task.suite.name().to_string(),
            task: self.task.id,
            init_id: Some(init_id),
            source: Source::Rollout,
            stage: cfg.stage,
            success: self.success,
            control_hz: self.task.suite.control_hz(),
            frame_stride: 1,
        };
        Ok(Episode { meta, init_state: self.states.first().cloned(), steps })
    }
}

/// Running totals of one task.
#[derive(Clone, Default)]
struct TaskTally {
    trials: usize,
    successes: usize,
    steps: u64,
    success_steps: u64,
}

/// Evaluates `model` in closed loop (see the [module docs](self)); `renderer` must render at
/// `model.resolution()`. `on_progress` is called after every round and every finished trial; an
/// error it returns stops the evaluation and is returned.
pub async fn evaluate(
    model: &dyn WorldActionModel,
    renderer: &mut Renderer,
    cfg: &EvalConfig,
    on_progress: &mut dyn FnMut(EvalProgress) -> Result<()>,
) -> Result<EvalReport> {
    cfg.validate()?;
    if renderer.res() != model.resolution() {
        return Err(Error::InvalidArgument(format!(
            "the renderer draws {0}x{0} images but the model expects {1}x{1}",
            renderer.res(),
            model.resolution()
        )));
    }
    let budget = cfg.budget();
    let total = cfg.tasks.len() * cfg.trials;
    let mut queue = (0..cfg.tasks.len()).flat_map(|p| (0..cfg.trials).map(move |k| (p, k)));
    let mut tallies = vec![TaskTally::default(); cfg.tasks.len()];
    let mut live: Vec<Env> = Vec::with_capacity(cfg.max_batch.min(total));
    let (mut done, mut successes, mut rounds) = (0, 0, 0);
    loop {
        while live.len() < cfg.max_batch {
            match queue.next() {
                Some((p, k)) => live.push(Env::start(cfg, p, k)?),
                None => break,
            }
        }
        if live.is_empty() {
            break;
        }
        let obs = observe(&live, renderer).await?;
        let instructions: Vec<&str> = live.iter().map(|e| e.task.instruction).collect();
        let seeds: Vec<u64> = live
            .iter()
            .map(|e| trial_seed(cfg.predict.seed, e.task.id, cfg.first_init + e.trial, e.steps))
            .collect();
        let preds = model.predict_rows(&obs, &instructions, &cfg.predict, &seeds)?;
        drop(obs);
        if preds.len() != live.len() {
            return Err(Error::Model(format!(
                "the model returned {} predictions for {} observations",
                preds.len(),
                live.len()
            )));
        }
        if preds.iter().any(|p| p.actions.is_empty()) {
            return Err(Error::Model("the model returned an empty action chunk".into()));
        }
        for (env, pred) in live.iter_mut().zip(&preds) {
            env.run_chunk(pred, cfg.exec_horizon, budget, cfg.record);
        }
        rounds += 1;

        let (finished, running): (Vec<Env>, Vec<Env>) = live.into_iter().partition(|e| e.finished(budget));
        live = running;
        for env in finished {
            let result = env.result(cfg);
            let tally = &mut tallies[env.task_pos];
            tally.trials += 1;
            tally.steps += u64::from(result.steps);
            if result.success {
                tally.successes += 1;
                tally.success_steps += u64::from(result.steps);
                successes += 1;
            }
            done += 1;
            let rollout = if cfg.record { Some(env.into_episode(cfg, renderer).await?) } else { None };
            on_progress(EvalProgress {
                done,
                total,
                successes,
                live: live.len(),
                rounds,
                trial: Some(result),
                rollout,
            })?;
        }
        on_progress(EvalProgress {
            done,
            total,
            successes,
            live: live.len(),
            rounds,
            trial: None,
            rollout: None,
        })?;
    }
    Ok(report(cfg, &tallies))
}

/// [`evaluate`], blocking the calling thread (pollster) until it is done.
#[cfg(not(target_arch = "wasm32"))]
pub fn evaluate_blocking(
    model: &dyn WorldActionModel,
    renderer: &mut Renderer,
    cfg: &EvalConfig,
    on_progress: &mut dyn FnMut(EvalProgress) -> Result<()>,
) -> Result<EvalReport> {
    pollster::block_on(evaluate(model, renderer, cfg, on_progress))
}

/// Both cameras and the proprio of every live environment, all views in one render call.
async fn observe(live: &[Env], renderer: &mut Renderer) -> Result<Vec<Observation>> {
    let worlds: Vec<&World> = live.iter().map(|e| &e.world).collect();
    let frames = crate::render::observe(&worlds, renderer).await?;
    if frames.len() != live.len() {
        return Err(Error::Render("renderer returned too few images".into()));
    }
    Ok(frames
        .into_iter()
        .zip(live)
        .map(|((agentview, wrist), env)| Observation { agentview, wrist, proprio: env.world.proprio() })
        .collect())
}

/// The report from the per-task tallies.
fn report(cfg: &EvalConfig, tallies: &[TaskTally]) -> EvalReport {
    let tasks: Vec<TaskEval> = cfg
        .tasks
        .iter()
        .zip(tallies)
        .map(|(&id, t)| {
            let n = t.trials.max(1) as f64;
            TaskEval {
                task: id,
                instruction: cfg.suite.instructions()[id].to_string(),
                success_rate: t.successes as f64 / n,
                successes: t.successes,
                trials: t.trials,
                mean_steps: t.steps as f64 / n,
                mean_success_steps: (t.successes > 0).then(|| t.success_steps as f64 / t.successes as f64),
            }
        })
        .collect();
    let mean_success = tasks.iter().map(|t| t.success_rate).sum::<f64>() / tasks.len().max(1) as f64;
    EvalReport {
        suite: cfg.suite,
        split: cfg.split,
        first_init: cfg.first_init,
        step_budget: cfg.budget(),
        predict: cfg.predict,
        tasks,
        mean_success,
    }
}
