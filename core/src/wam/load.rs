//! Loading a model from the file system, as lerobot's `from_pretrained` does (`native` feature).
//!
//! A *model* on disk is a pair of files: `NAME.safetensors` (weights) and `NAME.json` (its
//! [`CheckpointConfig`]). A path names it as either file of the pair, their common stem, or a
//! directory holding `model.safetensors` + `model.json` (a training run's folder).

use std::path::{Path, PathBuf};

use candle_core::Device;

use super::checkpoint::CheckpointConfig;
use super::model::CandleWam;
use crate::error::{Error, Result};

/// File stem of the model inside a training run's folder.
pub const RUN_MODEL: &str = "model";

/// The (weights, config) paths `path` names (see the module docs).
pub fn model_files(path: &Path) -> (PathBuf, PathBuf) {
    let stem = if path.is_dir() {
        path.join(RUN_MODEL)
    } else {
        match path.extension().and_then(|e| e.to_str()) {
            Some("safetensors" | "json") => path.with_extension(""),
            _ => path.to_path_buf(),
        }
    };
    (stem.with_extension("safetensors"), stem.with_extension("json"))
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| Error::File { path: path.to_path_buf(), source })
}

/// The JSON half of the model `path` names (no weights are read).
pub fn load_config(path: &Path) -> Result<CheckpointConfig> {
    let (_, config) = model_files(path);
    let bytes = read(&config)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Load { path: config, source: Box::new(Error::Json(e)) })
}

impl CandleWam {
    /// Loads the model `path` names (see [`model_files`]) on the CPU.
    ///
    /// ```no_run
    /// use regen_core::wam::{CandleWam, Policy};
    /// let model = CandleWam::load("models/object_base".as_ref())?;
    /// assert_eq!(model.resolution(), 64);
    /// # Ok::<(), regen_core::Error>(())
    /// ```
    pub fn load(path: &Path) -> Result<CandleWam> {
        CandleWam::load_on(path, &Device::Cpu)
    }

    /// [`Self::load`] onto `device`. A missing file is an [`Error::File`]; a file of another model
    /// or a corrupt one is an [`Error::Load`] naming the weights file.
    pub fn load_on(path: &Path, device: &Device) -> Result<CandleWam> {
        let (weights, config) = model_files(path);
        let bytes = read(&weights)?;
        let json = read(&config)?;
        let json = String::from_utf8(json).map_err(|e| Error::Load {
            path: config.clone(),
            source: Box::new(Error::InvalidArgument(format!("not UTF-8: {e}"))),
        })?;
        CandleWam::from_bytes_on(&bytes, &json, device)
            .map_err(|e| Error::Load { path: weights, source: Box::new(e) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_paths_resolve_to_the_pair() {
        let expect = (PathBuf::from("m/x.safetensors"), PathBuf::from("m/x.json"));
        assert_eq!(model_files(Path::new("m/x.safetensors")), expect);
        assert_eq!(model_files(Path::new("m/x.json")), expect);
        assert_eq!(model_files(Path::new("m/x")), expect);
        let dir = tempfile::tempdir().unwrap();
        let (w, c) = model_files(dir.path());
        assert_eq!(w, dir.path().join("model.safetensors"));
        assert_eq!(c, dir.path().join("model.json"));
    }

    #[test]
    fn missing_and_foreign_files_are_typed_errors_with_sources() {
        let e = CandleWam::load(Path::new("/nonexistent/regen/model")).unwrap_err();
        assert!(matches!(&e, Error::File { path, .. } if path.ends_with("model.safetensors")), "{e}");
        assert!(std::error::Error::source(&e).is_some());
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("model.safetensors"), b"not safetensors").unwrap();
        std::fs::write(dir.path().join("model.json"), b"{}").unwrap();
        let e = CandleWam::load(dir.path()).unwrap_err();
        assert!(matches!(&e, Error::Load { .. }), "{e}");
        assert!(e.to_string().contains("model.safetensors"), "{e}");
        assert!(load_config(dir.path()).is_err());
    }
}
