//! The ReGen episode MCAP layout: topics, schema names, JSON Schemas and message bodies.
//!
//! One episode is one MCAP file (`docs/architecture.md` §5). Every channel uses message encoding `json` and
//! schema encoding `jsonschema`, so Foxglove and the official `mcap` readers open it without
//! generated code:
//!
//! | topic               | schema              | messages                                   |
//! |---------------------|---------------------|--------------------------------------------|
//! | `/episode/meta`     | `regen.EpisodeMeta` | one, at t = 0                              |
//! | `/camera/agentview` | `foxglove.RawImage` | one per step, `rgb8`                       |
//! | `/camera/wrist`     | `foxglove.RawImage` | one per step, `rgb8`                       |
//! | `/proprio`          | `regen.Proprio`     | one per step                               |
//! | `/action`           | `regen.Action`      | one per step                               |
//! | `/value`            | `regen.Value`       | one per step that has a value (optional)   |
//! | `/sim/state`        | `regen.SimState`    | one per step that has a state (optional)   |
//!
//! Step `i` is logged at `i / control_hz` seconds with MCAP sequence number `i`.

use serde::{Deserialize, Serialize};

use crate::data::episode::EpisodeMeta;
use crate::sim::SimState;

/// Largest image side (pixels) written or read. A 4096x4096 RGB8 frame is 48 MiB, 64 MiB as
/// base64, well inside [`super::MAX_RECORD_BYTES`].
pub const MAX_IMAGE_SIDE: u32 = 4096;

/// Version of this layout, stored in the `/episode/meta` message.
pub const FORMAT_VERSION: u32 = 1;

/// Topic of the one episode-metadata message.
pub const TOPIC_META: &str = "/episode/meta";
/// Topic of the front (agentview) camera.
pub const TOPIC_AGENTVIEW: &str = "/camera/agentview";
/// Topic of the wrist camera.
pub const TOPIC_WRIST: &str = "/camera/wrist";
/// Topic of the per-step proprio.
pub const TOPIC_PROPRIO: &str = "/proprio";
/// Topic of the per-step action.
pub const TOPIC_ACTION: &str = "/action";
/// Topic of the per-step predicted value (only in episodes that have values).
pub const TOPIC_VALUE: &str = "/value";
/// Topic of the per-step simulator state (only in episodes recorded in simulation).
pub const TOPIC_STATE: &str = "/sim/state";

/// Schema name of the camera channels (Foxglove's well-known raw image).
pub const SCHEMA_RAW_IMAGE: &str = "foxglove.RawImage";
/// Schema name of [`TOPIC_META`].
pub const SCHEMA_META: &str = "regen.EpisodeMeta";
/// Schema name of [`TOPIC_PROPRIO`].
pub const SCHEMA_PROPRIO: &str = "regen.Proprio";
/// Schema name of [`TOPIC_ACTION`].
pub const SCHEMA_ACTION: &str = "regen.Action";
/// Schema name of [`TOPIC_VALUE`].
pub const SCHEMA_VALUE: &str = "regen.Value";
/// Schema name of [`TOPIC_STATE`].
pub const SCHEMA_STATE: &str = "regen.SimState";

/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// Image encoding written on the camera channels.
pub const IMAGE_ENCODING: &str = "rgb8";

/// Every topic with its schema name, JSON Schema and whether a ReGen episode must have it.
pub(crate) const CHANNELS: [(&str, &str, &str, bool); 7] = [
    (TOPIC_META, SCHEMA_META, META_SCHEMA, true),
    (TOPIC_AGENTVIEW, SCHEMA_RAW_IMAGE, RAW_IMAGE_SCHEMA, true),
    (TOPIC_WRIST, SCHEMA_RAW_IMAGE, RAW_IMAGE_SCHEMA, true),
    (TOPIC_PROPRIO, SCHEMA_PROPRIO, PROPRIO_SCHEMA, true),
    (TOPIC_ACTION, SCHEMA_ACTION, ACTION_SCHEMA, true),
    (TOPIC_VALUE, SCHEMA_VALUE, VALUE_SCHEMA, false),
    (TOPIC_STATE, SCHEMA_STATE, STATE_SCHEMA, false),
];

