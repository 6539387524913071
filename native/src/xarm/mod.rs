//! The xArm7 bridge (`docs/architecture.md` §8): the UFACTORY private TCP protocol codec, our client, and a
//! simulated controller that the official Python SDK can drive (reference
//! `docs/xarm-protocol.md`).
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
//! This is a library module inside the CLI crate; the `regen xarm` commands use part of it and
//! the policy loop (the second half of the bridge) will use the rest, hence the `dead_code`
//! allowance below.

#![allow(dead_code)]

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
