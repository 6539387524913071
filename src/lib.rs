//! # regen
//!
//! The facade of ReGen (Recurrent Generative Replay): everything a Rust program needs to embed the
//! library, re-exported from [`regen_core`]: the xArm7 tabletop simulator ([`sim`]), the
//! LIBERO-like suites and their scripted experts ([`suites`]), the off-screen renderer ([`render`])
//! and MCAP episodes ([`data`]).
//!
//! Run a scripted expert on a task and check that it succeeds:
//!
//! ```
//! use regen::suites::{Split, Suite, TaskId, run_expert};
//!
//! let suite = Suite::Goal;
//! let task = suite.task(TaskId(7))?; // "Turn on the stove."
//! let init = suite.init_state(TaskId(7), Split::Train, 0)?;
//! let run = run_expert(&task, init, suite.step_budget(), 1.0, 0);
//! assert!(run.success);
//! # Ok::<(), regen::Error>(())
//! ```

pub use regen_core::*;
