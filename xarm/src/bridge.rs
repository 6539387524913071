//! The policy loop (`docs/architecture.md` §8): a [`Policy`] drives an xArm7 controller through our
//! [`XarmClient`] at the control rate (15 Hz), with the [`Safety`] layer on every command and a
//! watchdog that holds or stops the arm.
//!
//! Each control tick:
//! 0. the loop waits (up to `settle_ms`) for a report newer than the last servo command, so the
//!    observation shows the arm where the last tick left it, not one report period behind;
//! 1. the watchdog checks the report stream: a controller error, a stopped state (4) or a
//!    lost connection stops the run; a report older than `stale_state` holds position;
//! 2. the [`CameraSource`] gives both camera frames (a frame older than `stale_camera` holds);
//! 3. when the executed part of the action chunk is exhausted the model is queried (the first
//!    `exec_horizon` actions of each chunk run before re-planning, as `regen eval --exec-horizon`); a call slower than `policy_deadline` holds for that tick. The call's noise
//!    seed is [`trial_seed`]`(seed, task_id, init, executed ticks)`, exactly as `regen eval`
//!    seeds trial `init` of task `task_id`, so a run against a simulated scene can be compared
//!    with the evaluator trial by trial;
//! 4. the action becomes a TCP target (delta in the base frame, scaled by [`POS_SCALE`] and
//!    [`ROT_SCALE`]) that is interpolated into `substeps` servo commands (mode 1), each through
//!    [`Safety::clip`], with the watchdog checked before every send. [`ServoTarget::Joints`]
//!    sends the safety layer's own IK solution (MOVE_SERVOJ), so the joint limits and speeds it
//!    checked are exactly what the arm does; [`ServoTarget::Cartesian`] sends the TCP pose
//!    (MOVE_SERVO_CART) and leaves the IK to the controller, whose solution can differ from ours
//!    near a singularity (a 7-joint arm reaches a pose with many elbow positions);
//! 5. the gripper is driven open/closed by the sign of the gripper action;
//! 6. the caller's `on_tick` sees the observation, the model's action, the action the arm
//!    actually executed (the motion from the tick's start target to the last target the safety
//!    layer let through, in action units) and that last target. It may answer
//!    [`TickFlow::Reached`] with the pose the arm really got to, when a local simulated scene
//!    stopped the hand at a contact the controller does not know about: the next action then
//!    applies to that pose (as in the simulator, where a blocked motion is lost), and the
//!    interpolation from the controller's target brings the arm back onto it through the safety
//!    layer.
//!
//! "Hold" sends nothing: in servo mode the controller keeps the last target. "Stop" sends
//! SET_STATE(4) (the protocol's stop, which clears the command cache; reference §6, §10) once,
//! best effort, and ends the run. The `stop` flag (for a caller's Ctrl-C handler) is handled as a
//! stop; `regen xarm run` installs no signal handler (that needs a dependency), so Ctrl-C there
//! kills the process and the controller keeps the last servo target.
//!
//! Only tested against the simulated controller ([`super::controller`]). On a real arm: keep the
//! e-stop in reach, shrink the workspace box ([`SafetyLimits`]) to the table in front of the
//! robot, and start with low speed limits; the limits here are the bridge's own, in addition
//! to the controller's (its TCP box, speed guards, collision detection).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use regen_core::data::{Image, Observation};
use regen_core::eval::trial_seed;
use regen_core::glam::Vec3;
use regen_core::sim::action::{POS_SCALE, ROT_SCALE};
use regen_core::sim::hand::gap_of_units;
use regen_core::wam::{Policy, PredictOptions};
use serde::Serialize;

use super::client::{ArmStatus, XarmClient};
use super::codec::Command;
use super::controller::arm::{MODE_SERVO, STATE_STOPPED};
use super::error::XarmError;
use super::pose::{pose_from_wire, pose_to_wire};
use super::safety::{Safety, SafetyLimits, ServoCommand, Violation};

/// Gripper target when the action's gripper component is ≤ 0, units.
pub const GRIPPER_OPEN: i32 = 850;
/// Gripper target when the action's gripper component is > 0, units.
pub const GRIPPER_CLOSED: i32 = 0;

