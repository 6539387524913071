//! Our client against the simulated controller, in-process, on free loopback ports.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use regen_core::sim::kinematics::{JOINT_LIMITS, flange_pose};

use crate::client::{ClientConfig, XarmClient};
use crate::codec::frame::{FEEDBACK_MOTION_FINISH, FEEDBACK_MOTION_START, FrameBuffer, Response};
use crate::codec::report::ReportKind;
use crate::codec::{Command, MoveLine, Request, register as reg};
use crate::controller::arm::{MODE_CARTESIAN_ONLINE, MODE_POSITION, MODE_SERVO};
use crate::controller::{ControllerConfig, SimController};
use crate::error::{ControllerError, GripperError, XarmError};
use crate::pose::{pose_from_wire, pose_to_wire, rotation_angle, wire_distance};

const LONG: Duration = Duration::from_secs(20);

fn start() -> (SimController, XarmClient) {
    let sim = SimController::start(ControllerConfig::ephemeral()).expect("controller starts");
    let client = connect(&sim);
    (sim, client)
}

fn connect(sim: &SimController) -> XarmClient {
    let cfg = ClientConfig {
        control_port: sim.control_addr().port(),
        reports: vec![
            (ReportKind::Real, sim.report_addr(ReportKind::Real).port()),
            (ReportKind::Normal, sim.report_addr(ReportKind::Normal).port()),
        ],
        ..ClientConfig::default()
    };
    XarmClient::connect("127.0.0.1", cfg).expect("client connects")
}

/// The pose the controller reports equals our FK of the joints it reports (flange, no offset).
fn assert_pose_is_fk(joints: &[f32; 7], pose: &[f32; 6]) {
    let fk = pose_to_wire(&flange_pose(joints));
    assert!(wire_distance(&fk, pose) < 1e-3, "pose {pose:?} vs FK {fk:?}");
    let ang = rotation_angle(pose_from_wire(&fk).rot, pose_from_wire(pose).rot);
    assert!(ang < 1e-5, "orientation off by {ang} rad");
}

#[test]
fn connect_enable_and_read_the_pose() {
    let (sim, c) = start();
    assert_eq!(c.version().to_string(), "7,7,XS1304,AC1303,v2.5.5");
    let sn = c.robot_sn().unwrap();
    assert!(sn.arm.starts_with("XS1304") && sn.control_box.starts_with("AC1303"), "{sn:?}");
    // Power-up: stopped, motors off; motion is refused as "not ready".
    assert_eq!(c.state().unwrap(), 4);
    let s = c.wait_status(LONG, |s| s.frames.iter().all(|&n| n > 0)).unwrap();
    assert_eq!((s.state, s.mode, s.enable_bits), (4, 0, 0));
    assert!(matches!(c.move_joint([0.0; 7], 0.5, 5.0), Err(XarmError::NotReady { state: 4 })));
    c.motion_enable(true).unwrap();
    assert_eq!(c.state().unwrap(), 5);
    c.set_mode(MODE_POSITION).unwrap();
    c.set_state(0).unwrap();
    assert_eq!(c.state().unwrap(), 2);
    let s = c.wait_status(LONG, |s| s.state == 2 && s.enable_bits == 0xFF).unwrap();
    assert_eq!((s.error, s.warn, s.brake_bits), (0, 0, 0xFF));
    let (joints, pose) = (c.joints().unwrap(), c.pose().unwrap());
    assert_pose_is_fk(&joints, &pose);
    assert_pose_is_fk(&s.joints, &s.pose);
    assert_eq!(c.error_warn().unwrap(), (None, None));
    assert_eq!(c.cmd_num().unwrap(), 0);
    sim.shutdown();
}

