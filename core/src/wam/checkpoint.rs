//! Checkpoints of [`CandleWam`]: safetensors bytes plus a JSON config (`docs/architecture.md` §6).
//!
//! * safetensors: the transformer's tensors under `dit.`, the frozen tokenizer's under `tokenizer.`,
//!   and `__metadata__` `{"format": "regen-wam/candle-flow-dit"}` (one key, so the bytes are
//!   deterministic: safetensors writes its metadata map in hash order);
//! * JSON ([`CheckpointConfig`]): the same tags, a version, the [`WamConfig`] (which holds the tokenizer
//!   and text-encoder configs) and the [`NormStats`].
//!
//! Both load from bytes (the browser fetches them). A file of another model (a wrong tag, a missing,
//! unexpected or mis-shaped tensor) or a truncated file gives a one-line [`Error::Model`], never a
//! panic.

use std::collections::{BTreeMap, HashMap};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use super::config::WamConfig;
use super::model::CandleWam;
use super::ops::seeded_var_builder;
use super::tokenizer::ImageTokenizer;
use crate::data::NormStats;
use crate::error::{Error, Result};

/// Format tag of WAM checkpoints.
pub const FORMAT: &str = "regen-wam";
/// Model tag of [`CandleWam`] checkpoints.
pub const MODEL: &str = "candle-flow-dit";
/// Version of the checkpoint layout.
pub const VERSION: u32 = 1;

/// The JSON half of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`MODEL`] for this model.
    pub model: String,
    /// Layout version ([`VERSION`]).
    pub version: u32,
    /// Hyper-parameters, including the tokenizer and text-encoder configs.
    pub wam: WamConfig,
    /// Normalisation statistics of actions and proprio.
    pub stats: NormStats,
}

fn bad(msg: impl std::fmt::Display) -> Error {
    // Candle errors may carry a multi-line backtrace; keep the first line.
    let text = msg.to_string();
    Error::Model(format!("bad WAM checkpoint: {}", text.lines().next().unwrap_or("")))
}

fn check_tags(format: Option<&str>, model: Option<&str>, what: &str) -> Result<()> {
    if format != Some(FORMAT) {
        return Err(bad(format!("{what} is not a `{FORMAT}` checkpoint (format tag {format:?})")));
    }
    if model != Some(MODEL) {
        return Err(bad(format!("{what} holds model {model:?}, expected `{MODEL}`")));
    }
    Ok(())
}

impl CandleWam {
    /// The JSON half of the checkpoint.
    pub fn checkpoint_config(&self) -> CheckpointConfig {
        CheckpointConfig {
            format: FORMAT.into(),
            model: MODEL.into(),
            version: VERSION,
            wam: self.config().clone(),
            stats: self.stats().clone(),
        }
    }