/// Camera frames for one tick.
#[derive(Clone, Debug)]
pub struct Frames {
    /// Front camera.
    pub agentview: Image,
    /// Wrist camera.
    pub wrist: Image,
    /// When the frames were captured.
    pub captured: Instant,
    /// The gripper's measured opening (xArm units, 0 closed … 850 open) when the source knows it
    /// (a simulated scene does); otherwise the proprio uses the last commanded gripper target.
    pub gripper_units: Option<f32>,
}

/// Where the bridge's images come from. An implementation for real cameras grabs the latest
/// frame of each camera, resizes it to `resolution`² RGB and stamps it with its capture time.
pub trait CameraSource {
    /// Frames for the arm as `status` shows it.
    fn frames(&mut self, status: &ArmStatus, resolution: u32) -> Result<Frames, XarmError>;
}

/// Uniform grey frames (for tests and dry runs: the model then acts blind).
#[derive(Clone, Debug, Default)]
pub struct BlankCameras;

impl CameraSource for BlankCameras {
    fn frames(&mut self, _status: &ArmStatus, resolution: u32) -> Result<Frames, XarmError> {
        let mut img = Image::new(resolution, resolution);
        img.data.fill(128);
        Ok(Frames { agentview: img.clone(), wrist: img, captured: Instant::now(), gripper_units: None })
    }
}

/// What the servo commands carry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum ServoTarget {
    /// Joint angles from the safety layer's IK (MOVE_SERVOJ).
    Joints,
    /// The TCP pose, solved by the controller (MOVE_SERVO_CART).
    Cartesian,
}

/// How the loop runs.
#[derive(Clone, Debug, Serialize)]
pub struct BridgeConfig {
    /// Control (policy) rate, Hz.
    pub hz: f32,
    /// Servo commands per control tick (15 Hz × 7 ≈ 105 Hz).
    pub substeps: usize,
    /// Joint or TCP servo commands.
    pub servo: ServoTarget,
    /// Control ticks before the run ends.
    pub max_steps: usize,
    /// A report older than this holds position, ms.
    pub stale_state_ms: u64,
    /// No fresh report for this long stops the run (connection considered lost), ms.
    pub lost_state_ms: u64,
    /// A camera frame older than this holds position, ms.
    pub stale_camera_ms: u64,
    /// Longest wait for a report newer than the last servo command before observing, ms.
    pub settle_ms: u64,
    /// A model call slower than this holds the arm for that tick, ms.
    pub policy_deadline_ms: u64,
    /// Denoising steps and seed of the model.
    pub steps: usize,
    /// Seed of the model's noise.
    pub seed: u64,
    /// Scale of the model's initial noise (0 = the mean prediction).
    pub temperature: f32,
    /// Actions of each predicted chunk executed before re-planning (at least 1).
    pub exec_horizon: usize,
    /// Task index in the noise seed (see the module docs; any number on a real robot).
    pub task_id: usize,
    /// Init-state index in the noise seed (see the module docs; any number on a real robot).
    pub init: usize,
    /// Drive the gripper.
    pub gripper: bool,
    /// The safety limits.
    pub limits: SafetyLimits,
    /// Log violations and holds on stderr.
    pub verbose: bool,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            hz: 15.0,
            substeps: 7,
            servo: ServoTarget::Joints,
            max_steps: 300,
            stale_state_ms: 100,
            lost_state_ms: 1000,
            stale_camera_ms: 200,
            settle_ms: 25,
            policy_deadline_ms: 1000,
            steps: 5,
            seed: 0,
            temperature: regen_core::wam::InferenceDefaults::default().temperature,
            exec_horizon: regen_core::eval::DEFAULT_EXEC_HORIZON,
            task_id: 0,
            init: 0,
            gripper: true,
            limits: SafetyLimits::default(),
            verbose: false,
        }
    }
}

/// Why the run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum StopReason {
    /// `max_steps` ticks done.
    Finished,
    /// The stop flag (Ctrl-C) was set.
    Interrupted,
    /// The controller reported an error code.
    ControllerError(u8),
    /// The controller entered the stopped state (4) without an error.
    ControllerStopped,
    /// A request failed or no report arrived for `lost_state_ms`.
    ConnectionLost(String),
    /// The model or the cameras failed.
    Failed(String),
}

