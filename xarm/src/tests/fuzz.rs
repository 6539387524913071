//! A seeded random-bytes fuzzer: every decoder, the stream reassemblers and the simulated
//! controller's dispatcher get random and mutated inputs and must answer with a value or an
//! error, never a panic; valid commands must round-trip.
//!
//! `XARM_FUZZ_CASES` sets the number of cases (default 50 000: about 2 s in a release build);
//! `XARM_FUZZ_SEED` the seed. Each test prints its case count and time.

use std::time::Instant;

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::codec::sample_commands;
use crate::codec::frame::{FrameBuffer, Request, Response, ServerFrame, frame_len};
use crate::codec::modbus::{RtuRequest, RtuResponse};
use crate::codec::reply::{self, JointStates, RobotSn, VersionInfo};
use crate::codec::report::{Report, ReportBuffer, ReportKind};
use crate::codec::{Command, register as reg};
use crate::controller::arm::{Arm, ArmConfig, STATE_MOVING};
use crate::controller::dispatch::Session;

fn cases() -> usize {
    std::env::var("XARM_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(50_000)
}

fn rng(salt: u64) -> ChaCha8Rng {
    let seed = std::env::var("XARM_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0x5eed_ca11_u64);
    ChaCha8Rng::seed_from_u64(seed ^ salt)
}

fn random_bytes(r: &mut ChaCha8Rng, max: usize) -> Vec<u8> {
    let n = r.random_range(0..=max);
    let mut v = vec![0u8; n];
    r.fill_bytes(&mut v);
    v
}

/// A float that is sometimes special (inf, NaN, huge, tiny, negative zero).
fn random_f32(r: &mut ChaCha8Rng) -> f32 {
    match r.random_range(0..10) {
        0 => f32::INFINITY,
        1 => f32::NAN,
        2 => f32::from_bits(r.next_u32()),
        3 => -0.0,
        4 => r.random_range(-1e6..1e6),
        _ => r.random_range(-4.0..4.0),
    }
}

/// Mutates `v` in place: flips, overwrites, truncation, extension, splices.
fn mutate(r: &mut ChaCha8Rng, v: &mut Vec<u8>) {
    for _ in 0..r.random_range(1..4) {
        match r.random_range(0..5) {
            0 if !v.is_empty() => {
                let i = r.random_range(0..v.len());
                v[i] ^= 1 << r.random_range(0..8);
            }
            1 if !v.is_empty() => {
                let i = r.random_range(0..v.len());
                v[i] = r.random();
            }
            2 if !v.is_empty() => {
                let n = r.random_range(0..v.len());
                v.truncate(n);
            }
            3 => {
                let extra = random_bytes(r, 16);
                v.extend(extra);
            }
            _ if v.len() >= 6 => {
                // A plausible header with a random length field.
                let len: u16 = r.random_range(0..1200);
                v[4..6].copy_from_slice(&len.to_be_bytes());
            }
            _ => {}
        }
    }
}

/// A random well-formed request frame of a known or unknown register.
fn random_request(r: &mut ChaCha8Rng, samples: &[Command]) -> Vec<u8> {
    let tid: u16 = r.random();
    let protocol = [2u16, 3, 3, 3, 0, 1][r.random_range(0..6)];
    if r.random_bool(0.5) {
        let cmd = &samples[r.random_range(0..samples.len())];
        let mut params = cmd.encode_params();
        // Random floats in the float slots keep the layout valid.
        for chunk in params.chunks_mut(4).filter(|c| c.len() == 4) {
            if r.random_bool(0.3) {
                chunk.copy_from_slice(&random_f32(r).to_le_bytes());
            }
        }
        Request::new(tid, protocol, cmd.register(), params).encode().unwrap_or_default()
    } else {
        let register: u8 = r.random();
        let params = random_bytes(r, 64);
        Request::new(tid, protocol, register, params).encode().unwrap_or_default()
    }
}

fn decode_everything(bytes: &[u8]) {
    let _ = frame_len(bytes);
    let _ = Request::decode(bytes);
    let _ = Response::decode(bytes);
    let _ = ServerFrame::decode(bytes);
    for kind in ReportKind::ALL {
        let _ = Report::decode(kind, bytes);
    }
    let _ = RtuRequest::decode(bytes);
    let _ = RtuResponse::decode(bytes);
    let _ = VersionInfo::decode(bytes);
    let _ = RobotSn::decode(bytes);
    let _ = JointStates::decode(bytes);
    let _ = reply::decode_rs485(bytes);
    let _ = reply::decode_error_warn(bytes);
    let _ = reply::decode_f32s::<6>(bytes, "fuzz");
    if let Some((&register, params)) = bytes.split_first() {
        if let Ok(cmd) = Command::decode(register, params) {
            // Whatever decodes re-encodes to a layout that decodes to the same command.
            let again = Command::decode(cmd.register(), &cmd.encode_params()).expect("re-decodes");
            assert_eq!(again.encode_params(), cmd.encode_params(), "{cmd:?}");
        }
    }
}

fn report(name: &str, n: usize, start: Instant) {
    eprintln!("fuzz {name}: {n} cases in {:.2} s", start.elapsed().as_secs_f64());
}

#[test]
fn decoders_never_panic_on_random_or_mutated_bytes() {
    let mut r = rng(1);
    let samples = sample_commands();
    let valid: Vec<Vec<u8>> = samples.iter().map(|c| c.to_request(1, 3).encode().unwrap()).collect();
    let reports: Vec<Vec<u8>> =
        ReportKind::ALL.iter().map(|k| Arm::new(ArmConfig::default()).report(*k).encode()).collect();
    let n = cases();
    let start = Instant::now();
    for i in 0..n {
        let mut bytes = match i % 3 {
            0 => random_bytes(&mut r, 1100),
            1 => valid[r.random_range(0..valid.len())].clone(),
            _ => reports[r.random_range(0..reports.len())].clone(),
        };
        if i % 3 != 0 {
            mutate(&mut r, &mut bytes);
        }
        decode_everything(&bytes);
        if bytes.len() > 6 {
            decode_everything(&bytes[6..]);
        }
    }
    report("decoders", n, start);
}

#[test]
fn stream_reassembly_never_panics_and_never_grows_unbounded() {
    let mut r = rng(2);
    let samples = sample_commands();
    let n = cases() / 2;
    let start = Instant::now();
    for _ in 0..n {
        let mut fb = FrameBuffer::new();
        let mut rb = ReportBuffer::new();
        let mut stream = Vec::new();
        for _ in 0..r.random_range(1..8) {
            let mut f = random_request(&mut r, &samples);
            if r.random_bool(0.2) {
                mutate(&mut r, &mut f);
            }
            stream.extend(f);
        }
        let mut at = 0;
        'feed: while at < stream.len() {
            let step = r.random_range(1..=64).min(stream.len() - at);
            fb.push(&stream[at..at + step]);
            rb.push(&stream[at..at + step]);
            at += step;
            loop {
                match fb.next_frame() {
                    Ok(Some(f)) => {
                        let req = Request::decode(&f).expect("a frame the buffer returns is complete");
                        let _ = Command::from_request(&req);
                    }
                    Ok(None) => break,
                    Err(_) => break 'feed,
                }
            }
            while let Ok(Some(f)) = rb.next_frame() {
                for kind in ReportKind::ALL {
                    let _ = Report::decode(kind, &f);
                }
            }
            // A valid header caps a frame at 1030 bytes, so less than that (plus one read) waits.
            assert!(fb.pending() < 1030 + 64);
        }
    }
    report("reassembly", n, start);
}

#[test]
fn the_controller_answers_random_requests_without_panicking() {
    let mut r = rng(3);
    let samples = sample_commands();
    let mut arm = Arm::new(ArmConfig::default());
    let mut session = Session::default();
    let n = cases();
    let start = Instant::now();
    let mut answered = 0usize;
    let mut moving = 0usize;
    for i in 0..n {
        // Keep the arm mostly enabled and ready so that motion paths are exercised too.
        if i % 500 == 0 || (matches!(arm.state, 4 | 5) && r.random_bool(0.3)) {
            for cmd in [
                Command::CleanError,
                Command::MotionEnable { joint: 8, enable: true },
                Command::SetMode { mode: [0, 1, 6, 7][r.random_range(0..4)], detection: Some(0) },
                Command::SetState(0),
            ] {
                arm.handle(&cmd.to_request(1, 3), &mut session);
            }
        }
        let mut f = random_request(&mut r, &samples);
        if r.random_bool(0.1) {
            mutate(&mut r, &mut f);
        }
        let Ok(req) = Request::decode(&f) else { continue };
        if let Some(resp) = arm.handle(&req, &mut session) {
            answered += 1;
            assert_eq!((resp.tid, resp.protocol), (req.tid, req.protocol));
            assert!(resp.encode().is_ok());
        } else {
            assert_eq!(req.protocol, 1, "only heartbeats go unanswered");
        }
        let before = arm.joints;
        arm.step(r.random_range(0.0..0.02));
        if arm.joints != before || arm.state == STATE_MOVING {
            moving += 1;
        }
        assert!(arm.joints.iter().all(|v| v.is_finite()), "joints stay finite: {:?}", arm.joints);
        assert!(Arm::within_limits(&arm.joints), "joints stay within the limits: {:?}", arm.joints);
        assert!(arm.report(ReportKind::Rich).encode().len() == 587);
    }
    assert!(answered > n / 2);
    assert!(moving > n / 100, "motion code paths exercised in only {moving} of {n} steps");
    eprintln!("fuzz controller dispatch: the arm moved in {moving} of {n} steps");
    report("controller dispatch", n, start);
}

#[test]
fn random_valid_commands_round_trip() {
    let mut r = rng(4);
    let n = cases();
    let start = Instant::now();
    for _ in 0..n {
        let f = |r: &mut ChaCha8Rng| random_f32(r);
        let cmd = match r.random_range(0..6) {
            0 => Command::ServoCartesian {
                pose: std::array::from_fn(|_| f(&mut r)),
                speed: f(&mut r),
                acc: f(&mut r),
                tool_coord: f(&mut r),
            },
            1 => Command::ServoJ {
                joints: std::array::from_fn(|_| f(&mut r)),
                speed: f(&mut r),
                acc: f(&mut r),
                mvtime: f(&mut r),
            },
            2 => Command::MoveLine(crate::codec::MoveLine::new(
                std::array::from_fn(|_| f(&mut r)),
                f(&mut r),
                f(&mut r),
            )),
            3 => Command::MoveJoint(crate::codec::MoveJoint::new(
                std::array::from_fn(|_| f(&mut r)),
                f(&mut r),
                f(&mut r),
            )),
            4 => Command::Rs485Rtu {
                host: r.random(),
                pdu: random_bytes(&mut r, 40).into_iter().chain([0, 0]).collect(),
            },
            _ => Command::TgpioWrite16 { bid: r.random(), addr: r.random(), value: f(&mut r), sync: None },
        };
        let bytes = cmd.to_request(r.random(), 3).encode().unwrap();
        let back = Command::from_request(&Request::decode(&bytes).unwrap()).unwrap();
        // Compare encodings: bit-exact, and NaN-safe.
        assert_eq!(back.encode_params(), cmd.encode_params());
        assert_eq!(back.register(), cmd.register());
        assert!(matches!(
            back.register(),
            reg::MOVE_SERVO_CART
                | reg::MOVE_SERVOJ
                | reg::MOVE_LINE
                | reg::MOVE_JOINT
                | reg::RS485_RTU
                | reg::TGPIO_W16B
        ));
    }
    report("round trips", n, start);
}
