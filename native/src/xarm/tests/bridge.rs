//! The policy loop against the in-process simulated controller, with a stub model that always
//! proposes the same action: normal running, and the watchdog's faults (an error code mid-motion,
//! a dropped connection, stalled reports, a late policy, Ctrl-C) and an out-of-bounds target.
//! Each fault test prints the measured time from the fault to the end of the run (after the stop
//! command) and asserts it with a generous CI margin.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use regen_core::data::Observation;
use regen_core::wam::{CHUNK, PredictOptions, Prediction, WorldActionModel};

use crate::xarm::bridge::{self, BlankCameras, BridgeConfig, BridgeReport, CameraSource, StopReason};
use crate::xarm::client::{ClientConfig, XarmClient};
use crate::xarm::codec::report::ReportKind;
use crate::xarm::controller::arm::STATE_STOPPED;
use crate::xarm::controller::{ControllerConfig, SimController};
use crate::xarm::error::ControllerError;

/// How long after a visible fault the loop must have stopped (spec 100 ms; CI margin ×3).
const STOP_BUDGET: Duration = Duration::from_millis(300);

struct StubModel {
    action: [f32; 7],
    delay: Duration,
    calls: AtomicUsize,
}

impl StubModel {
    fn new(action: [f32; 7]) -> StubModel {
        StubModel { action, delay: Duration::ZERO, calls: AtomicUsize::new(0) }
    }
}

impl WorldActionModel for StubModel {
    fn resolution(&self) -> u32 {
        16
    }

    fn predict(
        &self,
        obs: &[Observation],
        _instructions: &[&str],
        _opts: &PredictOptions,
    ) -> regen_core::Result<Vec<Prediction>> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        std::thread::sleep(self.delay);
        Ok(obs
            .iter()
            .map(|o| Prediction { actions: vec![self.action; CHUNK], future: o.clone(), value: 0.0 })
            .collect())
    }
}

fn start(cfg: ControllerConfig) -> (SimController, XarmClient) {
    let sim = SimController::start(cfg).expect("controller starts");
    let ccfg = ClientConfig {
        control_port: sim.control_addr().port(),
        reports: vec![
            (ReportKind::Real, sim.report_addr(ReportKind::Real).port()),
            (ReportKind::Normal, sim.report_addr(ReportKind::Normal).port()),
        ],
        ..ClientConfig::default()
    };
    let client = XarmClient::connect("127.0.0.1", ccfg).expect("client connects");
    (sim, client)
}

fn run(client: &XarmClient, model: &StubModel, cfg: &BridgeConfig, stop: &AtomicBool) -> BridgeReport {
    bridge::prepare(client, cfg).expect("bring-up");
    bridge::run(client, model, &mut BlankCameras, "put the carrot in the bowl", cfg, stop, |_, _| true)
}

/// Runs the loop while `fault` fires after `after`; returns the report and the time from the
/// fault to the loop's return.
fn run_with_fault(
    client: &XarmClient,
    model: &StubModel,
    cfg: &BridgeConfig,
    after: Duration,
    fault: impl FnOnce() + Send,
) -> (BridgeReport, Duration) {
    bridge::prepare(client, cfg).expect("bring-up");
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let h = s.spawn(move || {
            std::thread::sleep(after);
            fault();
            Instant::now()
        });
        let report = bridge::run(
            client,
            model,
            &mut BlankCameras,
            "put the carrot in the bowl",
            cfg,
            &stop,
            |_, _| true,
        );
        let done = Instant::now();
        let fired = h.join().unwrap();
        (report, done.saturating_duration_since(fired))
    })
}

