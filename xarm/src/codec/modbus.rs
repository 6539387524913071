//! Modbus-RTU PDUs (without CRC) tunnelled through register 124 to the xArm Gripper, and the
//! gripper's register map (`docs/xarm-protocol.md` §3.6). Modbus values are big-endian.

use super::wire::Cursor;
use crate::error::{Result, XarmError};

/// RS485 host id of the robot's tool connector (where the gripper sits).
pub const HOST_TOOL: u8 = 9;
/// RS485 host id of the control box.
pub const HOST_CONTROL_BOX: u8 = 11;
/// Board id of the tool board for registers 127/128.
pub const TOOL_BOARD: u8 = 9;
/// Modbus slave id of the xArm Gripper.
pub const GRIPPER_SLAVE: u8 = 8;

/// Tool-board register: Modbus baud-rate index (read through 128).
pub const TOOL_BAUD: u16 = 0x0A0B;
/// Tool-board register: baud-rate index write address (through 127).
pub const TOOL_BAUD_WRITE: u16 = 0x1A0B;
/// Tool-board register: soft reboot (write 1).
pub const TOOL_SOFT_REBOOT: u16 = 0x0607;
/// Baud-rate index of 2 Mbit/s, the gripper's default (table of §3.6).
pub const BAUD_INDEX_2M: i32 = 11;

/// Gripper register: status (bits 0–1: 0 stopped, 1 moving, 2 grasped).
pub const GRIPPER_STATUS: u16 = 0x0000;
/// Gripper register: error code.
pub const GRIPPER_ERROR: u16 = 0x000F;
/// Gripper register: enable (1) / disable (0).
pub const GRIPPER_ENABLE: u16 = 0x0100;
/// Gripper register: control mode (0 = position).
pub const GRIPPER_MODE: u16 = 0x0101;
/// Gripper register: clear error (write 1).
pub const GRIPPER_CLEAR_ERROR: u16 = 0x0109;
/// Gripper register: position speed, r/min.
pub const GRIPPER_SPEED: u16 = 0x0303;
/// Gripper registers 0x0700–0x0701: target position (int32 BE, high word first).
pub const GRIPPER_TARGET: u16 = 0x0700;
/// Gripper registers 0x0702–0x0703: current position (int32 BE).
pub const GRIPPER_POSITION: u16 = 0x0702;
/// Gripper registers 0x0801–0x0803: firmware major, minor, revision.
pub const GRIPPER_VERSION: u16 = 0x0801;
/// Gripper register: set zero (debug only).
pub const GRIPPER_ZERO: u16 = 0x0817;

/// Modbus function: read holding registers.
pub const FN_READ_HOLDING: u8 = 0x03;
/// Modbus function: write single register.
pub const FN_WRITE_SINGLE: u8 = 0x06;
/// Modbus function: write multiple registers.
pub const FN_WRITE_MULTIPLE: u8 = 0x10;

/// Modbus exception: illegal function.
pub const EX_ILLEGAL_FUNCTION: u8 = 0x01;
/// Modbus exception: illegal data address.
pub const EX_ILLEGAL_ADDRESS: u8 = 0x02;
/// Modbus exception: illegal data value.
pub const EX_ILLEGAL_VALUE: u8 = 0x03;

/// The most registers one request may read (Modbus limit 125).
pub const MAX_READ: u16 = 125;
/// The most registers one request may write (Modbus limit 123).
pub const MAX_WRITE: u16 = 123;

/// A Modbus request PDU for a slave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RtuRequest {
    /// Function 0x03.
    ReadHolding {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Register count (1–125).
        count: u16,
    },
    /// Function 0x06.
    WriteSingle {
        /// Slave id.
        slave: u8,
        /// Register.
        addr: u16,
        /// Value.
        value: u16,
    },
    /// Function 0x10.
    WriteMultiple {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Values (1–123).
        values: Vec<u16>,
    },
}

impl RtuRequest {
    /// The slave id.
    pub fn slave(&self) -> u8 {
        match self {
            RtuRequest::ReadHolding { slave, .. }
            | RtuRequest::WriteSingle { slave, .. }
            | RtuRequest::WriteMultiple { slave, .. } => *slave,
        }
    }

    /// The function code.
    pub fn function(&self) -> u8 {
        match self {
            RtuRequest::ReadHolding { .. } => FN_READ_HOLDING,
            RtuRequest::WriteSingle { .. } => FN_WRITE_SINGLE,
            RtuRequest::WriteMultiple { .. } => FN_WRITE_MULTIPLE,
        }
    }

    /// The PDU bytes: slave, function, data (no CRC).
    pub fn encode(&self) -> Vec<u8> {
        let mut v = vec![self.slave(), self.function()];
        match self {
            RtuRequest::ReadHolding { addr, count, .. } => {
                v.extend_from_slice(&addr.to_be_bytes());
                v.extend_from_slice(&count.to_be_bytes());
            }
            RtuRequest::WriteSingle { addr, value, .. } => {
                v.extend_from_slice(&addr.to_be_bytes());
                v.extend_from_slice(&value.to_be_bytes());
            }
            RtuRequest::WriteMultiple { addr, values, .. } => {
                v.extend_from_slice(&addr.to_be_bytes());
                v.extend_from_slice(&(values.len() as u16).to_be_bytes());
                v.push((values.len() * 2) as u8);
                for x in values {
                    v.extend_from_slice(&x.to_be_bytes());
                }
            }
        }
        v
    }

