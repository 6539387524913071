//! The official UFACTORY Python SDK (`xarm-python-sdk`, pinned in `.ci/setup`) drives
//! `regen xarm sim-controller`: connect, enable, modes, states, poses, `set_position(wait=True)`,
//! `set_servo_angle`, mode-1 `set_servo_cartesian` / `set_servo_angle_j` streaming, the gripper,
//! a controller error and `clean_error`, and `emergency_stop` (`tests/python/xarm_sdk_check.py`).
//! Every pose the SDK reads back must equal our forward kinematics of the joints it reads back.
//!
//! The controller listens on free high ports; the script points the SDK at them (it hard-codes
//! 502 and 30001–30003, see the script's docstring). Runs `$REGEN_PYTHON`, else `.venv/bin/python`
//! at the workspace root when it exists, else `python3`.

mod common;

use common::Reaped;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use regen_core::glam::{Mat3, Vec3};
use regen_core::sim::kinematics::flange_pose;

const SETUP_HINT: &str = "run `.ci/setup` at the workspace root (it creates .venv with the pinned \
                          `xarm-python-sdk`), or point REGEN_PYTHON at an interpreter that has it";

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("REGEN_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() { venv } else { PathBuf::from("python3") }
}

/// Starts `regen xarm sim-controller` on free ports; returns it with (control, [normal, rich, real]).
fn start_controller() -> (Reaped, u16, [u16; 3]) {
    let (child, v) = common::start_sim_controller();
    let port = |p: &serde_json::Value| p.as_u64().expect("port number") as u16;
    let r = &v["report_ports"];
    (child, port(&v["control_port"]), [port(&r["normal"]), port(&r["rich"]), port(&r["real"])])
}

/// Runs the SDK script with a time limit; returns its result JSON.
fn run_sdk_check(report_type: &str) -> serde_json::Value {
    let (_controller, control, reports) = start_controller();
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("result.json");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/xarm_sdk_check.py");
    let py = python();
    let ports = reports.map(|p| p.to_string()).join(",");
    let child = Command::new(&py)
        .arg(&script)
        .args(["--port", &control.to_string(), "--report-ports", &ports, "--report-type", report_type])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; {SETUP_HINT}", py.display()));
    let mut child = Reaped(child);
    let deadline = Instant::now() + Duration::from_secs(180);
    let status = loop {
        if let Some(s) = child.0.try_wait().expect("wait for the SDK script") {
            break s;
        }
        assert!(Instant::now() < deadline, "the SDK script ran over 180 s");
        std::thread::sleep(Duration::from_millis(50));
    };
    let (mut stdout, mut stderr) = (String::new(), String::new());
    if let Some(mut s) = child.0.stdout.take() {
        let _ = s.read_to_string(&mut stdout);
    }
    if let Some(mut s) = child.0.stderr.take() {
        let _ = s.read_to_string(&mut stderr);
    }
    if status.code() == Some(2) || stderr.contains("No module named") {
        panic!("the Python `xarm-python-sdk` is not installed for {}: {stderr}\n{SETUP_HINT}", py.display());
    }
    let text = std::fs::read_to_string(&out).unwrap_or_else(|e| {
        panic!("no result file ({e}); status {status}; stdout {stdout}; stderr {stderr}")
    });
    let v: serde_json::Value = serde_json::from_str(&text).expect("result JSON");
    assert!(
        status.success() && v["ok"] == true,
        "SDK check failed ({status}): {}\nstdout: {stdout}\nstderr: {stderr}",
        v["failure"]
    );
    v
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

/// Checks every (joints, pose) sample against our FK (the controller's TCP offset is 0).
fn assert_samples_match_fk(v: &serde_json::Value) -> usize {
    let samples = v["samples"].as_array().expect("samples");
    for s in samples {
        let q: [f32; 7] = floats(&s["joints"]).try_into().expect("7 joints");
        let p = floats(&s["pose"]);
        let fk = flange_pose(&q);
        let pos = Vec3::new(p[0], p[1], p[2]) / 1000.0;
        assert!((fk.pos - pos).length() < 1e-5, "{}: SDK pose {p:?} vs FK {:?} m", s["label"], fk.pos);
        let r = Mat3::from_rotation_z(p[5]) * Mat3::from_rotation_y(p[4]) * Mat3::from_rotation_x(p[3]);
        let d = Mat3::from_quat(fk.rot) - r;
        let frob = (d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()).sqrt();
        assert!(frob < 1e-4, "{}: SDK orientation {:?} vs FK ({frob})", s["label"], &p[3..]);
    }
    samples.len()
}

#[test]
fn official_python_sdk_drives_the_simulated_controller() {
    let v = run_sdk_check("rich");
    assert_eq!(v["sdk_version"], "1.18.4", "the pinned SDK version");
    assert_eq!(v["version"], "7,7,XS1304,AC1303,v2.5.5");
    let calls = v["calls"].as_object().expect("calls");
    for name in [
        "motion_enable",
        "set_mode(0)",
        "set_state(0)",
        "get_position[start]",
        "get_servo_angle[start]",
        "set_position(wait=True)",
        "set_servo_angle(wait=True)",
        "set_mode(1)",
        "set_servo_cartesian",
        "set_servo_angle_j",
        "set_gripper_enable",
        "set_gripper_position(400, wait=True)",
        "get_gripper_position",
        "clean_error[C60]",
        "emergency_stop",
    ] {
        assert_eq!(calls.get(name), Some(&serde_json::json!(0)), "SDK call {name}");
    }
    assert!(calls.values().all(|c| c == 0), "{calls:?}");
    assert!(assert_samples_match_fk(&v) >= 8);
}

#[test]
fn official_python_sdk_with_normal_and_real_reports() {
    for kind in ["normal", "real"] {
        let v = run_sdk_check(kind);
        assert_eq!(v["report_type"], kind);
        assert!(assert_samples_match_fk(&v) >= 8);
    }
}
