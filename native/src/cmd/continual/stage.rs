//! One method's stages: replay, fine-tuning, the strategy's end-of-stage step, evaluation and the
//! analyses, each stage in its own folder and finished by `done.json` (written last, atomically).
//!
//! `OUT/<method>/stage-<k>/`: `model.*` (the stage's model, when it differs from the previous one),
//! `strategy.safetensors` (EWC Fisher + anchor, PackNet owners), `replay/*.mcap` (the replay the stage
//! trained on), `done.json` ([`StageRecord`]). A stage without `done.json` is redone from the previous
//! finished stage; every random choice is seeded, so the result is the same as an uninterrupted run.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use candle_core::{Device, Tensor};
use regen_core::continual::{
    Ewc, PackNet, Probe, PruneReport, Strategy, action_drift, select_real_replay, task_centroids,
};
use regen_core::data::{Episode, episode_to_bytes};
use regen_core::eval::{EvalConfig, EvalReport, evaluate_blocking};
use regen_core::regen::{
    GroundedReport, PseudoTrajectory, Seed, SeedPolicy, dagger_seeds_blocking, generate, ground_blocking,
    plan_chains,
};
use regen_core::render::Renderer;
use regen_core::suites::Split;
use regen_core::wam::augment::AugmentConfig;
use regen_core::wam::{CandleWam, PredictOptions, SampleSet, TrainConfig, TrainHook, Trainer};
use serde::{Deserialize, Serialize};

use super::protocol::Protocol;
use crate::model_io::{load_model, save_model, write_atomic};

/// Fine-tuning figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    pub steps: usize,
    pub samples: usize,
    pub new_task_episodes: usize,
    pub replay_episodes: usize,
    pub first_loss: f32,
    pub last_loss: f32,
    pub last_penalty: f32,
    pub seconds: f64,
}

/// Replay figures of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplayRecord {
    pub episodes: usize,
    pub steps: usize,
    pub mean_len: f64,
    /// Generated trajectories the value rule stopped (ReGen) / successful rollouts (RAR).
    pub successes: usize,
    pub seconds: f64,
}

/// An (x, y) end-effector path in metres.
pub type Path2 = Vec<(f64, f64)>;

/// Imagined vs demonstrated end-effector paths of one previous task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct XyPaths {
    pub task: usize,
    pub imagined: Path2,
    pub demonstrated: Path2,
}

/// `done.json`: everything a finished stage measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub method: Strategy,
    /// 1-based stage number.
    pub stage: usize,
    pub introduced: Vec<usize>,
    /// Success rate (0..1) of every task seen so far, after this stage.
    pub rates: BTreeMap<usize, f64>,
    pub eval: Vec<EvalReport>,
    pub train: Option<TrainRecord>,
    pub replay: Option<ReplayRecord>,
    pub grounded: Option<GroundedReport>,
    /// Mean L2 distance of the base tasks' action-feature centroids from the base model's.
    pub drift: Option<f64>,
    pub prune: Option<PruneReport>,
    pub xy: Option<XyPaths>,
    /// Whether this stage folder holds its own `model.*`.
    pub has_model: bool,
    pub seconds: f64,
}

/// The shared data of a run.
pub struct Shared<'a> {
    pub protocol: &'a Protocol,
    pub out: &'a Path,
    /// All train-split demonstrations of the suite.
    pub demos: &'a [Episode],
    /// The base model's evaluation on the base tasks.
    pub base_eval: &'a EvalReport,
}

fn stage_dir(out: &Path, method: Strategy, stage: usize) -> PathBuf {
    out.join(method.name()).join(format!("stage-{stage}"))
}