/// What happened during a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BridgeReport {
    /// Control ticks executed (with or without motion).
    pub steps: usize,
    /// Ticks held (stale state, stale camera, late policy).
    pub held: usize,
    /// Servo commands sent.
    pub commands: usize,
    /// Model calls.
    pub model_calls: usize,
    /// Mean and max model call time, ms.
    pub model_ms_mean: f64,
    /// Slowest model call, ms.
    pub model_ms_max: f64,
    /// Mean servo-command round trip, ms.
    pub send_ms_mean: f64,
    /// Slowest servo-command round trip, ms.
    pub send_ms_max: f64,
    /// Achieved control rate, Hz.
    pub loop_hz: f64,
    /// Safety violations (count) and the first few.
    pub violations: usize,
    /// The first violations, as text.
    pub violation_samples: Vec<String>,
    /// Why the run ended.
    pub stop: Option<StopReason>,
    /// Whether SET_STATE(4) was acknowledged after a fault.
    pub stop_sent: bool,
    /// From the moment the loop saw the fault to the stop command's reply, ms.
    pub stop_ms: Option<f64>,
}

/// The proprio vector (`docs/architecture.md` §4) of a reported TCP pose (mm, rpy), joints and gripper units.
/// A rotation has two quaternions (q and −q); the simulator's comes from its forward kinematics,
/// so the sign is the one that agrees with the FK of the reported `joints` (what the model was
/// trained on), not whatever the roll/pitch/yaw conversion happens to give.
pub fn proprio_of(pose: &[f32; 6], joints: &[f32; 7], gripper_units: f32) -> [f32; 9] {
    let mut p = pose_from_wire(pose);
    let fk = regen_core::sim::kinematics::tcp_pose(joints, regen_core::sim::kinematics::GRIPPER_TCP_OFFSET);
    if p.rot.dot(fk.rot) < 0.0 {
        p.rot = -p.rot;
    }
    let half = gap_of_units(gripper_units) * 0.5;
    [p.pos.x, p.pos.y, p.pos.z, p.rot.x, p.rot.y, p.rot.z, p.rot.w, half, -half]
}

/// The TCP target (wire units) that `action` asks for from `from` (wire units): translation
/// `a[0..3]·POS_SCALE` m and rotation `a[3..6]·ROT_SCALE` rad (axis-angle), both in the base
/// frame; components are clamped to [-1, 1] and non-finite ones read as 0.
pub fn action_target(from: &[f32; 6], action: &[f32; 7]) -> [f32; 6] {
    let a = regen_core::sim::Action(*action).clamped();
    let mut p = pose_from_wire(from);
    p.pos += Vec3::new(a[0], a[1], a[2]) * POS_SCALE;
    let w = Vec3::new(a[3], a[4], a[5]) * ROT_SCALE;
    p.rot = (regen_core::glam::Quat::from_scaled_axis(w) * p.rot).normalize();
    pose_to_wire(&p)
}

/// The action (the inverse of [`action_target`], unclamped) that moves the TCP from `from` to
/// `to` (wire units), with gripper component `gripper`.
pub fn executed_action(from: &[f32; 6], to: &[f32; 6], gripper: f32) -> [f32; 7] {
    let (a, b) = (pose_from_wire(from), pose_from_wire(to));
    let d = (b.pos - a.pos) / POS_SCALE;
    let w = (b.rot * a.rot.inverse()).normalize().to_scaled_axis() / ROT_SCALE;
    [d.x, d.y, d.z, w.x, w.y, w.z, gripper]
}

/// One executed control tick, as the loop's `on_tick` callback sees it.
#[derive(Clone, Debug)]
pub struct Tick<'a> {
    /// The observation the action was chosen from.
    pub obs: &'a Observation,
    /// The model's action.
    pub action: [f32; 7],
    /// The action the arm executed: the model's after the safety layer (shortened or held
    /// steps, a substep loop cut by a stale report); see [`executed_action`].
    pub executed: [f32; 7],
    /// The last TCP target sent (wire units): where the controller's arm is going.
    pub target: [f32; 6],
}

