//! The episode MCAP encoding, in floors: [`schema`] (topics, schema names, JSON Schemas, message
//! bodies, size limits) < `scan` (a streaming pass over any MCAP file's records) < `read` /
//! `write` (one [`Episode`](crate::data::Episode) from / to bytes) and `info` (a summary of any
//! file). The layout is described in `docs/architecture.md` §5.

mod info;
mod read;
mod scan;
pub mod schema;
mod write;

#[cfg(test)]
mod tests;

pub use info::{ChannelSummary, McapSummary, describe};
pub use read::read_episode;
pub use scan::MAX_RECORD_BYTES;
pub use schema::MAX_IMAGE_SIDE;
pub use write::{episode_to_bytes, step_time_ns, write_episode};