    /// The JSON config of the checkpoint (pretty).
    pub fn config_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(&self.checkpoint_config())?)
    }

    /// The safetensors half of the checkpoint.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut tensors: BTreeMap<String, Tensor> = BTreeMap::new();
        {
            let data =
                self.varmap().data().lock().map_err(|_| Error::Model("variable map lock poisoned".into()))?;
            for (name, var) in data.iter() {
                tensors.insert(format!("dit.{name}"), var.as_tensor().to_device(&Device::Cpu)?);
            }
        }
        for (name, t) in self.tokenizer_tensors() {
            tensors.insert(format!("tokenizer.{name}"), t.to_device(&Device::Cpu)?);
        }
        let meta = HashMap::from([("format".to_string(), format!("{FORMAT}/{MODEL}"))]);
        safetensors::serialize(tensors.iter(), Some(meta))
            .map_err(|e| Error::Model(format!("cannot write checkpoint: {e}")))
    }

    /// Loads a checkpoint on the CPU (see [`Self::from_bytes_on`]).
    pub fn from_bytes(safetensors: &[u8], config_json: &str) -> Result<CandleWam> {
        CandleWam::from_bytes_on(safetensors, config_json, &Device::Cpu)
    }

    /// Loads a checkpoint written by [`Self::to_bytes`] and [`Self::config_json`] onto `device`.
    pub fn from_bytes_on(safetensors: &[u8], config_json: &str, device: &Device) -> Result<CandleWam> {
        let value: serde_json::Value =
            serde_json::from_str(config_json).map_err(|e| bad(format!("config JSON: {e}")))?;
        let tag = |k: &str| value.get(k).and_then(serde_json::Value::as_str);
        check_tags(tag("format"), tag("model"), "the config")?;
        let cfg: CheckpointConfig =
            serde_json::from_value(value).map_err(|e| bad(format!("config JSON: {e}")))?;
        if cfg.version != VERSION {
            return Err(bad(format!("version {} is not supported (expected {VERSION})", cfg.version)));
        }
        cfg.wam.validate().map_err(bad)?;
        cfg.stats.validate().map_err(bad)?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(safetensors)
            .map_err(|e| bad(format!("not a valid safetensors file (truncated or corrupt?): {e:?}")))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let tags = meta.get("format").map(|f| f.split_once('/').unwrap_or((f.as_str(), "")));
        check_tags(tags.map(|t| t.0), tags.map(|t| t.1), "the safetensors file")?;
        let all = candle_core::safetensors::load_buffer(safetensors, &Device::Cpu).map_err(bad)?;
        let (mut dit, mut tok) = (HashMap::new(), HashMap::new());
        for (name, t) in all {
            if let Some(rest) = name.strip_prefix("dit.") {
                dit.insert(rest.to_string(), t);
            } else if let Some(rest) = name.strip_prefix("tokenizer.") {
                tok.insert(rest.to_string(), t);
            } else {
                return Err(bad(format!("unexpected tensor `{name}`")));
            }
        }
        check_tokenizer_names(&cfg.wam, &tok)?;
        let model = CandleWam::from_parts(cfg.wam, tok, cfg.stats, Some(&dit), device).map_err(bad)?;
        let expected = model.varmap().data().lock().map_err(|_| bad("variable map lock poisoned"))?.len();
        if dit.len() != expected {
            let data = model.varmap().data().lock().map_err(|_| bad("variable map lock poisoned"))?;
            let mut extra: Vec<&String> = dit.keys().filter(|k| !data.contains_key(*k)).collect();
            extra.sort();
            return Err(bad(format!(
                "unexpected tensor `dit.{}`",
                extra.first().map_or("?", |s| s.as_str())
            )));
        }
        Ok(model)
    }
}

/// Reads a trained tokenizer's weights (a safetensors file of its variables, as `VarMap::save` or
/// [`tokenizer_to_bytes`] write them) and checks them against `cfg.tokenizer`.
pub fn tokenizer_from_bytes(bytes: &[u8], cfg: &WamConfig) -> Result<HashMap<String, Tensor>> {
    let tok = candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| {
        Error::Model(format!("bad tokenizer file: {}", e.to_string().lines().next().unwrap_or("")))
    })?;
    check_tokenizer_names(cfg, &tok)?;
    Ok(tok)
}

/// A tokenizer's variables as safetensors bytes (sorted names, deterministic).
pub fn tokenizer_to_bytes(vars: &VarMap) -> Result<Vec<u8>> {
    let data = vars.data().lock().map_err(|_| Error::Model("variable map lock poisoned".into()))?;
    let tensors: BTreeMap<String, Tensor> = data
        .iter()
        .map(|(k, v)| Ok((k.clone(), v.as_tensor().to_device(&Device::Cpu)?)))
        .collect::<Result<_>>()?;
    safetensors::serialize(tensors.iter(), None)
        .map_err(|e| Error::Model(format!("cannot write tokenizer: {e}")))
}

/// The tokenizer tensors must be exactly those its config builds (names and shapes).
fn check_tokenizer_names(cfg: &WamConfig, tok: &HashMap<String, Tensor>) -> Result<()> {
    let reference = VarMap::new();
    ImageTokenizer::new(cfg.tokenizer.clone(), seeded_var_builder(&reference, 0, DType::F32, &Device::Cpu))
        .map_err(bad)?;
    let data = reference.data().lock().map_err(|_| bad("variable map lock poisoned"))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let t = tok.get(name).ok_or_else(|| bad(format!("missing tensor `tokenizer.{name}`")))?;
        let want = data[name].dims();
        if t.dims() != want {
            return Err(bad(format!(
                "tensor `tokenizer.{name}` has shape {:?}, the config needs {want:?}",
                t.dims()
            )));
        }
    }
    if let Some(extra) = tok.keys().filter(|k| !data.contains_key(*k)).min() {
        return Err(bad(format!("unexpected tensor `tokenizer.{extra}`")));
    }
    Ok(())
}
