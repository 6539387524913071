//! Register dispatch of the simulated controller: every request gets an answer (§9.2) — typed
//! replies for the registers modelled here, an empty status-only reply for the others (with the
//! "invalid" bit for motion registers that are not modelled, so that nothing pretends to move).

use std::sync::Arc;

use regen_core::sim::kinematics::{DOF, IkSolver, JOINT_LIMITS};

use super::arm::{
    Arm, FeedbackSink, FeedbackTicket, JOINT_ACC_MAX, JOINT_SPEED_MAX, MODE_CARTESIAN_ONLINE,
    MODE_JOINT_ONLINE, MODE_POSITION, MODE_SERVO, Motion, QUEUE_CAPACITY, SERVO_LINEAR_SPEED_MAX,
    SERVO_MAX_DT, SERVO_MIN_DT, STATE_MOVING, STATE_PAUSED, STATE_READY, STATE_STOPPED, TCP_ACC_MAX, TCP_BOX,
    TCP_SPEED_MAX, VALID_MODES,
};
use crate::codec::frame::{PROTOCOL_HEARTBEAT, PROTOCOL_MODBUS};
use crate::codec::modbus::{self as mb, GRIPPER_SLAVE, HOST_TOOL, RtuRequest, RtuResponse, TOOL_BOARD};
use crate::codec::reply::{self, JointStates};
use crate::codec::{Command, MoveJoint, MoveLine, Request, Response, Status, register as reg};
use crate::error::{ControllerError, ControllerWarning};
use crate::pose::{fill_unspecified, pose_from_wire, pose_to_wire, remove_offset, wire_distance};

/// Per-connection state of the control socket.
#[derive(Default)]
pub struct Session {
    /// SET_FEEDBACK_TYPE bitmask of this connection.
    pub feedback_mask: u8,
    /// Where this connection's feedback frames go.
    pub sink: Option<Arc<dyn FeedbackSink>>,
}

/// What a handler produced: reply data and whether to set the "invalid / failed" bit.
struct Outcome {
    data: Vec<u8>,
    invalid: bool,
}

impl Outcome {
    fn ok(data: Vec<u8>) -> Outcome {
        Outcome { data, invalid: false }
    }
    fn empty() -> Outcome {
        Outcome::ok(Vec::new())
    }
    fn invalid() -> Outcome {
        Outcome { data: Vec::new(), invalid: true }
    }
}

/// Registers of motion commands the controller does not model (blended lines, tool-frame and
/// relative moves, axis-angle variants, velocity control): answered with the invalid bit.
const UNMODELLED_MOTION: [u8; 7] = [reg::MOVE_LINEB, reg::MOVE_LINE_TOOL, reg::MOVE_RELATIVE, 92, 93, 81, 82];

impl Arm {
    /// Answers one request; `None` for frames that get no answer (protocol-1 heartbeats).
    pub fn handle(&mut self, req: &Request, session: &mut Session) -> Option<Response> {
        match req.protocol {
            PROTOCOL_HEARTBEAT => return None,
            PROTOCOL_MODBUS => {
                // Standard Modbus TCP is not modelled: "illegal function" for whatever was asked.
                let function = req.params.first().copied().unwrap_or(0);
                let mut r = Response::to(req, Status(function | 0x80), vec![mb::EX_ILLEGAL_FUNCTION]);
                r.register = req.register;
                return Some(r);
            }
            _ => {}
        }
        let out = match Command::from_request(req) {
            Ok(cmd) => self.execute(&cmd, req, session),
            Err(_) => Outcome::invalid(),
        };
        let status = if out.invalid { self.status().with_invalid() } else { self.status() };
        Some(Response::to(req, status, out.data))
    }

    fn ticket(&self, req: &Request, session: &Session) -> Option<FeedbackTicket> {
        let sink = session.sink.clone()?;
        (session.feedback_mask != 0).then_some(FeedbackTicket {
            sink,
            tid: req.tid,
            protocol: req.protocol,
            register: req.register,
            mask: session.feedback_mask,
        })
    }

