//! Errors of the xArm7 bridge, and the controller's error, warning and gripper codes as types
//! (`docs/xarm-protocol.md` §7).

use std::fmt;
use std::time::Duration;

/// Everything that can go wrong while encoding, decoding or talking to a controller.
#[derive(Debug, thiserror::Error)]
pub enum XarmError {
    /// The bytes do not form a valid frame (bad protocol id, zero length, wrong parameter count, a
    /// value out of its domain).
    #[error("malformed frame: {0}")]
    Malformed(String),
    /// The frame (or one of its fields) ends early.
    #[error("short frame: {what} needs {need} bytes, got {got}")]
    Short {
        /// What was being decoded.
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes present.
        got: usize,
    },
    /// The frame announces a length above what the protocol allows.
    #[error("oversized frame: length {len} exceeds the maximum {max}")]
    Oversized {
        /// Announced length, bytes.
        len: usize,
        /// The limit, bytes.
        max: usize,
    },
    /// The controller has an error code set (status bit 0x40, or the code read back).
    #[error("controller error {0}")]
    Controller(ControllerError),
    /// The controller raised a warning that the caller asked to treat as a failure.
    #[error("controller warning {0}")]
    Warning(ControllerWarning),
    /// The gripper reported an error code.
    #[error("gripper error {0}")]
    Gripper(GripperError),
    /// The controller refused a motion command because it is not ready (status bit 0x10: state 4
    /// "stopped" or 5 "needs set_state(0)").
    #[error("controller not ready for motion (state {state})")]
    NotReady {
        /// The controller state when it refused, if known.
        state: u8,
    },
    /// The controller answered "invalid result / execution failed" (status bit 0x08).
    #[error("register {register} was rejected by the controller (invalid or failed)")]
    Rejected {
        /// The register of the rejected request.
        register: u8,
    },
    /// A reply did not match its request (protocol id or register).
    #[error("reply mismatch: expected {expected}, got {got}")]
    Mismatch {
        /// What was expected.
        expected: String,
        /// What arrived.
        got: String,
    },
    /// A reply whose data does not have the shape its register defines.
    #[error("unexpected reply to register {register}: {why}")]
    BadReply {
        /// The register.
        register: u8,
        /// What is wrong.
        why: String,
    },
    /// The peer closed the connection.
    #[error("connection closed by the peer")]
    Disconnected,
    /// No (complete) answer within the deadline.
    #[error("timed out after {after:?} waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// How long we waited.
        after: Duration,
    },
    /// A socket error.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// A camera gave no usable frame (a command that did not start or ended, a frame of the wrong
    /// size, none in time).
    #[error("camera: {0}")]
    Camera(String),
    /// The core library failed (rendering the local scene, the policy).
    #[error(transparent)]
    Core(#[from] regen_core::Error),
}

impl XarmError {
    /// A [`XarmError::Short`] error.
    pub fn short(what: &'static str, need: usize, got: usize) -> XarmError {
        XarmError::Short { what, need, got }
    }

    /// A [`XarmError::Malformed`] error.
    pub fn malformed(why: impl Into<String>) -> XarmError {
        XarmError::Malformed(why.into())
    }

    /// Whether this is a decoding error of the input bytes (malformed, short or oversized).
    pub fn is_framing(&self) -> bool {
        matches!(self, XarmError::Malformed(_) | XarmError::Short { .. } | XarmError::Oversized { .. })
    }
}

/// Result alias of the bridge.
pub type Result<T> = std::result::Result<T, XarmError>;

macro_rules! code_enum {
    (
        $(#[$meta:meta])* $name:ident, $prefix:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $variant, )*
            /// A code this table does not name.
            Other(u8),
        }

        impl $name {
            /// The type for a wire code (0 is "none" and is not a valid argument; it maps to `Other(0)`).
            pub fn from_code(code: u8) -> $name {
                match code {
                    $( $code => $name::$variant, )*
                    c => $name::Other(c),
                }
            }

            /// The wire code.
            pub fn code(self) -> u8 {
                match self {
                    $( $name::$variant => $code, )*
                    $name::Other(c) => c,
                }
            }

            /// The vendor's one-line description.
            pub fn description(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )*
                    $name::Other(_) => "unknown code",
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{}{} ({})", $prefix, self.code(), self.description())
            }
        }
    };
}

