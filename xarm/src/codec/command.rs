//! Typed requests: each [`Command`] knows its register and its parameter layout
//! (`docs/xarm-protocol.md` §3). Units on the wire are millimetres and radians; a non-finite
//! coordinate or joint (the SDK sends +inf for "unspecified") means "keep the current value".

use super::register as reg;
use super::wire::{Cursor, f32s_bytes, put_f32s};
use crate::error::{Result, XarmError};

/// The trailing bytes of the "common" MOVE_LINE form (SDK for fw ≥ 1.11.100).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFlags {
    /// Coordinate byte: false = base frame, true = tool frame (relative).
    pub tool_coord: bool,
    /// Whether the orientation is an axis-angle vector instead of roll/pitch/yaw.
    pub axis_angle: bool,
    /// 0 = execute; > 0 = only check reachability (the reply then carries 3 bytes).
    pub only_check: u8,
    /// Motion type, sent only when non-zero.
    pub motion_type: Option<u8>,
}

/// MOVE_LINE (register 21): a straight-line TCP move (queued in mode 0, replanned in mode 7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveLine {
    /// Target x, y, z (mm), roll, pitch, yaw (rad); non-finite entries keep the current value.
    pub pose: [f32; 6],
    /// TCP speed, mm/s.
    pub speed: f32,
    /// TCP acceleration, mm/s².
    pub acc: f32,
    /// Motion time (0; the controller ignores it).
    pub mvtime: f32,
    /// Blend radius, mm (−1 = none); `None` for the legacy 9-float form.
    pub radius: Option<f32>,
    /// The common form's trailing bytes (`None` = legacy, or 10 floats without bytes).
    pub flags: Option<LineFlags>,
}

impl MoveLine {
    /// The common form the SDK sends for an absolute base-frame move without blending.
    pub fn new(pose: [f32; 6], speed: f32, acc: f32) -> MoveLine {
        MoveLine { pose, speed, acc, mvtime: 0.0, radius: Some(-1.0), flags: Some(LineFlags::default()) }
    }
}

/// MOVE_JOINT (register 23) or, with a blend radius, MOVE_JOINTB (register 24).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveJoint {
    /// Target J1..J7, rad; non-finite entries keep the current value.
    pub joints: [f32; 7],
    /// Joint speed, rad/s.
    pub speed: f32,
    /// Joint acceleration, rad/s².
    pub acc: f32,
    /// Motion time (register 23) — ignored by the controller.
    pub mvtime: f32,
    /// Blend radius (register 24 sends it in place of `mvtime`); `Some` selects register 24.
    pub radius: Option<f32>,
    /// The optional only-check byte.
    pub only_check: Option<u8>,
}

impl MoveJoint {
    /// A plain joint move (register 23, no only-check byte).
    pub fn new(joints: [f32; 7], speed: f32, acc: f32) -> MoveJoint {
        MoveJoint { joints, speed, acc, mvtime: 0.0, radius: None, only_check: None }
    }
}

