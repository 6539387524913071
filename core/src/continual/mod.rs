//! Continual learning (`docs/architecture.md` §7): the protocol, the stage plan, the strategies and
//! their mechanisms.
//!
//! Stage 1 trains (or loads) the base tasks; each later stage fine-tunes the previous stage's
//! checkpoint on the new task's demonstrations plus the strategy's replay, mixed into every batch
//! at the protocol's ratio. This module holds the protocol ([`ContinualConfig`] and its presets),
//! which tasks each stage introduces ([`StagePlan`]), the strategies
//! ([`Strategy`]), online EWC ([`ewc`]), PackNet's pruning and masks ([`packnet`]), the choice of real
//! replay for ER ([`replay`]) and the action-representation drift analysis ([`drift`]); LoRA lives
//! with the model ([`crate::wam::lora`]) and generative replay in [`crate::regen`]. Orchestration
//! (folders, resumable stages, worker processes, reports) is the `regen continual` command's job;
//! the stage itself, its evaluation and its analyses ([`Analyses`]) are [`run_stage`]'s and the
//! strategies'.
//!
//! ```
//! use regen_core::continual::{StagePlan, Strategy};
//! use regen_core::suites::Suite;
//!
//! let plan = StagePlan::paper(Suite::Object);
//! assert_eq!(plan.stages[0], vec![0, 1, 2, 3, 4, 5]);
//! assert_eq!(plan.seen_after(2), vec![0, 1, 2, 3, 4, 5, 6, 7]);
//! assert_eq!("regen-dagger".parse::<Strategy>().unwrap(), Strategy::RegenDagger);
//! ```

pub mod analyses;
pub mod config;
#[cfg(not(target_arch = "wasm32"))]
pub mod context;
pub mod cost;
pub mod drift;
pub mod ewc;
#[cfg(not(target_arch = "wasm32"))]
pub mod methods;
pub mod packnet;
pub mod plan;
#[cfg(not(target_arch = "wasm32"))]
pub mod plugin;
pub mod replay;
#[cfg(not(target_arch = "wasm32"))]
pub mod runner;
pub mod strategy;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_runner;

pub use analyses::{Analyses, XyPaths};
pub use config::{
    ContinualConfig, FinetuneConfig, PackNetConfig, Preset, Prune, PruneRule, ReplayConfig, ReplayMix,
    StageEvalConfig,
};
#[cfg(not(target_arch = "wasm32"))]
pub use context::{MixedSampler, StageContext, StageData, TrainRecord};
pub use cost::{CostEstimate, UnitCosts, estimate, human_duration};
pub use drift::{Probe, ProbeSet, action_drift, task_centroids};
pub use ewc::{Ewc, EwcConfig};
pub use packnet::{PackNet, PruneCheck, PruneReport};
pub use plan::StagePlan;
#[cfg(not(target_arch = "wasm32"))]
pub use plugin::{BaseOutcome, ContinualStrategy, Replay};
pub use replay::select_real_replay;
#[cfg(not(target_arch = "wasm32"))]
pub use runner::{ReplayRecord, StageOutcome, evaluate_stage, run_stage};
pub use strategy::Strategy;
