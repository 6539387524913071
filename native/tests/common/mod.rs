//! Helpers for tests that run the `regen` binary as a process.
//!
//! Cargo builds the binary of this package before its integration tests and names it in
//! `CARGO_BIN_EXE_regen`; set `REGEN_BIN` to test another binary instead. Commands run in the
//! repository root, so the defaults that name `models/...` resolve as for a user there.

#![allow(dead_code, reason = "each test binary uses a part of these helpers")]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The `regen` binary under test.
pub fn regen_bin() -> PathBuf {
    match std::env::var_os("REGEN_BIN") {
        Some(bin) => PathBuf::from(bin),
        None => PathBuf::from(env!("CARGO_BIN_EXE_regen")),
    }
}

/// The repository root (the commands' working directory).
pub fn repo_root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// Runs `regen` with `args` (Mesa's device-select layer silenced, see [`command`]).
pub fn regen(args: &[&str]) -> Output {
    command(args).output().expect("running regen")
}

/// A `regen` command with `args`. `NODEVICE_SELECT=1` keeps Mesa's Vulkan device-select layer
/// from printing an unrelated `error: XDG_RUNTIME_DIR ...` line where that variable is unset.
pub fn command(args: &[&str]) -> Command {
    let mut cmd = Command::new(regen_bin());
    cmd.args(args).env("NODEVICE_SELECT", "1").current_dir(repo_root());
    cmd
}

/// Stdout as UTF-8.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Stderr as UTF-8.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Asserts success and parses stdout as JSON.
pub fn json_ok(args: &[&str]) -> serde_json::Value {
    let out = regen(args);
    assert!(out.status.success(), "regen {args:?} failed: {}", stderr(&out));
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("regen {args:?}: stdout is not JSON ({e}): {}", stdout(&out)))
}

/// Asserts the CLI's failure contract: exit code `code`, stderr exactly one line starting with
/// `error:`, no panic message. Returns that line.
pub fn assert_fails(args: &[&str], code: i32) -> String {
    let out = regen(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(code), "regen {args:?}: stderr {err:?}");
    assert!(!err.contains("panicked"), "regen {args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "regen {args:?}: expected one stderr line, got {err:?}");
    assert!(lines[0].starts_with("error: "), "regen {args:?}: {err:?}");
    lines[0].to_string()
}

/// A child process killed and reaped on drop.
pub struct Reaped(pub Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `regen xarm sim-controller` on free ports; returns it with the JSON line it printed
/// (`host`, `control_port`, `report_ports.{normal,rich,real}`).
pub fn start_sim_controller() -> (Reaped, serde_json::Value) {
    start_sim_controller_with(&[])
}

/// [`start_sim_controller`] with extra flags.
pub fn start_sim_controller_with(extra: &[&str]) -> (Reaped, serde_json::Value) {
    let mut args = vec!["--json", "xarm", "sim-controller", "--port", "0", "--report-ports", "0,0,0"];
    args.extend_from_slice(extra);
    let child = command(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn regen xarm sim-controller");
    let mut child = Reaped(child);
    let mut line = String::new();
    BufReader::new(child.0.stdout.take().expect("stdout")).read_line(&mut line).expect("read the port line");
    let v = serde_json::from_str(&line).unwrap_or_else(|e| panic!("sim-controller printed {line:?}: {e}"));
    (child, v)
}

/// The `--report-ports` value (`normal,rich,real`) of a sim-controller port line.
pub fn report_ports_arg(v: &serde_json::Value) -> String {
    let r = &v["report_ports"];
    format!("{},{},{}", r["normal"], r["rich"], r["real"])
}

/// Writes an untrained `tiny` WAM (32x32 images; a tokenizer after one training step) as
/// `dir/model.safetensors` + `dir/model.json` and returns the stem.
pub fn tiny_checkpoint(dir: &Path) -> PathBuf {
    use regen_core::data::{Image, StatsAccumulator};
    use regen_core::wam::tokenizer::train_tokenizer;
    use regen_core::wam::{CandleWam, WamConfig};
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
    std::fs::write(dir.join("model.safetensors"), model.to_bytes().unwrap()).unwrap();
    std::fs::write(dir.join("model.json"), model.config_json().unwrap()).unwrap();
    dir.join("model")
}
