//! # regen-web
//!
//! The browser demo of ReGen: the page in `web/www/` imagines a replay of a previous task with a
//! shipped WAM, block by block, then grounds the imagined actions in the simulator, side by side,
//! all computed in the browser (wasm). [`session`] is the run logic in plain Rust (tested natively);
//! on wasm32 a `wasm` module exports it to the page's Web Worker through `wasm-bindgen`.
//! `web/build.sh` writes the servable `web/dist/`.
//!
//! ```
//! use regen_web::{catalog, model_tasks, session::RunSettings};
//! let goal = regen_web::instructions("goal").unwrap();
//! assert_eq!(goal[7], "Turn on the stove.");
//! assert!(regen_web::instructions("nope").is_err());
//! let s = RunSettings::defaults("object".parse().unwrap());
//! assert_eq!((s.task, s.current, s.t_max), (0, 6, 48));
//! assert!(s.validate().is_ok());
//! assert_eq!(model_tasks("kitchen_t1").unwrap().1, vec![0]);
//! let c = catalog(r#"{"models": [{"name": "goal_base"}, {"name": "notes"}]}"#).unwrap();
//! assert_eq!(c["models"].as_array().unwrap().len(), 1);
//! assert_eq!(c["models"][0]["trained"], serde_json::json!([0, 1, 2, 3, 4, 5]));
//! // A model JSON's `trained_tasks` (carried by index.json) wins over the name.
//! let c = catalog(r#"{"models": [{"name": "goal_t8", "trained_tasks": [0, 1, 2, 3, 4, 5, 6]}]}"#).unwrap();
//! assert_eq!(c["models"][0]["trained"], serde_json::json!([0, 1, 2, 3, 4, 5, 6]));
//! ```

#[cfg(target_arch = "wasm32")]
mod peer;
pub mod session;
#[cfg(target_arch = "wasm32")]
mod wasm;

use regen_core::suites::Suite;

/// The names of the suites, in display order.
pub fn suites() -> Vec<&'static str> {
    Suite::ALL.iter().map(|s| s.name()).collect()
}

/// The instructions of a suite, in task order, or a one-line error for an unknown suite.
pub fn instructions(suite: &str) -> Result<Vec<&'static str>, String> {
    let suite: Suite = suite.parse().map_err(|e: regen_core::Error| e.to_string())?;
    Ok(suite.instructions().to_vec())
}

/// The suite and the trained tasks a shipped model's name stands for, by the convention of
/// `models/`: `<suite>_base` was trained on the suite's base tasks, `<suite>_t<k>` on its first `k`
/// tasks. `None` for another name.
pub fn model_tasks(name: &str) -> Option<(Suite, Vec<usize>)> {
    let (suite, tag) = name.split_once('_')?;
    let suite: Suite = suite.parse().ok()?;
    let k = match tag {
        "base" => suite.num_base_tasks(),
        t => t.strip_prefix('t')?.parse::<usize>().ok()?.min(suite.num_tasks()),
    };
    Some((suite, (0..k).collect()))
}

/// What the page's pickers list: every suite with its instructions and base-task count, and the
/// models of `index` (`{"models": [{"name": ..., "trained_tasks": [...], ...}]}`, written by
/// `web/build.sh`) whose names follow [`model_tasks`]'s convention, each with its `suite` and
/// `trained` tasks (its JSON's `trained_tasks`, else the name's convention) added, and the
/// generator's `defaults` (loop, T_max, temperature, flow steps of [`session::RunSettings::defaults`]).
pub fn catalog(index: &str) -> Result<serde_json::Value, String> {
    let index: serde_json::Value = serde_json::from_str(index).map_err(|e| format!("index.json: {e}"))?;
    let listed = index["models"].as_array().ok_or("index.json: no \"models\" list")?;
    let models: Vec<serde_json::Value> = listed
        .iter()
        .filter_map(|m| {
            let (suite, by_name) = model_tasks(m["name"].as_str()?)?;
            // The model JSON's `trained_tasks` (index.json carries it), else the name's convention.
            let trained: Vec<usize> = match m["trained_tasks"].as_array() {
                Some(t) => t.iter().filter_map(|v| v.as_u64().map(|v| v as usize)).collect(),
                None => by_name,
            };
            let mut m = m.clone();
            m["suite"] = suite.name().into();
            m["trained"] = trained.into();
            Some(m)
        })
        .collect();
    let suites: serde_json::Map<String, serde_json::Value> = Suite::ALL
        .iter()
        .map(|s| {
            let info =
                serde_json::json!({ "instructions": s.instructions(), "baseTasks": s.num_base_tasks() });
            (s.name().to_string(), info)
        })
        .collect();
    // The generator's settings (the page fills its inputs with them): `regen generate`'s defaults.
    let d = session::RunSettings::defaults(Suite::Object);
    let defaults = serde_json::json!({
        "feedback": d.feedback, "t_max": d.t_max, "temperature": d.temperature, "flow_steps": d.flow_steps,
    });
    Ok(serde_json::json!({ "suites": suites, "models": models, "defaults": defaults }))
}