/// A request, typed by register.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// 1: the version string.
    GetVersion,
    /// 2: the serial numbers.
    GetRobotSn,
    /// 11: enable (true) or disable one joint (1–7) or all (8).
    MotionEnable {
        /// Joint 1–7, or 8 for all.
        joint: u8,
        /// Enable or disable.
        enable: bool,
    },
    /// 12: 0 run, 3 pause, 4 stop, 6 decelerated stop.
    SetState(u8),
    /// 13.
    GetState,
    /// 14.
    GetCmdNum,
    /// 15.
    GetError,
    /// 16.
    CleanError,
    /// 17.
    CleanWarn,
    /// 18: brake on (true) or released for one joint (1–7) or all (8).
    SetBrake {
        /// Joint 1–7, or 8 for all.
        joint: u8,
        /// Brake on.
        on: bool,
    },
    /// 19: the mode, and the detection parameter the SDK adds for fw ≥ 1.10.0.
    SetMode {
        /// Mode (0 position, 1 servo, 2 joint teaching, 4/5 velocity, 6/7 online planning).
        mode: u8,
        /// 0 = payload check before manual mode, 1 = off.
        detection: Option<u8>,
    },
    /// 21.
    MoveLine(MoveLine),
    /// 23 / 24.
    MoveJoint(MoveJoint),
    /// 25: to all-zero joints.
    MoveHome {
        /// Joint speed, rad/s.
        speed: f32,
        /// Joint acceleration, rad/s².
        acc: f32,
        /// Motion time (ignored).
        mvtime: f32,
    },
    /// 26: a queued pause, seconds.
    Sleep(f32),
    /// 29: mode-1 joint servo target (speed, acc and time are ignored by the controller).
    ServoJ {
        /// J1..J7, rad.
        joints: [f32; 7],
        /// Ignored.
        speed: f32,
        /// Ignored.
        acc: f32,
        /// Ignored.
        mvtime: f32,
    },
    /// 30: mode-1 Cartesian servo target.
    ServoCartesian {
        /// x, y, z (mm), roll, pitch, yaw (rad); a relative step in the tool frame when
        /// `tool_coord` is set.
        pose: [f32; 6],
        /// Ignored.
        speed: f32,
        /// Ignored.
        acc: f32,
        /// The 9th float: 0.0 base frame, 1.0 tool frame.
        tool_coord: f32,
    },
    /// 35: TCP offset from the flange, x, y, z (mm), roll, pitch, yaw (rad).
    SetTcpOffset([f32; 6]),
    /// 36: payload mass (kg) and centre of gravity (mm).
    SetLoad([f32; 4]),
    /// 37: collision sensitivity 0–5.
    SetCollisionSensitivity(u8),
    /// 38: teach sensitivity 0–5.
    SetTeachSensitivity(u8),
    /// 41.
    GetTcpPose,
    /// 42: `num` (fw ≥ 1.9.110) asks for positions, velocities and efforts.
    GetJointPos {
        /// Low nibble: how many of positions / velocities / efforts.
        num: Option<u8>,
    },
    /// 43: IK of a pose; the SDK may append more parameters, which are kept verbatim.
    GetIk {
        /// x, y, z (mm), roll, pitch, yaw (rad).
        pose: [f32; 6],
        /// Optional trailing parameters (limited flag, reference angles).
        extra: Vec<u8>,
    },
    /// 44: FK of joints.
    GetFk([f32; 7]),
    /// 45: whether joints are beyond the limits.
    IsJointLimit([f32; 7]),
    /// 46: whether a pose is beyond the TCP limits.
    IsTcpLimit([f32; 6]),
    /// 67: the D-H parameters.
    GetDh,
    /// 124: a Modbus-RTU PDU (without CRC) for the RS485 device behind `host`.
    Rs485Rtu {
        /// 9 = tool RS485 (the gripper), 11 = control box.
        host: u8,
        /// Slave id, function, data… (no CRC).
        pdu: Vec<u8>,
    },
    /// 127: write a tool-board register.
    TgpioWrite16 {
        /// Board id (9 = tool board).
        bid: u8,
        /// Register address.
        addr: u16,
        /// Value (sent as f32 LE).
        value: f32,
        /// Optional sync byte.
        sync: Option<u8>,
    },
    /// 128: read a tool-board register.
    TgpioRead16 {
        /// Board id.
        bid: u8,
        /// Register address.
        addr: u16,
    },
    /// 253.
    FeedbackCheck,
    /// 254: which feedback frames to push (bitmask of `FEEDBACK_*`).
    SetFeedbackType(u8),
    /// Any register without a typed layout here, parameters verbatim.
    Other {
        /// Register.
        register: u8,
        /// Parameters.
        params: Vec<u8>,
    },
}

impl Command {
    /// The register this command is sent to.
    pub fn register(&self) -> u8 {
        use Command as C;
        match self {
            C::GetVersion => reg::GET_VERSION,
            C::GetRobotSn => reg::GET_ROBOT_SN,
            C::MotionEnable { .. } => reg::MOTION_EN,
            C::SetState(_) => reg::SET_STATE,
            C::GetState => reg::GET_STATE,
            C::GetCmdNum => reg::GET_CMDNUM,
            C::GetError => reg::GET_ERROR,
            C::CleanError => reg::CLEAN_ERR,
            C::CleanWarn => reg::CLEAN_WAR,
            C::SetBrake { .. } => reg::SET_BRAKE,
            C::SetMode { .. } => reg::SET_MODE,
            C::MoveLine(_) => reg::MOVE_LINE,
            C::MoveJoint(m) => {
                if m.radius.is_some() {
                    reg::MOVE_JOINTB
                } else {
                    reg::MOVE_JOINT
                }
            }
            C::MoveHome { .. } => reg::MOVE_HOME,
            C::Sleep(_) => reg::SLEEP_INSTT,
            C::ServoJ { .. } => reg::MOVE_SERVOJ,
            C::ServoCartesian { .. } => reg::MOVE_SERVO_CART,
            C::SetTcpOffset(_) => reg::SET_TCP_OFFSET,
            C::SetLoad(_) => reg::SET_LOAD_PARAM,
            C::SetCollisionSensitivity(_) => reg::SET_COLLIS_SENS,
            C::SetTeachSensitivity(_) => reg::SET_TEACH_SENS,
            C::GetTcpPose => reg::GET_TCP_POSE,
            C::GetJointPos { .. } => reg::GET_JOINT_POS,
            C::GetIk { .. } => reg::GET_IK,
            C::GetFk(_) => reg::GET_FK,
            C::IsJointLimit(_) => reg::IS_JOINT_LIMIT,
            C::IsTcpLimit(_) => reg::IS_TCP_LIMIT,
            C::GetDh => reg::GET_DH,
            C::Rs485Rtu { .. } => reg::RS485_RTU,
            C::TgpioWrite16 { .. } => reg::TGPIO_W16B,
            C::TgpioRead16 { .. } => reg::TGPIO_R16B,
            C::FeedbackCheck => reg::FEEDBACK_CHECK,
            C::SetFeedbackType(_) => reg::SET_FEEDBACK_TYPE,
            C::Other { register, .. } => *register,
        }
    }

