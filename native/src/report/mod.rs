//! Report builders for continual-learning results (`docs/continual.md`, "Analyses"): SVG plots ([`svg`]) and
//! Markdown tables ([`markdown`]).
//!
//! Everything here builds a `String` and does no I/O (the caller writes the files atomically); the
//! output is deterministic, with fixed decimals.

pub mod markdown;
pub mod svg;

pub use markdown::{MethodRow, matrix_table_md, results_table_md};
pub use svg::{Series, bars_svg, heatmap_svg, line_svg};
