//! A simulated xArm7 controller that the official Python SDK and our [`XarmClient`] can drive
//! (`docs/xarm-protocol.md` §9).
//!
//! It listens on a control port (502 on hardware) and the three report ports (30001 normal at
//! 5 Hz, 30002 rich at 5 Hz, 30003 real at 100 Hz), answers every register (typed replies for the
//! ones in [`dispatch`], an empty status-only reply otherwise), and steps the arm in real time:
//!
//! - **States**: power-up 4 with motors off; MOTION_EN → 5; SET_MODE → 5; SET_STATE(0) → 2 (only
//!   without error and with every motor on); 1 while moving; 3 paused; 4 stopped (also on any
//!   error, which forces mode 0); 6 braking, then 4. E-stop is SET_STATE(4) (the SDK repeats it);
//!   the physical button is [`Arm::set_estop_button`] (error C1, motors off).
//! - **Mode 0**: MOVE_LINE / MOVE_JOINT / MOVE_HOME / SLEEP are queued (GET_CMDNUM counts them)
//!   and executed one after the other: lines interpolate the TCP at the commanded speed with a
//!   trapezoidal profile, tracked by IK every tick; joint moves interpolate all joints in sync.
//!   **Modes 6/7**: each new joint move / line replaces the running one and replans from the
//!   current pose. **Mode 1**: MOVE_SERVOJ / MOVE_SERVO_CART jump straight to the latest target
//!   (Cartesian targets clipped to the TCP box and the IK's joint limits).
//! - **Limits**: joint targets beyond the limits raise C23; joint speeds above π rad/s C24; servo
//!   steps faster than 1200 mm/s C60; a line the IK cannot follow C21; an unreachable line target
//!   is refused with warning W14; bad speeds with W12; a full queue with W11.
//! - **Gripper**: the xArm Gripper behind the RS485 tunnel (register 124, host 9, slave 8) and the
//!   tool board's baud register (127/128); see [`gripper`].
//! - **Feedback**: motion commands sent while SET_FEEDBACK_TYPE has bit 1 or 2 set get their
//!   "start" / "finish" frames (register 0xFF) on the connection that sent them.
//!
//! Malformed input (a bad header, an oversized length) closes that connection only; the other
//! clients are served on.
//!
//! [`XarmClient`]: crate::client::XarmClient

pub mod arm;
pub mod dispatch;
pub mod gripper;
pub mod motion;
pub mod server;

#[allow(unused_imports)]
pub use arm::{Arm, ArmConfig};
pub use server::{ControllerConfig, SimController};