    /// The parameter bytes.
    pub fn encode_params(&self) -> Vec<u8> {
        use Command as C;
        match self {
            C::GetVersion
            | C::GetRobotSn
            | C::GetState
            | C::GetCmdNum
            | C::GetError
            | C::CleanError
            | C::CleanWarn
            | C::GetTcpPose
            | C::GetDh
            | C::FeedbackCheck => Vec::new(),
            C::MotionEnable { joint, enable } => vec![*joint, u8::from(*enable)],
            C::SetBrake { joint, on } => vec![*joint, u8::from(*on)],
            C::SetState(s)
            | C::SetCollisionSensitivity(s)
            | C::SetTeachSensitivity(s)
            | C::SetFeedbackType(s) => vec![*s],
            C::SetMode { mode, detection } => {
                let mut v = vec![*mode];
                v.extend(detection);
                v
            }
            C::MoveLine(m) => {
                let mut v = Vec::with_capacity(44);
                put_f32s(&mut v, &m.pose);
                put_f32s(&mut v, &[m.speed, m.acc, m.mvtime]);
                if let Some(r) = m.radius {
                    put_f32s(&mut v, &[r]);
                    if let Some(f) = m.flags {
                        v.extend([u8::from(f.tool_coord), u8::from(f.axis_angle), f.only_check]);
                        v.extend(f.motion_type);
                    }
                }
                v
            }
            C::MoveJoint(m) => {
                let mut v = Vec::with_capacity(41);
                put_f32s(&mut v, &m.joints);
                put_f32s(&mut v, &[m.speed, m.acc, m.radius.unwrap_or(m.mvtime)]);
                v.extend(m.only_check);
                v
            }
            C::MoveHome { speed, acc, mvtime } => f32s_bytes(&[*speed, *acc, *mvtime]),
            C::Sleep(s) => f32s_bytes(&[*s]),
            C::ServoJ { joints, speed, acc, mvtime } => {
                let mut v = f32s_bytes(joints);
                put_f32s(&mut v, &[*speed, *acc, *mvtime]);
                v
            }
            C::ServoCartesian { pose, speed, acc, tool_coord } => {
                let mut v = f32s_bytes(pose);
                put_f32s(&mut v, &[*speed, *acc, *tool_coord]);
                v
            }
            C::SetTcpOffset(p) | C::IsTcpLimit(p) => f32s_bytes(p),
            C::SetLoad(p) => f32s_bytes(p),
            C::GetJointPos { num } => num.iter().copied().collect(),
            C::GetIk { pose, extra } => {
                let mut v = f32s_bytes(pose);
                v.extend_from_slice(extra);
                v
            }
            C::GetFk(q) | C::IsJointLimit(q) => f32s_bytes(q),
            C::Rs485Rtu { host, pdu } => {
                let mut v = vec![*host];
                v.extend_from_slice(pdu);
                v
            }
            C::TgpioWrite16 { bid, addr, value, sync } => {
                let mut v = vec![*bid];
                v.extend_from_slice(&addr.to_be_bytes());
                put_f32s(&mut v, &[*value]);
                v.extend(sync);
                v
            }
            C::TgpioRead16 { bid, addr } => {
                let mut v = vec![*bid];
                v.extend_from_slice(&addr.to_be_bytes());
                v
            }
            C::Other { params, .. } => params.clone(),
        }
    }