#[test]
fn move_line_waits_at_the_commanded_speed_and_joint_moves_follow() {
    let (sim, c) = start();
    c.bring_up(MODE_POSITION, LONG).unwrap();
    let p0 = c.pose().unwrap();
    let target = [p0[0] + 40.0, p0[1] - 30.0, p0[2] - 20.0, p0[3], p0[4], p0[5]];
    let t0 = Instant::now();
    c.move_line(target, 100.0, 1000.0).unwrap();
    assert_eq!(c.state().unwrap(), 1, "moving right after the command");
    c.wait_motion(LONG).unwrap();
    let took = t0.elapsed().as_secs_f64();
    let dist = wire_distance(&p0, &target);
    assert!(took > 0.9 * f64::from(dist) / 100.0, "{dist} mm in {took} s at 100 mm/s");
    let (joints, pose) = (c.joints().unwrap(), c.pose().unwrap());
    assert!(wire_distance(&pose, &target) < 0.05, "{pose:?} vs {target:?}");
    assert_pose_is_fk(&joints, &pose);
    // Unspecified (infinite) coordinates keep their value.
    let inf = f32::INFINITY;
    c.move_line([inf, inf, target[2] + 15.0, inf, inf, inf], 200.0, 2000.0).unwrap();
    c.wait_motion(LONG).unwrap();
    let pose = c.pose().unwrap();
    assert!(wire_distance(&pose, &[target[0], target[1], target[2] + 15.0, 0.0, 0.0, 0.0]) < 0.05);
    // Two queued joint moves, then home.
    let mut q = c.joints().unwrap();
    q[0] += 0.4;
    q[5] -= 0.3;
    c.move_joint(q, 1.0, 10.0).unwrap();
    q[0] -= 0.2;
    c.move_joint(q, 1.0, 10.0).unwrap();
    assert!(c.cmd_num().unwrap() >= 1);
    c.wait_motion(LONG).unwrap();
    let got = c.joints().unwrap();
    assert!(got.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-5), "{got:?} vs {q:?}");
    c.move_home(1.5, 10.0).unwrap();
    c.wait_motion(LONG).unwrap();
    let home = c.pose().unwrap();
    assert!(
        wire_distance(&home, &[206.0, 0.0, 120.5, 0.0, 0.0, 0.0]) < 0.01,
        "home is §5.3's zero pose: {home:?}"
    );
    sim.shutdown();
}

