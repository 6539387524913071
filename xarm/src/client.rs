//! [`XarmClient`]: our client of an xArm7 controller (real, or the simulated one) — the control
//! socket with one outstanding request at a time, report sockets that keep an [`ArmStatus`]
//! current, and typed calls for the registers the bridge uses (`docs/xarm-protocol.md` §10).

mod gripper;
mod reports;

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::codec::frame::{FrameBuffer, PROTOCOL_PRIVATE, Response, ServerFrame};
use super::codec::report::{Report, ReportKind};
use super::codec::{Command, Feedback, MoveJoint, MoveLine, RobotSn, VersionInfo, register as reg, reply};
use super::controller::arm::{STATE_MOVING, STATE_PAUSED, STATE_READY, STATE_STOPPED};
use super::error::{ControllerError, ControllerWarning, Result, XarmError};

/// How to reach and talk to a controller.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientConfig {
    /// Control port (502 on hardware).
    pub control_port: u16,
    /// Report streams to subscribe to, with their ports (none = no status tracking).
    pub reports: Vec<(ReportKind, u16)>,
    /// TCP connect timeout.
    pub connect_timeout: Duration,
    /// Reply timeout of ordinary requests (the SDK uses 2 s).
    pub request_timeout: Duration,
    /// Reply timeout of MOTION_EN (the SDK uses 5 s).
    pub enable_timeout: Duration,
    /// Protocol id of requests (2; 3 requires a request at least every 30 s).
    pub protocol: u16,
}

impl Default for ClientConfig {
    /// Port 502; the 100 Hz "real" report (joints, pose, state) and the 5 Hz "normal" one (error,
    /// warning, motor bits) on their standard ports.
    fn default() -> Self {
        ClientConfig {
            control_port: 502,
            reports: vec![(ReportKind::Real, 30003), (ReportKind::Normal, 30001)],
            connect_timeout: Duration::from_secs(2),
            request_timeout: Duration::from_secs(2),
            enable_timeout: Duration::from_secs(5),
            protocol: PROTOCOL_PRIVATE,
        }
    }
}

/// The arm as the report streams last showed it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ArmStatus {
    /// Controller state.
    pub state: u8,
    /// Mode.
    pub mode: u8,
    /// Queued commands.
    pub cmd_num: u16,
    /// Joints J1..J7, rad.
    pub joints: [f32; 7],
    /// TCP pose: x, y, z (mm), roll, pitch, yaw (rad).
    pub pose: [f32; 6],
    /// Error code (normal/rich reports only).
    pub error: u8,
    /// Warning code (normal/rich reports only).
    pub warn: u8,
    /// Motor enable bits (normal/rich reports only).
    pub enable_bits: u8,
    /// Motor brake bits (normal/rich reports only).
    pub brake_bits: u8,
    /// Report frames received, per subscribed stream, in subscription order.
    pub frames: Vec<u64>,
    /// Time of the last frame, if any.
    #[serde(skip)]
    pub updated: Option<Instant>,
}

impl ArmStatus {
    fn apply(&mut self, r: &Report) {
        self.state = r.header.state;
        self.mode = r.header.mode;
        self.cmd_num = r.header.cmd_num;
        self.joints = r.header.joints;
        self.pose = r.header.pose;
        if let Some(n) = &r.normal {
            self.error = n.error;
            self.warn = n.warn;
            self.enable_bits = n.enable;
            self.brake_bits = n.brake;
        }
        self.updated = Some(Instant::now());
    }
}

struct Control {
    stream: TcpStream,
    frames: FrameBuffer,
    tid: u16,
}

