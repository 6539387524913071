//! # regen-core
//!
//! The library behind ReGen (Recurrent Generative Replay): a lightweight, deterministic xArm7 tabletop
//! simulator with LIBERO-like suites ([`sim`], [`suites`]), an off-screen wgpu renderer ([`render`]),
//! episodes stored as MCAP ([`data`]).
//!
//! ```
//! use regen_core::suites::{Suite, TaskId};
//! use regen_core::sim::Action;
//!
//! let suite = Suite::Goal;
//! let task = suite.task(TaskId(7)).unwrap();
//! assert_eq!(task.instruction, "Turn on the stove.");
//! let mut world = task.build_world(suite.init_state(TaskId(7), regen_core::suites::Split::Train, 0).unwrap());
//! world.step(&Action::zero());
//! assert_eq!(world.step_count(), 1);
//! ```

pub mod continual;
pub mod data;
pub mod error;
pub mod eval;
pub mod regen;
pub mod render;
pub mod rng;
pub mod sim;
pub mod suites;
pub mod wam;

pub use error::{Error, McapError, Result};
/// The maths crate of every public type (re-exported so callers use the same version).
pub use glam;
