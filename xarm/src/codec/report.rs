//! Report frames pushed on ports 30001 ("normal", 145 B), 30002 ("rich", 587 B) and 30003
//! ("real", 87 B or 135 B with a force/torque sensor) (`docs/xarm-protocol.md` §4).
//!
//! Each frame starts with its total length as a big-endian u32 (the 4 bytes included); floats
//! are little-endian; joints in rad, positions in mm.

use super::wire::{padded_ascii, read_f32s, unpad_ascii, write_f32s};
use crate::error::{Result, XarmError};

/// Length of the common header (also the whole "real" frame without F/T data).
pub const HEADER_LEN: usize = 87;
/// Length of a "real" frame with force/torque data.
pub const REAL_FT_LEN: usize = 135;
/// Length of a "normal" frame.
pub const NORMAL_LEN: usize = 145;
/// The shortest "rich" frame the SDK parses.
pub const RICH_MIN_LEN: usize = 245;
/// Length of a current-firmware "rich" frame.
pub const RICH_LEN: usize = 587;
/// The longest report frame we accept.
pub const MAX_REPORT_LEN: usize = 1024;

/// Which report stream a frame comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ReportKind {
    /// Port 30001, 5 Hz, 145 B.
    Normal,
    /// Port 30002, 5 Hz, 587 B (the SDK's default).
    Rich,
    /// Port 30003, 100 Hz, 87 B.
    Real,
}

impl ReportKind {
    /// All three, in port order.
    pub const ALL: [ReportKind; 3] = [ReportKind::Normal, ReportKind::Rich, ReportKind::Real];

    /// The standard port.
    pub fn standard_port(self) -> u16 {
        match self {
            ReportKind::Normal => 30001,
            ReportKind::Rich => 30002,
            ReportKind::Real => 30003,
        }
    }

    /// The controller's push rate, Hz.
    pub fn rate_hz(self) -> f64 {
        match self {
            ReportKind::Normal | ReportKind::Rich => 5.0,
            ReportKind::Real => 100.0,
        }
    }

    /// The lowercase name used by the SDK (`report_type`).
    pub fn name(self) -> &'static str {
        match self {
            ReportKind::Normal => "normal",
            ReportKind::Rich => "rich",
            ReportKind::Real => "real",
        }
    }
}

/// The part every report carries (bytes 4–86).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReportHeader {
    /// Controller state (low nibble of byte 4).
    pub state: u8,
    /// Mode (high nibble of byte 4).
    pub mode: u8,
    /// Queued commands.
    pub cmd_num: u16,
    /// Actual joint angles J1..J7, rad.
    pub joints: [f32; 7],
    /// Actual TCP pose: x, y, z (mm), roll, pitch, yaw (rad).
    pub pose: [f32; 6],
    /// Joint torques, N·m (or currents, A).
    pub torques: [f32; 7],
}

/// The fields of the "normal" frame after the header (bytes 87–144).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalFields {
    /// Motor brake bits (bit i = joint i+1 released).
    pub brake: u8,
    /// Motor enable bits.
    pub enable: u8,
    /// Controller error code.
    pub error: u8,
    /// Controller warning code.
    pub warn: u8,
    /// TCP offset: x, y, z (mm), roll, pitch, yaw (rad).
    pub tcp_offset: [f32; 6],
    /// Payload: mass (kg), centre of gravity x, y, z (mm).
    pub tcp_load: [f32; 4],
    /// Collision sensitivity 0–5.
    pub collision_sensitivity: u8,
    /// Teach sensitivity 0–5.
    pub teach_sensitivity: u8,
    /// Gravity direction.
    pub gravity: [f32; 3],
}

impl Default for NormalFields {
    fn default() -> Self {
        NormalFields {
            brake: 0,
            enable: 0,
            error: 0,
            warn: 0,
            tcp_offset: [0.0; 6],
            tcp_load: [0.0; 4],
            collision_sensitivity: 3,
            teach_sensitivity: 3,
            gravity: [0.0, 0.0, -1.0],
        }
    }
}