    fn execute(&mut self, cmd: &Command, req: &Request, session: &mut Session) -> Outcome {
        use Command as C;
        match cmd {
            C::GetVersion => Outcome::ok(self.cfg.version.encode()),
            C::GetRobotSn => Outcome::ok(self.cfg.robot_sn.encode()),
            C::GetState => Outcome::ok(vec![self.state]),
            C::GetCmdNum => Outcome::ok(reply::encode_cmdnum(self.cmd_num())),
            C::GetError => Outcome::ok(reply::encode_error_warn(self.error, self.warn)),
            C::CleanError => {
                if self.estop_pressed {
                    return Outcome::invalid();
                }
                self.error = 0;
                Outcome::empty()
            }
            C::CleanWarn => {
                self.warn = 0;
                Outcome::empty()
            }
            C::MotionEnable { joint, enable } => self.motion_enable(*joint, *enable),
            C::SetBrake { joint, on } => {
                let Some(bits) = joint_bits(*joint) else { return Outcome::invalid() };
                if *on {
                    self.brake_bits |= bits
                } else {
                    self.brake_bits &= !bits
                }
                self.system_reset();
                Outcome::empty()
            }
            C::SetState(s) => self.set_state(*s),
            C::SetMode { mode, .. } => {
                if !VALID_MODES.contains(mode) {
                    return Outcome::invalid();
                }
                self.mode = *mode;
                self.system_reset();
                Outcome::empty()
            }
            C::MoveLine(m) => self.move_line(m, req, session),
            C::MoveJoint(m) => self.move_joint(m, req, session),
            C::MoveHome { speed, acc, .. } => {
                let m = MoveJoint::new([0.0; DOF], *speed, *acc);
                self.move_joint(&m, req, session)
            }
            C::Sleep(secs) => {
                if self.mode != MODE_POSITION || !secs.is_finite() || *secs < 0.0 {
                    return Outcome::invalid();
                }
                if !self.can_move() {
                    return Outcome::empty();
                }
                let (q, tcp) = (self.plan_q, self.plan_tcp);
                self.submit(Motion::Dwell(*secs), self.ticket(req, session), q, tcp);
                Outcome::empty()
            }
            C::ServoJ { joints, .. } => self.servo_joints(joints),
            C::ServoCartesian { pose, tool_coord, .. } => self.servo_cartesian(pose, *tool_coord >= 0.5),
            C::SetTcpOffset(p) => {
                if p.iter().any(|v| !v.is_finite()) {
                    return Outcome::invalid();
                }
                self.tcp_offset = *p;
                self.system_reset();
                Outcome::empty()
            }
            C::SetLoad(l) => {
                if l.iter().any(|v| !v.is_finite()) || l[0] < 0.0 {
                    return Outcome::invalid();
                }
                self.load = *l;
                self.system_reset();
                Outcome::empty()
            }
            C::SetCollisionSensitivity(s) | C::SetTeachSensitivity(s) if *s > 5 => Outcome::invalid(),
            C::SetCollisionSensitivity(s) => {
                self.collision_sensitivity = *s;
                self.system_reset();
                Outcome::empty()
            }
            C::SetTeachSensitivity(s) => {
                self.teach_sensitivity = *s;
                self.system_reset();
                Outcome::empty()
            }
            C::GetTcpPose => Outcome::ok(reply::encode_f32s(&self.tcp_wire())),
            C::GetJointPos { num: None } => Outcome::ok(reply::encode_f32s(&self.joints)),
            C::GetJointPos { num: Some(n) } => {
                let s = JointStates {
                    positions: self.joints,
                    velocities: self.joint_speeds,
                    efforts: [0.0; DOF],
                };
                Outcome::ok(s.encode(*n))
            }
            C::GetIk { pose, .. } => {
                let target = remove_offset(&pose_from_wire(pose), &self.tcp_offset);
                let r = IkSolver::default().solve(&self.joints, &target, 0.0);
                Outcome { data: reply::encode_f32s(&r.q), invalid: !r.converged }
            }
            C::GetFk(q) => Outcome::ok(reply::encode_f32s(&pose_to_wire(&self.tcp_of(q)))),
            C::IsJointLimit(q) => Outcome::ok(vec![u8::from(!Arm::within_limits(q))]),
            C::IsTcpLimit(p) => Outcome::ok(vec![u8::from(!in_tcp_box(p))]),
            C::GetDh => Outcome::ok(reply::encode_f32s(&dh_table())),
            C::Rs485Rtu { host, pdu } => self.rs485(*host, pdu),
            C::TgpioRead16 { bid, addr } => {
                match (*bid == TOOL_BOARD).then(|| self.tool.read(*addr)).flatten() {
                    Some(v) => Outcome::ok(reply::encode_tgpio_value(v)),
                    None => Outcome::invalid(),
                }
            }
            C::TgpioWrite16 { bid, addr, value, .. } => {
                if *bid == TOOL_BOARD && self.tool.write(*addr, *value) {
                    Outcome::empty()
                } else {
                    Outcome::invalid()
                }
            }
            C::SetFeedbackType(mask) => {
                session.feedback_mask = *mask;
                Outcome::empty()
            }
            C::FeedbackCheck => Outcome::empty(),
            C::Other { register, .. } if UNMODELLED_MOTION.contains(register) => Outcome::invalid(),
            C::Other { .. } => Outcome::empty(),
        }
    }