/// A connection to an xArm7 controller.
pub struct XarmClient {
    control: Mutex<Control>,
    status: Arc<Mutex<ArmStatus>>,
    feedback: Mutex<Vec<Feedback>>,
    version: VersionInfo,
    cfg: ClientConfig,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn resolve(host: &str, port: u16) -> Result<SocketAddr> {
    (host, port).to_socket_addrs()?.next().ok_or_else(|| {
        XarmError::Io(io::Error::new(io::ErrorKind::NotFound, format!("cannot resolve {host}")))
    })
}

impl XarmClient {
    /// Connects to `host`: the control socket, the report streams of `cfg` (each must accept a
    /// connection; they reconnect by themselves afterwards), then GET_VERSION, which must name a
    /// 7-axis arm.
    pub fn connect(host: &str, cfg: ClientConfig) -> Result<XarmClient> {
        let addr = resolve(host, cfg.control_port)?;
        let stream = TcpStream::connect_timeout(&addr, cfg.connect_timeout)?;
        stream.set_nodelay(true)?;
        let status =
            Arc::new(Mutex::new(ArmStatus { frames: vec![0; cfg.reports.len()], ..ArmStatus::default() }));
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for (i, (kind, port)) in cfg.reports.iter().copied().enumerate() {
            let raddr = resolve(host, port)?;
            let first = TcpStream::connect_timeout(&raddr, cfg.connect_timeout).map_err(|e| {
                XarmError::Io(io::Error::new(
                    e.kind(),
                    format!("{} report stream at {raddr}: {e}", kind.name()),
                ))
            })?;
            let (st, sp, timeout) = (status.clone(), stop.clone(), cfg.connect_timeout);
            let t = std::thread::Builder::new()
                .name(format!("xarm-report-{}", kind.name()))
                .spawn(move || reports::report_loop(first, raddr, kind, i, &st, &sp, timeout))?;
            threads.push(t);
        }
        let mut client = XarmClient {
            control: Mutex::new(Control { stream, frames: FrameBuffer::new(), tid: 1 }),
            status,
            feedback: Mutex::new(Vec::new()),
            version: VersionInfo::simulated(),
            cfg,
            stop,
            threads,
        };
        let version = client.get_version()?;
        if version.axis != 7 {
            return Err(XarmError::BadReply {
                register: reg::GET_VERSION,
                why: format!(
                    "controller reports {} axes ({version}); this bridge drives an xArm7",
                    version.axis
                ),
            });
        }
        client.version = version;
        Ok(client)
    }

    /// The version the controller reported at connect time.
    pub fn version(&self) -> &VersionInfo {
        &self.version
    }

    /// The configuration this client was connected with.
    pub fn config(&self) -> &ClientConfig {
        &self.cfg
    }

    /// The latest report-derived status.
    pub fn status(&self) -> ArmStatus {
        lock(&self.status).clone()
    }

    /// Motion-feedback frames received since the last call.
    pub fn take_feedback(&self) -> Vec<Feedback> {
        std::mem::take(&mut *lock(&self.feedback))
    }

