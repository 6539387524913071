//! Reading an [`Episode`] back from MCAP bytes, with validation (layout in [`super::schema`]).

use serde::de::DeserializeOwned;

use super::scan::{ChannelInfo, MessageInfo, scan};
use super::schema::{
    ActionMsg, CHANNELS, FORMAT_VERSION, IMAGE_ENCODING, MAX_IMAGE_SIDE, MESSAGE_ENCODING, MetaMsg,
    ProprioMsg, RawImageMsg, SCHEMA_ENCODING, StateMsg, TOPIC_ACTION, TOPIC_AGENTVIEW, TOPIC_META,
    TOPIC_PROPRIO, TOPIC_STATE, TOPIC_VALUE, TOPIC_WRIST, ValueMsg,
};
use crate::data::base64;
use crate::data::episode::{Episode, Observation, Step};
use crate::data::image::Image;
use crate::error::{Error, Result};
use crate::sim::SimState;

fn episode_err(msg: impl Into<String>) -> Error {
    Error::Episode(msg.into())
}

/// Checks that a channel on a known topic has the expected schema and encodings; unknown topics
/// pass (they are ignored by [`read_episode`]).
fn check_channel(channel: &ChannelInfo) -> Result<()> {
    let Some(&(topic, schema_name, _, _)) = CHANNELS.iter().find(|c| c.0 == channel.topic) else {
        return Ok(());
    };
    let Some(schema) = &channel.schema else {
        return Err(episode_err(format!("channel {topic} has no schema (expected {schema_name})")));
    };
    if schema.name != schema_name {
        return Err(episode_err(format!(
            "channel {topic} has schema `{}` (expected {schema_name})",
            schema.name
        )));
    }
    if schema.encoding != SCHEMA_ENCODING || channel.message_encoding != MESSAGE_ENCODING {
        return Err(episode_err(format!(
            "channel {topic} is encoded as `{}` with a `{}` schema (expected {MESSAGE_ENCODING} with {SCHEMA_ENCODING})",
            channel.message_encoding, schema.encoding
        )));
    }
    Ok(())
}

fn decode<T: DeserializeOwned>(topic: &str, seq: u32, data: &[u8]) -> Result<T> {
    serde_json::from_slice(data).map_err(|e| episode_err(format!("{topic} message {seq}: bad JSON: {e}")))
}

fn check_index(topic: &str, seq: u32, step_index: u32) -> Result<()> {
    if seq != step_index {
        return Err(episode_err(format!("{topic} message {seq} has step_index {step_index}")));
    }
    Ok(())
}

fn decode_image(topic: &str, seq: u32, data: &[u8]) -> Result<Image> {
    let msg: RawImageMsg = decode(topic, seq, data)?;
    let at = || format!("{topic} message {seq}");
    if msg.encoding != IMAGE_ENCODING {
        return Err(episode_err(format!(
            "{}: encoding `{}` (expected {IMAGE_ENCODING})",
            at(),
            msg.encoding
        )));
    }
    if msg.width > MAX_IMAGE_SIDE || msg.height > MAX_IMAGE_SIDE {
        return Err(episode_err(format!("{}: absurd image size {}x{}", at(), msg.width, msg.height)));
    }
    if msg.step != msg.width * 3 {
        return Err(episode_err(format!(
            "{}: row step {} for width {} (expected width*3)",
            at(),
            msg.step,
            msg.width
        )));
    }
    let bytes = base64::decode(&msg.data)
        .ok_or_else(|| episode_err(format!("{}: data is not valid base64", at())))?;
    let expected = msg.width as usize * msg.height as usize * 3;
    if bytes.len() != expected {
        return Err(episode_err(format!(
            "{}: {} data bytes for a {}x{} rgb8 image (expected {expected})",
            at(),
            bytes.len(),
            msg.width,
            msg.height
        )));
    }
    Ok(Image { width: msg.width, height: msg.height, data: bytes })
}

