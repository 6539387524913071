//! `regen continual`: the continual-learning benchmark, from nothing to the table
//! (`docs/architecture.md` §7).
//!
//! `regen continual --suite S --methods seq-ft,er,regen,... [--preset quick|paper] --out DIR`:
//! 1. records train-split demonstrations of every task of the suite into `DIR/demos` (unless
//!    `--data` names them; kept when already there);
//! 2. evaluates the base checkpoint (stage 1: the shipped `models/<suite>_base`) on the base tasks
//!    once, `DIR/base-eval.json` (every method but PackNet, whose stage 1 prunes, shares it);
//! 3. runs every method's stages ([`stage`]), methods in parallel worker processes (`--jobs`, one
//!    thread each), each stage finished by its `done.json`;
//! 4. writes `results.json`, `results.md` and `plots/*.svg` ([`results`]).
//!
//! `DIR/plan.json` holds the whole protocol ([`protocol::Protocol`]); rerunning the same command
//! resumes (finished stages are never redone, a killed stage restarts from the previous one and, all
//! choices being seeded, gives the same numbers); other settings on an existing `DIR` are refused.

mod protocol;
mod results;
mod stage;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use regen_core::continual::{
    ContinualConfig, Preset, Prune, ReplayMix, StagePlan, Strategy, UnitCosts, estimate, human_duration,
};
use regen_core::data::Episode;
use regen_core::eval::{EvalReport, evaluate_blocking};
use regen_core::regen::Termination;
use regen_core::render::Renderer;
use regen_core::suites::Suite;

use self::protocol::Protocol;
use self::stage::{Shared, StageRecord, read_record, run_method};
use crate::args::{parse_noise, parse_positive, parse_suite};
use crate::errors::BadInput;
use crate::model_io::{load_config, load_episodes, load_model_on, parse_device, write_atomic};
use crate::ui::Ui;

