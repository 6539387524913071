//! A summary of any MCAP file, for `regen data info`.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use super::scan::scan;
use super::schema::{MetaMsg, TOPIC_META};
use crate::data::episode::EpisodeMeta;
use crate::error::Result;

/// One channel of an MCAP file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelSummary {
    /// Topic name.
    pub topic: String,
    /// Schema name (empty when the channel has no schema).
    pub schema_name: String,
    /// Schema encoding (`jsonschema`, `protobuf`, ...; empty without a schema).
    pub schema_encoding: String,
    /// Message encoding (`json`, `protobuf`, ...).
    pub message_encoding: String,
    /// Number of messages on the channel.
    pub message_count: u64,
}

/// What is in an MCAP file: channels, message counts, time span and, for a ReGen episode, its
/// metadata. Serialisable for `--json`; [`fmt::Display`] prints it for people.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct McapSummary {
    /// File size in bytes.
    pub bytes: u64,
    /// Channels in declaration order.
    pub channels: Vec<ChannelSummary>,
    /// Messages over all channels.
    pub message_count: u64,
    /// Earliest message log time, ns (`None` without messages).
    pub start_time_ns: Option<u64>,
    /// Latest message log time, ns.
    pub end_time_ns: Option<u64>,
    /// `end - start` in seconds (0 without messages).
    pub duration_s: f64,
    /// Number of steps, from `/episode/meta`, if the file is a ReGen episode.
    pub num_steps: Option<u32>,
    /// Episode metadata, from `/episode/meta`, if present and decodable.
    pub meta: Option<EpisodeMeta>,
}

/// Summarises the MCAP file in `bytes` (any MCAP file, not only ReGen episodes). Fails with
/// [`crate::Error::Mcap`] on a corrupt or truncated file; an undecodable `/episode/meta` just
/// leaves [`McapSummary::meta`] empty.
pub fn describe(bytes: &[u8]) -> Result<McapSummary> {
    let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
    let mut span: Option<(u64, u64)> = None;
    let mut meta: Option<MetaMsg> = None;
    let channels = scan(bytes, |channel, info, data| {
        *counts.entry(channel.id).or_default() += 1;
        let t = info.log_time;
        span = Some(span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        if channel.topic == TOPIC_META && meta.is_none() {
            meta = serde_json::from_slice(data).ok();
        }
        Ok(())
    })?;
    let channels: Vec<ChannelSummary> = channels
        .iter()
        .map(|ch| ChannelSummary {
            topic: ch.topic.clone(),
            schema_name: ch.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            schema_encoding: ch.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
            message_encoding: ch.message_encoding.clone(),
            message_count: counts.get(&ch.id).copied().unwrap_or(0),
        })
        .collect();
    Ok(McapSummary {
        bytes: bytes.len() as u64,
        message_count: counts.values().sum(),
        channels,
        start_time_ns: span.map(|s| s.0),
        end_time_ns: span.map(|s| s.1),
        duration_s: span.map_or(0.0, |(a, b)| (b - a) as f64 / 1e9),
        num_steps: meta.as_ref().map(|m| m.num_steps),
        meta: meta.map(|m| m.meta),
    })
}

impl fmt::Display for McapSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "MCAP: {} bytes, {} messages on {} channels, {:.3} s",
            self.bytes,
            self.message_count,
            self.channels.len(),
            self.duration_s
        )?;
        if let Some(m) = &self.meta {
            writeln!(f, "episode: {:?}", m.instruction)?;
            let init = m.init_id.map_or("-".to_string(), |i| i.to_string());
            writeln!(
                f,
                "  suite {} task {} init {} source {:?} stage {} {} {} Hz, {} steps",
                m.suite,
                m.task,
                init,
                m.source,
                m.stage,
                if m.success { "success" } else { "failure" },
                m.control_hz,
                self.num_steps.unwrap_or(0)
            )?;
        }
        let width = self.channels.iter().map(|c| c.topic.len()).max().unwrap_or(0);
        let swidth = self.channels.iter().map(|c| c.schema_name.len()).max().unwrap_or(0);
        for c in &self.channels {
            writeln!(
                f,
                "  {:width$}  {:swidth$}  {:5}  {}",
                c.topic, c.schema_name, c.message_encoding, c.message_count
            )?;
        }
        Ok(())
    }
}
