//! Writing an [`Episode`] as one MCAP file (layout in [`super::schema`]).

use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};

use mcap::WriteOptions;
use mcap::records::MessageHeader;
use serde::Serialize;

use super::scan::mcap_error;
use super::schema::{
    ActionMsg, CHANNELS, FORMAT_VERSION, IMAGE_ENCODING, MAX_IMAGE_SIDE, MESSAGE_ENCODING, MetaMsg,
    ProprioMsg, RawImageMsg, SCHEMA_ENCODING, StateMsg, TOPIC_ACTION, TOPIC_AGENTVIEW, TOPIC_META,
    TOPIC_PROPRIO, TOPIC_STATE, TOPIC_VALUE, TOPIC_WRIST, Time, ValueMsg,
};
use crate::data::base64;
use crate::data::episode::Episode;
use crate::data::image::Image;
use crate::error::{Error, Result};

/// Chunk compression: lz4 on hosts, none on wasm32 (lz4 is C code).
fn compression() -> Option<mcap::Compression> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        Some(mcap::Compression::Lz4)
    }
    #[cfg(target_arch = "wasm32")]
    {
        None
    }
}

/// Log time of step `index` in nanoseconds: `index / control_hz` seconds.
pub fn step_time_ns(index: usize, control_hz: f32) -> u64 {
    (index as f64 * 1e9 / f64::from(control_hz)).round() as u64
}

/// Checks what the file format cannot represent or the reader would reject.
fn validate(ep: &Episode) -> Result<()> {
    let hz = ep.meta.control_hz;
    if !(hz.is_finite() && hz > 0.0) {
        return Err(Error::Episode(format!("control_hz must be finite and > 0, got {hz}")));
    }
    if u32::try_from(ep.steps.len()).is_err() {
        return Err(Error::Episode(format!("too many steps ({})", ep.steps.len())));
    }
    let first = ep.steps.first().map(|s| (&s.obs.agentview, &s.obs.wrist));
    for (i, step) in ep.steps.iter().enumerate() {
        for (name, img) in [("agentview", &step.obs.agentview), ("wrist", &step.obs.wrist)] {
            if img.width > MAX_IMAGE_SIDE || img.height > MAX_IMAGE_SIDE {
                return Err(Error::Episode(format!(
                    "step {i}: {name} image is {}x{} (at most {MAX_IMAGE_SIDE} per side)",
                    img.width, img.height
                )));
            }
            let expected = u64::from(img.width) * u64::from(img.height) * 3;
            if img.data.len() as u64 != expected {
                return Err(Error::Episode(format!(
                    "step {i}: {name} image is {}x{} but holds {} bytes (expected {expected})",
                    img.width,
                    img.height,
                    img.data.len()
                )));
            }
        }
        if let Some((a, w)) = first {
            let same = |x: &Image, y: &Image| x.width == y.width && x.height == y.height;
            if !same(a, &step.obs.agentview) || !same(w, &step.obs.wrist) {
                return Err(Error::Episode(format!("step {i}: image size differs from step 0")));
            }
        }
        let finite = step.obs.proprio.iter().chain(&step.action).chain(&step.value).all(|x| x.is_finite());
        if !finite {
            return Err(Error::Episode(format!("step {i}: non-finite proprio, action or value")));
        }
    }
    Ok(())
}

/// Writes `ep` as an MCAP file to `w` (lz4 chunks with the `native` feature), with the summary
/// section, chunk and message indexes and statistics.
///
/// Fails with [`Error::Episode`] for an episode the format cannot hold (a non-positive control
/// rate, an image whose byte count is not `width * height * 3`, non-finite numbers) and with
/// [`Error::Mcap`] when the writer fails.
pub fn write_episode<W: Write + Seek>(w: W, ep: &Episode) -> Result<()> {
    write_episode_with(w, ep, compression())
}

