//! Tests of the bridge: codec round trips and fuzzing, and our client against the simulated
//! controller in-process.

mod codec;
mod fuzz;
mod loopback;