/// The fields of the "rich" frame after the normal part that the bridge uses (bytes 145–314 and
/// a few later ones; everything else is sent as zero).
#[derive(Clone, Debug, PartialEq)]
pub struct RichFields {
    /// Robot type (7 = current xArm7).
    pub robot_type: u8,
    /// Axis count.
    pub axis: u8,
    /// Master id (0xAA).
    pub master_id: u8,
    /// Slave id (0x55).
    pub slave_id: u8,
    /// Firmware version text (30 bytes; the SDK ignores it).
    pub version: String,
    /// TCP jerk, min acc, max acc, min speed, max speed.
    pub tcp_limits: [f32; 5],
    /// Joint jerk, min acc, max acc, min speed, max speed (rad).
    pub joint_limits: [f32; 5],
    /// Servo (status, error) pairs for J1..J7.
    pub servo_codes: [u8; 14],
    /// Joint temperatures, °C.
    pub temperatures: [i8; 7],
    /// Realtime TCP speed, mm/s.
    pub tcp_speed: f32,
    /// Realtime joint speeds, rad/s.
    pub joint_speeds: [f32; 7],
    /// Frame counter.
    pub counter: u32,
    /// World/user offset.
    pub world_offset: [f32; 6],
    /// 1 on UFACTORY's own simulation robot (the SDK then skips gripper commands): keep 0.
    pub is_simulation_robot: u8,
    /// Collision detection on.
    pub collision_detection: u8,
    /// Joint currents, A.
    pub joint_currents: [f32; 7],
    /// TCP orientation as an axis-angle vector (rad).
    pub axis_angle: [f32; 3],
}

impl Default for RichFields {
    fn default() -> Self {
        RichFields {
            robot_type: 7,
            axis: 7,
            master_id: 0xAA,
            slave_id: 0x55,
            version: String::new(),
            tcp_limits: [0.0; 5],
            joint_limits: [0.0; 5],
            servo_codes: [0; 14],
            temperatures: [0; 7],
            tcp_speed: 0.0,
            joint_speeds: [0.0; 7],
            counter: 0,
            world_offset: [0.0; 6],
            is_simulation_robot: 0,
            collision_detection: 0,
            joint_currents: [0.0; 7],
            axis_angle: [0.0; 3],
        }
    }
}

/// One report frame, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// The stream it belongs to.
    pub kind: ReportKind,
    /// The common header.
    pub header: ReportHeader,
    /// Present in normal and rich frames.
    pub normal: Option<NormalFields>,
    /// Present in rich frames.
    pub rich: Option<RichFields>,
    /// Filtered and raw force/torque (real frames of 135 B).
    pub ft: Option<[[f32; 6]; 2]>,
}

impl Report {
    /// The frame bytes. Missing parts are encoded with their defaults; a real frame carries F/T
    /// data only when `ft` is set.
    pub fn encode(&self) -> Vec<u8> {
        let len = match self.kind {
            ReportKind::Real if self.ft.is_some() => REAL_FT_LEN,
            ReportKind::Real => HEADER_LEN,
            ReportKind::Normal => NORMAL_LEN,
            ReportKind::Rich => RICH_LEN,
        };
        let mut b = vec![0u8; len];
        b[0..4].copy_from_slice(&(len as u32).to_be_bytes());
        let h = &self.header;
        b[4] = (h.state & 0x0F) | (h.mode << 4);
        b[5..7].copy_from_slice(&h.cmd_num.to_be_bytes());
        write_f32s(&mut b, 7, &h.joints);
        write_f32s(&mut b, 35, &h.pose);
        write_f32s(&mut b, 59, &h.torques);
        if self.kind == ReportKind::Real {
            if let Some([filtered, raw]) = &self.ft {
                write_f32s(&mut b, 87, filtered);
                write_f32s(&mut b, 111, raw);
            }
            return b;
        }
        let n = self.normal.unwrap_or_default();
        b[87] = n.brake;
        b[88] = n.enable;
        b[89] = n.error;
        b[90] = n.warn;
        write_f32s(&mut b, 91, &n.tcp_offset);
        write_f32s(&mut b, 115, &n.tcp_load);
        b[131] = n.collision_sensitivity;
        b[132] = n.teach_sensitivity;
        write_f32s(&mut b, 133, &n.gravity);
        if self.kind == ReportKind::Normal {
            return b;
        }
        let r = self.rich.clone().unwrap_or_default();
        b[145] = r.robot_type;
        b[146] = r.axis;
        b[147] = r.master_id;
        b[148] = r.slave_id;
        b[151..181].copy_from_slice(&padded_ascii(&r.version, 30));
        write_f32s(&mut b, 181, &r.tcp_limits);
        write_f32s(&mut b, 201, &r.joint_limits);
        b[229..243].copy_from_slice(&r.servo_codes);
        for (i, t) in r.temperatures.iter().enumerate() {
            b[245 + i] = *t as u8;
        }
        write_f32s(&mut b, 252, &[r.tcp_speed]);
        write_f32s(&mut b, 256, &r.joint_speeds);
        b[284..288].copy_from_slice(&r.counter.to_be_bytes());
        write_f32s(&mut b, 288, &r.world_offset);
        b[314] = r.is_simulation_robot;
        b[315] = r.collision_detection;
        write_f32s(&mut b, 355, &r.joint_currents);
        write_f32s(&mut b, 482, &r.axis_angle);
        b
    }

