//! Typed reply data (the bytes after the status byte), encoders for the controller and decoders
//! for the client (`docs/xarm-protocol.md` §3).

use std::fmt;

use super::wire::{Cursor, f32s_bytes, padded_ascii, unpad_ascii};
use crate::error::{Result, XarmError};

/// Length of the GET_VERSION and GET_ROBOT_SN strings.
pub const STRING_LEN: usize = 40;

/// The parsed GET_VERSION string `<axis>,<type>,<arm SN>,<box SN>,v<major>.<minor>.<rev>`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VersionInfo {
    /// Number of axes (7 for the xArm7).
    pub axis: u8,
    /// Device type (7 for the xArm7).
    pub device_type: u16,
    /// Arm serial number or its prefix; `sn[2..6]` must be four digits for the SDK.
    pub arm_sn: String,
    /// Control-box serial number or its prefix.
    pub box_sn: String,
    /// Firmware version (major, minor, revision).
    pub firmware: (u16, u16, u16),
}

impl VersionInfo {
    /// The version our simulated controller reports: an xArm7 on firmware 2.5.5 (every SDK
    /// feature switch of §8 on).
    pub fn simulated() -> VersionInfo {
        VersionInfo {
            axis: 7,
            device_type: 7,
            arm_sn: "XS1304".into(),
            box_sn: "AC1303".into(),
            firmware: (2, 5, 5),
        }
    }

    /// Parses the text form (a leading `v`/`V` on the version is optional; anything after the
    /// revision digits is ignored).
    pub fn parse(text: &str) -> Result<VersionInfo> {
        let bad = |why: &str| XarmError::malformed(format!("version string {text:?}: {why}"));
        let fields: Vec<&str> = text.trim().split(',').collect();
        if fields.len() < 5 {
            return Err(bad("expected 5 comma-separated fields"));
        }
        let axis = fields[0].trim().parse::<u8>().map_err(|_| bad("axis is not a number"))?;
        let device_type = fields[1].trim().parse::<u16>().map_err(|_| bad("type is not a number"))?;
        let ver = fields[4].trim().trim_start_matches(['v', 'V']);
        let mut parts = ver.split('.').map(|p| {
            let digits: String = p.chars().take_while(char::is_ascii_digit).collect();
            digits.parse::<u16>().map_err(|_| bad("version is not <major>.<minor>.<rev>"))
        });
        let mut next = || parts.next().unwrap_or_else(|| Err(bad("version is not <major>.<minor>.<rev>")));
        let firmware = (next()?, next()?, next()?);
        Ok(VersionInfo {
            axis,
            device_type,
            arm_sn: fields[2].trim().to_string(),
            box_sn: fields[3].trim().to_string(),
            firmware,
        })
    }

    /// The 40-byte reply data.
    pub fn encode(&self) -> Vec<u8> {
        padded_ascii(&self.to_string(), STRING_LEN)
    }

    /// Parses the reply data (NUL-padded ASCII).
    pub fn decode(data: &[u8]) -> Result<VersionInfo> {
        VersionInfo::parse(&unpad_ascii(data))
    }

    /// Whether the firmware is at least `major.minor.rev`.
    pub fn firmware_at_least(&self, major: u16, minor: u16, rev: u16) -> bool {
        self.firmware >= (major, minor, rev)
    }
}

impl fmt::Display for VersionInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (a, b, c) = self.firmware;
        write!(f, "{},{},{},{},v{a}.{b}.{c}", self.axis, self.device_type, self.arm_sn, self.box_sn)
    }
}

/// The GET_ROBOT_SN reply: `<arm SN>\0<control-box SN>` padded to 40 bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RobotSn {
    /// Arm serial number.
    pub arm: String,
    /// Control-box serial number.
    pub control_box: String,
}

impl RobotSn {
    /// The 40-byte reply data.
    pub fn encode(&self) -> Vec<u8> {
        let mut s = self.arm.clone();
        s.push('\0');
        s.push_str(&self.control_box);
        padded_ascii(&s, STRING_LEN)
    }

