//! # regen-web
//!
//! The browser facade over [`regen_core`]. This crate builds for `wasm32-unknown-unknown`. The page
//! that imagines replays in the browser (wasm-bindgen exports, `www/`) is not built yet; today the
//! crate exposes what such a page lists first: the suites and their instructions.
//!
//! ```
//! let goal = regen_web::instructions("goal").unwrap();
//! assert_eq!(goal[7], "Turn on the stove.");
//! assert!(regen_web::instructions("nope").is_err());
//! ```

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
