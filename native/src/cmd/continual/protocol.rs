//! What defines a continual-learning run (`plan.json`): the presets and their overrides.

use std::path::PathBuf;

use regen_core::continual::{ContinualConfig, StagePlan, Strategy};
use regen_core::regen::GenerateConfig;
use regen_core::suites::Suite;
use regen_core::wam::PredictOptions;
use serde::{Deserialize, Serialize};

/// Every setting of a run; a rerun with the same flags resumes it, different flags are refused.
/// `plan.json` keeps the library's [`ContinualConfig`] flattened beside the CLI's own settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// Preset name the settings started from.
    pub preset: String,
    /// Methods, in report order.
    pub methods: Vec<Strategy>,
    /// Stage-1 checkpoint (trained on the base tasks).
    pub base_model: PathBuf,
    /// Image side of the model (and of the demonstrations).
    pub resolution: u32,
    /// Train-split demonstrations per task (the new task's data; ER's pool; EWC's Fisher data).
    pub demos_per_task: usize,
    /// What the stage runner needs: suite, plan, trials, training and strategy settings, seed.
    #[serde(flatten)]
    pub config: ContinualConfig,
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
