//! Argument parsers and validators shared by the subcommands.

use std::str::FromStr;

use regen_core::render::{MAX_RES, MIN_RES};
use regen_core::suites::{Suite, Task, TaskId};

use crate::errors::BadInput;

/// The flags that name a model and where it runs (`regen eval`, `regen generate`).
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// The model: NAME.safetensors, NAME.json, their common stem, or a training run's folder.
    #[arg(long = "model")]
    pub path: std::path::PathBuf,
    /// Suite: object, goal, spatial or kitchen.
    #[arg(long, value_parser = parse_suite)]
    pub suite: Suite,
    /// Compute device of the model: `cpu`, or `cuda[:N]` with a `cuda` build.
    #[arg(long, default_value = "cpu", value_parser = crate::model_io::parse_device)]
    pub device: candle_core::Device,
}

/// `--suite`: one of object, goal, spatial, kitchen.
pub fn parse_suite(s: &str) -> Result<Suite, String> {
    Suite::from_str(s).map_err(|e| e.to_string())
}

/// `--res`: an image side within the renderer's limits.
pub fn parse_res(s: &str) -> Result<u32, String> {
    let res: u32 = s.parse().map_err(|_| format!("`{s}` is not a resolution in pixels"))?;
    if !(MIN_RES..=MAX_RES).contains(&res) {
        return Err(format!("resolution {res} outside {MIN_RES}..={MAX_RES}"));
    }
    Ok(res)
}

/// A non-negative, finite noise scale.
pub fn parse_noise(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a finite noise scale >= 0")),
    }
}

/// `--perturb-hold`: 1 ..= 1000 steps.
pub fn parse_hold(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(v) if (1..=1000).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a hold length (1 to 1000 steps)")),
    }
}

/// `--exec-horizon`: 1 ..= the chunk length.
pub fn parse_horizon(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(v) if (1..=regen_core::wam::CHUNK).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not an execution horizon (1 to {} actions)", regen_core::wam::CHUNK)),
    }
}

/// A positive count.
pub fn parse_positive(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive integer")),
    }
}

/// `--episodes`: 1..=50, the number of fixed train init states per task.
pub fn parse_episodes(s: &str) -> Result<usize, String> {
    let max = regen_core::suites::TRAIN_INITS;
    match s.parse::<usize>() {
        Ok(v) if (1..=max).contains(&v) => Ok(v),
        Ok(v) => {
            Err(format!("{v} episodes requested, but each task has {max} train init states (1..={max})"))
        }
        Err(_) => Err(format!("`{s}` is not a number of episodes")),
    }
}

/// `--tasks`: `all`, a range `0-9`, a list `0,3,5`, or a mix `0-3,7`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskList {
    /// Every task of the suite.
    All,
    /// These task ids, in order, without duplicates.
    Ids(Vec<usize>),
}

impl FromStr for TaskList {
    type Err = String;
    fn from_str(s: &str) -> Result<TaskList, String> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(TaskList::All);
        }
        let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("`{t}` is not a task id"));
        let mut ids = Vec::new();
        for part in s.split(',') {
            let (a, b) = match part.split_once('-') {
                Some((a, b)) => (num(a)?, num(b)?),
                None => (num(part)?, num(part)?),
            };
            if a > b {
                return Err(format!("empty task range `{part}`"));
            }
            ids.extend((a..=b).filter(|i| !ids.contains(i)).collect::<Vec<_>>());
        }
        Ok(TaskList::Ids(ids))
    }
}

impl TaskList {
    /// `trained` (a model's `trained_tasks`), or every task when the model does not say.
    pub fn trained_or_all(trained: &[usize]) -> TaskList {
        if trained.is_empty() { TaskList::All } else { TaskList::Ids(trained.to_vec()) }
    }

    /// The tasks of `suite`, or a [`BadInput`] naming the first id out of range.
    pub fn resolve(&self, suite: Suite) -> Result<Vec<Task>, BadInput> {
        let ids: Vec<usize> = match self {
            TaskList::All => (0..suite.num_tasks()).collect(),
            TaskList::Ids(ids) => ids.clone(),
        };
        ids.into_iter().map(|i| suite.task(TaskId(i)).map_err(|e| BadInput(e.to_string()))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_lists() {
        assert_eq!("all".parse(), Ok(TaskList::All));
        assert_eq!("0-3,2,7".parse(), Ok(TaskList::Ids(vec![0, 1, 2, 3, 7])));
        assert_eq!("5".parse(), Ok(TaskList::Ids(vec![5])));
        assert!("3-1".parse::<TaskList>().is_err());
        assert!("x".parse::<TaskList>().is_err());
        assert!(TaskList::Ids(vec![10]).resolve(Suite::Goal).is_err());
        assert_eq!(TaskList::All.resolve(Suite::Goal).map(|t| t.len()).ok(), Some(10));
    }

    #[test]
    fn resolutions() {
        assert_eq!(parse_res("64"), Ok(64));
        assert!(parse_res("8").is_err());
        assert!(parse_res("513").is_err());
        assert!(parse_noise("-1").is_err());
        assert!(parse_positive("0").is_err());
        assert_eq!(parse_episodes("50"), Ok(50));
        assert!(parse_episodes("51").is_err());
    }
}
