//! Tests of the bridge: codec round trips and fuzzing, our client against the simulated
//! controller in-process, the safety layer, and the policy loop's watchdog.

mod bridge;
mod codec;
mod fuzz;
mod loopback;
mod safety;