/// `regen continual`.
#[derive(Debug, Args)]
pub struct ContinualArgs {
    /// Suite.
    #[arg(long, value_parser = parse_suite)]
    suite: Suite,
    /// Methods, comma-separated (seq-ft, seq-lora, ewc, packnet, er, rar, regen, regen-dagger,
    /// regen-chunk) or `all`.
    #[arg(long, default_value = "all")]
    methods: String,
    /// `quick` (minutes: 3 stages, few steps, trials and replays) or `paper` (the paper's protocol as
    /// far as 2 CPU cores allow: days). Without it a new run prints both plans with their estimated
    /// hours and stops; an existing `--out` resumes with its own.
    #[arg(long)]
    preset: Option<String>,
    /// Run folder (created; rerun the same command to resume).
    #[arg(long)]
    out: PathBuf,
    /// Demonstrations folder (default: recorded into OUT/demos).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Stage-1 checkpoint trained on the base tasks (default: models/<suite>_base, kitchen: models/kitchen_t1).
    #[arg(long)]
    base: Option<PathBuf>,
    /// Number of stages to run (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    stages: Option<usize>,
    /// Test trials per task after every stage (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    trials: Option<usize>,
    /// Fine-tuning steps per stage (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    iters: Option<usize>,
    /// Peak learning rate of a stage's full fine-tuning (default: the preset's).
    #[arg(long, value_parser = parse_lr)]
    lr: Option<f64>,
    /// Fraction of every mini-batch drawn from the replay (ER, RAR, ReGen and its variants; 0 to
    /// 1), or `union` for uniform sampling over new and replay samples together (the paper's
    /// D ∪ R). Default: the preset's (0.5).
    #[arg(long, value_parser = parse_mix)]
    replay_fraction: Option<ReplayMix>,
    /// RAR replays only its successful rollouts.
    #[arg(long)]
    rar_success_only: bool,
    /// ReGen and ReGen-chunk: start phases per seed demonstration (1: every chain starts at a
    /// demonstration's first frame, the paper's; 2: every other chain starts half a chunk into it,
    /// so the chunk loop's replays also hold states a policy executing 8 of 16 actions is queried
    /// at; default 1).
    #[arg(long, value_parser = parse_positive)]
    seed_phases: Option<usize>,
    /// ReGen-chunk: keep out of the replay every pseudo-trajectory one of whose blocks imagines the
    /// hand farther than M metres (horizontally) from where its own actions command it (no
    /// simulator needed; default: keep every one).
    #[arg(long, value_name = "M", value_parser = parse_metres)]
    max_residual: Option<f64>,
    /// Mini-batch size of fine-tuning (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    batch: Option<usize>,
    /// Replays per previous task (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    replays: Option<usize>,
    /// Maximum pseudo-trajectory length T_max (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    t_max: Option<usize>,
    /// Samples per generation step, the highest-valued kept (the paper's best-of-N ablation;
    /// default 1). ReGen and ReGen-dagger sample at the protocol's temperature; ReGen-chunk samples
    /// the mean prediction, where every sample is the same.
    #[arg(long, value_parser = parse_positive)]
    best_of: Option<usize>,
    /// How a replay ends: `value` (the paper's rule) or `fixed` (every replay runs T_max steps:
    /// the paper's fixed-horizon ablation).
    #[arg(long, default_value = "value")]
    termination: Termination,
    /// PackNet: fraction of a stage's free weights pruned after the stage (0 to <1), or
    /// `by-tasks` (each stage keeps a share in proportion to its tasks; default: the preset's).
    #[arg(long, value_parser = parse_prune)]
    prune: Option<Prune>,
    /// PackNet: re-training steps of the kept weights after each pruning (0: none; default: the
    /// preset's).
    #[arg(long)]
    retrain: Option<usize>,
    /// PackNet: peak learning rate of the re-training (default: the stage's fine-tuning rate).
    #[arg(long, value_parser = parse_lr)]
    retrain_lr: Option<f64>,
    /// PackNet: test trials per task of the stage's own tasks before pruning, after it and after
    /// re-training (0: only the loss probe; default: the preset's).
    #[arg(long)]
    prune_trials: Option<usize>,
    /// Train demonstrations per task (default: the preset's).
    #[arg(long, value_parser = parse_positive)]
    demos_per_task: Option<usize>,
    /// Step budget of an evaluation trial (default: the suite's, as the paper).
    #[arg(long, value_parser = parse_positive)]
    max_steps: Option<usize>,
    /// Actions of each predicted chunk executed before re-planning in the evaluations (1 to 16;
    /// default: the base model's `inference.exec_horizon`).
    #[arg(long, value_parser = crate::args::parse_horizon)]
    exec_horizon: Option<usize>,
    /// Scale of the initial noise in the evaluations (default: the base model's
    /// `inference.temperature`).
    #[arg(long, value_parser = parse_noise)]
    temperature: Option<f32>,
    /// Flow steps per prediction in the evaluations (default: the base model's `flow_steps`).
    #[arg(long, value_parser = parse_positive)]
    flow_steps: Option<usize>,
    /// Where the models train and run: `cpu` or `cuda[:N]` (a CUDA build).
    #[arg(long, default_value = "cpu", value_parser = parse_device)]
    device: candle_core::Device,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Methods run at once (worker processes of one thread each).
    #[arg(long, default_value_t = 2, value_parser = parse_positive)]
    jobs: usize,
    /// Internal: run only this method's stages (what a worker process does).
    #[arg(long, hide = true)]
    only: Option<String>,
}

fn default_base(suite: Suite) -> PathBuf {
    match suite {
        Suite::Kitchen => PathBuf::from("models/kitchen_t1"),
        s => PathBuf::from(format!("models/{}_base", s.name())),
    }
}

/// `--lr`: a positive, finite learning rate.
fn parse_lr(s: &str) -> Result<f64, String> {
    parse_positive_f64(s, "learning rate")
}

/// A positive distance in metres.
fn parse_metres(s: &str) -> Result<f64, String> {
    parse_positive_f64(s, "distance in metres")
}

/// A finite number above 0; `what` names it in the error.
fn parse_positive_f64(s: &str, what: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive {what}")),
    }
}

/// `--prune`: `by-tasks` or a fraction in [0, 1).
fn parse_prune(s: &str) -> Result<Prune, String> {
    s.parse::<Prune>().map_err(|e| e.to_string())
}

/// `--replay-fraction`: `union` or a fraction in [0, 1].
fn parse_mix(s: &str) -> Result<ReplayMix, String> {
    if s == "union" {
        return Ok(ReplayMix::Union);
    }
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(ReplayMix::Fraction(v)),
        _ => Err(format!("`{s}` is neither `union` nor a fraction in [0, 1]")),
    }
}