    /// Parses the parameters of `register`. Unknown registers become [`Command::Other`]; a known
    /// register with a wrong parameter layout is an error.
    pub fn decode(register: u8, params: &[u8]) -> Result<Command> {
        use Command as C;
        let mut c = Cursor::new(params, "command parameters");
        let cmd = match register {
            reg::GET_VERSION => C::GetVersion,
            reg::GET_ROBOT_SN => C::GetRobotSn,
            reg::GET_STATE => C::GetState,
            reg::GET_CMDNUM => C::GetCmdNum,
            reg::GET_ERROR => C::GetError,
            reg::CLEAN_ERR => C::CleanError,
            reg::CLEAN_WAR => C::CleanWarn,
            reg::GET_TCP_POSE => C::GetTcpPose,
            reg::GET_DH => C::GetDh,
            reg::FEEDBACK_CHECK => C::FeedbackCheck,
            reg::MOTION_EN => C::MotionEnable { joint: c.u8()?, enable: c.u8()? != 0 },
            reg::SET_BRAKE => C::SetBrake { joint: c.u8()?, on: c.u8()? != 0 },
            reg::SET_STATE => C::SetState(c.u8()?),
            reg::SET_COLLIS_SENS => C::SetCollisionSensitivity(c.u8()?),
            reg::SET_TEACH_SENS => C::SetTeachSensitivity(c.u8()?),
            reg::SET_FEEDBACK_TYPE => C::SetFeedbackType(c.u8()?),
            reg::SET_MODE => C::SetMode { mode: c.u8()?, detection: c.opt_u8() },
            reg::MOVE_LINE => C::MoveLine(decode_line(&mut c)?),
            reg::MOVE_JOINT | reg::MOVE_JOINTB => {
                let joints = c.f32s::<7>()?;
                let [speed, acc, last] = c.f32s::<3>()?;
                let (mvtime, radius) =
                    if register == reg::MOVE_JOINTB { (0.0, Some(last)) } else { (last, None) };
                C::MoveJoint(MoveJoint { joints, speed, acc, mvtime, radius, only_check: c.opt_u8() })
            }
            reg::MOVE_HOME => {
                let [speed, acc, mvtime] = c.f32s::<3>()?;
                C::MoveHome { speed, acc, mvtime }
            }
            reg::SLEEP_INSTT => C::Sleep(c.f32()?),
            reg::MOVE_SERVOJ => {
                let joints = c.f32s::<7>()?;
                let [speed, acc, mvtime] = c.f32s::<3>()?;
                C::ServoJ { joints, speed, acc, mvtime }
            }
            reg::MOVE_SERVO_CART => {
                let pose = c.f32s::<6>()?;
                let [speed, acc, tool_coord] = c.f32s::<3>()?;
                C::ServoCartesian { pose, speed, acc, tool_coord }
            }
            reg::SET_TCP_OFFSET => C::SetTcpOffset(c.f32s()?),
            reg::SET_LOAD_PARAM => C::SetLoad(c.f32s()?),
            reg::GET_JOINT_POS => C::GetJointPos { num: c.opt_u8() },
            reg::GET_IK => C::GetIk { pose: c.f32s()?, extra: c.rest().to_vec() },
            reg::GET_FK => C::GetFk(c.f32s()?),
            reg::IS_JOINT_LIMIT => C::IsJointLimit(c.f32s()?),
            reg::IS_TCP_LIMIT => C::IsTcpLimit(c.f32s()?),
            reg::RS485_RTU => {
                let host = c.u8()?;
                let pdu = c.rest().to_vec();
                if pdu.len() < 2 {
                    return Err(XarmError::short("RS485 RTU PDU (slave, function)", 3, params.len()));
                }
                C::Rs485Rtu { host, pdu }
            }
            reg::TGPIO_W16B => {
                C::TgpioWrite16 { bid: c.u8()?, addr: c.u16_be()?, value: c.f32()?, sync: c.opt_u8() }
            }
            reg::TGPIO_R16B => C::TgpioRead16 { bid: c.u8()?, addr: c.u16_be()? },
            _ => return Ok(C::Other { register, params: params.to_vec() }),
        };
        c.finish()?;
        Ok(cmd)
    }
}

fn decode_line(c: &mut Cursor<'_>) -> Result<MoveLine> {
    let pose = c.f32s::<6>()?;
    let [speed, acc, mvtime] = c.f32s::<3>()?;
    let mut m = MoveLine { pose, speed, acc, mvtime, radius: None, flags: None };
    if c.remaining() == 0 {
        return Ok(m);
    }
    m.radius = Some(c.f32()?);
    if c.remaining() == 0 {
        return Ok(m);
    }
    let b = c.take(3)?;
    m.flags = Some(LineFlags {
        tool_coord: b[0] != 0,
        axis_angle: b[1] != 0,
        only_check: b[2],
        motion_type: c.opt_u8(),
    });
    Ok(m)
}
