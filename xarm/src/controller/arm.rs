//! The simulated arm: state machine (enable, modes, states, errors, e-stop), the mode-0 command
//! queue, modes 6/7 online replanning, mode-1 servo targets, and the time step that executes it
//! all (`docs/xarm-protocol.md` §6 and §9). Pure state: no sockets, no clocks.
//!
//! The arm is the core simulator's xArm7: joints within [`JOINT_LIMITS`], poses from its forward
//! kinematics ([`flange_pose`]) and Cartesian targets through its damped-least-squares
//! [`IkSolver`], so the pose a client reads back is our FK of the joints it reads back.

use std::collections::VecDeque;
use std::f32::consts::PI;
use std::sync::Arc;

use regen_core::sim::Pose;
use regen_core::sim::kinematics::{DOF, IkSolver, JOINT_LIMITS, READY_JOINTS, flange_pose};

use super::gripper::{Gripper, ToolBoard};
use super::motion::{Path, Profile, Track, track, tracking_ik};
use crate::codec::frame::{FEEDBACK_MOTION_FINISH, FEEDBACK_MOTION_START, Feedback, Status};
use crate::codec::report::{NormalFields, Report, ReportHeader, ReportKind, RichFields};
use crate::codec::{RobotSn, VersionInfo};
use crate::error::{ControllerError, ControllerWarning};
use crate::pose::{apply_offset, pose_to_wire};

/// Reported state 1: moving.
pub const STATE_MOVING: u8 = 1;
/// Reported state 2: ready / idle.
pub const STATE_READY: u8 = 2;
/// Reported state 3: paused.
pub const STATE_PAUSED: u8 = 3;
/// Reported state 4: stopped (entered on any error); needs SET_STATE(0).
pub const STATE_STOPPED: u8 = 4;
/// Reported state 5: mode or configuration changed ("system reset"); needs SET_STATE(0).
pub const STATE_RESET: u8 = 5;
/// Reported state 6: decelerating to a stop.
pub const STATE_DECELERATING: u8 = 6;

/// Mode 0: position (queued, planned by the controller).
pub const MODE_POSITION: u8 = 0;
/// Mode 1: servo (streamed targets, latest wins).
pub const MODE_SERVO: u8 = 1;
/// Mode 6: joint online planning (each joint move replans the running one).
pub const MODE_JOINT_ONLINE: u8 = 6;
/// Mode 7: Cartesian online planning (each line replans the running one).
pub const MODE_CARTESIAN_ONLINE: u8 = 7;
/// Modes SET_MODE accepts (2 joint teaching, 4/5 velocity: accepted, no motion is modelled).
pub const VALID_MODES: [u8; 7] = [0, 1, 2, 4, 5, 6, 7];

/// Maximum joint speed, rad/s (180°/s, §5.5).
pub const JOINT_SPEED_MAX: f32 = PI;
/// Maximum joint acceleration, rad/s².
pub const JOINT_ACC_MAX: f32 = 20.0;
/// Maximum TCP speed, mm/s.
pub const TCP_SPEED_MAX: f32 = 1000.0;
/// Maximum TCP acceleration, mm/s².
pub const TCP_ACC_MAX: f32 = 50_000.0;
/// Servo-mode linear speed limit, mm/s (error C60 above it).
pub const SERVO_LINEAR_SPEED_MAX: f32 = 1200.0;
/// Tolerance on the joint limits, rad (0.1°, as the SDK's own check).
pub const JOINT_LIMIT_TOL: f32 = 0.1 * PI / 180.0;
/// TCP position box (x, y, z min/max, mm) of the SDK's xArm7 table; servo targets are clipped to it.
pub const TCP_BOX: [(f32, f32); 3] = [(-750.0, 750.0), (-750.0, 750.0), (-400.0, 1000.0)];
/// Commands the mode-0 queue holds before it refuses with warning W11.
pub const QUEUE_CAPACITY: usize = 1024;
/// Servo commands are timed over at least this long, s (100 Hz streaming), for the speed checks.
pub const SERVO_MIN_DT: f64 = 0.01;
/// … and at most this long, s (a first command after a pause counts as 0.1 s).
pub const SERVO_MAX_DT: f64 = 0.1;
/// Joint speeds above `JOINT_SPEED_MAX` times this raise C24.
const SPEED_MARGIN: f32 = 1.05;

