//! # regen-web
//!
//! The browser demo of ReGen: the page in `web/www/` imagines a replay of a previous task with a
//! shipped WAM, block by block, then grounds the imagined actions in the simulator, side by side,
//! all computed in the browser (wasm). [`session`] is the run logic in plain Rust (tested natively);
//! on wasm32 a `wasm` module exports it to the page's Web Worker through `wasm-bindgen`.
//! `web/build.sh` writes the servable `web/dist/`.
//!
//! ```
//! use regen_web::session::RunSettings;
//! let goal = regen_web::instructions("goal").unwrap();
//! assert_eq!(goal[7], "Turn on the stove.");
//! assert!(regen_web::instructions("nope").is_err());
//! let s = RunSettings::defaults("object".parse().unwrap());
//! assert_eq!((s.task, s.current, s.t_max), (0, 6, 48));
//! assert!(s.validate().is_ok());
//! ```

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
