//! Tests of the bridge: codec round trips and fuzzing, our client against the simulated
//! controller in-process, the safety layer, the policy loop's watchdog, the pipe cameras and keyboard teleoperation.

mod bridge;
mod codec;
mod fuzz;
mod loopback;
mod pipe_camera;
mod safety;
mod teleop;