/// Where the controller pushes motion-feedback frames of a connection.
pub trait FeedbackSink: Send + Sync {
    /// Sends one frame (errors are the connection's problem).
    fn send(&self, frame: &[u8]);
}

/// A motion command's claim on feedback frames.
#[derive(Clone)]
pub struct FeedbackTicket {
    /// The connection's sink.
    pub sink: Arc<dyn FeedbackSink>,
    /// The command's transaction id.
    pub tid: u16,
    /// Its protocol id.
    pub protocol: u16,
    /// Its register.
    pub register: u8,
    /// The feedback types asked for when it was sent.
    pub mask: u8,
}

impl std::fmt::Debug for FeedbackTicket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FeedbackTicket(tid {}, register {}, mask {:#x})", self.tid, self.register, self.mask)
    }
}

/// Configuration of the simulated arm.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    /// What GET_VERSION answers.
    pub version: VersionInfo,
    /// What GET_ROBOT_SN answers.
    pub robot_sn: RobotSn,
    /// Joints at power-up, rad.
    pub initial_joints: [f32; DOF],
    /// TCP offset at power-up (mm, rad); 0 = the flange, as on a controller never configured.
    pub tcp_offset: [f32; 6],
    /// Joint speed guard, rad/s: faster motion raises C24. [`JOINT_SPEED_MAX`] (π, the xArm7's)
    /// unless a simulation lifts it on purpose.
    pub joint_speed_max: f32,
}

impl Default for ArmConfig {
    fn default() -> Self {
        ArmConfig {
            version: VersionInfo::simulated(),
            robot_sn: RobotSn { arm: "XS1304SIM00001".into(), control_box: "AC1303SIM00001".into() },
            initial_joints: READY_JOINTS,
            tcp_offset: [0.0; 6],
            joint_speed_max: JOINT_SPEED_MAX,
        }
    }
}

/// A queued motion.
#[derive(Clone, Debug)]
pub(super) enum Motion {
    /// A TCP line to a target TCP pose.
    Line { to: Pose, speed: f32, acc: f32 },
    /// A joint move.
    Joint { to: [f32; DOF], speed: f32, acc: f32 },
    /// A dwell, seconds.
    Dwell(f32),
}

#[derive(Clone, Debug)]
pub(super) struct Queued {
    pub motion: Motion,
    pub ticket: Option<FeedbackTicket>,
}

#[derive(Clone, Debug)]
pub(super) struct Active {
    pub path: Path,
    pub profile: Profile,
    pub ticket: Option<FeedbackTicket>,
}

/// The simulated arm and its end effector.
pub struct Arm {
    pub(super) cfg: ArmConfig,
    /// Actual joints, rad.
    pub joints: [f32; DOF],
    /// Joint speeds of the last step, rad/s.
    pub joint_speeds: [f32; DOF],
    /// Reported state (`STATE_*`).
    pub state: u8,
    /// Mode (`MODE_*`).
    pub mode: u8,
    /// Controller error code (0 = none).
    pub error: u8,
    /// Controller warning code (0 = none).
    pub warn: u8,
    /// Motor enable bits (bit i = joint i+1).
    pub enable_bits: u8,
    /// Motor brake bits (1 = released, as the report reads).
    pub brake_bits: u8,
    /// TCP offset (mm, rad).
    pub tcp_offset: [f32; 6],
    /// Payload (kg, mm).
    pub load: [f32; 4],
    /// Collision sensitivity 0–5.
    pub collision_sensitivity: u8,
    /// Teach sensitivity 0–5.
    pub teach_sensitivity: u8,
    /// The gripper.
    pub gripper: Gripper,
    /// The tool board.
    pub tool: ToolBoard,
    /// The physical e-stop button is pressed.
    pub estop_pressed: bool,
    pub(super) queue: VecDeque<Queued>,
    pub(super) active: Option<Active>,
    /// Joints and TCP pose where the queue will end.
    pub(super) plan_q: [f32; DOF],
    pub(super) plan_tcp: Pose,
    pub(super) servo_last: Option<f64>,
    pub(super) time: f64,
    pub(super) ik: IkSolver,
    pub(super) outbox: Vec<(Arc<dyn FeedbackSink>, Vec<u8>)>,
    pub(super) counter: u32,
}