    fn motion_enable(&mut self, joint: u8, enable: bool) -> Outcome {
        let Some(bits) = joint_bits(joint) else { return Outcome::invalid() };
        if enable && self.estop_pressed {
            return Outcome::invalid();
        }
        if enable {
            self.enable_bits |= bits;
            self.brake_bits |= bits;
        } else {
            self.enable_bits &= !bits;
            self.brake_bits &= !bits;
        }
        self.system_reset();
        Outcome::empty()
    }

    fn set_state(&mut self, s: u8) -> Outcome {
        match s {
            0 => {
                if self.error != 0 || !self.all_enabled() {
                    return Outcome::empty();
                }
                let busy = self.active.is_some() || !self.queue.is_empty();
                self.state = if busy { STATE_MOVING } else { STATE_READY };
            }
            3 => {
                if matches!(self.state, STATE_MOVING | STATE_READY) {
                    self.state = STATE_PAUSED;
                }
            }
            4 => {
                self.clear_motion();
                self.state = STATE_STOPPED;
            }
            6 => self.decelerate(),
            _ => return Outcome::invalid(),
        }
        Outcome::empty()
    }

    /// Common checks of a planned motion command; `Err` is the reply to give.
    fn motion_gate(&mut self, planned_mode: bool) -> Result<(), Outcome> {
        if !planned_mode {
            return Err(Outcome::invalid());
        }
        if !self.can_move() {
            // Status bit 0x10 (states 4/5) or 0x40 tells the client why.
            return Err(Outcome::empty());
        }
        if self.mode == MODE_POSITION && self.queue.len() >= QUEUE_CAPACITY {
            self.warning(ControllerWarning::CacheFull);
            return Err(Outcome::invalid());
        }
        Ok(())
    }

    fn move_line(&mut self, m: &MoveLine, req: &Request, session: &Session) -> Outcome {
        let flags = m.flags.unwrap_or_default();
        if flags.only_check > 0 {
            // Reachability check only: 3 bytes, the third is the result (0 = ok).
            let target = fill_unspecified(&m.pose, &pose_to_wire(&self.plan_tcp));
            let flange = remove_offset(&pose_from_wire(&target), &self.tcp_offset);
            let ok = self.ik.solve(&self.plan_q, &flange, 0.0).converged;
            return Outcome::ok(vec![0, 0, u8::from(!ok)]);
        }
        if flags.tool_coord || flags.axis_angle {
            return Outcome::invalid();
        }
        if let Err(o) = self.motion_gate(matches!(self.mode, MODE_POSITION | MODE_CARTESIAN_ONLINE)) {
            return o;
        }
        let (Some(speed), Some(acc)) = (param(m.speed, 0.1, TCP_SPEED_MAX), param(m.acc, 1.0, TCP_ACC_MAX))
        else {
            self.warning(ControllerWarning::Parameter);
            return Outcome::invalid();
        };
        let (from_q, from_tcp) = self.plan_origin();
        let target = fill_unspecified(&m.pose, &pose_to_wire(&from_tcp));
        let tcp = pose_from_wire(&target);
        let Some(end_q) = super::motion::solve(&from_q, &remove_offset(&tcp, &self.tcp_offset), &self.ik)
        else {
            self.warning(ControllerWarning::NoSolution);
            return Outcome::invalid();
        };
        let ticket = self.ticket(req, session);
        self.submit(Motion::Line { to: tcp, speed, acc }, ticket, end_q, tcp);
        Outcome::empty()
    }

