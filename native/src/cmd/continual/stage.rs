//! One method's stages on the library's stage runner ([`regen_core::continual::run_stage`]), each
//! stage in its own folder and finished by `done.json` (written last, atomically).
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
    ContinualConfig, ContinualStrategy, Probe, PruneReport, ReplayRecord, StageContext, Strategy,
    TrainRecord, action_drift, evaluate_stage, run_stage, task_centroids,
};
use regen_core::data::{Episode, episode_to_bytes};
use regen_core::eval::EvalReport;
use regen_core::regen::{GroundedReport, PseudoTrajectory};
use regen_core::render::Renderer;
use regen_core::wam::CandleWam;
use serde::{Deserialize, Serialize};

use super::protocol::Protocol;
use crate::model_io::{load_model, save_model, write_atomic};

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

/// The model and the strategy's state between stages.
type State = (CandleWam, Box<dyn ContinualStrategy>);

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
    let config = &p.config;
    let mut records: Vec<StageRecord> = Vec::new();
    let mut state: Option<State> = None;
    let mut renderer: Option<Renderer> = None;
    let probes = drift_probes(sh);
    let mut base_centroids = None;
    for stage in 1..=p.config.plan.len() {
        if let Some(r) = read_record(sh.out, method, stage)? {
            log(&format!("{method} stage {stage}: done before"));
            records.push(r);
            state = None; // reloaded from disk when needed
            continue;
        }
        let started = Instant::now();
        let (model, mut strategy) = match state.take() {
            Some(s) => s,
            None => load_state(sh, config, method, &records)?,
        };
        if base_centroids.is_none() {
            let base = load_model(&p.base_model)?;
            base_centroids = Some(task_centroids(&base, &probes_ref(&probes), p.config.seed)?);
        }
        if renderer.is_none() {
            renderer =
                Some(pollster::block_on(Renderer::new(p.resolution)).context("cannot start the renderer")?);
        }
        let dir = stage_dir(sh.out, method, stage);
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mut ctx = StageContext {
            config,
            stage,
            demos: sh.demos,
            renderer: renderer.as_mut().expect("started above"),
            log: &mut *log,
        };
        let out = run_stage(strategy.as_mut(), model, &mut ctx)?;
        if !out.replay_episodes.is_empty() {
            let rdir = dir.join("replay");
            std::fs::create_dir_all(&rdir)?;
            for (i, ep) in out.replay_episodes.iter().enumerate() {
                let name = format!("task{}_{i:03}.mcap", ep.meta.task);
                write_atomic(&rdir.join(name), &episode_to_bytes(ep)?)?;
            }
        }
        let model = out.model;
        let mut rec = StageRecord {
            method,
            stage,
            introduced: p.config.plan.stages[stage - 1].clone(),
            rates: BTreeMap::new(),
            eval: Vec::new(),
            train: out.train,
            replay: out.replay,
            grounded: out.grounded,
            drift: None,
            prune: out.prune,
            xy: xy_paths(sh, &out.trajectories),
            has_model: out.model_changed,
            seconds: 0.0,
        };
        if rec.has_model {
            save_model(&model, &dir, "model")?;
        }
        if let Some(t) = strategy.state_tensors()? {
            save_tensors(&dir.join("strategy.safetensors"), t)?;
        }
        // Evaluation on every task seen so far (stage 1 of a method that leaves the base model as
        // it is shares the base model's evaluation).
        if stage == 1 && !rec.has_model {
            rec.eval = vec![sh.base_eval.clone()];
        } else {
            (ctx.log)(&format!("{method} stage {stage}: evaluating"));
            rec.eval = evaluate_stage(strategy.as_ref(), &model, &mut ctx)?;
        }
        for e in &rec.eval {
            for t in &e.tasks {
                rec.rates.insert(t.task, t.success_rate);
            }
        }
        let masked = strategy.model_for_stage(&model, 1)?;
        let centroids =
            task_centroids(masked.as_ref().unwrap_or(&model), &probes_ref(&probes), p.config.seed)?;
        rec.drift = Some(action_drift(base_centroids.as_ref().expect("computed above"), &centroids)?);
        rec.seconds = started.elapsed().as_secs_f64();
        write_atomic(&dir.join("done.json"), serde_json::to_string_pretty(&rec)?.as_bytes())?;
        log(&format!(
            "{method} stage {stage}: done in {:.0}s, rates {:?}",
            rec.seconds,
            rec.rates.values().map(|r| (r * 100.0).round() as i64).collect::<Vec<_>>()
        ));
        records.push(rec);
        state = Some((model, strategy));
    }
    Ok(records)
}

/// Restores the state at the end of the last finished stage (the base model before stage 1).
fn load_state(
    sh: &Shared<'_>,
    config: &ContinualConfig,
    method: Strategy,
    records: &[StageRecord],
) -> anyhow::Result<State> {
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
    let strategy = method.plugin(config, &model, tensors)?;
    Ok((model, strategy))
}

/// Probe frames for the drift analysis: every 10th frame of the first 2 demos of each base task.
struct ProbeSet {
    tasks: Vec<(usize, String, Vec<regen_core::data::Observation>)>,
}

fn drift_probes(sh: &Shared<'_>) -> ProbeSet {
    let p = sh.protocol;
    let mut tasks = Vec::new();
    for &t in &p.config.plan.stages[0] {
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