/// [`write_episode`] with an explicit chunk compression.
pub(crate) fn write_episode_with<W: Write + Seek>(
    w: W,
    ep: &Episode,
    compression: Option<mcap::Compression>,
) -> Result<()> {
    validate(ep)?;
    let options = WriteOptions::new().compression(compression).library(concat!(
        "regen-core/",
        env!("CARGO_PKG_VERSION"),
        " (",
        "mcap-rust",
        ")"
    ));
    let mut writer = options.create(w).map_err(mcap_error)?;
    let mut ids = BTreeMap::new();
    let has_values = ep.steps.iter().any(|s| s.value.is_some());
    let has_states = ep.steps.iter().any(|s| s.state.is_some());
    for (topic, schema_name, schema, required) in CHANNELS {
        let wanted = required || (topic == TOPIC_VALUE && has_values) || (topic == TOPIC_STATE && has_states);
        if wanted {
            let schema_id =
                writer.add_schema(schema_name, SCHEMA_ENCODING, schema.as_bytes()).map_err(mcap_error)?;
            let id = writer
                .add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_error)?;
            ids.insert(topic, id);
        }
    }
    let mut put = |topic: &str, index: usize, log_time: u64, msg: &dyn ErasedJson| -> Result<()> {
        let channel_id = *ids
            .get(topic)
            .ok_or_else(|| super::scan::malformed(format!("internal: no channel for {topic}")))?;
        let header = MessageHeader { channel_id, sequence: index as u32, log_time, publish_time: log_time };
        writer.write_to_known_channel(&header, &msg.to_json()?).map_err(mcap_error)
    };

    let meta = MetaMsg {
        timestamp: Time::from_ns(0),
        format_version: FORMAT_VERSION,
        num_steps: ep.steps.len() as u32,
        meta: ep.meta.clone(),
        init_state: ep.init_state.clone(),
    };
    put(TOPIC_META, 0, 0, &meta)?;

    for (i, step) in ep.steps.iter().enumerate() {
        let t = step_time_ns(i, ep.meta.control_hz);
        let timestamp = Time::from_ns(t);
        let step_index = i as u32;
        for (topic, frame_id, img) in
            [(TOPIC_AGENTVIEW, "agentview", &step.obs.agentview), (TOPIC_WRIST, "wrist", &step.obs.wrist)]
        {
            let msg = RawImageMsg {
                timestamp,
                frame_id: frame_id.to_string(),
                width: img.width,
                height: img.height,
                encoding: IMAGE_ENCODING.to_string(),
                step: img.width.saturating_mul(3),
                data: base64::encode(&img.data),
            };
            put(topic, i, t, &msg)?;
        }
        let p = &step.obs.proprio;
        let proprio = ProprioMsg {
            timestamp,
            step_index,
            ee_position: [p[0], p[1], p[2]],
            ee_orientation_xyzw: [p[3], p[4], p[5], p[6]],
            gripper_fingers: [p[7], p[8]],
        };
        put(TOPIC_PROPRIO, i, t, &proprio)?;
        let a = &step.action;
        let action = ActionMsg {
            timestamp,
            step_index,
            translation: [a[0], a[1], a[2]],
            rotation_axis_angle: [a[3], a[4], a[5]],
            gripper: a[6],
        };
        put(TOPIC_ACTION, i, t, &action)?;
        if let Some(value) = step.value {
            put(TOPIC_VALUE, i, t, &ValueMsg { timestamp, step_index, value })?;
        }
        if let Some(state) = &step.state {
            put(TOPIC_STATE, i, t, &StateMsg { timestamp, step_index, state: state.clone() })?;
        }
    }
    writer.finish().map_err(mcap_error)?;
    // Flush explicitly so a buffered writer's late I/O error is reported, not dropped.
    writer.into_inner().flush()?;
    Ok(())
}

/// [`write_episode`] into memory: the bytes of the MCAP file.
pub fn episode_to_bytes(ep: &Episode) -> Result<Vec<u8>> {
    let mut cursor = Cursor::new(Vec::new());
    write_episode(&mut cursor, ep)?;
    Ok(cursor.into_inner())
}

/// Object-safe JSON serialisation for the message closure.
trait ErasedJson {
    fn to_json(&self) -> Result<Vec<u8>>;
}

impl<T: Serialize> ErasedJson for T {
    fn to_json(&self) -> Result<Vec<u8>> {
        Ok(serde_json::to_vec(self)?)
    }
}