    /// Parses one complete frame of stream `kind`. Normal and rich frames are validated as the
    /// SDK does (announced length, state ≤ 9, mode ≤ 11, sensitivities ≤ 5).
    pub fn decode(kind: ReportKind, frame: &[u8]) -> Result<Report> {
        if frame.len() < 4 {
            return Err(XarmError::short("report length", 4, frame.len()));
        }
        let announced = u32::from_be_bytes([frame[0], frame[1], frame[2], frame[3]]) as usize;
        if announced != frame.len() {
            return Err(XarmError::malformed(format!(
                "report announces {announced} bytes but has {}",
                frame.len()
            )));
        }
        let need = match kind {
            ReportKind::Real => HEADER_LEN,
            ReportKind::Normal => NORMAL_LEN,
            ReportKind::Rich => RICH_MIN_LEN,
        };
        if frame.len() < need {
            return Err(XarmError::short("report frame", need, frame.len()));
        }
        if frame.len() > MAX_REPORT_LEN {
            return Err(XarmError::Oversized { len: frame.len(), max: MAX_REPORT_LEN });
        }
        let b = frame;
        let header = ReportHeader {
            state: b[4] & 0x0F,
            mode: b[4] >> 4,
            cmd_num: u16::from_be_bytes([b[5], b[6]]),
            joints: read_f32s(b, 7),
            pose: read_f32s(b, 35),
            torques: read_f32s(b, 59),
        };
        let mut report = Report { kind, header, normal: None, rich: None, ft: None };
        if kind == ReportKind::Real {
            if b.len() >= REAL_FT_LEN {
                report.ft = Some([read_f32s(b, 87), read_f32s(b, 111)]);
            }
            return Ok(report);
        }
        let normal = NormalFields {
            brake: b[87],
            enable: b[88],
            error: b[89],
            warn: b[90],
            tcp_offset: read_f32s(b, 91),
            tcp_load: read_f32s(b, 115),
            collision_sensitivity: b[131],
            teach_sensitivity: b[132],
            gravity: read_f32s(b, 133),
        };
        if header.state > 9
            || header.mode > 11
            || normal.collision_sensitivity > 5
            || normal.teach_sensitivity > 5
        {
            return Err(XarmError::malformed(format!(
                "report state {} / mode {} / sensitivities {} {} out of range",
                header.state, header.mode, normal.collision_sensitivity, normal.teach_sensitivity
            )));
        }
        report.normal = Some(normal);
        if kind == ReportKind::Rich {
            let at = |off: usize, n: usize| b.len() >= off + n;
            let mut r = RichFields {
                robot_type: b[145],
                axis: b[146],
                master_id: b[147],
                slave_id: b[148],
                version: unpad_ascii(&b[151..181]),
                tcp_limits: read_f32s(b, 181),
                joint_limits: read_f32s(b, 201),
                ..RichFields::default()
            };
            r.servo_codes.copy_from_slice(&b[229..243]);
            if at(245, 7) {
                for (i, t) in r.temperatures.iter_mut().enumerate() {
                    *t = b[245 + i] as i8;
                }
            }
            if at(252, 32) {
                r.tcp_speed = read_f32s::<1>(b, 252)[0];
                r.joint_speeds = read_f32s(b, 256);
            }
            if at(284, 4) {
                r.counter = u32::from_be_bytes([b[284], b[285], b[286], b[287]]);
            }
            if at(288, 24) {
                r.world_offset = read_f32s(b, 288);
            }
            if at(314, 2) {
                r.is_simulation_robot = b[314];
                r.collision_detection = b[315];
            }
            if at(355, 28) {
                r.joint_currents = read_f32s(b, 355);
            }
            if at(482, 12) {
                r.axis_angle = read_f32s(b, 482);
            }
            report.rich = Some(r);
        }
        Ok(report)
    }
}

/// Reassembles length-prefixed report frames from a byte stream.
#[derive(Debug, Default)]
pub struct ReportBuffer {
    buf: Vec<u8>,
}

impl ReportBuffer {
    /// An empty buffer.
    pub fn new() -> ReportBuffer {
        ReportBuffer::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete frame, `None` when more bytes are needed, or an error for an announced
    /// length below [`HEADER_LEN`] or above [`MAX_REPORT_LEN`] (the stream cannot be resynchronised
    /// then: reconnect).
    pub fn next_frame(&mut self) -> Result<Option<Vec<u8>>> {
        if self.buf.len() < 4 {
            return Ok(None);
        }
        let len = u32::from_be_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]) as usize;
        if len < HEADER_LEN {
            return Err(XarmError::malformed(format!(
                "report length {len} below the {HEADER_LEN}-byte header"
            )));
        }
        if len > MAX_REPORT_LEN {
            return Err(XarmError::Oversized { len, max: MAX_REPORT_LEN });
        }
        if self.buf.len() < len {
            return Ok(None);
        }
        Ok(Some(self.buf.drain(..len).collect()))
    }
}