    fn move_joint(&mut self, m: &MoveJoint, req: &Request, session: &Session) -> Outcome {
        if let Err(o) = self.motion_gate(matches!(self.mode, MODE_POSITION | MODE_JOINT_ONLINE)) {
            return o;
        }
        let (Some(speed), Some(acc)) =
            (param(m.speed, 1e-4, JOINT_SPEED_MAX), param(m.acc, 0.01, JOINT_ACC_MAX))
        else {
            self.warning(ControllerWarning::Parameter);
            return Outcome::invalid();
        };
        let (from_q, _) = self.plan_origin();
        let to = fill_unspecified(&m.joints, &from_q);
        if !Arm::within_limits(&to) {
            self.fault(ControllerError::JointLimit);
            return Outcome::invalid();
        }
        let to = clamp_joints(&to);
        let ticket = self.ticket(req, session);
        let tcp = self.tcp_of(&to);
        self.submit(Motion::Joint { to, speed, acc }, ticket, to, tcp);
        Outcome::empty()
    }

    /// Where a new motion starts: the end of the queue (mode 0) or the current pose (modes 6/7).
    fn plan_origin(&self) -> ([f32; DOF], regen_core::sim::Pose) {
        if self.mode == MODE_POSITION { (self.plan_q, self.plan_tcp) } else { (self.joints, self.tcp_pose()) }
    }

    /// Servo timing: seconds since the previous servo command, clamped to the servo period range.
    fn servo_dt(&mut self) -> f64 {
        let dt = self.servo_last.map_or(SERVO_MAX_DT, |t| (self.time - t).clamp(SERVO_MIN_DT, SERVO_MAX_DT));
        self.servo_last = Some(self.time);
        dt
    }

    fn servo_gate(&self) -> bool {
        self.mode == MODE_SERVO
            && self.error == 0
            && self.all_enabled()
            && matches!(self.state, STATE_MOVING | STATE_READY)
    }

    fn servo_joints(&mut self, joints: &[f32; DOF]) -> Outcome {
        if self.mode != MODE_SERVO {
            return Outcome::invalid();
        }
        if !self.servo_gate() {
            return Outcome::empty();
        }
        let target = fill_unspecified(joints, &self.joints);
        if !Arm::within_limits(&target) {
            self.fault(ControllerError::JointLimit);
            return Outcome::invalid();
        }
        let target = clamp_joints(&target);
        self.servo_jump(target, None)
    }

    fn servo_cartesian(&mut self, pose: &[f32; 6], tool_coord: bool) -> Outcome {
        if self.mode != MODE_SERVO {
            return Outcome::invalid();
        }
        if !self.servo_gate() {
            return Outcome::empty();
        }
        let current = self.tcp_wire();
        let mut target = if tool_coord {
            let step: [f32; 6] = std::array::from_fn(|i| if pose[i].is_finite() { pose[i] } else { 0.0 });
            pose_to_wire(&self.tcp_pose().mul(&pose_from_wire(&step)))
        } else {
            fill_unspecified(pose, &current)
        };
        for (v, (lo, hi)) in target.iter_mut().zip(TCP_BOX) {
            *v = v.clamp(lo, hi);
        }
        let flange = remove_offset(&pose_from_wire(&target), &self.tcp_offset);
        let r = self.ik.solve(&self.joints, &flange, 0.0);
        if !r.converged {
            // Out of reach: go as far as the (clipped) best solution and say so.
            self.warning(ControllerWarning::NoSolution);
        }
        self.servo_jump(r.q, Some(wire_distance(&current, &target)))
    }