/// What `on_tick` tells the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TickFlow {
    /// Go on.
    Continue,
    /// End the run (as finished).
    Stop,
    /// Go on; the arm only got to this TCP pose (wire units), so the next action starts there.
    Reached([f32; 6]),
}

/// Linear position / slerp orientation between two wire poses, `t` in [0, 1].
fn interpolate(a: &[f32; 6], b: &[f32; 6], t: f32) -> [f32; 6] {
    let (pa, pb) = (pose_from_wire(a), pose_from_wire(b));
    let pos = pa.pos.lerp(pb.pos, t);
    let rot = pa.rot.slerp(pb.rot, t).normalize();
    pose_to_wire(&regen_core::sim::Pose { pos, rot })
}

enum Watch {
    Ok,
    Hold,
    Stop(StopReason),
}

fn watch(status: &ArmStatus, cfg: &BridgeConfig, stop: &AtomicBool) -> Watch {
    if stop.load(Ordering::Relaxed) {
        return Watch::Stop(StopReason::Interrupted);
    }
    if status.error != 0 {
        return Watch::Stop(StopReason::ControllerError(status.error));
    }
    if status.state == STATE_STOPPED {
        return Watch::Stop(StopReason::ControllerStopped);
    }
    let age = status.updated.map_or(Duration::MAX, |t| t.elapsed());
    if age > Duration::from_millis(cfg.lost_state_ms) {
        return Watch::Stop(StopReason::ConnectionLost(format!("no report for {} ms", age.as_millis())));
    }
    if age > Duration::from_millis(cfg.stale_state_ms) {
        return Watch::Hold;
    }
    Watch::Ok
}

#[derive(Default)]
struct Stats {
    model: Vec<f64>,
    send: Vec<f64>,
}

fn mean_max(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    (v.iter().sum::<f64>() / v.len() as f64, v.iter().copied().fold(0.0, f64::max))
}

/// Brings the arm up in servo mode (mode 1, state 0), waits for a fresh report and opens the
/// gripper (best effort: a controller without a gripper still runs the arm).
pub fn prepare(client: &XarmClient, cfg: &BridgeConfig) -> Result<(), XarmError> {
    client.set_tcp_offset([0.0, 0.0, cfg.limits.tcp_offset_mm, 0.0, 0.0, 0.0])?;
    client.bring_up(MODE_SERVO, Duration::from_secs(10))?;
    client.wait_status(Duration::from_secs(5), |s| s.mode == MODE_SERVO && s.state != STATE_STOPPED)?;
    if cfg.gripper {
        let _ = client.gripper_set_mode(0).and_then(|_| client.gripper_enable(true));
        let _ = client.gripper_set_speed(3000).and_then(|_| client.gripper_set_position(GRIPPER_OPEN));
    }
    Ok(())
}