#[test]
fn servo_cartesian_streams_in_mode_1() {
    let (sim, c) = start();
    c.bring_up(MODE_SERVO, LONG).unwrap();
    let p0 = c.pose().unwrap();
    for i in 1..=50 {
        let mut p = p0;
        p[0] += i as f32;
        p[2] += 0.5 * i as f32;
        c.servo_cartesian(p, false).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(c.state().unwrap(), 1, "servoing");
    let pose = c.pose().unwrap();
    assert!(wire_distance(&pose, &[p0[0] + 50.0, p0[1], p0[2] + 25.0, 0.0, 0.0, 0.0]) < 0.05, "{pose:?}");
    assert!(rotation_angle(pose_from_wire(&pose).rot, pose_from_wire(&p0).rot) < 1e-3);
    // A relative step in the tool frame: the tool's z points down here, so +5 mm lowers the TCP.
    c.servo_cartesian([0.0, 0.0, 5.0, 0.0, 0.0, 0.0], true).unwrap();
    let lowered = c.pose().unwrap();
    assert!((lowered[2] - (pose[2] - 5.0)).abs() < 0.05, "{lowered:?}");
    // Joint streaming.
    let mut q = c.joints().unwrap();
    for _ in 0..5 {
        q[6] += 0.01;
        c.servo_joints(q).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!((c.joints().unwrap()[6] - q[6]).abs() < 1e-6);
    // Idle: back to ready.
    c.wait_status(LONG, |s| s.state == 2).unwrap();
    // A servo command outside mode 1 is rejected.
    c.set_mode(MODE_POSITION).unwrap();
    c.set_state(0).unwrap();
    assert!(matches!(
        c.servo_cartesian(p0, false),
        Err(XarmError::Rejected { register: reg::MOVE_SERVO_CART })
    ));
    sim.shutdown();
}

#[test]
fn mode_7_replans_to_the_latest_target() {
    let (sim, c) = start();
    c.bring_up(MODE_CARTESIAN_ONLINE, LONG).unwrap();
    let p0 = c.pose().unwrap();
    let a = [p0[0] + 80.0, p0[1], p0[2], p0[3], p0[4], p0[5]];
    let b = [p0[0], p0[1] + 40.0, p0[2] + 10.0, p0[3], p0[4], p0[5]];
    c.move_line(a, 100.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    c.move_line(b, 100.0, 1000.0).unwrap();
    assert!(c.cmd_num().unwrap() <= 1, "online planning keeps no queue");
    c.wait_motion(LONG).unwrap();
    let pose = c.pose().unwrap();
    assert!(wire_distance(&pose, &b) < 0.05, "{pose:?} vs {b:?}");
    sim.shutdown();
}

#[test]
fn gripper_through_the_rs485_tunnel() {
    let (sim, c) = start();
    assert_eq!(c.tool_baud_index().unwrap(), 11);
    assert_eq!(c.gripper_version().unwrap(), [3, 4, 3]);
    c.gripper_set_mode(0).unwrap();
    c.gripper_enable(true).unwrap();
    c.gripper_set_speed(5000).unwrap();
    assert_eq!(c.gripper_error().unwrap(), None);
    assert_eq!(c.gripper_position().unwrap(), 850);
    assert_eq!(c.gripper_move_wait(300, LONG).unwrap(), 300);
    assert_eq!(c.gripper_status().unwrap(), 0);
    assert_eq!(sim.with_arm(|a| a.gripper.position), 300.0);
    let gap = sim.with_arm(|a| a.gripper.gap());
    assert!((gap - regen_core::sim::hand::gap_of_units(300.0)).abs() < 1e-7);
    // Slower speed, then a target out of range: error G25, the motor drops out.
    c.gripper_set_speed(1000).unwrap();
    c.gripper_set_position(600).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(c.gripper_status().unwrap(), 1, "moving");
    c.gripper_set_position(2000).unwrap();
    assert_eq!(c.gripper_error().unwrap(), Some(GripperError::CommandSoftLimit));
    c.gripper_clean_error().unwrap();
    assert_eq!(c.gripper_error().unwrap(), None);
    c.gripper_enable(true).unwrap();
    assert_eq!(c.gripper_move_wait(0, LONG).unwrap(), 0);
    // An unknown gripper register is a Modbus exception, reported as a bad reply.
    let bad = c.gripper_rtu(&crate::codec::RtuRequest::ReadHolding { slave: 8, addr: 0x4444, count: 1 });
    assert!(matches!(bad, Err(XarmError::BadReply { .. })), "{bad:?}");
    sim.shutdown();
}

#[test]
fn emergency_stop_and_errors() {
    let (sim, c) = start();
    c.bring_up(MODE_POSITION, LONG).unwrap();
    let p0 = c.pose().unwrap();
    c.move_line([p0[0], p0[1], p0[2] + 150.0, p0[3], p0[4], p0[5]], 50.0, 500.0).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    c.emergency_stop().unwrap();
    let stopped = c.joints().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(c.joints().unwrap(), stopped, "nothing moves after the stop");
    assert!(c.pose().unwrap()[2] < p0[2] + 100.0, "the move was cut short");
    assert_eq!(c.cmd_num().unwrap(), 0, "the queue was cleared");
    assert!(matches!(c.move_line(p0, 50.0, 500.0), Err(XarmError::NotReady { state: 4 })));
    c.set_state(0).unwrap();
    assert_eq!(c.state().unwrap(), 2);

    // A joint target beyond the limits: C23, state 4, mode 0.
    let mut q = c.joints().unwrap();
    q[1] = JOINT_LIMITS[1].1 + 0.5;
    assert!(matches!(c.move_joint(q, 0.5, 5.0), Err(XarmError::Controller(ControllerError::JointLimit))));
    assert_eq!(c.state().unwrap(), 4);
    let s = c.wait_status(LONG, |s| s.error == 23).unwrap();
    assert_eq!(s.mode, 0);
    c.set_state(0).unwrap();
    assert_eq!(c.state().unwrap(), 4, "SET_STATE(0) does not clear an error");
    c.clean_error().unwrap();
    assert_eq!(c.error_warn().unwrap(), (None, None));
    c.set_state(0).unwrap();
    assert_eq!(c.state().unwrap(), 2);

    // A servo jump far beyond 1200 mm/s: C60.
    c.set_mode(MODE_SERVO).unwrap();
    c.set_state(0).unwrap();
    let p = c.pose().unwrap();
    let far = [p[0] - 150.0, p[1], p[2], p[3], p[4], p[5]];
    let e = c.servo_cartesian(far, false);
    assert!(matches!(e, Err(XarmError::Controller(ControllerError::ServoLinearSpeed))), "{e:?}");
    c.bring_up(MODE_POSITION, LONG).unwrap();

    // The physical e-stop button: C1, motors off, no recovery while pressed.
    sim.with_arm(|a| a.set_estop_button(true));
    assert_eq!(c.error_warn().unwrap().0, Some(ControllerError::EStopButton));
    assert!(matches!(c.clean_error(), Err(XarmError::Rejected { .. })));
    c.wait_status(LONG, |s| s.enable_bits == 0 && s.error == 1).unwrap();
    sim.with_arm(|a| a.set_estop_button(false));
    c.bring_up(MODE_POSITION, LONG).unwrap();
    assert_eq!(c.error_warn().unwrap(), (None, None));
    sim.shutdown();
}

#[test]
fn pause_resume_and_decelerated_stop() {
    let (sim, c) = start();
    c.bring_up(MODE_POSITION, LONG).unwrap();
    let p0 = c.pose().unwrap();
    let target = [p0[0] + 60.0, p0[1], p0[2], p0[3], p0[4], p0[5]];
    c.move_line(target, 100.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(150));
    c.set_state(3).unwrap();
    assert_eq!(c.state().unwrap(), 3);
    let paused = c.pose().unwrap();
    std::thread::sleep(Duration::from_millis(150));
    assert_eq!(c.pose().unwrap(), paused, "paused");
    c.set_state(0).unwrap();
    c.wait_motion(LONG).unwrap();
    assert!(wire_distance(&c.pose().unwrap(), &target) < 0.05);
    // SET_STATE(6): brake to a stop, then state 4.
    c.move_line(p0, 100.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(250));
    c.set_state(6).unwrap();
    c.wait_status(LONG, |s| s.state == 4).unwrap();
    let pose = c.pose().unwrap();
    assert!(
        wire_distance(&pose, &p0) > 1.0 && wire_distance(&pose, &target) > 1.0,
        "stopped midway: {pose:?}"
    );
    sim.shutdown();
}

#[test]
fn motion_feedback_frames_reach_the_sender() {
    let (sim, c) = start();
    c.bring_up(MODE_POSITION, LONG).unwrap();
    c.call(&Command::SetFeedbackType(FEEDBACK_MOTION_START | FEEDBACK_MOTION_FINISH)).unwrap();
    let p = c.pose().unwrap();
    c.move_line([p[0] + 10.0, p[1], p[2], p[3], p[4], p[5]], 200.0, 2000.0).unwrap();
    c.wait_motion(LONG).unwrap();
    // Feedback frames are read along with replies: exchange until both have arrived.
    let mut fb = Vec::new();
    let deadline = Instant::now() + LONG;
    while fb.len() < 2 && Instant::now() < deadline {
        c.state().unwrap();
        fb.extend(c.take_feedback());
    }
    let kinds: Vec<(u8, u8, u8)> = fb.iter().map(|f| (f.kind, f.register, f.code)).collect();
    assert_eq!(kinds, vec![(1, reg::MOVE_LINE, 0), (2, reg::MOVE_LINE, 0)]);
    assert_eq!(fb[0].tid, fb[1].tid);
    assert!(fb[1].timestamp_us > fb[0].timestamp_us);
    sim.shutdown();
}

/// Sends raw bytes, returns whatever comes back before the controller closes or 1 s passes.
fn raw_exchange(sim: &SimController, bytes: &[u8]) -> (Vec<u8>, bool) {
    let mut s = TcpStream::connect(sim.control_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    s.write_all(bytes).unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 1024];
    let deadline = Instant::now() + Duration::from_secs(1);
    while Instant::now() < deadline {
        match s.read(&mut buf) {
            Ok(0) => return (out, true),
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(_) => break,
        }
    }
    (out, false)
}

fn responses(bytes: &[u8]) -> Vec<Response> {
    let mut fb = FrameBuffer::new();
    fb.push(bytes);
    std::iter::from_fn(|| fb.next_frame().unwrap()).map(|f| Response::decode(&f).unwrap()).collect()
}

#[test]
fn malformed_input_closes_only_that_connection() {
    let (sim, c) = start();
    c.bring_up(MODE_POSITION, LONG).unwrap();
    // HTTP garbage: unknown protocol id -> closed.
    let (out, closed) = raw_exchange(&sim, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(out.is_empty() && closed);
    // An oversized length field -> closed.
    let (out, closed) = raw_exchange(&sim, &[0, 1, 0, 2, 0xFF, 0xFF, 1, 2, 3]);
    assert!(out.is_empty() && closed);
    // Random bytes: whatever parses as frames is answered (and may reconfigure the arm), the rest
    // closes the connection or waits for more; the controller survives either way.
    let noise: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    raw_exchange(&sim, &noise);
    // A half frame, then hang up.
    drop(TcpStream::connect(sim.control_addr()).unwrap().write_all(&[0, 1, 0, 2, 0, 9, 21]));
    // Well-formed but odd frames get answers: unknown register -> status only; a known register
    // with a broken layout -> the invalid bit; a heartbeat -> nothing; standard Modbus -> exception.
    let frames = [
        Request::new(10, 3, 200, vec![1, 2, 3]).encode().unwrap(),
        Request::new(11, 3, reg::MOVE_LINE, vec![0; 5]).encode().unwrap(),
        vec![0, 0, 0, 1, 0, 2, 0, 0],
        Request::new(12, 0, 1, vec![3, 0, 0, 0, 1]).encode().unwrap(),
        Command::GetState.to_request(13, 2).encode().unwrap(),
    ]
    .concat();
    let (out, closed) = raw_exchange(&sim, &frames);
    assert!(!closed);
    let rs = responses(&out);
    assert_eq!(rs.iter().map(|r| r.tid).collect::<Vec<_>>(), vec![10, 11, 12, 13]);
    assert!(rs[0].data.is_empty() && !rs[0].status.invalid());
    assert!(rs[1].status.invalid());
    assert_eq!((rs[2].protocol, rs[2].status.0, rs[2].data.as_slice()), (0, 0x83, &[1u8][..]));
    assert_eq!((rs[3].protocol, rs[3].data.as_slice()), (2, &[2u8][..]));
    // The first client was served throughout, and new clients are welcome.
    c.bring_up(MODE_POSITION, LONG).unwrap();
    let (joints, pose) = (c.joints().unwrap(), c.pose().unwrap());
    assert_pose_is_fk(&joints, &pose);
    let p = pose;
    c.move_line([p[0], p[1], p[2] + 5.0, p[3], p[4], p[5]], 100.0, 1000.0).unwrap();
    c.wait_motion(LONG).unwrap();
    let other = connect(&sim);
    assert_eq!(other.state().unwrap(), 2);
    // A motion command with only-check set answers 3 bytes and does not move.
    let before = other.joints().unwrap();
    let mut check = MoveLine::new([p[0], p[1], p[2] + 5000.0, p[3], p[4], p[5]], 100.0, 1000.0);
    check.flags.as_mut().unwrap().only_check = 1;
    let data = other.call(&Command::MoveLine(check)).unwrap();
    assert_eq!(data, [0, 0, 1], "unreachable");
    assert_eq!(other.joints().unwrap(), before);
    sim.shutdown();
}

#[test]
fn reports_stream_at_their_rates_to_every_subscriber() {
    let (sim, c) = start();
    let d = connect(&sim);
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_millis(1000));
    let (a, b) = (c.status(), d.status());
    let secs = t0.elapsed().as_secs_f64();
    for s in [&a, &b] {
        let real = s.frames[0] as f64 / secs;
        let normal = s.frames[1] as f64 / secs;
        // 100 Hz and 5 Hz on an idle machine; generous bounds for a loaded one.
        assert!(real > 40.0 && real < 130.0, "real report at {real:.1} Hz");
        assert!(normal > 2.0 && normal < 8.0, "normal report at {normal:.1} Hz");
    }
    sim.shutdown();
}
