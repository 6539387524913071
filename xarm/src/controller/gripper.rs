//! The simulated xArm Gripper (Modbus-RTU slave 8 behind tool RS485 host 9) and the tool board's
//! registers that the SDK touches (`docs/xarm-protocol.md` §3.6, §9.6).
//!
//! Positions are xArm units, 0 = closed, [`hand::GRIPPER_OPEN`] = 850 = fully open, the same
//! scale as the core simulator's gripper ([`hand::gap_of_units`] gives the finger gap).

use regen_core::sim::hand;

use crate::codec::modbus::{
    self as mb, BAUD_INDEX_2M, GRIPPER_SLAVE, RtuRequest, RtuResponse, TOOL_BAUD, TOOL_BAUD_WRITE,
    TOOL_SOFT_REBOOT,
};
use crate::error::GripperError;

/// Gripper firmware version reported in registers 0x0801–0x0803 (≥ 3.4.3 has the status register).
pub const FIRMWARE: [u16; 3] = [3, 4, 3];
/// The largest position speed, r/min.
pub const MAX_SPEED_RPM: u16 = 5000;
/// Finger travel at [`MAX_SPEED_RPM`], units/s: the core simulator's per-step travel
/// ([`hand::GRIPPER_SPEED`]) at its 20 Hz control rate. Slower speeds scale linearly.
pub const MAX_UNITS_PER_S: f32 = hand::GRIPPER_SPEED * 20.0;
/// Targets below this (units) or above `GRIPPER_OPEN − TARGET_MIN` are refused with error G25;
/// targets in between are clipped to 0..=850 (hardware accepts slightly negative targets).
pub const TARGET_MIN: i32 = -10;

/// Gripper state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gripper {
    /// Motor enabled (register 0x0100).
    pub enabled: bool,
    /// Control mode (register 0x0101; 0 = position).
    pub mode: u16,
    /// Position speed, r/min (register 0x0303).
    pub speed_rpm: u16,
    /// Commanded target, units (as written, before clipping).
    pub target: i32,
    /// Actual position, units.
    pub position: f32,
    /// Error code (register 0x000F).
    pub error: u8,
    /// Whether the fingers moved in the last step.
    pub moving: bool,
}

impl Default for Gripper {
    fn default() -> Self {
        let open = hand::GRIPPER_OPEN as i32;
        Gripper {
            enabled: false,
            mode: 0,
            speed_rpm: MAX_SPEED_RPM,
            target: open,
            position: hand::GRIPPER_OPEN,
            error: 0,
            moving: false,
        }
    }
}

impl Gripper {
    /// Finger gap, metres (the core simulator's mapping).
    pub fn gap(&self) -> f32 {
        hand::gap_of_units(self.position)
    }

    /// The status register: 1 moving, 0 stopped (the controller has no objects, so never 2).
    pub fn status(&self) -> u16 {
        u16::from(self.moving)
    }

    /// Moves the fingers toward the target for `dt` seconds (only when enabled, in position mode
    /// and without error).
    pub fn step(&mut self, dt: f32) {
        let goal = (self.target as f32).clamp(0.0, hand::GRIPPER_OPEN);
        if !self.enabled || self.mode != 0 || self.error != 0 {
            self.moving = false;
            return;
        }
        let rate =
            MAX_UNITS_PER_S * f32::from(self.speed_rpm.clamp(1, MAX_SPEED_RPM)) / f32::from(MAX_SPEED_RPM);
        let d = goal - self.position;
        let stepped = d.clamp(-rate * dt, rate * dt);
        self.position += stepped;
        self.moving = stepped.abs() > 0.0;
        if (goal - self.position).abs() < 1e-3 {
            self.position = goal;
        }
    }

    fn read(&self, addr: u16) -> Option<u16> {
        let [pos_hi, pos_lo] = mb::i32_to_regs(self.position.round() as i32);
        let [tgt_hi, tgt_lo] = mb::i32_to_regs(self.target);
        Some(match addr {
            mb::GRIPPER_STATUS => self.status(),
            mb::GRIPPER_ERROR => u16::from(self.error),
            mb::GRIPPER_ENABLE => u16::from(self.enabled),
            mb::GRIPPER_MODE => self.mode,
            mb::GRIPPER_SPEED => self.speed_rpm,
            a if a == mb::GRIPPER_TARGET => tgt_hi,
            a if a == mb::GRIPPER_TARGET + 1 => tgt_lo,
            a if a == mb::GRIPPER_POSITION => pos_hi,
            a if a == mb::GRIPPER_POSITION + 1 => pos_lo,
            a if (mb::GRIPPER_VERSION..mb::GRIPPER_VERSION + 3).contains(&a) => {
                FIRMWARE[usize::from(a - mb::GRIPPER_VERSION)]
            }
            _ => return None,
        })
    }

