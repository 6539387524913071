//! The gripper calls of [`XarmClient`]: Modbus-RTU through the tool RS485 tunnel (register 124)
//! and the tool board's baud register (128), see `docs/xarm-protocol.md` §3.6.

use std::time::{Duration, Instant};

use super::XarmClient;
use crate::codec::modbus::{self as mb, GRIPPER_SLAVE, HOST_TOOL, RtuRequest, RtuResponse, TOOL_BOARD};
use crate::codec::{Command, register as reg, reply};
use crate::error::{GripperError, Result, XarmError};

impl XarmClient {
    /// One Modbus-RTU exchange with the gripper through the tool RS485 tunnel (register 124).
    pub fn gripper_rtu(&self, req: &RtuRequest) -> Result<RtuResponse> {
        let data = self.call(&Command::Rs485Rtu { host: HOST_TOOL, pdu: req.encode() })?;
        let (host, rtu) = reply::decode_rs485(&data)?;
        if host != HOST_TOOL {
            return Err(XarmError::BadReply {
                register: reg::RS485_RTU,
                why: format!("host id {host}, expected 9"),
            });
        }
        match RtuResponse::decode(&rtu)? {
            RtuResponse::Exception { function, code, .. } => Err(XarmError::BadReply {
                register: reg::RS485_RTU,
                why: format!("gripper answered Modbus exception {code} to function {function:#04x}"),
            }),
            r => Ok(r),
        }
    }

    fn gripper_write(&self, addr: u16, values: Vec<u16>) -> Result<()> {
        self.gripper_rtu(&RtuRequest::WriteMultiple { slave: GRIPPER_SLAVE, addr, values }).map(drop)
    }

    fn gripper_read(&self, addr: u16, count: u16) -> Result<Vec<u16>> {
        match self.gripper_rtu(&RtuRequest::ReadHolding { slave: GRIPPER_SLAVE, addr, count })? {
            RtuResponse::ReadHolding { values, .. } if values.len() == usize::from(count) => Ok(values),
            other => Err(XarmError::BadReply { register: reg::RS485_RTU, why: format!("{other:?}") }),
        }
    }

    /// The tool board's Modbus baud index (register 128, 0x0A0B); the gripper needs 11 (2 Mbit/s).
    pub fn tool_baud_index(&self) -> Result<i32> {
        reply::decode_tgpio_value(&self.call(&Command::TgpioRead16 { bid: TOOL_BOARD, addr: mb::TOOL_BAUD })?)
    }

    /// Gripper mode (0 = position).
    pub fn gripper_set_mode(&self, mode: u16) -> Result<()> {
        self.gripper_write(mb::GRIPPER_MODE, vec![mode])
    }

    /// Enables or disables the gripper motor.
    pub fn gripper_enable(&self, enable: bool) -> Result<()> {
        self.gripper_write(mb::GRIPPER_ENABLE, vec![u16::from(enable)])
    }

    /// Gripper position speed, r/min (1–5000).
    pub fn gripper_set_speed(&self, rpm: u16) -> Result<()> {
        self.gripper_write(mb::GRIPPER_SPEED, vec![rpm])
    }

    /// Gripper target, units (0 closed … 850 open). Does not wait.
    pub fn gripper_set_position(&self, units: i32) -> Result<()> {
        self.gripper_write(mb::GRIPPER_TARGET, mb::i32_to_regs(units).to_vec())
    }

    /// Gripper position, units.
    pub fn gripper_position(&self) -> Result<i32> {
        let v = self.gripper_read(mb::GRIPPER_POSITION, 2)?;
        Ok(mb::regs_to_i32(v[0], v[1]))
    }

    /// Gripper status: 0 stopped, 1 moving, 2 grasped.
    pub fn gripper_status(&self) -> Result<u16> {
        Ok(self.gripper_read(mb::GRIPPER_STATUS, 1)?[0] & 0x03)
    }

    /// The gripper's error, if any.
    pub fn gripper_error(&self) -> Result<Option<GripperError>> {
        let code = self.gripper_read(mb::GRIPPER_ERROR, 1)?[0];
        Ok((code != 0).then(|| GripperError::from_code(code.min(255) as u8)))
    }

    /// Clears the gripper's error.
    pub fn gripper_clean_error(&self) -> Result<()> {
        self.gripper_write(mb::GRIPPER_CLEAR_ERROR, vec![1])
    }

    /// Gripper firmware version (major, minor, revision).
    pub fn gripper_version(&self) -> Result<[u16; 3]> {
        let v = self.gripper_read(mb::GRIPPER_VERSION, 3)?;
        Ok([v[0], v[1], v[2]])
    }

    /// Moves the gripper to `units` and waits (status polling every 20 ms) until it stops.
    pub fn gripper_move_wait(&self, units: i32, timeout: Duration) -> Result<i32> {
        self.gripper_set_position(units)?;
        let deadline = Instant::now() + timeout;
        let mut seen_moving = false;
        loop {
            if let Some(e) = self.gripper_error()? {
                return Err(XarmError::Gripper(e));
            }
            let moving = self.gripper_status()? == 1;
            seen_moving |= moving;
            let pos = self.gripper_position()?;
            if !moving && (seen_moving || (pos - units.clamp(0, 850)).abs() <= 1) {
                return Ok(pos);
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Timeout { what: "the gripper to stop".into(), after: timeout });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
