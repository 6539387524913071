//! End-to-end tests of the policy loop and the recorder as processes: `regen xarm sim-controller`
//! on free ports, driven by `regen xarm record` (the kitchen scripted expert through the bridge,
//! written in the demonstrations' MCAP schema) and by `regen xarm run` with an untrained tiny
//! checkpoint built here (nothing is trained), plus the bad-input contract. The watchdog's fault
//! cases are unit tests against the in-process controller (`native/src/xarm/tests/bridge.rs`).

mod common;

use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};

use common::{assert_fails, json_ok};
use regen::data::{Image, Source, StatsAccumulator, read_episode};
use regen::wam::tokenizer::train_tokenizer;
use regen::wam::{CandleWam, WamConfig};

const TASK: &str = "put the carrot in the bowl";

/// A child process killed and reaped on drop.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `regen xarm sim-controller` on free ports; returns it with "HOST:PORT" and the
/// `--report-ports` value.
fn start_controller() -> (Reaped, String, String) {
    let child =
        common::command(&["--json", "xarm", "sim-controller", "--port", "0", "--report-ports", "0,0,0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn regen xarm sim-controller");
    let mut child = Reaped(child);
    let mut line = String::new();
    BufReader::new(child.0.stdout.take().expect("stdout")).read_line(&mut line).expect("read the port line");
    let v: serde_json::Value =
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("sim-controller printed {line:?}: {e}"));
    let r = &v["report_ports"];
    let robot = format!("127.0.0.1:{}", v["control_port"]);
    (child, robot, format!("{},{},{}", r["normal"], r["rich"], r["real"]))
}

/// Writes an untrained `tiny` WAM as `dir/model.safetensors` + `dir/model.json`; returns the stem.
fn tiny_checkpoint(dir: &Path) -> PathBuf {
    let cfg = WamConfig::tiny();
    let res = cfg.tokenizer.res as u32;
    let images: Vec<Image> = (0..2u8)
        .map(|k| {
            let mut img = Image::new(res, res);
            img.data
                .iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = (i as u8).wrapping_mul(7).wrapping_add(90 * k));
            img
        })
        .collect();
    let (vars, _) = train_tokenizer(&images, &cfg.tokenizer, 1, 2, 1e-3, 7, &mut |_, _| {}).unwrap();
    let device = vars.all_vars()[0].device().clone();
    let mut stats = StatsAccumulator::new();
    stats.push(&[-1.0; 7], &[0.2, -0.4, 0.0, -1.0, -1.0, -1.0, -1.0, 0.0, -0.045]);
    stats.push(&[1.0; 7], &[0.7, 0.4, 0.6, 1.0, 1.0, 1.0, 1.0, 0.045, 0.0]);
    let model = CandleWam::new(cfg, &vars, stats.finish().unwrap(), &device).unwrap();
    fs::write(dir.join("model.safetensors"), model.to_bytes().unwrap()).unwrap();
    fs::write(dir.join("model.json"), model.config_json().unwrap()).unwrap();
    dir.join("model")
}

#[test]
fn record_drives_the_sim_controller_and_writes_demo_mcap() {
    let (_ctl, robot, ports) = start_controller();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let args = [
        "--json",
        "xarm",
        "record",
        "--robot",
        &robot,
        "--report-ports",
        &ports,
        "--task",
        TASK,
        "--out",
        out.to_str().unwrap(),
        "--res",
        "32",
        "--max-steps",
        "250",
    ];
    let v = json_ok(&args);
    let ep = &v[0];
    println!("record: {ep}");
    assert_eq!(ep["stop"], "Finished", "{v}");
    assert_eq!(ep["success"], true, "the expert puts the carrot in the bowl through the bridge: {v}");
    let hz = ep["loop_hz"].as_f64().unwrap();
    assert!(hz > 10.0 && hz < 16.0, "loop at {hz} Hz");
    let bytes = fs::read(ep["file"].as_str().unwrap()).unwrap();
    let e = read_episode(&bytes).unwrap();
    assert_eq!((e.meta.suite.as_str(), e.meta.task, e.meta.source), ("kitchen", 0, Source::Demo));
    assert!(e.meta.success && e.meta.control_hz == 15.0 && e.meta.instruction == TASK);
    assert_eq!(e.steps.len() as u64, ep["steps"].as_u64().unwrap());
    let s = &e.steps[0];
    assert_eq!((s.obs.agentview.width, s.obs.wrist.height), (32, 32));
    assert!(s.state.is_some() && e.init_state.is_some());
    assert!(e.steps.iter().all(|s| s.action.iter().all(|a| a.is_finite() && a.abs() <= 1.0)));
}

#[test]
fn run_an_untrained_model_against_the_sim_controller() {
    let (_ctl, robot, ports) = start_controller();
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_checkpoint(dir.path());
    let args = [
        "--json",
        "xarm",
        "run",
        "--model",
        model.to_str().unwrap(),
        "--task",
        TASK,
        "--robot",
        &robot,
        "--report-ports",
        &ports,
        "--max-steps",
        "20",
    ];
    let v = json_ok(&args);
    let r = &v["report"];
    println!(
        "run: {} steps at {:.2} Hz, model mean {:.1} ms, send mean {:.3} ms, {} violations",
        r["steps"], r["loop_hz"], r["model_ms_mean"], r["send_ms_mean"], r["violations"]
    );
    assert_eq!(r["stop"], "Finished", "{v}");
    assert_eq!(r["steps"], 20);
    assert_eq!(r["model_calls"], 2, "one call per 16-action chunk");
    assert_eq!(v["cameras"], "sim");
    assert!(v["success"].is_boolean());
}

#[test]
fn bad_input_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_checkpoint(dir.path());
    let m = model.to_str().unwrap();
    let e = assert_fails(
        &["xarm", "run", "--model", m, "--task", "fly to the moon", "--robot", "127.0.0.1:1"],
        2,
    );
    assert!(e.contains("not a kitchen task"), "{e}");
    let e = assert_fails(&["xarm", "run", "--model", m, "--task", TASK, "--robot", "h:x"], 2);
    assert!(e.contains("--robot"), "{e}");
    let e = assert_fails(
        &["xarm", "run", "--model", m, "--task", TASK, "--robot", "127.0.0.1", "--workspace", "1,2,3"],
        2,
    );
    assert!(e.contains("--workspace"), "{e}");
    let out = dir.path().join("o");
    let e = assert_fails(
        &["xarm", "record", "--robot", "127.0.0.1:1", "--task", "x", "--out", out.to_str().unwrap()],
        2,
    );
    assert!(e.contains("not a kitchen task"), "{e}");
}