/// A Foxglove `Time`: seconds and nanoseconds since the start of the episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds (saturating at `u32::MAX` seconds, ~136 years).
    pub fn from_ns(ns: u64) -> Time {
        let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
        Time { sec, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// A `foxglove.RawImage` message (JSON form: `data` is base64).
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct RawImageMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    /// Row stride in bytes.
    pub step: u32,
    pub data: String,
}

/// A `regen.Proprio` message.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct ProprioMsg {
    pub timestamp: Time,
    pub step_index: u32,
    pub ee_position: [f32; 3],
    pub ee_orientation_xyzw: [f32; 4],
    pub gripper_fingers: [f32; 2],
}

/// A `regen.Action` message.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct ActionMsg {
    pub timestamp: Time,
    pub step_index: u32,
    pub translation: [f32; 3],
    pub rotation_axis_angle: [f32; 3],
    pub gripper: f32,
}

/// A `regen.Value` message.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct ValueMsg {
    pub timestamp: Time,
    pub step_index: u32,
    pub value: f32,
}

/// A `regen.SimState` message.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct StateMsg {
    pub timestamp: Time,
    pub step_index: u32,
    pub state: SimState,
}

/// The `regen.EpisodeMeta` message.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct MetaMsg {
    pub timestamp: Time,
    pub format_version: u32,
    pub num_steps: u32,
    pub meta: EpisodeMeta,
    pub init_state: Option<SimState>,
}

/// JSON Schema of `foxglove.RawImage` in its JSON encoding (Foxglove's published schema).
pub const RAW_IMAGE_SCHEMA: &str = r##"{
  "title": "foxglove.RawImage",
  "description": "A raw image",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "title": "time",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "description": "Timestamp of image"
    },
    "frame_id": {
      "type": "string",
      "description": "Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image."
    },
    "width": { "type": "integer", "minimum": 0, "description": "Image width" },
    "height": { "type": "integer", "minimum": 0, "description": "Image height" },
    "encoding": {
      "type": "string",
      "description": "Encoding of the raw image data. ReGen writes `rgb8`."
    },
    "step": { "type": "integer", "minimum": 0, "description": "Byte length of a single row" },
    "data": { "type": "string", "contentEncoding": "base64", "description": "Raw image data" }
  }
}"##;

/// JSON Schema of `regen.Proprio`.
pub const PROPRIO_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "regen.Proprio",
  "description": "Robot proprioception at one control step",
  "type": "object",
  "properties": {
    "timestamp": { "$ref": "#/$defs/Time" },
    "step_index": { "type": "integer", "minimum": 0, "description": "Control step index" },
    "ee_position": { "$ref": "#/$defs/Vec3", "description": "End-effector position, metres, robot base frame" },
    "ee_orientation_xyzw": { "$ref": "#/$defs/Quat", "description": "End-effector orientation quaternion (x, y, z, w)" },
    "gripper_fingers": {
      "type": "array", "items": { "type": "number" }, "minItems": 2, "maxItems": 2,
      "description": "Gripper finger positions, metres"
    }
  },
  "required": ["timestamp", "step_index", "ee_position", "ee_orientation_xyzw", "gripper_fingers"],
  "$defs": {
    "Time": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "Vec3": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3 },
    "Quat": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4 }
  }
}"##;

/// JSON Schema of `regen.Action`.
pub const ACTION_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "regen.Action",
  "description": "Action taken at one control step, each component nominally in [-1, 1]",
  "type": "object",
  "properties": {
    "timestamp": { "$ref": "#/$defs/Time" },
    "step_index": { "type": "integer", "minimum": 0, "description": "Control step index" },
    "translation": { "$ref": "#/$defs/Vec3", "description": "End-effector translation delta (scaled)" },
    "rotation_axis_angle": { "$ref": "#/$defs/Vec3", "description": "End-effector rotation delta as axis-angle (scaled)" },
    "gripper": { "type": "number", "description": "-1 open, +1 close" }
  },
  "required": ["timestamp", "step_index", "translation", "rotation_axis_angle", "gripper"],
  "$defs": {
    "Time": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "Vec3": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3 }
  }
}"##;