    /// Applies writes to consecutive registers from `addr`; `Err(code)` is a Modbus exception.
    fn write(&mut self, addr: u16, values: &[u16]) -> Result<(), u8> {
        let writable = |a: u16| {
            matches!(
                a,
                mb::GRIPPER_ENABLE
                    | mb::GRIPPER_MODE
                    | mb::GRIPPER_CLEAR_ERROR
                    | mb::GRIPPER_SPEED
                    | mb::GRIPPER_ZERO
            ) || a == mb::GRIPPER_TARGET
                || a == mb::GRIPPER_TARGET + 1
        };
        let end = addr.checked_add(values.len() as u16).ok_or(mb::EX_ILLEGAL_ADDRESS)?;
        if !(addr..end).all(writable) {
            return Err(mb::EX_ILLEGAL_ADDRESS);
        }
        let [mut hi, mut lo] = mb::i32_to_regs(self.target);
        let mut target_written = false;
        for (i, &v) in values.iter().enumerate() {
            let a = addr + i as u16;
            match a {
                mb::GRIPPER_ENABLE => self.enabled = v != 0 && self.error == 0,
                mb::GRIPPER_MODE => self.mode = v,
                mb::GRIPPER_CLEAR_ERROR if v != 0 => self.error = 0,
                mb::GRIPPER_SPEED => self.speed_rpm = v,
                mb::GRIPPER_ZERO if v != 0 => self.position = 0.0,
                a if a == mb::GRIPPER_TARGET => (hi, target_written) = (v, true),
                a if a == mb::GRIPPER_TARGET + 1 => (lo, target_written) = (v, true),
                _ => {}
            }
        }
        if target_written {
            let t = mb::regs_to_i32(hi, lo);
            if t < TARGET_MIN || t > hand::GRIPPER_OPEN as i32 - TARGET_MIN {
                self.error = GripperError::CommandSoftLimit.code();
                self.enabled = false;
            } else {
                self.target = t;
            }
        }
        Ok(())
    }

    /// Answers one Modbus request addressed to the gripper.
    pub fn handle(&mut self, req: &RtuRequest) -> RtuResponse {
        let slave = GRIPPER_SLAVE;
        let exception = |function: u8, code: u8| RtuResponse::Exception { slave, function, code };
        match req {
            RtuRequest::ReadHolding { addr, count, .. } => {
                let mut values = Vec::with_capacity(usize::from(*count));
                for i in 0..*count {
                    match addr.checked_add(i).and_then(|a| self.read(a)) {
                        Some(v) => values.push(v),
                        None => return exception(mb::FN_READ_HOLDING, mb::EX_ILLEGAL_ADDRESS),
                    }
                }
                RtuResponse::ReadHolding { slave, values }
            }
            RtuRequest::WriteSingle { addr, value, .. } => match self.write(*addr, &[*value]) {
                Ok(()) => RtuResponse::WriteSingle { slave, addr: *addr, value: *value },
                Err(code) => exception(mb::FN_WRITE_SINGLE, code),
            },
            RtuRequest::WriteMultiple { addr, values, .. } => match self.write(*addr, values) {
                Ok(()) => RtuResponse::WriteMultiple { slave, addr: *addr, count: values.len() as u16 },
                Err(code) => exception(mb::FN_WRITE_MULTIPLE, code),
            },
        }
    }
}

/// The tool board's registers reachable through 127/128 (board id 9).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ToolBoard {
    /// Modbus baud-rate index; the gripper only answers at index 11 (2 Mbit/s).
    pub baud_index: i32,
}

impl Default for ToolBoard {
    fn default() -> Self {
        ToolBoard { baud_index: BAUD_INDEX_2M }
    }
}

impl ToolBoard {
    /// Reads a register (`None` = not modelled).
    pub fn read(&self, addr: u16) -> Option<i32> {
        match addr {
            TOOL_BAUD => Some(self.baud_index),
            // Digital in/out and analog in read as zero.
            0x0A14..=0x0A17 => Some(0),
            _ => None,
        }
    }

    /// Writes a register; false when not modelled.
    pub fn write(&mut self, addr: u16, value: f32) -> bool {
        match addr {
            TOOL_BAUD_WRITE if value.is_finite() && (0.0..=12.0).contains(&value) => {
                self.baud_index = value.round() as i32;
                true
            }
            TOOL_SOFT_REBOOT | 0x0A15 => true,
            _ => false,
        }
    }

    /// Whether the gripper can be reached (the baud rates match).
    pub fn gripper_reachable(&self) -> bool {
        self.baud_index == BAUD_INDEX_2M
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(g: &mut Gripper, addr: u16, values: &[u16]) -> RtuResponse {
        g.handle(&RtuRequest::WriteMultiple { slave: 8, addr, values: values.to_vec() })
    }

    #[test]
    fn moves_toward_target_only_when_enabled() {
        let mut g = Gripper::default();
        write(&mut g, mb::GRIPPER_TARGET, &mb::i32_to_regs(400));
        g.step(0.1);
        assert_eq!(g.position, 850.0);
        write(&mut g, mb::GRIPPER_ENABLE, &[1]);
        g.step(0.1);
        assert!((g.position - (850.0 - MAX_UNITS_PER_S * 0.1)).abs() < 1e-3);
        assert_eq!(g.status(), 1);
        for _ in 0..20 {
            g.step(0.1);
        }
        assert_eq!(g.position, 400.0);
        assert_eq!(g.status(), 0);
        let r = g.handle(&RtuRequest::ReadHolding { slave: 8, addr: mb::GRIPPER_POSITION, count: 2 });
        assert_eq!(r, RtuResponse::ReadHolding { slave: 8, values: vec![0, 400] });
    }

    #[test]
    fn out_of_range_target_is_a_gripper_error() {
        let mut g = Gripper::default();
        write(&mut g, mb::GRIPPER_ENABLE, &[1]);
        write(&mut g, mb::GRIPPER_TARGET, &mb::i32_to_regs(5000));
        assert_eq!(g.error, GripperError::CommandSoftLimit.code());
        assert!(!g.enabled);
        write(&mut g, mb::GRIPPER_CLEAR_ERROR, &[1]);
        assert_eq!(g.error, 0);
        let bad = g.handle(&RtuRequest::ReadHolding { slave: 8, addr: 0x1234, count: 1 });
        assert!(matches!(bad, RtuResponse::Exception { code: mb::EX_ILLEGAL_ADDRESS, .. }));
    }
}