impl Arm {
    /// A powered-up arm: state 4, mode 0, motors disabled (§9.3).
    pub fn new(cfg: ArmConfig) -> Arm {
        let joints = cfg.initial_joints;
        let tcp_offset = cfg.tcp_offset;
        let mut arm = Arm {
            cfg,
            joints,
            joint_speeds: [0.0; DOF],
            state: STATE_STOPPED,
            mode: MODE_POSITION,
            error: 0,
            warn: 0,
            enable_bits: 0,
            brake_bits: 0,
            tcp_offset,
            load: [0.0; 4],
            collision_sensitivity: 3,
            teach_sensitivity: 3,
            gripper: Gripper::default(),
            tool: ToolBoard::default(),
            estop_pressed: false,
            queue: VecDeque::new(),
            active: None,
            plan_q: joints,
            plan_tcp: Pose::IDENTITY,
            servo_last: None,
            time: 0.0,
            ik: tracking_ik(),
            outbox: Vec::new(),
            counter: 0,
        };
        arm.plan_tcp = arm.tcp_pose();
        arm
    }

    /// The configuration.
    pub fn config(&self) -> &ArmConfig {
        &self.cfg
    }

    /// Seconds simulated since power-up.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// TCP pose of joints `q` with the current TCP offset.
    pub fn tcp_of(&self, q: &[f32; DOF]) -> Pose {
        apply_offset(&flange_pose(q), &self.tcp_offset)
    }

    /// The current TCP pose.
    pub fn tcp_pose(&self) -> Pose {
        self.tcp_of(&self.joints)
    }

    /// The current TCP pose on the wire (mm, rad).
    pub fn tcp_wire(&self) -> [f32; 6] {
        pose_to_wire(&self.tcp_pose())
    }

    /// Whether all seven motors are enabled with brakes released.
    pub fn all_enabled(&self) -> bool {
        self.enable_bits & 0x7F == 0x7F && self.brake_bits & 0x7F == 0x7F
    }

    /// Queued commands, the running one included.
    pub fn cmd_num(&self) -> u16 {
        (self.queue.len() + usize::from(self.active.is_some())).min(usize::from(u16::MAX)) as u16
    }

    /// The status byte for replies: 0x10 in states 4/5, 0x20 with a warning, 0x40 with an error.
    pub fn status(&self) -> Status {
        Status::from_parts(matches!(self.state, STATE_STOPPED | STATE_RESET), self.warn != 0, self.error != 0)
    }

    /// Whether a motion command may be accepted now.
    pub(super) fn can_move(&self) -> bool {
        self.error == 0
            && self.all_enabled()
            && matches!(self.state, STATE_MOVING | STATE_READY | STATE_PAUSED)
    }

    /// Raises a controller error: state 4, mode 0, motion and queue dropped (§6).
    pub fn fault(&mut self, e: ControllerError) {
        self.error = e.code();
        self.clear_motion();
        self.state = STATE_STOPPED;
        self.mode = MODE_POSITION;
    }

    /// Sets a warning (motion continues).
    pub fn warning(&mut self, w: ControllerWarning) {
        self.warn = w.code();
    }

    /// Presses or releases the physical e-stop button: pressing cuts motor power (error C1,
    /// state 4, motors disabled); after release CLEAN_ERR, MOTION_EN and SET_STATE(0) recover.
    pub fn set_estop_button(&mut self, pressed: bool) {
        self.estop_pressed = pressed;
        if pressed {
            self.fault(ControllerError::EStopButton);
            self.enable_bits = 0;
            self.brake_bits = 0;
        }
    }

    /// Drops the running motion and the queue (their feedback is never sent).
    pub(super) fn clear_motion(&mut self) {
        self.queue.clear();
        self.active = None;
        self.joint_speeds = [0.0; DOF];
        self.plan_q = self.joints;
        self.plan_tcp = self.tcp_pose();
        self.servo_last = None;
    }

    /// "System reset" (enable, mode change, configuration change): stop and go to state 5, or
    /// stay in 4 while an error is present or a motor is off.
    pub(super) fn system_reset(&mut self) {
        self.clear_motion();
        self.state = if self.error != 0 || !self.all_enabled() { STATE_STOPPED } else { STATE_RESET };
    }

