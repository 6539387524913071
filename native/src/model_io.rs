//! Where models and datasets live on disk.
//!
//! A *model* is a pair of files: `NAME.safetensors` (weights) and `NAME.json` (its
//! [`regen_core::wam::CheckpointConfig`]). `--model` accepts either file of the pair, their common
//! stem, or a directory holding `model.safetensors` + `model.json` (a training run's folder): see
//! [`regen_core::wam::load`].
//! A *dataset* is a folder of episode MCAP files (searched recursively), as `regen sim demos` writes.

use std::path::{Path, PathBuf};

use anyhow::Context;
use candle_core::Device;
use regen_core::data::{Episode, read_episode};
use regen_core::wam::{CandleWam, CheckpointConfig};

use crate::errors::BadInput;
pub use crate::files::write_atomic;

/// A core loading error as a one-line [`BadInput`] that says a *model* file is at fault.
fn bad_model_file(e: regen_core::Error) -> anyhow::Error {
    match e {
        regen_core::Error::File { path, source } => {
            BadInput(format!("cannot read model file {}: {source}", path.display())).into()
        }
        e => BadInput(e.to_string()).into(),
    }
}

/// The compute device `cpu` or `cuda` (`cuda[:N]`; needs a build with the `cuda` feature).
pub fn parse_device(s: &str) -> Result<Device, String> {
    match s {
        "cpu" => Ok(Device::Cpu),
        _ => {
            let ordinal = match s.strip_prefix("cuda") {
                Some("") => 0,
                Some(rest) => {
                    rest.strip_prefix(':').and_then(|n| n.parse().ok()).ok_or("bad CUDA ordinal")?
                }
                None => return Err(format!("unknown device `{s}` (cpu or cuda[:N])")),
            };
            Device::new_cuda(ordinal)
                .map_err(|e| format!("{s}: {}", e.to_string().lines().next().unwrap_or("unavailable")))
        }
    }
}

/// Loads the model `arg` names (see the module docs) on the CPU; a missing or foreign file is a
/// [`BadInput`].
pub fn load_model(arg: &Path) -> anyhow::Result<CandleWam> {
    load_model_on(arg, &Device::Cpu)
}

/// The JSON half of the model `arg` names (no weights are read): a missing or foreign file is a
/// [`BadInput`].
pub fn load_config(arg: &Path) -> anyhow::Result<CheckpointConfig> {
    regen_core::wam::load_config(arg).map_err(bad_model_file)
}

/// [`load_model`] onto `device`.
pub fn load_model_on(arg: &Path, device: &Device) -> anyhow::Result<CandleWam> {
    CandleWam::load_on(arg, device).map_err(bad_model_file)
}

/// Writes `model` as `dir/<stem>.safetensors` + `dir/<stem>.json`, each atomically.
pub fn save_model(model: &CandleWam, dir: &Path, stem: &str) -> anyhow::Result<()> {
    write_atomic(&dir.join(format!("{stem}.safetensors")), &model.to_bytes()?)?;
    write_atomic(&dir.join(format!("{stem}.json")), model.config_json()?.as_bytes())
}

/// Every `.mcap` file under `dir` (recursively), sorted by path.
pub fn mcap_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Err(BadInput(format!("data folder {} does not exist", dir.display())).into());
    }
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).with_context(|| format!("cannot list {}", d.display()))? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "mcap") {
                out.push(path);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The successful episodes under `dir` of `suite` whose task is in `tasks`, sorted by path. A file
/// that does not read back is a [`BadInput`] naming it.
pub fn load_episodes(dir: &Path, suite: &str, tasks: &[usize]) -> anyhow::Result<Vec<Episode>> {
    load_where(dir, suite, tasks, true)
}

/// The *failed* episodes of `suite`'s `tasks` under `dir` (searched recursively), in path order.
pub fn load_failures(dir: &Path, suite: &str, tasks: &[usize]) -> anyhow::Result<Vec<Episode>> {
    load_where(dir, suite, tasks, false)
}

fn load_where(dir: &Path, suite: &str, tasks: &[usize], success: bool) -> anyhow::Result<Vec<Episode>> {
    let mut out = Vec::new();
    for path in mcap_files(dir)? {
        let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let ep = read_episode(&bytes).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
        if ep.meta.suite == suite && tasks.contains(&ep.meta.task) && ep.meta.success == success {
            out.push(ep);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse() {
        assert!(matches!(parse_device("cpu"), Ok(Device::Cpu)));
        assert!(parse_device("tpu").unwrap_err().contains("unknown device"));
        // Without the `cuda` feature (or a GPU) asking for CUDA is a clear error, not a panic.
        if !candle_core::utils::cuda_is_available() {
            assert!(parse_device("cuda").is_err());
        }
    }

    #[test]
    fn missing_data_and_models_are_bad_input() {
        let e = load_episodes(Path::new("/nonexistent/regen"), "goal", &[0]).unwrap_err();
        assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
        let e = load_model(Path::new("/nonexistent/regen/model")).unwrap_err();
        assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
        assert!(e.to_string().contains("cannot read model file"), "{e}");
    }
}