    /// Parses the reply data (NUL or newline padding is dropped).
    pub fn decode(data: &[u8]) -> Result<RobotSn> {
        if data.is_empty() {
            return Err(XarmError::short("robot SN", STRING_LEN, 0));
        }
        let arm_end = data.iter().position(|&c| c == 0).unwrap_or(data.len());
        let arm = unpad_ascii(&data[..arm_end]);
        let rest = data.get(arm_end + 1..).unwrap_or(&[]);
        let control_box = unpad_ascii(rest).trim_end_matches(['\n', '\r', ' ']).to_string();
        Ok(RobotSn { arm, control_box })
    }
}

/// One byte (GET_STATE, IS_*_LIMIT).
pub fn decode_u8(data: &[u8], what: &'static str) -> Result<u8> {
    Cursor::new(data, what).u8()
}

/// GET_CMDNUM: a big-endian u16.
pub fn encode_cmdnum(n: u16) -> Vec<u8> {
    n.to_be_bytes().to_vec()
}

/// Parses GET_CMDNUM data.
pub fn decode_cmdnum(data: &[u8]) -> Result<u16> {
    Cursor::new(data, "command count").u16_be()
}

/// GET_ERROR data: (error code, warning code).
pub fn encode_error_warn(error: u8, warn: u8) -> Vec<u8> {
    vec![error, warn]
}

/// Parses GET_ERROR data.
pub fn decode_error_warn(data: &[u8]) -> Result<(u8, u8)> {
    let mut c = Cursor::new(data, "error/warn codes");
    Ok((c.u8()?, c.u8()?))
}

/// `N` little-endian floats (GET_TCP_POSE: 6, GET_JOINT_POS: 7, GET_DH: 28).
pub fn encode_f32s(values: &[f32]) -> Vec<u8> {
    f32s_bytes(values)
}

/// Parses `N` little-endian floats; longer data is accepted (the controller may pad).
pub fn decode_f32s<const N: usize>(data: &[u8], what: &'static str) -> Result<[f32; N]> {
    Cursor::new(data, what).f32s::<N>()
}

/// GET_JOINT_POS with a `num` byte: positions, then velocities, then efforts (7 each).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointStates {
    /// J1..J7, rad.
    pub positions: [f32; 7],
    /// rad/s.
    pub velocities: [f32; 7],
    /// N·m.
    pub efforts: [f32; 7],
}

impl JointStates {
    /// The reply data for `num` (low nibble 1–3 = how many blocks).
    pub fn encode(&self, num: u8) -> Vec<u8> {
        let blocks = [self.positions, self.velocities, self.efforts];
        let n = usize::from(num & 0x0F).clamp(1, 3);
        blocks[..n].iter().flat_map(|b| f32s_bytes(b)).collect()
    }

    /// Parses 1–3 blocks of 7 floats (missing blocks are zero).
    pub fn decode(data: &[u8]) -> Result<JointStates> {
        let mut c = Cursor::new(data, "joint states");
        let mut s = JointStates { positions: c.f32s()?, ..JointStates::default() };
        if c.remaining() >= 28 {
            s.velocities = c.f32s()?;
        }
        if c.remaining() >= 28 {
            s.efforts = c.f32s()?;
        }
        Ok(s)
    }
}

/// TGPIO_R16B data: a big-endian int32.
pub fn encode_tgpio_value(v: i32) -> Vec<u8> {
    v.to_be_bytes().to_vec()
}

/// Parses TGPIO_R16B data.
pub fn decode_tgpio_value(data: &[u8]) -> Result<i32> {
    Cursor::new(data, "tool-board register value").i32_be()
}

/// RS485_RTU data: the host id followed by the slave's RTU reply without CRC.
pub fn encode_rs485(host: u8, rtu: &[u8]) -> Vec<u8> {
    let mut v = vec![host];
    v.extend_from_slice(rtu);
    v
}

/// Parses RS485_RTU data into (host id, RTU reply).
pub fn decode_rs485(data: &[u8]) -> Result<(u8, Vec<u8>)> {
    let mut c = Cursor::new(data, "RS485 reply");
    let host = c.u8()?;
    Ok((host, c.rest().to_vec()))
}
