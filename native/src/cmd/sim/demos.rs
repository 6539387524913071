//! `regen sim demos`: scripted-expert demonstrations, one MCAP file per successful run.
//!
//! Layout: `OUT/<suite>/task<k>/ep<iii>.mcap` (`iii` = train init index), `OUT/<suite>/summary.json`
//! (rewritten after each task) and `OUT/<suite>/norm_stats.json` (over every kept episode of the
//! tasks of this invocation). An episode file that already exists and reads back as this
//! (suite, task, init, resolution) is kept, not recomputed, so an interrupted run resumes. Failed
//! expert runs write nothing (and are simply retried, deterministically, on a rerun).
//!
//! Expert seeds: episode `i` of task `k` uses `splitmix64(seed, k, i)`, so the runs do not depend on which
//! other tasks or how many episodes are requested.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use regen_core::data::{Episode, StatsAccumulator, read_episode};
use regen_core::rng::splitmix64;
use regen_core::suites::{Perturbation, Split, Suite, Task, TaskId};
use serde::{Deserialize, Serialize};

use super::pool::{Job, Pool};
use super::record::Recorder;
use crate::args::{
    TaskList, parse_episodes, parse_hold, parse_noise, parse_positive, parse_res, parse_suite,
};
use crate::files::{ensure_writable_dir, write_atomic};
use crate::ui::Ui;

/// `regen sim demos`.
#[derive(Debug, Args)]
pub struct DemosArgs {
    /// Suite: object, goal, spatial or kitchen.
    #[arg(long, value_parser = parse_suite)]
    suite: Suite,
    /// Tasks: `all`, a range `0-9`, a list `0,3,5` or a mix `0-3,7`.
    #[arg(long, default_value = "all")]
    tasks: TaskList,
    /// Expert attempts per task: init states 0..episodes of `--split` (at most 50).
    #[arg(long, default_value_t = 50, value_parser = parse_episodes)]
    episodes: usize,
    /// Init-state split: `train` (the demonstrations models learn from) or `test` (held-out demos,
    /// e.g. for `regen eval --imagine`; write them to another `--out`).
    #[arg(long, value_enum, default_value = "train")]
    split: super::SplitArg,
    /// Image side in pixels (16..=512).
    #[arg(long, default_value_t = 64, value_parser = parse_res)]
    res: u32,
    /// Base seed of the experts' noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Expert noise scale (0 = deterministic, 1 = default).
    #[arg(long, default_value_t = 1.0, value_parser = parse_noise)]
    noise: f32,
    /// DART perturbation: standard deviation of an offset added to the executed translation command
    /// (action units; rotation gets a third), while the expert's own command is recorded. 0 = off.
    #[arg(long, default_value_t = 0.0, value_parser = parse_noise)]
    perturb: f32,
    /// Steps each DART offset is held.
    #[arg(long, default_value_t = 4, value_parser = parse_hold)]
    perturb_hold: u32,
    /// Physics worker threads (default: CPU cores - 1, at least 1; rendering runs on the main thread).
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
    /// Output directory (the suite's folder is created inside it).
    #[arg(long)]
    out: PathBuf,
}

/// Per-task outcome in `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSummary {
    /// Task id.
    pub task: usize,
    /// Its instruction.
    pub instruction: String,
    /// Expert runs (init states tried).
    pub attempts: usize,
    /// Successful runs (episode files kept).
    pub successes: usize,
    /// `successes / attempts`.
    pub success_rate: f64,
    /// Mean length of the successful episodes, steps (`null` without one).
    pub mean_steps: Option<f64>,
}

/// `summary.json`, also what `--json` prints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemosSummary {
    /// Suite name.
    pub suite: String,
    /// Image side.
    pub res: u32,
    /// Attempts per task requested.
    pub episodes: usize,
    /// Base expert seed.
    pub seed: u64,
    /// Expert noise scale.
    pub noise: f32,
    /// DART perturbation scale (0 = off; absent in summaries written before it existed).
    #[serde(default)]
    pub perturb: f32,
    /// Steps each DART offset is held.
    #[serde(default)]
    pub perturb_hold: u32,
    /// One entry per task, in the order requested.
    pub tasks: Vec<TaskSummary>,
}