/// Reads a finished stage's record, if there is one.
pub fn read_record(out: &Path, method: Strategy, stage: usize) -> anyhow::Result<Option<StageRecord>> {
    let path = stage_dir(out, method, stage).join("done.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)?;
    Ok(Some(
        serde_json::from_str(&text).with_context(|| format!("{} is not a stage record", path.display()))?,
    ))
}

/// The strategy's state between stages.
struct State {
    model: CandleWam,
    ewc: Option<Ewc>,
    packnet: Option<PackNet>,
}

fn save_tensors(path: &Path, tensors: HashMap<String, Tensor>) -> anyhow::Result<()> {
    let sorted: BTreeMap<String, Tensor> = tensors.into_iter().collect();
    write_atomic(path, &safetensors::serialize(&sorted, None)?)
}

/// Runs every stage of `method` not finished yet; `log` gets one line per step of the work.
pub fn run_method(
    sh: &Shared<'_>,
    method: Strategy,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<Vec<StageRecord>> {
    let p = sh.protocol;
    let mut records: Vec<StageRecord> = Vec::new();
    let mut state: Option<State> = None;
    let mut renderer: Option<Renderer> = None;
    let probes = drift_probes(sh);
    let mut base_centroids = None;
    for stage in 1..=p.plan.len() {
        if let Some(r) = read_record(sh.out, method, stage)? {
            log(&format!("{method} stage {stage}: done before"));
            records.push(r);
            state = None; // reloaded from disk when needed
            continue;
        }
        let started = Instant::now();
        let mut st = match state.take() {
            Some(s) => s,
            None => load_state(sh, method, &records)?,
        };
        if base_centroids.is_none() {
            let base = load_model(&p.base_model)?;
            base_centroids = Some(task_centroids(&base, &probes_ref(&probes), p.seed)?);
        }
        if renderer.is_none() {
            renderer =
                Some(pollster::block_on(Renderer::new(p.resolution)).context("cannot start the renderer")?);
        }
        let r = renderer.as_mut().expect("started above");
        let dir = stage_dir(sh.out, method, stage);
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mut rec = StageRecord {
            method,
            stage,
            introduced: p.plan.stages[stage - 1].clone(),
            rates: BTreeMap::new(),
            eval: Vec::new(),
            train: None,
            replay: None,
            grounded: None,
            drift: None,
            prune: None,
            xy: None,
            has_model: false,
            seconds: 0.0,
        };
        if stage == 1 {
            st = base_stage(sh, method, st, &mut rec, log)?;
        } else {
            st = continual_stage(sh, method, st, &mut rec, &dir, r, log)?;
        }
        if rec.has_model {
            save_model(&st.model, &dir, "model")?;
        }
        if let Some(e) = &st.ewc {
            save_tensors(&dir.join("strategy.safetensors"), e.to_tensors())?;
        }
        if let Some(n) = &st.packnet {
            save_tensors(&dir.join("strategy.safetensors"), n.to_tensors()?)?;
        }
        // Evaluation on every task seen so far.
        if stage == 1 && method != Strategy::PackNet {
            rec.eval = vec![sh.base_eval.clone()];
        } else {
            log(&format!("{method} stage {stage}: evaluating"));
            rec.eval = evaluate_stage(sh, method, &st, stage, r)?;
        }
        for e in &rec.eval {
            for t in &e.tasks {
                rec.rates.insert(t.task, t.success_rate);
            }
        }
        let masked = masked_model(&st, method, 1)?;
        let centroids = task_centroids(masked.as_ref().unwrap_or(&st.model), &probes_ref(&probes), p.seed)?;
        rec.drift = Some(action_drift(base_centroids.as_ref().expect("computed above"), &centroids)?);
        rec.seconds = started.elapsed().as_secs_f64();
        write_atomic(&dir.join("done.json"), serde_json::to_string_pretty(&rec)?.as_bytes())?;
        log(&format!(
            "{method} stage {stage}: done in {:.0}s, rates {:?}",
            rec.seconds,
            rec.rates.values().map(|r| (r * 100.0).round() as i64).collect::<Vec<_>>()
        ));
        records.push(rec);
        state = Some(st);
    }
    Ok(records)
}

/// PackNet's task-masked copy of the model for tasks of `stage`; `None` = the model itself answers.
fn masked_model(st: &State, method: Strategy, stage: usize) -> anyhow::Result<Option<CandleWam>> {
    match (&st.packnet, method) {
        (Some(n), Strategy::PackNet) => Ok(Some(n.masked_for_stage(&st.model, (stage - 1) as u8)?)),
        _ => Ok(None),
    }
}

fn evaluate_stage(
    sh: &Shared<'_>,
    method: Strategy,
    st: &State,
    stage: usize,
    r: &mut Renderer,
) -> anyhow::Result<Vec<EvalReport>> {
    let p = sh.protocol;
    let groups: Vec<(usize, Vec<usize>)> = if method == Strategy::PackNet {
        (1..=stage).map(|s| (s, p.plan.stages[s - 1].clone())).collect()
    } else {
        vec![(stage, p.plan.seen_after(stage - 1))]
    };
    let mut out = Vec::new();
    for (s, tasks) in groups {
        let masked = masked_model(st, method, s)?;
        let model = masked.as_ref().unwrap_or(&st.model);
        out.push(evaluate_blocking(model, r, &eval_config(p, tasks, stage), &mut |_| Ok(()))?);
    }
    Ok(out)
}

/// The evaluation protocol: test split, `trials` per task, the suite's budget, one seed for all
/// methods and stages.
pub fn eval_config(p: &Protocol, tasks: Vec<usize>, stage: usize) -> EvalConfig {
    let mut cfg = EvalConfig::new(p.suite, tasks);
    cfg.trials = p.trials;
    cfg.max_batch = p.eval_batch;
    cfg.step_budget = p.step_budget;
    cfg.exec_horizon = p.exec_horizon;
    cfg.predict = PredictOptions { seed: p.seed, ..PredictOptions::default() };
    cfg.stage = stage as u32;
    cfg
}

/// Restores the state at the end of the last finished stage (the base model before stage 1).
fn load_state(sh: &Shared<'_>, method: Strategy, records: &[StageRecord]) -> anyhow::Result<State> {
    let p = sh.protocol;
    let model_dir = records
        .iter()
        .rev()
        .find(|r| r.has_model)
        .map(|r| stage_dir(sh.out, method, r.stage))
        .unwrap_or_else(|| p.base_model.clone());
    let model = load_model(&model_dir)?;
    let strategy_file =
        records.last().map(|r| stage_dir(sh.out, method, r.stage).join("strategy.safetensors"));
    let tensors = match &strategy_file {
        Some(f) if f.exists() => Some(candle_core::safetensors::load(f, &Device::Cpu)?),
        _ => None,
    };
    let ewc = match (method, &tensors) {
        (Strategy::Ewc, Some(t)) => Some(Ewc::from_tensors(p.ewc, t.clone())?),
        (Strategy::Ewc, None) => Some(Ewc::new(p.ewc)),
        _ => None,
    };
    let packnet = match (method, &tensors) {
        (Strategy::PackNet, Some(t)) => Some(PackNet::from_tensors(&model, t)?),
        (Strategy::PackNet, None) => Some(PackNet::new(&model, p.packnet_prune)?),
        _ => None,
    };
    Ok(State { model, ewc, packnet })
}

fn demos_of<'a>(sh: &'a Shared<'_>, tasks: &[usize]) -> Vec<&'a Episode> {
    sh.demos.iter().filter(|e| tasks.contains(&e.meta.task)).collect()
}

fn sample_set(
    p: &Protocol,
    model: &CandleWam,
    episodes: &[&Episode],
    stage: usize,
) -> anyhow::Result<SampleSet> {
    let aug = AugmentConfig { copies: p.aug_copies, ..AugmentConfig::default() };
    let seed = p.seed ^ (stage as u64).wrapping_mul(0x9E37_79B9);
    Ok(SampleSet::build_augmented(
        episodes,
        model.stats(),
        model.tokenizer(),
        model.text_encoder(),
        model.device(),
        &aug,
        seed,
    )?)
}

fn train_config(_p: &Protocol, steps: usize, lr: f64) -> TrainConfig {
    // Stages train a few hundred steps and evaluate the last weights (no EMA).
    TrainConfig {
        lr,
        warmup_steps: (steps / 10).max(1),
        total_steps: steps,
        ema: None,
        ..TrainConfig::default()
    }
}

/// Trains `steps` steps; returns the trained model and the figures.
fn train(
    p: &Protocol,
    trainer: &mut Trainer,
    set: &SampleSet,
    steps: usize,
    stage: usize,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<TrainRecord> {
    let started = Instant::now();
    let mut sampler = set.sampler(p.batch, p.seed.wrapping_add(stage as u64))?;
    let mut rec = TrainRecord { samples: set.len(), ..TrainRecord::default() };
    for i in 0..steps {
        let loss = trainer.step(&sampler.next_batch(set)?)?;
        if i == 0 {
            rec.first_loss = loss;
        }
        rec.last_loss = loss;
        if (i + 1) % 25 == 0 {
            log(&format!("  step {}/{steps} loss {loss:.4} penalty {:.4}", i + 1, trainer.last_penalty()));
        }
    }
    rec.steps = steps;
    rec.last_penalty = trainer.last_penalty();
    rec.seconds = started.elapsed().as_secs_f64();
    Ok(rec)
}

/// Stage 1: the shipped base model; EWC consolidates it on the base demos, PackNet prunes it and
/// re-trains what it kept.
fn base_stage(
    sh: &Shared<'_>,
    method: Strategy,
    mut st: State,
    rec: &mut StageRecord,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<State> {
    let p = sh.protocol;
    let base_demos = demos_of(sh, &p.plan.stages[0]);
    match method {
        Strategy::Ewc => {
            log("ewc stage 1: Fisher of the base model on the base demos");
            let set = sample_set(p, &st.model, &base_demos, 1)?;
            let ewc = st.ewc.as_mut().expect("ewc state");
            let f = ewc.estimate_fisher(&st.model, &set, p.seed)?;
            ewc.consolidate(&st.model, f)?;
        }
        Strategy::PackNet => {
            let net = st.packnet.as_mut().expect("packnet state");
            rec.prune = Some(net.prune_stage(&st.model, 0)?);
            log(&format!("packnet stage 1: pruned {:?}", rec.prune));
            let (model, tr) = packnet_retrain(p, net, st.model, 0, &base_demos, 1, log)?;
            st.model = model;
            rec.train = tr;
            rec.has_model = true;
        }
        _ => {}
    }
    Ok(st)
}

/// PackNet's short re-training of the entries `owner` just kept (none with `packnet_retrain` = 0).
fn packnet_retrain(
    p: &Protocol,
    net: &PackNet,
    model: CandleWam,
    owner: u8,
    demos: &[&Episode],
    stage: usize,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<(CandleWam, Option<TrainRecord>)> {
    if p.packnet_retrain == 0 {
        return Ok((model, None));
    }
    let set = sample_set(p, &model, demos, stage)?;
    let hook = net.retrain_hook(&model, owner)?;
    let mut trainer = Trainer::new(model, train_config(p, p.packnet_retrain, p.lr))?;
    trainer.set_hook(Box::new(hook));
    let tr = train(p, &mut trainer, &set, p.packnet_retrain, stage, log)?;
    Ok((trainer.into_model(), Some(tr)))
}

/// A continual stage: replay, fine-tuning, the strategy's end-of-stage step.
fn continual_stage(
    sh: &Shared<'_>,
    method: Strategy,
    mut st: State,
    rec: &mut StageRecord,
    dir: &Path,
    r: &mut Renderer,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<State> {
    let p = sh.protocol;
    let previous = p.plan.previous(stage_index(rec));
    let new_demos = demos_of(sh, &rec.introduced);
    anyhow::ensure!(!new_demos.is_empty(), "no demonstration of tasks {:?}", rec.introduced);
    // Replay.
    let replay_started = Instant::now();
    let mut replay: Vec<Episode> = Vec::new();
    let mut successes = 0;
    match method {
        Strategy::Er => {
            replay = select_real_replay(sh.demos, &previous, p.replays).into_iter().cloned().collect();
            successes = replay.iter().filter(|e| e.meta.success).count();
        }
        Strategy::Rar => {
            log(&format!(
                "rar stage {}: rolling out the policy on {} previous tasks",
                rec.stage,
                previous.len()
            ));
            let mut cfg = eval_config(p, previous.clone(), rec.stage);
            cfg.split = Split::Train;
            cfg.trials = p.replays;
            cfg.record = true;
            let mut eps = Vec::new();
            evaluate_blocking(&st.model, r, &cfg, &mut |prog| {
                if let Some(ep) = prog.rollout {
                    eps.push(ep);
                }
                Ok(())
            })?;
            successes = eps.iter().filter(|e| e.meta.success).count();
            replay = eps;
        }
        Strategy::Regen | Strategy::RegenDagger => {
            let (seeds, policy) = if method == Strategy::Regen {
                let seeds = new_demos.iter().map(|e| Seed::from_episode(e)).collect::<Result<Vec<_>, _>>()?;
                (seeds, SeedPolicy::Shared)
            } else {
                let mut seeds = Vec::new();
                let indices: Vec<usize> = (0..p.replays).collect();
                for &t in &previous {
                    seeds.extend(dagger_seeds_blocking(p.suite, t, &indices, r)?);
                }
                (seeds, SeedPolicy::OwnTask)
            };
            let chains = plan_chains(p.suite, &previous, p.replays, &seeds, policy)?;
            log(&format!("{method} stage {}: generating {} pseudo-trajectories", rec.stage, chains.len()));
            let mut gen_cfg = p.generate;
            gen_cfg.predict.seed = p.seed.wrapping_add(rec.stage as u64);
            let trajs = generate(&st.model, &gen_cfg, &seeds, &chains, &mut |_| {})?;
            successes = trajs.iter().filter(|t| t.stopped_by_value).count();
            log(&format!("{method} stage {}: grounding", rec.stage));
            let grounded = ground_blocking(p.suite, &trajs, r, &mut |_, _| {})?;
            rec.xy = xy_paths(sh, &trajs);
            rec.grounded = Some(grounded);
            replay = trajs.iter().map(|t| t.to_episode(p.suite, rec.stage as u32)).collect();
        }
        _ => {}
    }
    if !replay.is_empty() {
        let rdir = dir.join("replay");
        std::fs::create_dir_all(&rdir)?;
        for (i, ep) in replay.iter().enumerate() {
            let name = format!("task{}_{i:03}.mcap", ep.meta.task);
            write_atomic(&rdir.join(name), &episode_to_bytes(ep)?)?;
        }
        let steps: usize = replay.iter().map(|e| e.steps.len()).sum();
        rec.replay = Some(ReplayRecord {
            episodes: replay.len(),
            steps,
            mean_len: steps as f64 / replay.len() as f64,
            successes,
            seconds: replay_started.elapsed().as_secs_f64(),
        });
    }
    // Fine-tuning on the new task's demos plus the replay.
    let mut data: Vec<&Episode> = new_demos.clone();
    data.extend(replay.iter().filter(|e| !e.steps.is_empty()));
    let set = sample_set(p, &st.model, &data, rec.stage)?;
    let stage_u8 = stage_index(rec) as u8;
    let model = st.model;
    let mut trainer = match method {
        Strategy::SeqLora => {
            let mut model = model;
            let mut lora = p.lora;
            lora.seed = p.seed.wrapping_add(rec.stage as u64);
            let vars = model.attach_lora(&lora)?;
            Trainer::with_vars(model, train_config(p, p.iters, p.lora_lr), vars)?
        }
        _ => Trainer::new(model, train_config(p, p.iters, p.lr))?,
    };
    let hook: Option<Box<dyn TrainHook>> = match method {
        Strategy::Ewc => Some(Box::new(st.ewc.as_ref().expect("ewc").hook(trainer.model())?)),
        Strategy::PackNet => {
            Some(Box::new(st.packnet.as_ref().expect("packnet").hook(trainer.model(), stage_u8)?))
        }
        _ => None,
    };
    if let Some(h) = hook {
        trainer.set_hook(h);
    }
    log(&format!(
        "{method} stage {}: fine-tuning on {} samples ({} replay episodes)",
        rec.stage,
        set.len(),
        replay.len()
    ));
    let mut tr = train(p, &mut trainer, &set, p.iters, rec.stage, log)?;
    tr.new_task_episodes = new_demos.len();
    tr.replay_episodes = replay.len();
    rec.train = Some(tr);
    st.model = trainer.into_model();
    // End of stage.
    match method {
        Strategy::SeqLora => {
            st.model.merge_lora()?;
        }
        Strategy::Ewc => {
            let own = sample_set(p, &st.model, &new_demos, rec.stage)?;
            let ewc = st.ewc.as_mut().expect("ewc");
            let f = ewc.estimate_fisher(&st.model, &own, p.seed.wrapping_add(rec.stage as u64))?;
            ewc.consolidate(&st.model, f)?;
        }
        Strategy::PackNet => {
            let net = st.packnet.as_mut().expect("packnet");
            rec.prune = Some(net.prune_stage(&st.model, stage_u8)?);
            st.model = packnet_retrain(p, net, st.model, stage_u8, &new_demos, rec.stage, log)?.0;
        }
        _ => {}
    }
    rec.has_model = true;
    Ok(st)
}

/// 0-based index of a record's stage.
fn stage_index(rec: &StageRecord) -> usize {
    rec.stage - 1
}

/// Probe frames for the drift analysis: every 10th frame of the first 2 demos of each base task.
struct ProbeSet {
    tasks: Vec<(usize, String, Vec<regen_core::data::Observation>)>,
}

fn drift_probes(sh: &Shared<'_>) -> ProbeSet {
    let p = sh.protocol;
    let mut tasks = Vec::new();
    for &t in &p.plan.stages[0] {
        let eps: Vec<&Episode> = sh.demos.iter().filter(|e| e.meta.task == t).take(2).collect();
        let Some(first) = eps.first() else { continue };
        let obs = eps.iter().flat_map(|e| e.steps.iter().step_by(10).map(|s| s.obs.clone())).collect();
        tasks.push((t, first.meta.instruction.clone(), obs));
    }
    ProbeSet { tasks }
}

fn probes_ref(p: &ProbeSet) -> Vec<Probe<'_>> {
    p.tasks.iter().map(|(t, i, o)| Probe { task: *t, instruction: i, obs: o.clone() }).collect()
}

/// The first pseudo-trajectory of the first previous task against that task's first demonstration.
fn xy_paths(sh: &Shared<'_>, trajs: &[PseudoTrajectory]) -> Option<XyPaths> {
    let tr = trajs.first()?;
    let demo = sh.demos.iter().find(|e| e.meta.task == tr.task)?;
    let xy = |p: &[f32; 9]| (f64::from(p[0]), f64::from(p[1]));
    Some(XyPaths {
        task: tr.task,
        imagined: tr.steps.iter().map(|s| xy(&s.obs.proprio)).collect(),
        demonstrated: demo.steps.iter().map(|s| xy(&s.obs.proprio)).collect(),
    })
}
