//! Writes the page's `index.json` for a models folder: the suites with their instructions and the
//! models found there (`NAME.safetensors` + `NAME.json` pairs whose JSON is a WAM checkpoint config).
//!
//! `cargo run -p regen-web --example index -- models > web/dist/index.json` (`web/build.sh` runs it).
//! A model's suite and trained tasks come from its name, the convention of `models/`:
//! `<suite>_base` was trained on the suite's base tasks, `<suite>_t<k>` on its first `k` tasks.

use std::path::Path;
use std::process::ExitCode;

use regen_core::suites::Suite;
use regen_core::wam::CheckpointConfig;
use serde_json::json;

/// The suite and trained tasks a model's name stands for (see the module docs).
fn trained(name: &str) -> Option<(Suite, Vec<usize>)> {
    let (suite, tag) = name.split_once('_')?;
    let suite: Suite = suite.parse().ok()?;
    let k = match tag {
        "base" => suite.num_base_tasks(),
        t => t.strip_prefix('t')?.parse::<usize>().ok()?.min(suite.num_tasks()),
    };
    Some((suite, (0..k).collect()))
}

fn models(dir: &Path) -> Result<Vec<serde_json::Value>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str()?.strip_suffix(".safetensors").map(str::to_string))
        .collect();
    names.sort();
    let mut out = Vec::new();
    for name in names {
        let config = dir.join(format!("{name}.json"));
        let Ok(text) = std::fs::read_to_string(&config) else { continue };
        let Ok(cfg) = serde_json::from_str::<CheckpointConfig>(&text) else { continue };
        let Some((suite, tasks)) = trained(&name) else { continue };
        let bytes = std::fs::metadata(dir.join(format!("{name}.safetensors"))).map(|m| m.len()).unwrap_or(0);
        out.push(json!({
            "name": name,
            "suite": suite.name(),
            "trained": tasks,
            "res": cfg.wam.tokenizer.res,
            "weights": format!("models/{name}.safetensors"),
            "config": format!("models/{name}.json"),
            "bytes": bytes,
        }));
    }
    Ok(out)
}

fn main() -> ExitCode {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "models".into());
    let models = match models(Path::new(&dir)) {
        Ok(m) if !m.is_empty() => m,
        Ok(_) => {
            eprintln!("error: no WAM model (NAME.safetensors + NAME.json) under {dir}");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let suites: serde_json::Map<String, serde_json::Value> = Suite::ALL
        .iter()
        .map(|s| {
            (
                s.name().to_string(),
                json!({ "instructions": s.instructions(), "baseTasks": s.num_base_tasks() }),
            )
        })
        .collect();
    println!("{}", json!({ "suites": suites, "models": models }));
    ExitCode::SUCCESS
}
