//! Episodes, images, normalisation statistics and their MCAP encoding.
//!
//! One episode is one MCAP file ([`mcap_schema`] documents the layout): [`write_episode`] /
//! [`episode_to_bytes`] write it, [`read_episode`] reads and validates it, [`describe`]
//! summarises any MCAP file. [`NormStats`] holds the per-dimension statistics used to normalise
//! actions and proprio. Nothing here touches the file system: callers pass writers and bytes.

mod base64;
pub mod episode;
pub mod image;
mod mcap_info;
mod mcap_read;
mod mcap_scan;
pub mod mcap_schema;
mod mcap_write;
pub mod stats;

#[cfg(test)]
mod mcap_tests;

pub use episode::{Episode, EpisodeMeta, Observation, Source, Step};
pub use image::Image;
pub use mcap_info::{ChannelSummary, McapSummary, describe};
pub use mcap_read::{MAX_IMAGE_SIDE, read_episode};
pub use mcap_scan::MAX_RECORD_BYTES;
pub use mcap_write::{episode_to_bytes, step_time_ns, write_episode};
pub use stats::{DimStats, MIN_HALF_RANGE, NormMode, NormStats, StatsAccumulator};