    fn push_feedback(&mut self, ticket: &Option<FeedbackTicket>, kind: u8, code: u8) {
        let Some(t) = ticket else { return };
        if t.mask & kind == 0 {
            return;
        }
        let fb = Feedback {
            tid: t.tid,
            protocol: t.protocol,
            status: self.status(),
            kind,
            register: t.register,
            task_id: 0,
            code,
            timestamp_us: (self.time * 1e6) as u64,
        };
        self.outbox.push((t.sink.clone(), fb.encode()));
    }

    /// Feedback frames produced since the last call, with their sinks.
    pub fn take_feedback(&mut self) -> Vec<(Arc<dyn FeedbackSink>, Vec<u8>)> {
        std::mem::take(&mut self.outbox)
    }

    /// Plans `motion` from the current joints.
    fn activate(&mut self, q: Queued, start_speed: f64) {
        let (path, profile) = match q.motion {
            Motion::Line { to, speed, acc } => {
                let from = self.tcp_pose();
                let len = Path::line_len(&from, &to);
                let path = Path::Line { from, to, offset: self.tcp_offset };
                (path, Profile::new(len, start_speed, f64::from(speed), f64::from(acc)))
            }
            Motion::Joint { to, speed, acc } => {
                let len = Path::joint_len(&self.joints, &to);
                let path = Path::Joint { from: self.joints, to };
                (path, Profile::new(len, start_speed, f64::from(speed), f64::from(acc)))
            }
            Motion::Dwell(secs) => (Path::Dwell, Profile::new(f64::from(secs), 1.0, 1.0, 1e12)),
        };
        self.push_feedback(&q.ticket, FEEDBACK_MOTION_START, 0);
        self.active = Some(Active { path, profile, ticket: q.ticket });
    }

    /// Queues (mode 0) or replans to (modes 6/7) a validated motion ending at `end_q` / `end_tcp`.
    pub(super) fn submit(
        &mut self,
        motion: Motion,
        ticket: Option<FeedbackTicket>,
        end_q: [f32; DOF],
        end_tcp: Pose,
    ) {
        if matches!(self.mode, MODE_JOINT_ONLINE | MODE_CARTESIAN_ONLINE) {
            // Online planning: the new target interrupts the running one, which is discarded.
            let speed = self.active.as_ref().map_or(0.0, |a| a.profile.speed);
            let same_kind = matches!(
                (&motion, self.active.as_ref().map(|a| &a.path)),
                (Motion::Line { .. }, Some(Path::Line { .. }))
                    | (Motion::Joint { .. }, Some(Path::Joint { .. }))
            );
            if let Some(old) = self.active.take() {
                self.push_feedback(&old.ticket, FEEDBACK_MOTION_FINISH, 2);
            }
            self.queue.clear();
            self.activate(Queued { motion, ticket }, if same_kind { speed } else { 0.0 });
        } else {
            self.queue.push_back(Queued { motion, ticket });
        }
        self.plan_q = end_q;
        self.plan_tcp = end_tcp;
        if self.state == STATE_READY {
            self.state = STATE_MOVING;
        }
    }

