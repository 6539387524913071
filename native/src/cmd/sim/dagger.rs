//! `regen sim dagger`: DAgger-style relabelling of a policy's rollouts. From every `--every`-th
//! state a saved rollout visited (`regen eval --split train --save-rollouts DIR`), the task's
//! scripted expert takes over with a fresh plan; each run that reaches the goal is recorded as a
//! demonstration starting at that state. Training on these next to the plain demonstrations shows
//! the policy how to finish from the states *it* reaches (a half-open drawer, a bowl pushed aside),
//! which plain demonstrations never visit.
//!
//! Output: `OUT/<suite>/task<k>/r<rollout>_t<step>.mcap` (existing valid files are kept, so a rerun
//! resumes) and `OUT/<suite>/summary.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use regen_core::data::{Source, read_episode};
use regen_core::rng::splitmix64;
use regen_core::suites::{Perturbation, Split, Suite, TaskId};
use serde::Serialize;

use super::pool::{Job, Pool};
use super::record::Recorder;
use crate::args::{parse_noise, parse_positive, parse_suite};
use crate::errors::BadInput;
use crate::files::{ensure_writable_dir, write_atomic};
use crate::model_io::mcap_files;
use crate::ui::Ui;

/// `regen sim dagger`.
#[derive(Debug, Args)]
pub struct DaggerArgs {
    /// Suite of the rollouts.
    #[arg(long, value_parser = parse_suite)]
    suite: Suite,
    /// Folder of saved rollouts (searched recursively; `regen eval --save-rollouts`). Rollouts
    /// must come from the train split: their init states are rebuilt from it.
    #[arg(long)]
    rollouts: PathBuf,
    /// Take over every this many steps of a rollout (its first state excluded: plain demos cover it).
    #[arg(long, default_value_t = 16, value_parser = parse_positive)]
    every: usize,
    /// Also relabel the rollouts that succeeded (default: only the failed ones).
    #[arg(long)]
    all: bool,
    /// Base seed of the experts' noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Expert noise scale (0 = deterministic, 1 = default).
    #[arg(long, default_value_t = 1.0, value_parser = parse_noise)]
    noise: f32,
    /// Physics worker threads (default: CPU cores - 1, at least 1).
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
    /// Output directory (the suite's folder is created inside it).
    #[arg(long)]
    out: PathBuf,
}

/// `summary.json`, also what `--json` prints.
#[derive(Debug, Serialize)]
struct DaggerSummary {
    suite: String,
    rollouts: usize,
    relabelled_rollouts: usize,
    takeovers: usize,
    successes: usize,
    kept_before: usize,
    steps: usize,
    every: usize,
    seed: u64,
    noise: f32,
    seconds: f64,
}

fn out_path(root: &Path, task: usize, rollout: usize, step: usize) -> PathBuf {
    root.join(format!("task{task}")).join(format!("r{rollout:04}_t{step:03}.mcap"))
}

/// Runs `regen sim dagger`.
pub fn run(a: DaggerArgs, ui: &Ui) -> anyhow::Result<()> {
    let started = Instant::now();
    let root = a.out.join(a.suite.name());
    ensure_writable_dir(&root)?;
    let mut jobs = Vec::new();
    let mut paths = Vec::new();
    let (mut rollouts, mut relabelled, mut kept_before) = (0, 0, 0);
    let mut res = 64;
    for (r, path) in mcap_files(&a.rollouts)?.into_iter().enumerate() {
        let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let ep = read_episode(&bytes).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
        if ep.meta.suite != a.suite.name() || ep.meta.source != Source::Rollout {
            continue;
        }
        rollouts += 1;
        if ep.meta.success && !a.all {
            continue;
        }
        let index = ep.meta.init_id.ok_or_else(|| BadInput(format!("{}: no init id", path.display())))?;
        let init = a.suite.init_state(TaskId(ep.meta.task), Split::Train, index as usize).map_err(|e| {
            BadInput(format!("{}: {e} (rollouts must come from the train split)", path.display()))
        })?;
        let task = a.suite.task(TaskId(ep.meta.task))?;
        ensure_writable_dir(&root.join(format!("task{}", task.id)))?;
        relabelled += 1;
        res = ep.steps.first().map_or(res, |s| s.obs.agentview.width);
        for (t, step) in ep.steps.iter().enumerate().skip(a.every).step_by(a.every) {
            let Some(state) = step.state.clone() else {
                return Err(BadInput(format!("{}: step {t} has no simulator state", path.display())).into());
            };
            let out = out_path(&root, task.id, r, t);
            if read_episode(&std::fs::read(&out).unwrap_or_default()).is_ok() {
                kept_before += 1;
                continue;
            }
            let seed = splitmix64(a.seed ^ splitmix64(((r as u64) << 20) | t as u64));
            jobs.push(Job {
                task: task.clone(),
                init,
                max_steps: a.suite.step_budget(),
                noise: a.noise,
                seed,
                perturb: Perturbation::NONE,
                start: Some(state),
            });
            paths.push(out);
        }
    }
    if rollouts == 0 {
        return Err(BadInput(format!("no {} rollout in {}", a.suite.name(), a.rollouts.display())).into());
    }
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1)).max(1)
    });
    let pb = ui.progress(jobs.len() as u64, "dagger");
    let pool = Pool::new(&jobs);
    let (successes, steps) = std::thread::scope(|scope| -> anyhow::Result<_> {
        let mut runs = pool.start(scope, threads);
        let mut rec = Recorder::start(scope, res, regen_core::data::StatsAccumulator::new());
        let (mut successes, mut steps) = (0, 0);
        for (j, job) in jobs.iter().enumerate() {
            let run = runs.get(j).context("a physics worker stopped")?;
            if run.success {
                successes += 1;
                steps += run.len();
                rec.record(run, &job.task, paths[j].clone())?;
            }
            pb.inc(1);
        }
        drop(runs);
        rec.finish()?;
        Ok((successes, steps))
    })?;
    pb.finish_and_clear();
    let summary = DaggerSummary {
        suite: a.suite.name().into(),
        rollouts,
        relabelled_rollouts: relabelled,
        takeovers: jobs.len(),
        successes,
        kept_before,
        steps,
        every: a.every,
        seed: a.seed,
        noise: a.noise,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_atomic(&root.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    ui.result(&summary, || {
        ui.line(
            None,
            &format!(
                "{} of {} take-overs reached the goal ({} rollouts relabelled of {}, {} kept from before); \
                 {} steps in {} in {:.1} s",
                summary.successes,
                summary.takeovers,
                summary.relabelled_rollouts,
                summary.rollouts,
                summary.kept_before,
                summary.steps,
                root.display(),
                summary.seconds
            ),
        );
    })
}