/// What to do for one (task, init) slot.
enum Slot {
    /// A valid episode file exists: its number of steps.
    Kept(usize),
    /// Run job `j` of the pool.
    Run(usize),
}

/// The expert seed of episode `index` of task `task`.
pub fn expert_seed(seed: u64, task: usize, index: usize) -> u64 {
    splitmix64(seed ^ splitmix64(((task as u64) << 32) | index as u64))
}

/// `OUT/<suite>/task<k>/ep<iii>.mcap`.
fn episode_path(root: &Path, task: usize, index: usize) -> PathBuf {
    root.join(format!("task{task}")).join(format!("ep{index:03}.mcap"))
}

/// The episode at `path` if it reads back as the successful demo of (task, index) at `res`.
fn load_existing(path: &Path, task: &Task, index: usize, res: u32) -> Option<Episode> {
    let ep = read_episode(&std::fs::read(path).ok()?).ok()?;
    let m = &ep.meta;
    let same = m.suite == task.suite.name() && m.task == task.id && m.init_id == Some(index as u64);
    let sized = ep.steps.first().is_some_and(|s| s.obs.agentview.width == res);
    (same && sized && m.success).then_some(ep)
}

/// Runs `regen sim demos`.
pub fn run(a: DemosArgs, ui: &Ui) -> anyhow::Result<()> {
    let started = Instant::now();
    let tasks = a.tasks.resolve(a.suite)?;
    let root = a.out.join(a.suite.name());
    ensure_writable_dir(&root)?;
    for t in &tasks {
        ensure_writable_dir(&root.join(format!("task{}", t.id)))?;
    }

    // Plan: keep valid files, queue the rest for the physics workers.
    let mut stats = StatsAccumulator::new();
    let mut jobs = Vec::new();
    let mut plan: Vec<Vec<Slot>> = Vec::new();
    for t in &tasks {
        let mut slots = Vec::with_capacity(a.episodes);
        for i in 0..a.episodes {
            let path = episode_path(&root, t.id, i);
            match load_existing(&path, t, i, a.res) {
                Some(ep) => {
                    stats.push_episode(&ep);
                    slots.push(Slot::Kept(ep.steps.len()));
                }
                None => {
                    let init = a.suite.init_state(TaskId(t.id), Split::from(a.split), i)?;
                    let seed = expert_seed(a.seed, t.id, i);
                    let max_steps = a.suite.step_budget();
                    slots.push(Slot::Run(jobs.len()));
                    let perturb = Perturbation { scale: a.perturb, hold: a.perturb_hold };
                    jobs.push(Job {
                        task: t.clone(),
                        init,
                        max_steps,
                        noise: a.noise,
                        seed,
                        perturb,
                        start: None,
                    });
                }
            }
        }
        plan.push(slots);
    }

    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1)).max(1)
    });
    let mut summary = DemosSummary {
        suite: a.suite.name().into(),
        res: a.res,
        episodes: a.episodes,
        seed: a.seed,
        noise: a.noise,
        perturb: a.perturb,
        perturb_hold: a.perturb_hold,
        tasks: Vec::new(),
    };
    let pb = ui.progress((tasks.len() * a.episodes) as u64, "demos");
    let mut failed = Vec::new();
    let mut resumed_total = 0;
    let pool = Pool::new(&jobs);
    let (stats, times) = std::thread::scope(|scope| -> anyhow::Result<_> {
        let mut runs = pool.start(scope, threads);
        let mut rec = Recorder::start(scope, a.res, stats);
        for (t, slots) in tasks.iter().zip(&plan) {
            pb.set_message(format!("task {}", t.id));
            let (mut successes, mut steps, mut resumed) = (0, 0, 0);
            for (i, slot) in slots.iter().enumerate() {
                match *slot {
                    Slot::Kept(n) => {
                        (successes, steps, resumed) = (successes + 1, steps + n, resumed + 1);
                    }
                    Slot::Run(j) => {
                        let waited = Instant::now();
                        let run = runs.get(j).context("a physics worker stopped")?;
                        rec.times.wait += waited.elapsed().as_secs_f64();
                        if run.success {
                            steps += run.len();
                            successes += 1;
                            rec.record(run, t, episode_path(&root, t.id, i))?;
                        } else {
                            failed.push((t.id, i));
                        }
                    }
                }
                pb.inc(1);
            }
            resumed_total += resumed;
            let entry = TaskSummary {
                task: t.id,
                instruction: t.instruction.to_string(),
                attempts: slots.len(),
                successes,
                success_rate: successes as f64 / slots.len().max(1) as f64,
                mean_steps: (successes > 0).then(|| steps as f64 / successes as f64),
            };
            ui.line(Some(&pb), &task_line(&entry, resumed));
            summary.tasks.push(entry);
            rec.write_file(root.join("summary.json"), serde_json::to_string_pretty(&summary)?.into_bytes())?;
        }
        drop(runs);
        rec.finish()
    })?;
    pb.finish_and_clear();

    if stats.is_empty() {
        ui.notice(None, "no successful episode: norm_stats.json not written");
    } else {
        let norm = stats.finish().context("normalisation stats")?;
        write_atomic(&root.join("norm_stats.json"), norm.to_json()?.as_bytes())?;
    }
    if !failed.is_empty() {
        let list: Vec<String> = failed.iter().take(20).map(|(t, i)| format!("task{t}/ep{i:03}")).collect();
        let more = if failed.len() > 20 { ", ..." } else { "" };
        let n = failed.len();
        ui.notice(None, &format!("{n} expert runs failed (no episode written): {}{more}", list.join(", ")));
    }
    ui.result(&summary, || {
        let kept: usize = summary.tasks.iter().map(|t| t.successes).sum();
        let secs = started.elapsed().as_secs_f64();
        ui.line(
            None,
            &format!(
                "{kept} episodes in {} ({resumed_total} resumed, {} failed) in {secs:.1} s \
                 (waiting for physics {:.1} s, rendering {:.1} s, writing {:.1} s)",
                root.display(),
                failed.len(),
                times.wait,
                times.render,
                times.write
            ),
        );
    })
}

