//! An episode written by `regen::data` opens in the official Python `mcap` reader.
//!
//! Runs `tests/python/read_mcap.py` with `$REGEN_PYTHON`, else `.venv/bin/python` at the
//! workspace root when it exists, else `python3`. The reader needs the PyPI packages `mcap` and
//! `lz4`: `python3 -m venv .venv && .venv/bin/pip install mcap lz4`.

use std::path::{Path, PathBuf};
use std::process::Command;

use regen::data::{Episode, EpisodeMeta, Image, Observation, Source, Step, write_episode};
use regen::sim::{Pose, SimState};

const SETUP_HINT: &str = "run `python3 -m venv .venv && .venv/bin/pip install mcap lz4` at the workspace root \
                          (or point REGEN_PYTHON at an interpreter that has the `mcap` and `lz4` packages)";

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("REGEN_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if venv.exists() { venv } else { PathBuf::from("python3") }
}

/// Deterministic pseudo-random bytes (a 64-bit LCG), so the test needs no RNG crate.
struct Lcg(u64);

impl Lcg {
    fn next_u8(&mut self) -> u8 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 56) as u8
    }
    fn unit(&mut self) -> f32 {
        f32::from(self.next_u8()) / 255.0
    }
}

fn image(rng: &mut Lcg, w: u32, h: u32) -> Image {
    Image { width: w, height: h, data: (0..w * h * 3).map(|_| rng.next_u8()).collect() }
}

fn state(step: u32) -> SimState {
    SimState {
        joints: [0.1 * step as f32; 7],
        gripper: 850.0,
        objects: vec![("carrot".into(), Pose::from_xyz_yaw(0.4, 0.1, 0.02, 0.3))],
        articulations: vec![],
        grasped: None,
        step,
    }
}

fn episode(steps: usize) -> Episode {
    let mut rng = Lcg(2024);
    Episode {
        meta: EpisodeMeta {
            instruction: "put the carrot in the bowl".into(),
            suite: "kitchen".into(),
            task: 0,
            init_id: Some(3),
            source: Source::Rollout,
            stage: 1,
            success: false,
            control_hz: 15.0,
            frame_stride: 1,
        },
        init_state: Some(state(0)),
        steps: (0..steps)
            .map(|i| Step {
                obs: Observation {
                    agentview: image(&mut rng, 64, 64),
                    wrist: image(&mut rng, 32, 32),
                    proprio: std::array::from_fn(|_| rng.unit()),
                },
                action: std::array::from_fn(|_| rng.unit() * 2.0 - 1.0),
                value: Some(rng.unit()),
                state: Some(state(i as u32)),
            })
            .collect(),
    }
}

#[test]
fn python_mcap_reader_reads_episode() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("episode.mcap");
    let ep = episode(20);
    let file = std::fs::File::create(&path).expect("create");
    write_episode(std::io::BufWriter::new(file), &ep).expect("write episode");
    // The Rust reader agrees with the writer.
    let bytes = std::fs::read(&path).expect("read back");
    assert_eq!(regen::data::read_episode(&bytes).expect("rust read"), ep);

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_mcap.py");
    let py = python();
    let out = Command::new(&py)
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; {SETUP_HINT}", py.display()));
    let stderr = String::from_utf8_lossy(&out.stderr);
    if out.status.code() == Some(2) || stderr.contains("No module named") {
        panic!("the Python `mcap` reader is not installed for {}: {stderr}\n{SETUP_HINT}", py.display());
    }
    assert!(out.status.success(), "read_mcap.py failed ({}): {stderr}", out.status);

    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("summary JSON");
    assert_eq!(v["num_steps"], 20);
    assert_eq!(v["meta"]["instruction"], "put the carrot in the bowl");
    assert_eq!(v["meta"]["source"], "rollout");
    assert_eq!(v["has_init_state"], true);
    assert_eq!(v["chunk_compression"], serde_json::json!(["lz4"]));
    assert_eq!(v["statistics_message_count"], 1 + 20 * 6);
    let topics = &v["topics"];
    for (topic, schema) in [
        ("/camera/agentview", "foxglove.RawImage"),
        ("/camera/wrist", "foxglove.RawImage"),
        ("/proprio", "regen.Proprio"),
        ("/action", "regen.Action"),
        ("/value", "regen.Value"),
        ("/sim/state", "regen.SimState"),
    ] {
        assert_eq!(topics[topic]["count"], 20, "{topic}");
        assert_eq!(topics[topic]["schema"], schema, "{topic}");
        assert_eq!(topics[topic]["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(topics[topic]["message_encoding"], "json", "{topic}");
    }
    assert_eq!(topics["/episode/meta"]["count"], 1);
    assert_eq!(v["image_sizes"]["/camera/agentview"], serde_json::json!([[64, 64]]));
    assert_eq!(v["image_sizes"]["/camera/wrist"], serde_json::json!([[32, 32]]));
}