#[test]
fn the_loop_runs_at_15_hz_and_moves_as_commanded() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    // +x at 0.02 of POS_SCALE (0.05 m): 1 mm per step.
    let model = StubModel::new([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig { max_steps: 45, ..BridgeConfig::default() };
    bridge::prepare(&c, &cfg).unwrap();
    let x0 = c.status().pose[0];
    let r = bridge::run(&c, &model, &mut BlankCameras, "t", &cfg, &AtomicBool::new(false), |_, _| true);
    std::thread::sleep(Duration::from_millis(100));
    let s = c.status();
    println!(
        "bridge: {} steps at {:.2} Hz, {} commands, model {:.2} ms, send mean {:.3} ms max {:.3} ms",
        r.steps, r.loop_hz, r.commands, r.model_ms_mean, r.send_ms_mean, r.send_ms_max
    );
    assert_eq!(r.stop, Some(StopReason::Finished), "{r:?}");
    assert_eq!(r.steps, 45);
    assert_eq!(model.calls.load(Ordering::Relaxed), 45usize.div_ceil(CHUNK), "re-plans once per chunk");
    // On a loaded machine a report can go stale (> 100 ms) and a tick's last substeps are held.
    let full = 45 * cfg.substeps;
    assert!(r.commands <= full && r.commands * 10 >= full * 9, "{} of {full} commands", r.commands);
    assert!(r.loop_hz > 10.0 && r.loop_hz < 16.0, "loop at {} Hz", r.loop_hz);
    assert_eq!(r.violations, 0, "{:?}", r.violation_samples);
    let dx = s.pose[0] - x0;
    let want = r.commands as f32 / cfg.substeps as f32;
    assert!((dx - want).abs() < 3.0, "moved {dx} mm in x, expected {want}");
    assert_eq!((s.error, s.mode), (0, 1));
    sim.shutdown();
}

#[test]
fn an_error_code_mid_motion_stops_the_loop() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    let model = StubModel::new([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig::default();
    let (r, t) = run_with_fault(&c, &model, &cfg, Duration::from_millis(500), || {
        sim.with_arm(|a| a.fault(ControllerError::from_code(31)));
    });
    println!("bridge: controller error C31 -> loop stopped {:.1} ms later", t.as_secs_f64() * 1e3);
    assert!(
        matches!(r.stop, Some(StopReason::ControllerError(31) | StopReason::ControllerStopped)),
        "{:?}",
        r.stop
    );
    assert!(t < STOP_BUDGET, "stopped {t:?} after the fault");
    assert!(r.stop_sent, "SET_STATE(4) acknowledged");
    assert_eq!(c.state().unwrap(), STATE_STOPPED);
    sim.shutdown();
}

#[test]
fn a_dropped_connection_stops_the_loop() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    let model = StubModel::new([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig::default();
    let (r, t) = run_with_fault(&c, &model, &cfg, Duration::from_millis(500), move || sim.shutdown());
    println!("bridge: connection dropped -> loop stopped {:.1} ms later", t.as_secs_f64() * 1e3);
    assert!(matches!(r.stop, Some(StopReason::ConnectionLost(_))), "{:?}", r.stop);
    assert!(!r.stop_sent);
    // Either a send fails at once or the report stream goes silent for `lost_state_ms`.
    assert!(t < Duration::from_millis(cfg.lost_state_ms) + STOP_BUDGET, "stopped {t:?} after the drop");
}

#[test]
fn stalled_reports_hold_and_then_stop() {
    // Reports at 2 Hz: every report is older than the 100 ms threshold most of the time.
    let ctl = ControllerConfig { report_rates_hz: [2.0, 2.0, 2.0], ..ControllerConfig::ephemeral() };
    let (sim, c) = start(ctl);
    let model = StubModel::new([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig { max_steps: 30, ..BridgeConfig::default() };
    let r = run(&c, &model, &cfg, &AtomicBool::new(false));
    println!("bridge: 2 Hz reports -> {} of {} ticks held", r.held, r.steps);
    assert_eq!(r.stop, Some(StopReason::Finished), "{r:?}");
    assert!(r.held >= r.steps / 2, "held {} of {}", r.held, r.steps);
    // Reports stop altogether (1 per 3 s): the loop stops after `lost_state_ms`.
    sim.shutdown();
    let ctl = ControllerConfig { report_rates_hz: [0.3, 0.3, 0.3], ..ControllerConfig::ephemeral() };
    let (sim, c) = start(ctl);
    let cfg = BridgeConfig { max_steps: 100, lost_state_ms: 400, ..BridgeConfig::default() };
    bridge::prepare(&c, &cfg).expect("bring-up");
    let t0 = Instant::now();
    let r = bridge::run(&c, &model, &mut BlankCameras, "t", &cfg, &AtomicBool::new(false), |_, _| true);
    let t = t0.elapsed();
    println!("bridge: silent reports -> stopped after {:.0} ms (limit 400 ms)", t.as_secs_f64() * 1e3);
    // The last report can be up to 3.3 s old when the run starts: the loop stops at once then.
    assert!(t < Duration::from_millis(400) + STOP_BUDGET, "{t:?}");
    assert!(matches!(r.stop, Some(StopReason::ConnectionLost(_))), "{:?}", r.stop);
    assert!(r.stop_sent, "the control socket still answers");
    sim.shutdown();
}

#[test]
fn a_late_policy_holds_position() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    let model = StubModel {
        delay: Duration::from_millis(150),
        ..StubModel::new([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    };
    let cfg = BridgeConfig { max_steps: 4, policy_deadline_ms: 50, ..BridgeConfig::default() };
    bridge::prepare(&c, &cfg).unwrap();
    let p0 = c.status().pose;
    let r = bridge::run(&c, &model, &mut BlankCameras, "t", &cfg, &AtomicBool::new(false), |_, _| true);
    assert_eq!(r.stop, Some(StopReason::Finished), "{r:?}");
    // Every tick holds (a late call, or a report gone stale meanwhile on a loaded machine).
    assert_eq!((r.commands, r.held), (0, 4), "{r:?}");
    assert!((1..=4).contains(&r.model_calls), "{r:?}");
    let p1 = c.status().pose;
    assert!((0..3).all(|i| (p1[i] - p0[i]).abs() < 0.01), "{p0:?} -> {p1:?}");
    sim.shutdown();
}

#[test]
fn an_out_of_bounds_target_is_clamped_at_the_box() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    // Full speed +x (50 mm per step) toward a box face 20 mm ahead.
    let model = StubModel::new([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let mut cfg = BridgeConfig { max_steps: 30, ..BridgeConfig::default() };
    bridge::prepare(&c, &cfg).unwrap();
    let x0 = c.status().pose[0];
    let x_max = x0 + 20.0;
    cfg.limits.workspace_max[0] = x_max;
    let stop = AtomicBool::new(false);
    let (r, peak, reached, still) = std::thread::scope(|s| {
        let watcher = s.spawn(|| {
            // The reported x at 100 Hz: its peak, when it first reached the face, when it stopped.
            let (mut peak, mut reached, mut last, mut still) = (f32::MIN, None, f32::MIN, Instant::now());
            while !stop.load(Ordering::Relaxed) {
                let x = c.status().pose[0];
                peak = peak.max(x);
                if reached.is_none() && x >= x_max - 0.5 {
                    reached = Some(Instant::now());
                }
                if (x - last).abs() > 0.05 {
                    still = Instant::now();
                }
                last = x;
                std::thread::sleep(Duration::from_millis(5));
            }
            (peak, reached, still)
        });
        let r = bridge::run(&c, &model, &mut BlankCameras, "t", &cfg, &AtomicBool::new(false), |_, _| true);
        stop.store(true, Ordering::Relaxed);
        let (peak, reached, still) = watcher.join().unwrap();
        (r, peak, reached, still)
    });
    let reached = reached.expect("the arm reached the box face");
    let settle = still.saturating_duration_since(reached);
    println!(
        "bridge: out-of-bounds target -> peak x {:.2} mm (face {x_max:.2}), motion stopped {:.1} ms after reaching the face, {} violations",
        peak,
        settle.as_secs_f64() * 1e3,
        r.violations
    );
    assert_eq!(r.stop, Some(StopReason::Finished), "{r:?}");
    assert!(peak <= x_max + 0.5, "peak {peak} beyond the face {x_max}");
    assert!(settle < STOP_BUDGET, "still moving {settle:?} after reaching the face");
    assert!(r.violations > 0 && r.violation_samples.iter().any(|v| v.contains("outside the workspace")));
    sim.shutdown();
}

#[test]
fn ctrl_c_stops_the_arm() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    let model = StubModel::new([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig::default();
    bridge::prepare(&c, &cfg).unwrap();
    let stop = AtomicBool::new(false);
    let (r, t) = std::thread::scope(|s| {
        let h = s.spawn(|| {
            std::thread::sleep(Duration::from_millis(300));
            stop.store(true, Ordering::Relaxed);
            Instant::now()
        });
        let r = bridge::run(&c, &model, &mut BlankCameras, "t", &cfg, &stop, |_, _| true);
        let done = Instant::now();
        (r, done.saturating_duration_since(h.join().unwrap()))
    });
    println!("bridge: Ctrl-C -> stopped {:.1} ms later", t.as_secs_f64() * 1e3);
    assert_eq!(r.stop, Some(StopReason::Interrupted));
    assert!(r.stop_sent && t < STOP_BUDGET, "{r:?} {t:?}");
    assert_eq!(c.state().unwrap(), STATE_STOPPED);
    sim.shutdown();
}

/// Frames stamped `age` in the past (a frozen camera driver).
struct StaleCameras {
    age: Duration,
}

impl CameraSource for StaleCameras {
    fn frames(
        &mut self,
        status: &crate::xarm::client::ArmStatus,
        res: u32,
    ) -> anyhow::Result<bridge::Frames> {
        let mut f = BlankCameras.frames(status, res)?;
        f.captured = Instant::now() - self.age;
        Ok(f)
    }
}

#[test]
fn stale_camera_frames_hold_position() {
    let (sim, c) = start(ControllerConfig::ephemeral());
    let model = StubModel::new([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cfg = BridgeConfig { max_steps: 6, ..BridgeConfig::default() };
    bridge::prepare(&c, &cfg).unwrap();
    let p0 = c.status().pose;
    let mut cams = StaleCameras { age: Duration::from_millis(cfg.stale_camera_ms + 300) };
    let r = bridge::run(&c, &model, &mut cams, "t", &cfg, &AtomicBool::new(false), |_, _| true);
    assert_eq!(r.stop, Some(StopReason::Finished), "{r:?}");
    assert_eq!((r.commands, r.held, r.model_calls), (0, 6, 0), "{r:?}");
    let p1 = c.status().pose;
    assert!((0..3).all(|i| (p1[i] - p0[i]).abs() < 0.01), "{p0:?} -> {p1:?}");
    sim.shutdown();
}