/// The protocol the flags ask for: the preset's ([`ContinualConfig::preset`], evaluated at the
/// base model's inference settings), then the flags.
fn requested(a: &ContinualArgs, preset: Preset) -> anyhow::Result<Protocol> {
    let mut methods = Strategy::parse_list(&a.methods).map_err(|e| BadInput(e.to_string()))?;
    methods.sort(); // the paper's table order
    let base_model = a.base.clone().unwrap_or_else(|| default_base(a.suite));
    let card = load_config(&base_model).map_err(|e| BadInput(format!("base model: {e:#}")))?;
    let mut c = ContinualConfig::preset(preset, a.suite, &card.wam);
    if let Some(n) = a.stages {
        c.plan = StagePlan::first_stages(a.suite, n).map_err(|e| BadInput(e.to_string()))?;
    }
    let f = &mut c.finetune;
    f.iters = a.iters.unwrap_or(f.iters);
    f.batch = a.batch.unwrap_or(f.batch);
    f.lr = a.lr.unwrap_or(f.lr);
    c.replay.per_task = a.replays.unwrap_or(c.replay.per_task);
    c.replay.mix = a.replay_fraction.unwrap_or(c.replay.mix);
    c.replay.rar_success_only = a.rar_success_only;
    c.replay.seed_phases = a.seed_phases.unwrap_or(c.replay.seed_phases);
    c.replay.max_residual = a.max_residual.map(|m| m as f32).or(c.replay.max_residual);
    c.generate.t_max = a.t_max.unwrap_or(c.generate.t_max);
    c.generate.best_of = a.best_of.unwrap_or(c.generate.best_of);
    c.generate = c.generate.with_termination(a.termination);
    c.generate.predict.seed = a.seed;
    let p = &mut c.packnet;
    p.prune = a.prune.unwrap_or(p.prune);
    p.retrain = a.retrain.unwrap_or(p.retrain);
    p.retrain_lr = a.retrain_lr.or(p.retrain_lr);
    p.check_trials = a.prune_trials.unwrap_or(p.check_trials);
    c.demos_per_task = a.demos_per_task.unwrap_or(c.demos_per_task).min(regen_core::suites::TRAIN_INITS);
    let e = &mut c.eval;
    e.trials = a.trials.unwrap_or(e.trials);
    e.step_budget = a.max_steps.map(|s| s as u32);
    e.exec_horizon = a.exec_horizon.unwrap_or(e.exec_horizon);
    e.temperature = a.temperature.unwrap_or(e.temperature);
    e.flow_steps = a.flow_steps.unwrap_or(e.flow_steps);
    c.seed = a.seed;
    c.validate().map_err(|e| BadInput(e.to_string()))?;
    Ok(Protocol {
        preset: preset.name().to_string(),
        methods,
        base_model,
        resolution: card.wam.resolution() as u32,
        config: c,
    })
}

/// Runs `regen continual`.
pub fn run(a: ContinualArgs, ui: &Ui) -> anyhow::Result<()> {
    let started = Instant::now();
    let plan_file = a.out.join("plan.json");
    let preset = match &a.preset {
        Some(p) => p.parse().map_err(|e: regen_core::Error| BadInput(e.to_string()))?,
        None if plan_file.exists() => saved_plan(&plan_file)?.config_preset()?,
        None => return Err(choose_a_preset(&a, ui)?.into()),
    };
    let protocol = requested(&a, preset)?;
    if let Some(only) = &a.only {
        // Worker: the parent wrote plan.json and prepared the data.
        let method: Strategy = only.parse().map_err(|e: regen_core::Error| BadInput(e.to_string()))?;
        let (demos, base_eval) = prepare(&a, &protocol, ui)?;
        let sh = Shared {
            protocol: &protocol,
            out: &a.out,
            demos: &demos,
            base_eval: &base_eval,
            device: &a.device,
        };
        run_method(&sh, method, &mut |line| eprintln!("{line}"))?;
        return Ok(());
    }
    if plan_file.exists() {
        let saved = saved_plan(&plan_file)?;
        if saved != protocol {
            return Err(BadInput(format!(
                "{} holds a run with other settings; rerun it with the same flags (or pick a new --out)",
                a.out.display()
            ))
            .into());
        }
        ui.notice(None, &format!("resuming the run in {}", a.out.display()));
    } else {
        std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
        write_atomic(&plan_file, serde_json::to_string_pretty(&protocol)?.as_bytes())?;
        let commit = results::git_commit().unwrap_or_default();
        write_atomic(&a.out.join("commit.txt"), commit.as_bytes())?;
    }
    let (demos, base_eval) = prepare(&a, &protocol, ui)?;
    let sh =
        Shared { protocol: &protocol, out: &a.out, demos: &demos, base_eval: &base_eval, device: &a.device };
    let failures = if a.jobs > 1 && protocol.methods.len() > 1 {
        run_workers(&a, &protocol, ui)?
    } else {
        let mut failures = Vec::new();
        for &m in &protocol.methods {
            let pb = ui.progress(protocol.config.plan.len() as u64, m.name());
            if let Err(e) = run_method(&sh, m, &mut |line| ui.line(Some(&pb), line)) {
                failures.push(format!("{m}: {e:#}"));
            }
            pb.finish_and_clear();
        }
        failures
    };
    let mut per_method = Vec::new();
    for &m in &protocol.methods {
        let mut recs: Vec<StageRecord> = Vec::new();
        for s in 1..=protocol.config.plan.len() {
            match read_record(&a.out, m, s)? {
                Some(r) => recs.push(r),
                None => break,
            }
        }
        per_method.push((m, recs));
    }
    let first_commit =
        std::fs::read_to_string(a.out.join("commit.txt")).ok().filter(|c| !c.trim().is_empty());
    let results = results::collect(&protocol, first_commit.map(|c| c.trim().to_string()), per_method)?;
    results::write(&a.out, &results)?;
    let summary = results::summary(&results, &a.out);
    ui.result(&summary, || {
        let md = results::markdown(&results);
        let table: String = md
            .lines()
            .skip_while(|l| !l.starts_with("| Method"))
            .take_while(|l| l.starts_with('|'))
            .map(|l| format!("{l}\n"))
            .collect();
        let _ = write!(std::io::stderr(), "{table}");
        ui.line(
            None,
            &format!(
                "{} methods on {} in {:.0}s; results in {}",
                results.methods.len(),
                results.suite,
                started.elapsed().as_secs_f64(),
                a.out.join("results.md").display()
            ),
        );
    })?;
    anyhow::ensure!(failures.is_empty(), "{} method(s) failed: {}", failures.len(), failures.join("; "));
    Ok(())
}