    /// Sends one request and waits for its reply (frames of other transactions are skipped,
    /// feedback frames are kept for [`take_feedback`](Self::take_feedback)). No status checks.
    pub fn request(&self, cmd: &Command) -> Result<Response> {
        let timeout =
            if cmd.register() == reg::MOTION_EN { self.cfg.enable_timeout } else { self.cfg.request_timeout };
        let mut c = lock(&self.control);
        let tid = c.tid;
        c.tid = if c.tid == u16::MAX { 1 } else { c.tid + 1 };
        let bytes = cmd.to_request(tid, self.cfg.protocol).encode()?;
        c.stream.write_all(&bytes)?;
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 2048];
        loop {
            loop {
                let frame = match c.frames.next_frame() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(e) => {
                        // The stream cannot be resynchronised: drop what is buffered.
                        c.frames.clear();
                        return Err(e);
                    }
                };
                match ServerFrame::decode(&frame)? {
                    ServerFrame::Feedback(fb) => lock(&self.feedback).push(fb),
                    ServerFrame::Response(r) if r.tid != tid => {}
                    ServerFrame::Response(r) => {
                        if r.protocol != self.cfg.protocol || r.register != cmd.register() {
                            return Err(XarmError::Mismatch {
                                expected: format!(
                                    "protocol {} register {}",
                                    self.cfg.protocol,
                                    cmd.register()
                                ),
                                got: format!("protocol {} register {}", r.protocol, r.register),
                            });
                        }
                        return Ok(r);
                    }
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                let what = reg::name(cmd.register())
                    .map_or_else(|| format!("register {}", cmd.register()), String::from);
                return Err(XarmError::Timeout { what: format!("the reply to {what}"), after: timeout });
            }
            c.stream.set_read_timeout(Some(left.max(Duration::from_millis(1))))?;
            match c.stream.read(&mut chunk) {
                Ok(0) => return Err(XarmError::Disconnected),
                Ok(n) => c.frames.push(&chunk[..n]),
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// A request whose reply must not carry the invalid bit; returns the reply data. Error and
    /// warning bits do not fail it (as in the SDK for non-motion commands).
    pub fn call(&self, cmd: &Command) -> Result<Vec<u8>> {
        let r = self.request(cmd)?;
        if r.status.invalid() {
            return Err(XarmError::Rejected { register: r.register });
        }
        Ok(r.data)
    }

    /// A motion request: fails when the controller has an error, is not ready, or rejected it.
    pub fn motion(&self, cmd: &Command) -> Result<()> {
        let r = self.request(cmd)?;
        if r.status.error() {
            return Err(self.current_error());
        }
        if r.status.not_ready() {
            return Err(XarmError::NotReady { state: self.state().unwrap_or(STATE_STOPPED) });
        }
        if r.status.invalid() {
            return Err(XarmError::Rejected { register: r.register });
        }
        Ok(())
    }

    /// The controller's error as an [`XarmError`] (read with GET_ERROR).
    fn current_error(&self) -> XarmError {
        match self.error_warn() {
            Ok((Some(e), _)) => XarmError::Controller(e),
            Ok((None, _)) => XarmError::Controller(ControllerError::Other(0)),
            Err(e) => e,
        }
    }

    /// GET_VERSION.
    pub fn get_version(&self) -> Result<VersionInfo> {
        VersionInfo::decode(&self.call(&Command::GetVersion)?)
    }

    /// GET_ROBOT_SN.
    pub fn robot_sn(&self) -> Result<RobotSn> {
        RobotSn::decode(&self.call(&Command::GetRobotSn)?)
    }

    /// GET_STATE.
    pub fn state(&self) -> Result<u8> {
        reply::decode_u8(&self.call(&Command::GetState)?, "state")
    }

    /// GET_CMDNUM.
    pub fn cmd_num(&self) -> Result<u16> {
        reply::decode_cmdnum(&self.call(&Command::GetCmdNum)?)
    }

    /// GET_ERROR: the error and warning, `None` where the code is 0.
    pub fn error_warn(&self) -> Result<(Option<ControllerError>, Option<ControllerWarning>)> {
        let (e, w) = reply::decode_error_warn(&self.call(&Command::GetError)?)?;
        Ok((
            (e != 0).then(|| ControllerError::from_code(e)),
            (w != 0).then(|| ControllerWarning::from_code(w)),
        ))
    }

    /// MOTION_EN for all joints.
    pub fn motion_enable(&self, enable: bool) -> Result<()> {
        self.call(&Command::MotionEnable { joint: 8, enable }).map(drop)
    }

    /// SET_MODE (with detection parameter 0, as the SDK sends).
    pub fn set_mode(&self, mode: u8) -> Result<()> {
        self.call(&Command::SetMode { mode, detection: Some(0) }).map(drop)
    }

    /// SET_STATE.
    pub fn set_state(&self, state: u8) -> Result<()> {
        self.call(&Command::SetState(state)).map(drop)
    }

    /// CLEAN_ERR (SET_STATE(0) is still needed to move again).
    pub fn clean_error(&self) -> Result<()> {
        self.call(&Command::CleanError).map(drop)
    }

    /// CLEAN_WAR.
    pub fn clean_warn(&self) -> Result<()> {
        self.call(&Command::CleanWarn).map(drop)
    }

    /// SET_TCP_OFFSET (mm, rad); the controller then needs SET_STATE(0).
    pub fn set_tcp_offset(&self, offset: [f32; 6]) -> Result<()> {
        self.call(&Command::SetTcpOffset(offset)).map(drop)
    }

    /// GET_JOINT_POS: J1..J7, rad.
    pub fn joints(&self) -> Result<[f32; 7]> {
        reply::decode_f32s(&self.call(&Command::GetJointPos { num: None })?, "joint angles")
    }

    /// GET_TCP_POSE: x, y, z (mm), roll, pitch, yaw (rad).
    pub fn pose(&self) -> Result<[f32; 6]> {
        reply::decode_f32s(&self.call(&Command::GetTcpPose)?, "TCP pose")
    }

    /// MOVE_LINE to `pose` (mm, rad; non-finite entries keep their value) at `speed` mm/s and
    /// `acc` mm/s²; queued in mode 0, replanned in mode 7. Does not wait.
    pub fn move_line(&self, pose: [f32; 6], speed: f32, acc: f32) -> Result<()> {
        self.motion(&Command::MoveLine(MoveLine::new(pose, speed, acc)))
    }

    /// MOVE_JOINT to `joints` (rad) at `speed` rad/s and `acc` rad/s². Does not wait.
    pub fn move_joint(&self, joints: [f32; 7], speed: f32, acc: f32) -> Result<()> {
        self.motion(&Command::MoveJoint(MoveJoint::new(joints, speed, acc)))
    }

    /// MOVE_HOME (all joints to zero). Does not wait.
    pub fn move_home(&self, speed: f32, acc: f32) -> Result<()> {
        self.motion(&Command::MoveHome { speed, acc, mvtime: 0.0 })
    }

    /// Mode-1 MOVE_SERVO_CART: absolute base-frame target, or a relative step in the tool frame.
    pub fn servo_cartesian(&self, pose: [f32; 6], tool_frame: bool) -> Result<()> {
        let tool_coord = if tool_frame { 1.0 } else { 0.0 };
        self.motion(&Command::ServoCartesian { pose, speed: 0.0, acc: 0.0, tool_coord })
    }

    /// Mode-1 MOVE_SERVOJ: joint target, rad.
    pub fn servo_joints(&self, joints: [f32; 7]) -> Result<()> {
        self.motion(&Command::ServoJ { joints, speed: 0.0, acc: 0.0, mvtime: 0.0 })
    }

    /// Polls GET_STATE / GET_CMDNUM every 20 ms until the queue is done (state 2, nothing
    /// queued). Fails on a controller error or a stop, and after `timeout`.
    pub fn wait_motion(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            let state = self.state()?;
            match state {
                STATE_READY if self.cmd_num()? == 0 => return Ok(()),
                STATE_READY | STATE_MOVING | STATE_PAUSED | 0 => {}
                _ => {
                    return Err(match self.error_warn()? {
                        (Some(e), _) => XarmError::Controller(e),
                        _ => XarmError::NotReady { state },
                    });
                }
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Timeout { what: "the motion to finish".into(), after: timeout });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The bring-up of §10: clear a pending error and warning, enable all motors, set `mode`,
    /// SET_STATE(0), and wait (reports, or GET_STATE without reports) until the arm is ready in
    /// that mode.
    pub fn bring_up(&self, mode: u8, timeout: Duration) -> Result<()> {
        let (e, w) = self.error_warn()?;
        if e.is_some() {
            self.clean_error()?;
        }
        if w.is_some() {
            self.clean_warn()?;
        }
        self.motion_enable(true)?;
        self.set_mode(mode)?;
        self.set_state(0)?;
        let deadline = Instant::now() + timeout;
        loop {
            let state = self.state()?;
            let reported = self.status();
            let mode_ok = self.cfg.reports.is_empty() || reported.mode == mode;
            let state_ok =
                state == STATE_READY && (self.cfg.reports.is_empty() || reported.state == STATE_READY);
            if mode_ok && state_ok {
                return Ok(());
            }
            if let (Some(e), _) = self.error_warn()? {
                return Err(XarmError::Controller(e));
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Timeout {
                    what: format!("state 2 in mode {mode} (state {state})"),
                    after: timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The SDK's `emergency_stop`: SET_STATE(4) every 0.1 s until GET_STATE reads 4 (at most 3 s).
    pub fn emergency_stop(&self) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs(3);
        loop {
            self.call(&Command::EMERGENCY_STOP)?;
            if self.state()? == STATE_STOPPED {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Timeout {
                    what: "state 4 after SET_STATE(4)".into(),
                    after: Duration::from_secs(3),
                });
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Waits until the report status satisfies `pred`, checking every 5 ms.
    pub fn wait_status(&self, timeout: Duration, pred: impl Fn(&ArmStatus) -> bool) -> Result<ArmStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            let s = self.status();
            if pred(&s) {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Timeout { what: "a matching report".into(), after: timeout });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Closes the connection (also done on drop).
    pub fn close(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = lock(&self.control).stream.shutdown(std::net::Shutdown::Both);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for XarmClient {
    fn drop(&mut self) {
        self.stop_threads();
    }
}