/// Runs the loop until `max_steps`, a fault, or `stop`. The arm must be prepared ([`prepare`]).
/// `on_tick` sees every tick that moved (not the held ones) after its commands were sent (for
/// logging, or to step a local scene); see [`TickFlow`] for its answer.
pub fn run(
    client: &XarmClient,
    model: &dyn Policy,
    cameras: &mut dyn CameraSource,
    task: &str,
    cfg: &BridgeConfig,
    stop: &AtomicBool,
    mut on_tick: impl FnMut(&Tick) -> TickFlow,
) -> BridgeReport {
    let mut report = BridgeReport::default();
    let mut stats = Stats::default();
    let period = Duration::from_secs_f64(1.0 / f64::from(cfg.hz.clamp(0.1, 100.0)));
    let substeps = cfg.substeps.max(1);
    let sub_period = period / substeps as u32;
    let status = client.status();
    let mut gripper_units = GRIPPER_OPEN as f32;
    let mut safety = match Safety::new(
        cfg.limits.clone(),
        sub_period.as_secs_f32(),
        status.joints,
        status.pose,
        gripper_units,
    ) {
        Ok(s) => s,
        Err(e) => {
            report.stop = Some(StopReason::Failed(format!("safety: {e}")));
            return report;
        }
    };
    let res = model.resolution();
    let opts = PredictOptions { steps: cfg.steps.max(1), seed: cfg.seed, temperature: cfg.temperature };
    let mut chunk: Vec<[f32; 7]> = Vec::new();
    let verbose = cfg.verbose;
    let log_violation = |v: &[Violation], report: &mut BridgeReport| {
        for x in v {
            report.violations += 1;
            if report.violation_samples.len() < 8 {
                report.violation_samples.push(x.to_string());
            }
            if verbose {
                eprintln!("xarm run: safety: {x}");
            }
        }
    };
    let started = Instant::now();
    let mut next_tick = started;
    let mut reason = StopReason::Finished;
    let mut fault_seen: Option<Instant> = None;
    let mut last_send: Option<Instant> = None;
    let mut executed_ticks = 0u32;
    let mut reached: Option<[f32; 6]> = None;
    'ticks: while report.steps < cfg.max_steps {
        if let Some(sent) = last_send {
            let deadline = sent.max(Instant::now()) + Duration::from_millis(cfg.settle_ms);
            while client.status().updated.is_none_or(|u| u <= sent) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_micros(500));
            }
        }
        let status = client.status();
        match watch(&status, cfg, stop) {
            Watch::Stop(r) => {
                fault_seen = Some(Instant::now());
                reason = r;
                break;
            }
            Watch::Hold => {
                report.held += 1;
                report.steps += 1;
                pace(&mut next_tick, period);
                continue;
            }
            Watch::Ok => {}
        }
        let frames = match cameras.frames(&status, res) {
            Ok(f) => f,
            Err(e) => {
                fault_seen = Some(Instant::now());
                reason = StopReason::Failed(format!("cameras: {e}"));
                break;
            }
        };
        if frames.captured.elapsed() > Duration::from_millis(cfg.stale_camera_ms) {
            report.held += 1;
            report.steps += 1;
            pace(&mut next_tick, period);
            continue;
        }
        let obs = Observation {
            agentview: frames.agentview,
            wrist: frames.wrist,
            proprio: proprio_of(&status.pose, &status.joints, frames.gripper_units.unwrap_or(gripper_units)),
        };
        if chunk.is_empty() {
            let t0 = Instant::now();
            let seed = trial_seed(cfg.seed, cfg.task_id, cfg.init, executed_ticks);
            let out = model.act(std::slice::from_ref(&obs), &[task], &opts, &[seed]);
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            stats.model.push(ms);
            report.model_calls += 1;
            match out {
                Ok(mut p) if !p.is_empty() && !p[0].actions.is_empty() => {
                    let mut acts = std::mem::take(&mut p[0].actions);
                    acts.truncate(cfg.exec_horizon.max(1));
                    acts.reverse();
                    chunk = acts;
                }
                Ok(_) => {
                    fault_seen = Some(Instant::now());
                    reason = StopReason::Failed("the model returned no actions".into());
                    break;
                }
                Err(e) => {
                    fault_seen = Some(Instant::now());
                    reason = StopReason::Failed(format!("model: {e}"));
                    break;
                }
            }
            if ms > cfg.policy_deadline_ms as f64 {
                // The observation is stale by now: hold, and re-plan from a fresh one.
                if cfg.verbose {
                    eprintln!("xarm run: policy took {ms:.0} ms > {} ms: holding", cfg.policy_deadline_ms);
                }
                chunk.clear();
                report.held += 1;
                report.steps += 1;
                next_tick = Instant::now();
                continue;
            }
        }
        let Some(action) = chunk.pop() else { continue };
        // With TCP targets the controller solves the IK itself and its elbow can drift from ours:
        // joint-speed checks then start from its reported joints (only from a report that is
        // newer than the last command; an older one would send the arm back on a hold).
        let fresh = match (status.updated, last_send) {
            (Some(u), Some(s)) => u > s,
            (Some(_), None) => true,
            _ => false,
        };
        if cfg.servo == ServoTarget::Cartesian && fresh {
            safety.sync_joints(&status.joints);
        }
        let from = safety.last().pose;
        let target = action_target(&reached.unwrap_or(from), &action);
        let want_gripper = if action[6] > 0.0 { GRIPPER_CLOSED } else { GRIPPER_OPEN };
        // Substeps are timed from now if the tick started late (e.g. after a model call).
        let tick_start = next_tick.max(Instant::now());
        let mut sent = 0usize;
        for k in 1..=substeps {
            let status = client.status();
            match watch(&status, cfg, stop) {
                Watch::Stop(r) => {
                    fault_seen = Some(Instant::now());
                    reason = r;
                    break 'ticks;
                }
                Watch::Hold => break,
                Watch::Ok => {}
            }
            let pose = interpolate(&from, &target, k as f32 / substeps as f32);
            let (cmd, v) = safety.clip(&ServoCommand { pose, gripper: want_gripper as f32 });
            log_violation(&v, &mut report);
            // Never faster than the servo period the safety layer's step limits assume.
            let earliest = last_send.map(|t: Instant| t + sub_period);
            if let Some(d) = earliest.and_then(|t| t.checked_duration_since(Instant::now())) {
                std::thread::sleep(d);
            }
            let t0 = Instant::now();
            last_send = Some(t0);
            let result = match cfg.servo {
                ServoTarget::Joints => client.servo_joints(safety.last_joints()),
                ServoTarget::Cartesian => client.servo_cartesian(cmd.pose, false),
            };
            if let Err(e) = result {
                fault_seen = Some(Instant::now());
                reason = match e {
                    XarmError::Controller(c) => StopReason::ControllerError(c.code()),
                    XarmError::NotReady { .. } => StopReason::ControllerStopped,
                    XarmError::Rejected { register } => {
                        StopReason::Failed(format!("the controller rejected register {register}"))
                    }
                    e => StopReason::ConnectionLost(e.to_string()),
                };
                break 'ticks;
            }
            stats.send.push(t0.elapsed().as_secs_f64() * 1e3);
            report.commands += 1;
            sent += 1;
            if k == 1 && cfg.gripper && cmd.gripper != gripper_units {
                if client.gripper_set_position(cmd.gripper as i32).is_err() && cfg.verbose {
                    eprintln!("xarm run: gripper command failed");
                }
                gripper_units = cmd.gripper;
            }
            let due = tick_start + sub_period * k as u32;
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
        report.steps += 1;
        if sent == 0 {
            // A stale report before the first substep: nothing moved, the tick was a hold.
            report.held += 1;
            next_tick = next_tick.max(tick_start);
            pace(&mut next_tick, period);
            continue;
        }
        executed_ticks += 1;
        reached = None;
        let last = safety.last().pose;
        let executed = executed_action(&from, &last, action[6]);
        match on_tick(&Tick { obs: &obs, action, executed, target: last }) {
            TickFlow::Continue => {}
            TickFlow::Stop => break,
            TickFlow::Reached(p) => reached = Some(p),
        }
        next_tick = next_tick.max(tick_start);
        pace(&mut next_tick, period);
    }
    let elapsed = started.elapsed().as_secs_f64();
    if elapsed > 0.0 {
        report.loop_hz = report.steps as f64 / elapsed;
    }
    if reason != StopReason::Finished {
        let t = fault_seen.unwrap_or_else(Instant::now);
        report.stop_sent = client.call(&Command::EMERGENCY_STOP).is_ok();
        report.stop_ms = Some(t.elapsed().as_secs_f64() * 1e3);
    }
    (report.model_ms_mean, report.model_ms_max) = mean_max(&stats.model);
    (report.send_ms_mean, report.send_ms_max) = mean_max(&stats.send);
    report.stop = Some(reason);
    report
}

/// Sleeps until the next tick; if the loop is late it does not try to catch up.
fn pace(next: &mut Instant, period: Duration) {
    *next += period;
    let now = Instant::now();
    match next.checked_duration_since(now) {
        Some(d) => std::thread::sleep(d),
        // More than a tick behind: drop the missed ticks rather than rush to catch up.
        None if now.duration_since(*next) > period => *next = now,
        None => {}
    }
}
