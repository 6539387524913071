//! The xArm7 private TCP protocol codec: control frames ([`frame`]), register numbers
//! ([`register`]), typed requests ([`command`]) and replies ([`reply`]), the tunnelled gripper
//! Modbus-RTU PDUs ([`modbus`]) and the report frames of ports 30001–30003 ([`report`]).
//!
//! Pure functions over bytes: nothing here touches a socket. Decoders never panic; every
//! malformed, short or oversized input is an [`XarmError`](super::error::XarmError).

pub mod command;
pub mod frame;
pub mod modbus;
pub mod register;
pub mod reply;
pub mod report;
pub mod wire;

// Re-exports of the codec's public API (the CLI uses only part of it).
#[allow(unused_imports)]
pub use command::{Command, LineFlags, MoveJoint, MoveLine};
#[allow(unused_imports)]
pub use frame::{Feedback, FrameBuffer, Request, Response, ServerFrame, Status};
#[allow(unused_imports)]
pub use modbus::{RtuRequest, RtuResponse};
#[allow(unused_imports)]
pub use reply::{JointStates, RobotSn, VersionInfo};
#[allow(unused_imports)]
pub use report::{NormalFields, Report, ReportBuffer, ReportHeader, ReportKind, RichFields};

use crate::error::Result;

impl Command {
    /// The e-stop: there is no dedicated register; SET_STATE(4) stops at once and clears the
    /// queue (the SDK's `emergency_stop` repeats it every 0.1 s until the state reads 4).
    pub const EMERGENCY_STOP: Command = Command::SetState(4);

    /// The request frame for this command.
    pub fn to_request(&self, tid: u16, protocol: u16) -> Request {
        Request::new(tid, protocol, self.register(), self.encode_params())
    }

    /// The typed command of a request frame.
    pub fn from_request(req: &Request) -> Result<Command> {
        Command::decode(req.register, &req.params)
    }
}
