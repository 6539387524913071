//! # regen-xarm
//!
//! ReGen's xArm7 bridge (`docs/architecture.md` §8): the UFACTORY private TCP protocol codec, our
//! client, a simulated controller that the official Python SDK can drive (reference
//! `docs/xarm-protocol.md`), the safety limits and the policy loop. The `regen xarm` commands are
//! a thin user of this crate.
//!
//! - [`codec`]: frames, registers, typed commands and replies, gripper Modbus-RTU, report frames.
//! - [`client`]: [`XarmClient`](client::XarmClient), control + report sockets, typed calls.
//! - [`controller`]: [`SimController`](controller::SimController), the simulated controller whose
//!   arm is the core simulator's xArm7 kinematics.
//! - [`error`]: [`XarmError`](error::XarmError) and the controller's typed codes.
//! - [`pose`]: wire poses (mm, roll/pitch/yaw) ↔ [`regen_core::sim::Pose`].
//! - [`safety`]: [`Safety`](safety::Safety), the workspace box, step, speed and joint limits every
//!   servo command passes.
//! - [`bridge`]: the policy loop (15 Hz, chunked re-planning, servo interpolation, watchdog).
//! - [`camera`]: [`SimCameras`](camera::SimCameras), images of a local scene following the arm.
//! - [`pipe_camera`]: [`PipeCameras`](pipe_camera::PipeCameras), real cameras through frame-writing
//!   commands (e.g. ffmpeg).
//! - [`record`]: episodes in the demonstrations' MCAP schema, the scripted expert or a person
//!   ([`teleop`], keyboard) driving the arm.
//!
//! Encode a request frame (transaction 1, private protocol 2, register 11 = `set_state`) and
//! parse it back:
//!
//! ```
//! use regen_xarm::codec::frame::Request;
//!
//! let req = Request::new(1, 2, 11, vec![0]);
//! let bytes = req.encode()?;
//! assert_eq!(Request::decode(&bytes)?, req);
//! # Ok::<(), regen_xarm::error::XarmError>(())
//! ```

pub mod bridge;
pub mod camera;
pub mod client;
pub mod codec;
pub mod controller;
pub mod error;
pub mod pipe_camera;
pub mod pose;
pub mod record;
pub mod safety;
pub mod teleop;

#[cfg(test)]
mod tests;