/// Demonstrations (recorded when missing) and the base model's evaluation (run once).
fn prepare(a: &ContinualArgs, p: &Protocol, ui: &Ui) -> anyhow::Result<(Vec<Episode>, EvalReport)> {
    let data = a.data.clone().unwrap_or_else(|| a.out.join("demos"));
    let tasks: Vec<usize> = p.config.plan.stages.iter().flatten().copied().collect();
    if a.data.is_none() && a.only.is_none() {
        ui.notice(
            None,
            &format!("recording {} demos per task into {}", p.config.demos_per_task, data.display()),
        );
        let list = tasks.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
        crate::cmd::sim::record_train_demos(
            p.config.suite,
            &list,
            p.config.demos_per_task,
            p.resolution,
            p.config.seed,
            &data,
        )?;
    }
    let mut demos = load_episodes(&data, p.config.suite.name(), &tasks)?;
    demos.retain(|e| e.meta.init_id.is_none_or(|i| (i as usize) < p.config.demos_per_task));
    for &t in &tasks {
        if !demos.iter().any(|e| e.meta.task == t) {
            return Err(BadInput(format!(
                "no successful demonstration of task {t} under {}",
                data.display()
            ))
            .into());
        }
    }
    if let Some(bad) =
        demos.iter().find(|e| e.steps.first().is_some_and(|s| s.obs.agentview.width != p.resolution))
    {
        return Err(BadInput(format!(
            "demos are {}px but the base model takes {}px",
            bad.steps[0].obs.agentview.width, p.resolution
        ))
        .into());
    }
    let file = a.out.join("base-eval.json");
    let base_eval: EvalReport = if file.exists() {
        serde_json::from_str(&std::fs::read_to_string(&file)?)?
    } else {
        anyhow::ensure!(a.only.is_none(), "{} is missing (the parent writes it)", file.display());
        let model = load_model_on(&p.base_model, &a.device)?;
        let mut renderer =
            pollster::block_on(Renderer::new(model.resolution())).context("cannot start the renderer")?;
        let cfg = p.config.eval_config(p.config.plan.stages[0].clone(), 1);
        let pb = ui.progress((cfg.tasks.len() * cfg.trials) as u64, "base eval");
        let report = evaluate_blocking(&model, &mut renderer, &cfg, &mut |prog| {
            pb.set_position(prog.done as u64);
            Ok(())
        })?;
        pb.finish_and_clear();
        write_atomic(&file, serde_json::to_string_pretty(&report)?.as_bytes())?;
        report
    };
    Ok((demos, base_eval))
}