/// JSON Schema of `regen.Value`.
pub const VALUE_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "regen.Value",
  "description": "Predicted value (task progress) at one control step",
  "type": "object",
  "properties": {
    "timestamp": { "$ref": "#/$defs/Time" },
    "step_index": { "type": "integer", "minimum": 0, "description": "Control step index" },
    "value": { "type": "number", "description": "Predicted value, nominally in [0, 1]" }
  },
  "required": ["timestamp", "step_index", "value"],
  "$defs": {
    "Time": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    }
  }
}"##;

/// JSON Schema of `regen.SimState` (the serde form of [`SimState`]).
pub const STATE_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "regen.SimState",
  "description": "Simulator state before the action of one control step",
  "type": "object",
  "properties": {
    "timestamp": { "$ref": "#/$defs/Time" },
    "step_index": { "type": "integer", "minimum": 0, "description": "Control step index" },
    "state": { "$ref": "#/$defs/SimState" }
  },
  "required": ["timestamp", "step_index", "state"],
  "$defs": {
    "Time": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "Pose": {
      "type": "object",
      "properties": {
        "pos": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3, "description": "Translation, metres" },
        "rot": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4, "description": "Unit quaternion (x, y, z, w)" }
      },
      "required": ["pos", "rot"]
    },
    "NamedPose": {
      "type": "array",
      "prefixItems": [{ "type": "string" }, { "$ref": "#/$defs/Pose" }],
      "minItems": 2, "maxItems": 2
    },
    "SimState": {
      "type": "object",
      "properties": {
        "joints": { "type": "array", "items": { "type": "number" }, "minItems": 7, "maxItems": 7, "description": "xArm7 joint angles, radians" },
        "gripper": { "type": "number", "description": "Gripper position, xArm units (0 closed, 850 open)" },
        "objects": { "type": "array", "items": { "$ref": "#/$defs/NamedPose" }, "description": "Free-object poses by name, world frame" },
        "articulations": {
          "type": "array",
          "items": { "type": "array", "prefixItems": [{ "type": "string" }, { "type": "number" }], "minItems": 2, "maxItems": 2 },
          "description": "Articulation values by name (drawer slide m, knob angle rad)"
        },
        "grasped": {
          "oneOf": [{ "type": "null" }, { "$ref": "#/$defs/NamedPose" }],
          "description": "Grasped body and its pose in the hand (TCP) frame"
        },
        "step": { "type": "integer", "minimum": 0, "description": "Steps since the episode began" }
      },
      "required": ["joints", "gripper", "objects", "articulations", "grasped", "step"]
    }
  }
}"##;

/// JSON Schema of `regen.EpisodeMeta`.
pub const META_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "regen.EpisodeMeta",
  "description": "Episode-level metadata of a ReGen episode (one message at t = 0)",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "format_version": { "type": "integer", "const": 1, "description": "ReGen MCAP layout version" },
    "num_steps": { "type": "integer", "minimum": 0, "description": "Number of control steps" },
    "meta": {
      "type": "object",
      "properties": {
        "instruction": { "type": "string", "description": "Natural-language instruction" },
        "suite": { "type": "string", "description": "object, goal, spatial, kitchen or xarm" },
        "task": { "type": "integer", "minimum": 0, "description": "Task id within the suite" },
        "init_id": { "type": ["integer", "null"], "minimum": 0, "description": "Init-state index or seed" },
        "source": { "type": "string", "enum": ["demo", "rollout", "pseudo"] },
        "stage": { "type": "integer", "minimum": 0, "description": "Continual-learning stage" },
        "success": { "type": "boolean" },
        "control_hz": { "type": "number", "exclusiveMinimum": 0, "description": "Control rate, Hz" },
        "frame_stride": { "type": "integer", "minimum": 1, "description": "Steps per distinct frame (absent: 1)" }
      },
      "required": ["instruction", "suite", "task", "init_id", "source", "stage", "success", "control_hz"]
    },
    "init_state": {
      "description": "Simulator state at the start (see regen.SimState), or null",
      "oneOf": [{ "type": "null" }, { "type": "object" }]
    }
  },
  "required": ["timestamp", "format_version", "num_steps", "meta", "init_state"]
}"##;