code_enum! {
    /// A controller error code (report byte 89, GET_ERROR byte 0; shown by the vendor as `C<n>`).
    ControllerError, "C" {
        /// 1
        EStopButton = 1 => "emergency-stop button on the controller pressed",
        /// 2
        EStopIo = 2 => "emergency-stop IO of the control box triggered",
        /// 3
        ThreeStateSwitch = 3 => "three-state switch emergency stop",
        /// 10
        Servo = 10 => "servo error",
        /// 11
        ServoJ1 = 11 => "servo motor J1 error",
        /// 12
        ServoJ2 = 12 => "servo motor J2 error",
        /// 13
        ServoJ3 = 13 => "servo motor J3 error",
        /// 14
        ServoJ4 = 14 => "servo motor J4 error",
        /// 15
        ServoJ5 = 15 => "servo motor J5 error",
        /// 16
        ServoJ6 = 16 => "servo motor J6 error",
        /// 17
        ServoJ7 = 17 => "servo motor J7 error",
        /// 18
        ForceTorqueComm = 18 => "force/torque sensor communication error",
        /// 19
        EndEffectorComm = 19 => "end-effector communication error",
        /// 21
        Kinematic = 21 => "kinematic error",
        /// 22
        SelfCollision = 22 => "self-collision",
        /// 23
        JointLimit = 23 => "joint angle over limit",
        /// 24
        SpeedLimit = 24 => "speed over limit",
        /// 25
        Planning = 25 => "planning error",
        /// 26
        LinuxRt = 26 => "Linux RT error",
        /// 27
        CommandReply = 27 => "command reply error",
        /// 28
        EndModuleComm = 28 => "end-module communication error",
        /// 30
        FeedbackSpeed = 30 => "feedback speed over limit",
        /// 31
        Collision = 31 => "collision (abnormal current)",
        /// 32
        CircleCalc = 32 => "three-point circle calculation error",
        /// 33
        ControllerGpio = 33 => "controller GPIO error",
        /// 34
        RecordingTimeout = 34 => "recording timeout",
        /// 35
        SafetyBoundary = 35 => "safety boundary reached",
        /// 36
        TooManyDelays = 36 => "too many delay commands",
        /// 37
        ManualMode = 37 => "abnormal motion in manual mode",
        /// 38
        AbnormalJoint = 38 => "abnormal joint angle",
        /// 39
        PowerBoardComm = 39 => "power-board master/slave IC communication error",
        /// 40
        TrajectorySolve = 40 => "error-free joint trajectory solve failure",
        /// 60
        ServoLinearSpeed = 60 => "linear speed over limit in servo mode",
        /// 110
        BaseBoardComm = 110 => "arm base-board communication error",
        /// 111
        ControlBoxRs485 = 111 => "control-box external RS485 device error",
    }
}

code_enum! {
    /// A controller warning code (report byte 90, GET_ERROR byte 1).
    ControllerWarning, "W" {
        /// 11
        CacheFull = 11 => "command cache full",
        /// 12
        Parameter = 12 => "parameter error",
        /// 13
        NoSuchCommand = 13 => "command does not exist",
        /// 14
        NoSolution = 14 => "no solution",
        /// 15
        ModbusQueueFull = 15 => "Modbus command queue full",
    }
}

code_enum! {
    /// An xArm Gripper error code (gripper register 0x000F; shown as `G<n>`).
    GripperError, "G" {
        /// 9
        CurrentDetection = 9 => "current detection error",
        /// 11
        OverCurrent = 11 => "over-current",
        /// 12
        OverSpeed = 12 => "over-speed",
        /// 14
        PositionOverLimit = 14 => "position command over limit",
        /// 15
        Eeprom = 15 => "EEPROM error",
        /// 20
        DriverIc = 20 => "driver IC hardware error",
        /// 21
        DriverInit = 21 => "driver IC initialisation error",
        /// 23
        PositionDeviation = 23 => "large position deviation",
        /// 25
        CommandSoftLimit = 25 => "command over software limit",
        /// 26
        FeedbackSoftLimit = 26 => "feedback over software limit",
        /// 33
        DriveOverload = 33 => "drive overload",
        /// 34
        MotorOverload = 34 => "motor overload",
        /// 36
        DriverType = 36 => "driver type error",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_print() {
        for c in 0..=255u8 {
            assert_eq!(ControllerError::from_code(c).code(), c);
            assert_eq!(ControllerWarning::from_code(c).code(), c);
            assert_eq!(GripperError::from_code(c).code(), c);
        }
        assert_eq!(ControllerError::from_code(23), ControllerError::JointLimit);
        assert_eq!(ControllerError::JointLimit.to_string(), "C23 (joint angle over limit)");
        assert_eq!(ControllerWarning::NoSolution.to_string(), "W14 (no solution)");
        assert_eq!(GripperError::from_code(99), GripperError::Other(99));
        let e = XarmError::Controller(ControllerError::SpeedLimit);
        assert_eq!(e.to_string(), "controller error C24 (speed over limit)");
        assert!(XarmError::short("header", 6, 2).is_framing());
        assert!(!XarmError::Disconnected.is_framing());
    }
}
