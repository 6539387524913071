//! Which tasks each continual-learning stage introduces.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::suites::Suite;

/// The stages of a continual-learning run: `stages[k]` = the tasks stage `k + 1` introduces.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagePlan {
    /// The suite.
    pub suite: Suite,
    /// Tasks introduced by each stage, stage 1 (the base tasks) first.
    pub stages: Vec<Vec<usize>>,
}

impl StagePlan {
    /// The paper's protocol: the suite's base tasks (0-5; kitchen: T1), then one task per stage in
    /// task order (6, 7, 8, 9; kitchen: T2, T3).
    pub fn paper(suite: Suite) -> StagePlan {
        let base = suite.num_base_tasks();
        let mut stages = vec![(0..base).collect::<Vec<_>>()];
        stages.extend((base..suite.num_tasks()).map(|t| vec![t]));
        StagePlan { suite, stages }
    }

    /// The paper's plan cut to its first `count` stages (at least the base stage).
    pub fn first_stages(suite: Suite, count: usize) -> Result<StagePlan> {
        let mut plan = StagePlan::paper(suite);
        if count == 0 || count > plan.stages.len() {
            return Err(Error::InvalidArgument(format!(
                "{} has {} stages; asked for {count}",
                suite.name(),
                plan.stages.len()
            )));
        }
        plan.stages.truncate(count);
        Ok(plan)
    }

    /// Number of stages.
    pub fn len(&self) -> usize {
        self.stages.len()
    }

    /// Whether there is no stage (never, for the constructors above).
    pub fn is_empty(&self) -> bool {
        self.stages.is_empty()
    }

    /// Every task seen after stage `stage` (0-based: 0 = the base stage), in order.
    pub fn seen_after(&self, stage: usize) -> Vec<usize> {
        self.stages.iter().take(stage + 1).flatten().copied().collect()
    }

    /// Tasks seen before stage `stage` (the previous tasks a replay covers).
    pub fn previous(&self, stage: usize) -> Vec<usize> {
        self.stages.iter().take(stage).flatten().copied().collect()
    }

    /// The stage (0-based) that introduces `task`.
    pub fn stage_of(&self, task: usize) -> Option<usize> {
        self.stages.iter().position(|s| s.contains(&task))
    }
}