    /// Jumps the joints to a servo target after the speed checks (C60 linear, C24 joint).
    fn servo_jump(&mut self, q: [f32; DOF], linear_mm: Option<f32>) -> Outcome {
        let dt = self.servo_dt();
        if let Some(d) = linear_mm {
            if f64::from(d) / dt > f64::from(SERVO_LINEAR_SPEED_MAX) {
                self.fault(ControllerError::ServoLinearSpeed);
                return Outcome::invalid();
            }
        }
        let step = self.joints.iter().zip(&q).fold(0.0f32, |m, (a, b)| m.max((b - a).abs()));
        if f64::from(step) / dt > f64::from(self.cfg.joint_speed_max) * 1.05 {
            self.fault(ControllerError::SpeedLimit);
            return Outcome::invalid();
        }
        for (i, v) in self.joint_speeds.iter_mut().enumerate() {
            *v = ((q[i] - self.joints[i]) as f64 / dt) as f32;
        }
        self.joints = q;
        self.plan_q = q;
        self.plan_tcp = self.tcp_pose();
        self.state = STATE_MOVING;
        Outcome::empty()
    }

    fn rs485(&mut self, host: u8, pdu: &[u8]) -> Outcome {
        if host != HOST_TOOL || !self.tool.gripper_reachable() || pdu.first() != Some(&GRIPPER_SLAVE) {
            // No device answered on that bus.
            return Outcome::invalid();
        }
        let resp = match RtuRequest::decode(pdu) {
            Ok(Ok(r)) => self.gripper.handle(&r),
            Ok(Err(function)) => {
                RtuResponse::Exception { slave: GRIPPER_SLAVE, function, code: mb::EX_ILLEGAL_FUNCTION }
            }
            Err(_) => return Outcome::invalid(),
        };
        Outcome::ok(reply::encode_rs485(host, &resp.encode()))
    }
}

/// A speed or acceleration parameter: `None` when not a positive finite number, else clamped.
fn param(v: f32, lo: f32, hi: f32) -> Option<f32> {
    (v.is_finite() && v > 0.0).then(|| v.clamp(lo, hi))
}

fn clamp_joints(q: &[f32; DOF]) -> [f32; DOF] {
    std::array::from_fn(|i| q[i].clamp(JOINT_LIMITS[i].0, JOINT_LIMITS[i].1))
}

fn joint_bits(joint: u8) -> Option<u8> {
    match joint {
        8 => Some(0xFF),
        1..=7 => Some(1 << (joint - 1)),
        _ => None,
    }
}

fn in_tcp_box(p: &[f32; 6]) -> bool {
    p.iter().take(3).zip(TCP_BOX).all(|(v, (lo, hi))| *v >= lo && *v <= hi)
        && p[3..].iter().all(|a| a.abs() <= std::f32::consts::PI + 1e-4)
}

/// GET_DH: `[theta offset, d (mm), alpha (rad), a (mm)]` per joint (the Modified D-H table, §5.1).
fn dh_table() -> [f32; 28] {
    use std::f32::consts::FRAC_PI_2 as H;
    let rows: [[f32; 4]; DOF] = [
        [0.0, 267.0, 0.0, 0.0],
        [0.0, 0.0, -H, 0.0],
        [0.0, 293.0, H, 0.0],
        [0.0, 0.0, H, 52.5],
        [0.0, 342.5, H, 77.5],
        [0.0, 0.0, H, 0.0],
        [0.0, 97.0, -H, 76.0],
    ];
    let mut out = [0.0; 28];
    for (i, v) in rows.iter().flatten().enumerate() {
        out[i] = *v;
    }
    out
}