/// Messages of one per-step topic, keyed by sequence number.
struct Track<T> {
    topic: &'static str,
    items: Vec<(u32, T)>,
}

impl<T> Track<T> {
    fn new(topic: &'static str) -> Self {
        Track { topic, items: Vec::new() }
    }

    /// Exactly one message per step, sequence numbers `0..n`.
    fn dense(mut self, n: usize) -> Result<Vec<T>> {
        if self.items.len() != n {
            return Err(episode_err(format!(
                "{} has {} messages but the episode has {n} steps",
                self.topic,
                self.items.len()
            )));
        }
        self.items.sort_by_key(|(seq, _)| *seq);
        let mut out = Vec::with_capacity(n);
        for (i, (seq, item)) in self.items.into_iter().enumerate() {
            if seq as usize != i {
                return Err(episode_err(format!("{} skips or repeats step {i}", self.topic)));
            }
            out.push(item);
        }
        Ok(out)
    }

    /// At most one message per step, sequence numbers below `n`.
    fn sparse(self, n: usize) -> Result<Vec<Option<T>>> {
        let mut out: Vec<Option<T>> = (0..n).map(|_| None).collect();
        for (seq, item) in self.items {
            let slot = out.get_mut(seq as usize).ok_or_else(|| {
                episode_err(format!("{} message {seq} is past the last step {n}", self.topic))
            })?;
            if slot.replace(item).is_some() {
                return Err(episode_err(format!("{} repeats step {seq}", self.topic)));
            }
        }
        Ok(out)
    }
}

/// Everything collected while scanning.
struct Collected {
    meta: Option<MetaMsg>,
    agentview: Track<Image>,
    wrist: Track<Image>,
    proprio: Track<[f32; 9]>,
    action: Track<[f32; 7]>,
    value: Track<f32>,
    state: Track<SimState>,
}

impl Collected {
    fn on_message(&mut self, channel: &ChannelInfo, info: MessageInfo, data: &[u8]) -> Result<()> {
        let seq = info.sequence;
        let topic = channel.topic.as_str();
        match topic {
            TOPIC_META => {
                if self.meta.is_some() {
                    return Err(episode_err(format!("{TOPIC_META} holds more than one message")));
                }
                self.meta = Some(decode(topic, seq, data)?);
            }
            TOPIC_AGENTVIEW => self.agentview.items.push((seq, decode_image(topic, seq, data)?)),
            TOPIC_WRIST => self.wrist.items.push((seq, decode_image(topic, seq, data)?)),
            TOPIC_PROPRIO => {
                let m: ProprioMsg = decode(topic, seq, data)?;
                check_index(topic, seq, m.step_index)?;
                let (p, q, g) = (m.ee_position, m.ee_orientation_xyzw, m.gripper_fingers);
                self.proprio.items.push((seq, [p[0], p[1], p[2], q[0], q[1], q[2], q[3], g[0], g[1]]));
            }
            TOPIC_ACTION => {
                let m: ActionMsg = decode(topic, seq, data)?;
                check_index(topic, seq, m.step_index)?;
                let (t, r) = (m.translation, m.rotation_axis_angle);
                self.action.items.push((seq, [t[0], t[1], t[2], r[0], r[1], r[2], m.gripper]));
            }
            TOPIC_VALUE => {
                let m: ValueMsg = decode(topic, seq, data)?;
                check_index(topic, seq, m.step_index)?;
                self.value.items.push((seq, m.value));
            }
            TOPIC_STATE => {
                let m: StateMsg = decode(topic, seq, data)?;
                check_index(topic, seq, m.step_index)?;
                self.state.items.push((seq, m.state));
            }
            _ => {}
        }
        Ok(())
    }
}