    /// Parses a PDU. An unsupported function is `Ok(Err(function))` so that the slave can answer
    /// with an "illegal function" exception; a broken PDU is an error.
    pub fn decode(pdu: &[u8]) -> Result<std::result::Result<RtuRequest, u8>> {
        let mut c = Cursor::new(pdu, "Modbus-RTU request");
        let slave = c.u8()?;
        let function = c.u8()?;
        let req = match function {
            FN_READ_HOLDING => {
                let (addr, count) = (c.u16_be()?, c.u16_be()?);
                if count == 0 || count > MAX_READ {
                    return Err(XarmError::malformed(format!("Modbus read of {count} registers")));
                }
                RtuRequest::ReadHolding { slave, addr, count }
            }
            FN_WRITE_SINGLE => RtuRequest::WriteSingle { slave, addr: c.u16_be()?, value: c.u16_be()? },
            FN_WRITE_MULTIPLE => {
                let (addr, count, bytes) = (c.u16_be()?, c.u16_be()?, c.u8()?);
                if count == 0 || count > MAX_WRITE || usize::from(bytes) != usize::from(count) * 2 {
                    return Err(XarmError::malformed(format!(
                        "Modbus write of {count} registers with {bytes} data bytes"
                    )));
                }
                let values = (0..count).map(|_| c.u16_be()).collect::<Result<Vec<_>>>()?;
                RtuRequest::WriteMultiple { slave, addr, values }
            }
            other => return Ok(Err(other)),
        };
        c.finish()?;
        Ok(Ok(req))
    }
}

/// A Modbus response PDU from a slave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RtuResponse {
    /// Answer to 0x03.
    ReadHolding {
        /// Slave id.
        slave: u8,
        /// The registers read.
        values: Vec<u16>,
    },
    /// Answer to 0x06 (an echo).
    WriteSingle {
        /// Slave id.
        slave: u8,
        /// Register.
        addr: u16,
        /// Value.
        value: u16,
    },
    /// Answer to 0x10.
    WriteMultiple {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Registers written.
        count: u16,
    },
    /// An exception (function | 0x80, code).
    Exception {
        /// Slave id.
        slave: u8,
        /// The request's function code (without the 0x80 bit).
        function: u8,
        /// Exception code.
        code: u8,
    },
}

impl RtuResponse {
    /// The PDU bytes (no CRC).
    pub fn encode(&self) -> Vec<u8> {
        match self {
            RtuResponse::ReadHolding { slave, values } => {
                let mut v = vec![*slave, FN_READ_HOLDING, (values.len() * 2) as u8];
                for x in values {
                    v.extend_from_slice(&x.to_be_bytes());
                }
                v
            }
            RtuResponse::WriteSingle { slave, addr, value } => {
                let mut v = vec![*slave, FN_WRITE_SINGLE];
                v.extend_from_slice(&addr.to_be_bytes());
                v.extend_from_slice(&value.to_be_bytes());
                v
            }
            RtuResponse::WriteMultiple { slave, addr, count } => {
                let mut v = vec![*slave, FN_WRITE_MULTIPLE];
                v.extend_from_slice(&addr.to_be_bytes());
                v.extend_from_slice(&count.to_be_bytes());
                v
            }
            RtuResponse::Exception { slave, function, code } => vec![*slave, function | 0x80, *code],
        }
    }

    /// Parses a response PDU.
    pub fn decode(pdu: &[u8]) -> Result<RtuResponse> {
        let mut c = Cursor::new(pdu, "Modbus-RTU response");
        let slave = c.u8()?;
        let function = c.u8()?;
        let resp = match function {
            f if f & 0x80 != 0 => RtuResponse::Exception { slave, function: f & 0x7F, code: c.u8()? },
            FN_READ_HOLDING => {
                let n = c.u8()?;
                if n % 2 != 0 {
                    return Err(XarmError::malformed(format!("Modbus read reply with {n} data bytes")));
                }
                let values = (0..n / 2).map(|_| c.u16_be()).collect::<Result<Vec<_>>>()?;
                RtuResponse::ReadHolding { slave, values }
            }
            FN_WRITE_SINGLE => RtuResponse::WriteSingle { slave, addr: c.u16_be()?, value: c.u16_be()? },
            FN_WRITE_MULTIPLE => RtuResponse::WriteMultiple { slave, addr: c.u16_be()?, count: c.u16_be()? },
            other => return Err(XarmError::malformed(format!("Modbus function {other:#04x} in a reply"))),
        };
        c.finish()?;
        Ok(resp)
    }
}

/// Splits an int32 into two big-endian registers, high word first.
pub fn i32_to_regs(v: i32) -> [u16; 2] {
    let u = v as u32;
    [(u >> 16) as u16, u as u16]
}

/// Joins two registers (high word first) into an int32.
pub fn regs_to_i32(hi: u16, lo: u16) -> i32 {
    ((u32::from(hi) << 16) | u32::from(lo)) as i32
}