    /// Advances the simulation by `dt` seconds: gripper, running motion, state bookkeeping.
    pub fn step(&mut self, dt: f64) {
        self.time += dt;
        self.counter = self.counter.wrapping_add(1);
        self.gripper.step(dt as f32);
        match self.state {
            STATE_PAUSED | STATE_STOPPED | STATE_RESET => {
                self.joint_speeds = [0.0; DOF];
                return;
            }
            _ => {}
        }
        if self.mode == MODE_SERVO {
            let idle = self.servo_last.is_none_or(|t| self.time - t > SERVO_MAX_DT);
            if idle {
                self.joint_speeds = [0.0; DOF];
                if self.state == STATE_MOVING {
                    self.state = STATE_READY;
                }
            }
            return;
        }
        let before = self.joints;
        if self.active.is_none() && self.state != STATE_DECELERATING {
            if let Some(q) = self.queue.pop_front() {
                self.activate(q, 0.0);
            }
        }
        if let Some(active) = self.active.as_mut() {
            let done = active.profile.advance(dt);
            let (path, u, braked) = (active.path, active.profile.fraction(), active.profile.stopping);
            match track(&path, u, &self.joints, &self.ik) {
                Track::Joints(q) => self.joints = q,
                Track::Unreachable => {
                    self.fault(ControllerError::Kinematic);
                    return;
                }
            }
            if done {
                let finished = self.active.take().and_then(|a| a.ticket);
                if !braked {
                    self.push_feedback(&finished, FEEDBACK_MOTION_FINISH, 0);
                }
            }
        }
        for (i, v) in self.joint_speeds.iter_mut().enumerate() {
            *v = if dt > 0.0 { ((self.joints[i] - before[i]) as f64 / dt) as f32 } else { 0.0 };
        }
        let fastest = self.joint_speeds.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        if fastest > self.cfg.joint_speed_max * SPEED_MARGIN {
            self.fault(ControllerError::SpeedLimit);
            return;
        }
        let busy = self.active.is_some() || !self.queue.is_empty();
        if self.state == STATE_DECELERATING && !busy {
            self.queue.clear();
            self.state = STATE_STOPPED;
        } else if self.state == STATE_MOVING && !busy {
            self.state = STATE_READY;
            self.plan_q = self.joints;
            self.plan_tcp = self.tcp_pose();
        } else if self.state == STATE_READY && busy {
            self.state = STATE_MOVING;
        }
    }

    /// Stops with deceleration (SET_STATE 6): the running motion brakes, the queue is dropped.
    pub(super) fn decelerate(&mut self) {
        self.queue.clear();
        match self.active.as_mut() {
            Some(a) if self.state == STATE_MOVING => {
                a.profile.stopping = true;
                self.state = STATE_DECELERATING;
            }
            _ => {
                self.clear_motion();
                self.state = STATE_STOPPED;
            }
        }
    }

    /// A report frame of `kind` for the current state.
    pub fn report(&self, kind: ReportKind) -> Report {
        let header = ReportHeader {
            state: self.state,
            mode: self.mode,
            cmd_num: self.cmd_num(),
            joints: self.joints,
            pose: self.tcp_wire(),
            torques: [0.0; DOF],
        };
        let normal = (kind != ReportKind::Real).then(|| NormalFields {
            brake: self.brake_bits,
            enable: self.enable_bits,
            error: self.error,
            warn: self.warn,
            tcp_offset: self.tcp_offset,
            tcp_load: self.load,
            collision_sensitivity: self.collision_sensitivity,
            teach_sensitivity: self.teach_sensitivity,
            gravity: [0.0, 0.0, -1.0],
        });
        let rich = (kind == ReportKind::Rich).then(|| {
            let v = &self.cfg.version;
            let (a, b, c) = v.firmware;
            let tcp_speed = self.tcp_speed();
            let rv = self.tcp_pose().rot.to_scaled_axis();
            RichFields {
                robot_type: 7,
                axis: v.axis,
                version: format!("v{a}.{b}.{c}"),
                tcp_limits: [100_000.0, 1.0, TCP_ACC_MAX, 0.1, TCP_SPEED_MAX],
                joint_limits: [500.0, 0.01, JOINT_ACC_MAX, 1e-4, JOINT_SPEED_MAX],
                temperatures: [30; DOF],
                tcp_speed,
                joint_speeds: self.joint_speeds,
                counter: self.counter,
                axis_angle: [rv.x, rv.y, rv.z],
                ..RichFields::default()
            }
        });
        Report { kind, header, normal, rich, ft: None }
    }

    /// TCP linear speed of the last step, mm/s (from the joint speeds through FK).
    fn tcp_speed(&self) -> f32 {
        let ahead: [f32; DOF] = std::array::from_fn(|i| self.joints[i] + self.joint_speeds[i] * 0.001);
        (self.tcp_of(&ahead).pos - self.tcp_pose().pos).length() * 1000.0 / 0.001
    }

    /// Whether `q` is within [`JOINT_LIMITS`] (with [`JOINT_LIMIT_TOL`]).
    pub fn within_limits(q: &[f32; DOF]) -> bool {
        q.iter()
            .zip(JOINT_LIMITS)
            .all(|(v, (lo, hi))| *v >= lo - JOINT_LIMIT_TOL && *v <= hi + JOINT_LIMIT_TOL)
    }
}