/// Checks that every frame of one camera has the size of the first.
fn check_same_size(topic: &str, images: &[Image]) -> Result<()> {
    if let Some(first) = images.first() {
        if let Some((i, img)) =
            images.iter().enumerate().find(|(_, m)| (m.width, m.height) != (first.width, first.height))
        {
            return Err(episode_err(format!(
                "{topic} frame {i} is {}x{} but frame 0 is {}x{}",
                img.width, img.height, first.width, first.height
            )));
        }
    }
    Ok(())
}

/// Reads an episode written by [`super::write_episode`] from the bytes of an MCAP file.
///
/// Validates that the bytes are MCAP (magic, record framing, CRCs), that the required channels
/// (`/episode/meta`, both cameras, `/proprio`, `/action`) exist with the expected schemas and
/// encodings, that every per-step channel has one message per step (optional `/value` and
/// `/sim/state` at most one), and that every image holds `width * height * 3` bytes. Channels on
/// other topics are ignored. Never panics: a corrupt or truncated file is [`Error::Mcap`], a
/// valid MCAP file that is not a well-formed episode is [`Error::Episode`].
pub fn read_episode(bytes: &[u8]) -> Result<Episode> {
    let mut c = Collected {
        meta: None,
        agentview: Track::new(TOPIC_AGENTVIEW),
        wrist: Track::new(TOPIC_WRIST),
        proprio: Track::new(TOPIC_PROPRIO),
        action: Track::new(TOPIC_ACTION),
        value: Track::new(TOPIC_VALUE),
        state: Track::new(TOPIC_STATE),
    };
    // Collect first, decode after: the scan checks CRCs and framing to the end of the file, so
    // a damaged file reports as damaged rather than as whatever its damage happens to look like.
    let mut raw: Vec<(u16, MessageInfo, Vec<u8>)> = Vec::new();
    let channels = scan(bytes, |ch, info, data| {
        if CHANNELS.iter().any(|c| c.0 == ch.topic) {
            raw.push((ch.id, info, data.to_vec()));
        }
        Ok(())
    })?;
    for ch in &channels {
        check_channel(ch)?;
    }
    for (topic, _, _, required) in CHANNELS {
        let n = channels.iter().filter(|ch| ch.topic == topic).count();
        if n > 1 {
            return Err(episode_err(format!("topic {topic} is on {n} channels")));
        }
        if required && n == 0 {
            return Err(episode_err(format!("missing channel {topic}")));
        }
    }
    for (id, info, data) in raw {
        let channel = channels
            .iter()
            .find(|ch| ch.id == id)
            .ok_or_else(|| super::scan::malformed(format!("message on undeclared channel {id}")))?;
        c.on_message(channel, info, &data)?;
    }
    let meta = c.meta.ok_or_else(|| episode_err(format!("{TOPIC_META} has no message")))?;
    if meta.format_version > FORMAT_VERSION {
        return Err(episode_err(format!(
            "format version {} is newer than this reader ({FORMAT_VERSION})",
            meta.format_version
        )));
    }
    let hz = meta.meta.control_hz;
    if !(hz.is_finite() && hz > 0.0) {
        return Err(episode_err(format!("control_hz must be finite and > 0, got {hz}")));
    }
    let n = meta.num_steps as usize;
    let agentview = c.agentview.dense(n)?;
    let wrist = c.wrist.dense(n)?;
    check_same_size(TOPIC_AGENTVIEW, &agentview)?;
    check_same_size(TOPIC_WRIST, &wrist)?;
    let proprio = c.proprio.dense(n)?;
    let action = c.action.dense(n)?;
    let value = c.value.sparse(n)?;
    let state = c.state.sparse(n)?;
    let steps = agentview
        .into_iter()
        .zip(wrist)
        .zip(proprio)
        .zip(action)
        .zip(value.into_iter().zip(state))
        .map(|((((agentview, wrist), proprio), action), (value, state))| Step {
            obs: Observation { agentview, wrist, proprio },
            action,
            value,
            state,
        })
        .collect();
    Ok(Episode { meta: meta.meta, init_state: meta.init_state, steps })
}
