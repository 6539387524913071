//! What defines a continual-learning run (`plan.json`): the presets and their overrides.

use std::path::PathBuf;

use regen_core::continual::{ContinualConfig, EwcConfig, StagePlan, Strategy};
use regen_core::regen::GenerateConfig;
use regen_core::suites::Suite;
use regen_core::wam::{LoraConfig, PredictOptions};
use serde::{Deserialize, Serialize};

/// Every setting of a run; a rerun with the same flags resumes it, different flags are refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// Suite.
    pub suite: Suite,
    /// Preset name the settings started from.
    pub preset: String,
    /// Methods, in report order.
    pub methods: Vec<Strategy>,
    /// Stage-1 checkpoint (trained on the base tasks).
    pub base_model: PathBuf,
    /// Image side of the model (and of the demonstrations).
    pub resolution: u32,
    /// Tasks per stage.
    pub plan: StagePlan,
    /// Train-split demonstrations per task (the new task's data; ER's pool; EWC's Fisher data).
    pub demos_per_task: usize,
    /// Test-split trials per task after every stage.
    pub trials: usize,
    /// Environments per evaluation model call.
    pub eval_batch: usize,
    /// Step budget per evaluation trial (`None` = the suite's).
    pub step_budget: Option<u32>,
    /// Actions of each predicted chunk executed before re-planning in the evaluations (a plan
    /// written before this setting existed ran whole chunks, and reads back so).
    #[serde(default = "whole_chunk")]
    pub exec_horizon: usize,
    /// Fine-tuning steps per stage.
    pub iters: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Peak learning rate of full fine-tuning.
    pub lr: f64,
    /// Peak learning rate of the LoRA adapters.
    pub lora_lr: f64,
    /// Augmented copies per frame.
    pub aug_copies: usize,
    /// Replays per previous task (ReGen's N; ER and RAR use the same count).
    pub replays: usize,
    /// Generation settings of ReGen and ReGen-dagger.
    pub generate: GenerateConfig,
    /// Online EWC.
    pub ewc: EwcConfig,
    /// LoRA adapters.
    pub lora: LoraConfig,
    /// PackNet prune fraction after every stage.
    pub packnet_prune: f64,
    /// PackNet re-training steps after each pruning.
    pub packnet_retrain: usize,
    /// Base seed (data order, flow noise, evaluation, generation).
    pub seed: u64,
}

impl Protocol {
    /// The settings the library's stage runner needs.
    pub fn config(&self) -> ContinualConfig {
        ContinualConfig {
            suite: self.suite,
            plan: self.plan.clone(),
            trials: self.trials,
            eval_batch: self.eval_batch,
            step_budget: self.step_budget,
            exec_horizon: self.exec_horizon,
            iters: self.iters,
            batch: self.batch,
            lr: self.lr,
            lora_lr: self.lora_lr,
            aug_copies: self.aug_copies,
            replays: self.replays,
            generate: self.generate,
            ewc: self.ewc,
            lora: self.lora,
            packnet_prune: self.packnet_prune,
            packnet_retrain: self.packnet_retrain,
            seed: self.seed,
        }
    }
}

fn whole_chunk() -> usize {
    regen_core::wam::CHUNK
}

/// Settings a preset fixes.
pub struct Preset {
    pub stages: usize,
    pub demos_per_task: usize,
    pub trials: usize,
    pub iters: usize,
    pub batch: usize,
    pub replays: usize,
    pub t_max: usize,
    pub fisher_samples: usize,
    pub packnet_retrain: usize,
    pub aug_copies: usize,
}

/// `quick`: a few minutes per method on 2 CPU cores; `paper`: the paper's protocol as far as this
/// machine allows (see the results document for what differs).
pub fn preset(name: &str, suite: Suite) -> Option<Preset> {
    let all = StagePlan::paper(suite).len();
    match name {
        "quick" => Some(Preset {
            stages: all.min(3),
            demos_per_task: 10,
            trials: 4,
            iters: 24,
            batch: 16,
            replays: 2,
            t_max: 64,
            fisher_samples: 16,
            packnet_retrain: 8,
            aug_copies: 0,
        }),
        "paper" => Some(Preset {
            stages: all,
            demos_per_task: 50,
            trials: 50,
            iters: 400,
            batch: 32,
            replays: 10,
            t_max: 200,
            fisher_samples: 64,
            packnet_retrain: 50,
            aug_copies: 2,
        }),
        _ => None,
    }
}

/// Defaults of the remaining settings.
pub fn generate_config(t_max: usize, replays: usize, seed: u64) -> GenerateConfig {
    GenerateConfig {
        t_max,
        replays,
        predict: PredictOptions { seed, ..PredictOptions::default() },
        ..GenerateConfig::default()
    }
}
