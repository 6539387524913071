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
use regen_core::continual::analyses::{DRIFT, GROUNDED, PRUNE, XY};
use regen_core::continual::{
    Analyses, ContinualConfig, ContinualStrategy, ProbeSet, PruneCheck, ReplayRecord, StageContext, Strategy,
    TrainRecord, XyPaths, action_drift, evaluate_stage, run_stage,
};
use regen_core::data::{Episode, episode_to_bytes};
use regen_core::eval::EvalReport;
use regen_core::regen::GroundedReport;
use regen_core::render::Renderer;
use regen_core::wam::CandleWam;
use serde::{Deserialize, Serialize};

use super::protocol::Protocol;
use crate::model_io::{load_model_on, save_model, write_atomic};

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
    /// The strategy's analyses (`grounded`, `xy`, `prune`) and the run's (`drift`: mean L2
    /// distance of the base tasks' action-feature centroids from the base model's).
    pub analyses: Analyses,
    /// Whether this stage folder holds its own `model.*`.
    pub has_model: bool,
    pub seconds: f64,
}

impl StageRecord {
    /// The generated replay's grounding.
    pub fn grounded(&self) -> Option<GroundedReport> {
        self.analyses.find(GROUNDED)
    }

    /// The action drift from the base model.
    pub fn drift(&self) -> Option<f64> {
        self.analyses.find(DRIFT)
    }

    /// PackNet's pruning check.
    pub fn prune(&self) -> Option<PruneCheck> {
        self.analyses.find(PRUNE)
    }

    /// Imagined vs demonstrated paths.
    pub fn xy(&self) -> Option<XyPaths> {
        self.analyses.find(XY)
    }
}

/// The shared data of a run.
pub struct Shared<'a> {
    pub protocol: &'a Protocol,
    pub out: &'a Path,
    /// All train-split demonstrations of the suite.
    pub demos: &'a [Episode],
    /// The base model's evaluation on the base tasks.
    pub base_eval: &'a EvalReport,
    /// Where the models run.
    pub device: &'a Device,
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
    let probes = ProbeSet::from_demos(sh.demos, &config.plan.stages[0]);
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
            let base = load_model_on(&p.base_model, sh.device)?;
            base_centroids = Some(probes.centroids(&base, p.config.seed)?);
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
            analyses: out.analyses,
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
        let centroids = probes.centroids(masked.as_ref().unwrap_or(&model), p.config.seed)?;
        let drift = action_drift(base_centroids.as_ref().expect("computed above"), &centroids)?;
        rec.analyses.insert(DRIFT, &drift)?;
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
    let model = load_model_on(&model_dir, sh.device)?;
    let strategy_file =
        records.last().map(|r| stage_dir(sh.out, method, r.stage).join("strategy.safetensors"));
    let tensors = match &strategy_file {
        Some(f) if f.exists() => Some(candle_core::safetensors::load(f, sh.device)?),
        _ => None,
    };
    let strategy = method.plugin(config, &model, tensors)?;
    Ok((model, strategy))
}
