//! # regen-fuzz
//!
//! Fuzz targets of the two readers that take untrusted bytes: the episode MCAP reader
//! ([`mcap_episode`]) and the WAM checkpoint loader ([`checkpoint`]). Each must answer any input
//! with a value or an error, never a panic. The same functions run under AFL++ (the binaries,
//! feature `afl`) and, seeded, in `cargo test` (`tests/seeded.rs`).
//!
//! ```sh
//! cargo install cargo-afl
//! cargo run -p regen-fuzz --example write_seeds -- fuzz/in        # seed corpora
//! cargo afl build -p regen-fuzz --features afl --release
//! cargo afl fuzz -i fuzz/in/mcap_episode -o fuzz/out/mcap_episode -V 600 target/release/fuzz_mcap_episode
//! ```
//!
//! ```
//! // Garbage is an error, not a panic.
//! regen_fuzz::mcap_episode(b"not an mcap file");
//! regen_fuzz::checkpoint(&[0xff; 64]);
//! ```

use candle_core::{DType, Device};
use candle_nn::VarMap;
use rand::Rng;
use regen_core::data::{
    Episode, EpisodeMeta, Image, NormStats, Observation, Source, Step, episode_to_bytes, read_episode,
};
use regen_core::wam::seeded_var_builder;
use regen_core::wam::tokenizer::ImageTokenizer;
use regen_core::wam::{CandleWam, WamConfig};

/// The MCAP target: read `data` as an episode; when it reads, write it back and read that again
/// (the writer must accept whatever the reader accepts, and the round trip must be exact).
pub fn mcap_episode(data: &[u8]) {
    if let Ok(ep) = read_episode(data) {
        let bytes = episode_to_bytes(&ep).expect("a read episode writes");
        assert_eq!(read_episode(&bytes).expect("a written episode reads"), ep, "round trip");
    }
}

/// The checkpoint input layout: `[u32 LE config length][config JSON][safetensors bytes]`.
pub fn checkpoint_input(config_json: &str, safetensors: &[u8]) -> Vec<u8> {
    let mut out = (config_json.len() as u32).to_le_bytes().to_vec();
    out.extend_from_slice(config_json.as_bytes());
    out.extend_from_slice(safetensors);
    out
}

/// The checkpoint target: split `data` as [`checkpoint_input`] lays it out and load it.
pub fn checkpoint(data: &[u8]) {
    let Some((len, rest)) = data.split_first_chunk::<4>() else { return };
    let len = (u32::from_le_bytes(*len) as usize).min(rest.len());
    let (json, weights) = rest.split_at(len);
    let Ok(json) = std::str::from_utf8(json) else { return };
    let _ = CandleWam::from_bytes(weights, json);
}

fn image(side: u32, hue: u8) -> Image {
    let mut img = Image::new(side, side);
    for (i, px) in img.data.chunks_mut(3).enumerate() {
        px.copy_from_slice(&[hue, (i % 251) as u8, 255 - hue]);
    }
    img
}

/// A small valid episode (`steps` steps, `side`-px images, values and no states).
pub fn seed_episode(steps: usize, side: u32) -> Episode {
    let steps = (0..steps)
        .map(|t| Step {
            obs: Observation {
                agentview: image(side, (t * 40) as u8),
                wrist: image(side, (t * 70) as u8),
                proprio: [0.1 * t as f32, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0, 0.04, 0.04],
            },
            action: [0.5, -0.5, 0.0, 0.0, 0.0, 0.1, if t % 2 == 0 { 1.0 } else { -1.0 }],
            value: Some(t as f32 / steps as f32),
            state: None,
        })
        .collect();
    let meta = EpisodeMeta {
        instruction: "open the top drawer of the cabinet".into(),
        suite: "goal".into(),
        task: 0,
        init_id: Some(0),
        source: Source::Demo,
        stage: 0,
        success: true,
        control_hz: 20.0,
        frame_stride: 1,
    };
    Episode { meta, init_state: None, steps }
}

/// The seed corpora: `(target, file name, bytes)`: a few episodes, and a tiny-preset checkpoint
/// whole and with its weights cut short.
pub fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out = Vec::new();
    for (i, (steps, side)) in [(2, 16), (5, 16), (3, 32)].into_iter().enumerate() {
        let bytes = episode_to_bytes(&seed_episode(steps, side)).expect("seed episode writes");
        out.push(("mcap_episode", format!("episode{i}.mcap"), bytes));
    }
    let (json, weights) = tiny_checkpoint();
    out.push(("checkpoint", "tiny.bin".into(), checkpoint_input(&json, &weights)));
    out.push(("checkpoint", "tiny_cut.bin".into(), checkpoint_input(&json, &weights[..weights.len() / 3])));
    out
}

/// A tiny-preset WAM checkpoint (config JSON, safetensors bytes), deterministic.
pub fn tiny_checkpoint() -> (String, Vec<u8>) {
    let cfg = WamConfig::tiny();
    let vm = VarMap::new();
    ImageTokenizer::new(cfg.tokenizer.clone(), seeded_var_builder(&vm, 7, DType::F32, &Device::Cpu))
        .expect("tiny tokenizer");
    let ep = seed_episode(4, cfg.resolution() as u32);
    let stats = NormStats::from_episodes(&[&ep]).expect("stats of the seed episode");
    let model = CandleWam::new(cfg, &vm, stats, &Device::Cpu).expect("tiny model");
    (model.config_json().expect("config"), model.to_bytes().expect("weights"))
}

/// One AFL-like mutation of `bytes`: bit flips, byte overwrites with interesting values, a cut,
/// an inserted or deleted run, or a splice of a length field.
pub fn mutate(rng: &mut impl Rng, bytes: &[u8]) -> Vec<u8> {
    let mut v = bytes.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        if v.is_empty() {
            v.push(rng.random());
            continue;
        }
        let at = rng.random_range(0..v.len());
        match rng.random_range(0..6) {
            0 => v[at] ^= 1 << rng.random_range(0..8),
            1 => v[at] = [0, 1, 0x7f, 0x80, 0xff][rng.random_range(0..5)],
            2 => v.truncate(at),
            3 => {
                let n = rng.random_range(1..=16);
                let mut run = vec![0u8; n];
                rng.fill_bytes(&mut run);
                v.splice(at..at, run);
            }
            4 => {
                let end = (at + rng.random_range(1..=64)).min(v.len());
                v.drain(at..end);
            }
            _ => {
                let end = (at + 8).min(v.len());
                let big = u64::MAX.to_le_bytes();
                v[at..end].copy_from_slice(&big[..end - at]);
            }
        }
    }
    v
}