/// The human line of one task.
fn task_line(t: &TaskSummary, resumed: usize) -> String {
    let steps = t.mean_steps.map_or("-".into(), |s| format!("{s:.0}"));
    let resumed = if resumed > 0 { format!(", {resumed} resumed") } else { String::new() };
    format!(
        "task {:>2}  {:>2}/{:<2} ok ({:>3.0}%)  mean {steps:>3} steps{resumed}  {}",
        t.task,
        t.successes,
        t.attempts,
        100.0 * t.success_rate,
        t.instruction
    )
}

/// Records the train-split demonstrations of `tasks` (a task list such as `0-9`) of `suite` into
/// `out` as `regen sim demos` would (`res` px, noise 1, existing episodes kept), printing nothing: the
/// continual-learning command prepares its data with it.
pub fn record_train_demos(
    suite: Suite,
    tasks: &str,
    episodes: usize,
    res: u32,
    seed: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let tasks: TaskList = tasks.parse().map_err(|e: String| anyhow::anyhow!(e))?;
    let args = DemosArgs {
        suite,
        tasks,
        episodes,
        split: super::SplitArg::Train,
        res,
        seed,
        noise: 1.0,
        perturb: 0.0,
        perturb_hold: 4,
        threads: None,
        out: out.to_path_buf(),
    };
    run(args, &Ui::silent())
}