/// The plan saved in a run folder.
fn saved_plan(file: &Path) -> anyhow::Result<Protocol> {
    let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    Ok(serde_json::from_str(&text)
        .map_err(|e| BadInput(format!("{}: not a continual-learning plan: {e}", file.display())))?)
}

/// A new run without `--preset`: prints what each preset would run and its estimated hours on
/// this project's reference machine (`UnitCosts::TWO_CORE_CPU`), and asks for one.
fn choose_a_preset(a: &ContinualArgs, ui: &Ui) -> anyhow::Result<BadInput> {
    let mut lines = Vec::new();
    let mut hours = Vec::new();
    for preset in [Preset::Quick, Preset::Paper] {
        let p = requested(a, preset)?;
        let c = &p.config;
        let est = estimate(c, &p.methods, &UnitCosts::TWO_CORE_CPU);
        let wall = human_duration(est.wall_s(a.jobs));
        lines.push(format!(
            "--preset {:<5}  {} stages, {} methods, {} x {} fine-tuning steps per stage, {} trials per task, \
             {} replays per previous task (T_max {}): about {wall} with --jobs {} ({} of work)",
            preset.name(),
            c.plan.len(),
            p.methods.len(),
            c.finetune.iters,
            c.finetune.batch,
            c.eval.trials,
            c.replay.per_task,
            c.generate.t_max,
            a.jobs,
            human_duration(est.total_s()),
        ));
        hours.push(format!("--preset {} (about {wall})", preset.name()));
    }
    ui.line(None, &format!("regen continual --suite {} --out {}:", a.suite.name(), a.out.display()));
    for l in &lines {
        ui.line(None, &format!("  {l}"));
    }
    ui.line(None, "  (estimates on a 2-core CPU; docs/continual.md, \"Compute plan\")");
    Ok(BadInput(format!("choose {} or {}", hours[0], hours[1])))
}

/// Runs the methods in worker processes, `a.jobs` at a time; returns the failures.
fn run_workers(a: &ContinualArgs, p: &Protocol, ui: &Ui) -> anyhow::Result<Vec<String>> {
    let exe = std::env::current_exe().context("cannot find the regen executable")?;
    let base_args: Vec<String> =
        std::env::args().skip(1).filter(|x| x != "--json" && x != "--quiet").collect();
    let total = (p.methods.len() * p.config.plan.len()) as u64;
    let pb = ui.progress(total, "continual");
    // The longest (generating, then simulator-replay and PackNet) methods start first.
    let cost = |m: &Strategy| match m {
        Strategy::Regen | Strategy::RegenDagger | Strategy::RegenChunk => 0,
        Strategy::PackNet | Strategy::Rar => 1,
        _ => 2,
    };
    let mut queue: Vec<Strategy> = p.methods.clone();
    queue.sort_by_key(|m| std::cmp::Reverse(cost(m)));
    let mut running: Vec<(Strategy, Child)> = Vec::new();
    let mut failures = Vec::new();
    loop {
        while running.len() < a.jobs {
            let Some(m) = queue.pop() else { break };
            let dir = a.out.join(m.name());
            std::fs::create_dir_all(&dir)?;
            let log = std::fs::OpenOptions::new().create(true).append(true).open(dir.join("log.txt"))?;
            let child = Command::new(&exe)
                .args(&base_args)
                .args(["--only", m.name(), "--quiet"])
                .env("RAYON_NUM_THREADS", "1")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::from(log))
                .spawn()
                .with_context(|| format!("cannot start the {m} worker"))?;
            running.push((m, child));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
        let mut still = Vec::new();
        for (m, mut child) in running {
            match child.try_wait()? {
                Some(status) if status.success() => ui.line(Some(&pb), &format!("{m}: all stages done")),
                Some(status) => {
                    let log = a.out.join(m.name()).join("log.txt");
                    let last =
                        std::fs::read_to_string(&log).ok().and_then(|t| t.lines().last().map(String::from));
                    failures.push(format!("{m} exited with {status}: {}", last.unwrap_or_default()));
                }
                None => still.push((m, child)),
            }
        }
        running = still;
        let done = p
            .methods
            .iter()
            .map(|&m| (1..=p.config.plan.len()).filter(|&s| stage_done(&a.out, m, s)).count())
            .sum::<usize>();
        pb.set_position(done as u64);
    }
    pb.finish_and_clear();
    Ok(failures)
}

fn stage_done(out: &Path, m: Strategy, s: usize) -> bool {
    out.join(m.name()).join(format!("stage-{s}")).join("done.json").exists()
}
