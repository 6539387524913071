//! Per-method analyses of a stage, by name: every strategy files its own (the generative methods
//! [`GROUNDED`] and [`XY`], PackNet [`PRUNE`]) and the run adds the ones every method gets
//! ([`DRIFT`]), so the stage runner and its report never name a method's figures.

use std::collections::BTreeMap;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The re-execution of the generated replay ([`crate::regen::GroundedReport`]).
pub const GROUNDED: &str = "grounded";
/// Which generated replays the kinematic screen kept ([`crate::regen::Consistency`]).
pub const CONSISTENCY: &str = "consistency";
/// PackNet's pruning of the stage ([`super::PruneCheck`]).
pub const PRUNE: &str = "prune";
/// Imagined vs demonstrated end-effector paths ([`XyPaths`]).
pub const XY: &str = "xy";
/// Mean L2 distance of the base tasks' action-feature centroids from the base model's (`f64`,
/// [`super::action_drift`]).
pub const DRIFT: &str = "drift";

/// Named analyses, each any serialisable value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Analyses(BTreeMap<String, serde_json::Value>);

impl Analyses {
    /// No analysis.
    pub fn new() -> Analyses {
        Analyses::default()
    }

    /// Files `value` under `name` (replacing an earlier one).
    pub fn insert<T: Serialize>(&mut self, name: &str, value: &T) -> Result<()> {
        self.0.insert(name.to_string(), serde_json::to_value(value)?);
        Ok(())
    }

    /// The analysis `name`, read back as a `T`; `None` when there is none.
    pub fn get<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>> {
        match self.0.get(name) {
            None => Ok(None),
            Some(v) => serde_json::from_value(v.clone())
                .map(Some)
                .map_err(|e| Error::InvalidArgument(format!("analysis `{name}`: {e}"))),
        }
    }

    /// [`Self::get`], `None` also when it does not read as a `T` (reports of older runs).
    pub fn find<T: DeserializeOwned>(&self, name: &str) -> Option<T> {
        self.get(name).ok().flatten()
    }

    /// Adds every analysis of `other`.
    pub fn extend(&mut self, other: Analyses) {
        self.0.extend(other.0);
    }

    /// The names filed.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.keys().map(String::as_str)
    }

    /// Whether nothing is filed.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// An (x, y) end-effector path in metres.
pub type Path2 = Vec<(f64, f64)>;

/// Imagined vs demonstrated end-effector paths of one previous task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct XyPaths {
    /// The previous task.
    pub task: usize,
    /// The first pseudo-trajectory of the task, as its proprio says.
    pub imagined: Path2,
    /// The task's first demonstration.
    pub demonstrated: Path2,
}
