//! Facade.
pub use regen_core::*;
