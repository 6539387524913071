//! Measurements of the WAM presets (ignored; run in release:
//! `cargo test -p regen-core --release --lib wam -- --ignored --nocapture`).

use candle_core::Device;

use super::tests_model::{episode, tokenizer_vars};
use super::*;
use crate::data::{Episode, Image, NormStats, Observation};

/// Parameter counts and throughput of the presets (release: `cargo test -p regen-core --release --lib
/// wam -- --ignored --nocapture`).
#[test]
#[ignore]
fn measure_presets() {
    let device = Device::Cpu;
    for cfg in [WamConfig::tiny(), WamConfig::small(), WamConfig::base()] {
        let ep = episode(4, 0, true, cfg.resolution() as u32);
        let stats = NormStats::from_episodes(&[&ep]).unwrap();
        let m = CandleWam::new(cfg.clone(), &tokenizer_vars(&cfg), stats, &device).unwrap();
        let tok: usize = m.tokenizer_tensors().values().map(|t| t.elem_count()).sum();
        eprintln!(
            "{}: {} trainable parameters (+{tok} frozen tokenizer), sequence {}",
            cfg.preset,
            m.num_params().unwrap(),
            cfg.sequence_len()
        );
    }
    let cfg = WamConfig::small();
    let eps: Vec<Episode> = (0..2).map(|k| episode(40, k, true, 64)).collect();
    let refs: Vec<&Episode> = eps.iter().collect();
    let stats = NormStats::from_episodes(&refs).unwrap();
    let model = CandleWam::new(cfg.clone(), &tokenizer_vars(&cfg), stats, &device).unwrap();
    let t = std::time::Instant::now();
    let set = model.sample_set(&refs).unwrap();
    eprintln!("small: encoded {} frames in {:?}", set.len(), t.elapsed());
    let mut trainer = Trainer::new(model, TrainConfig::default()).unwrap();
    let mut sampler = set.sampler(32, 0).unwrap();
    trainer.train(&set, &mut sampler, 2, &mut |_, _| {}).unwrap();
    let n = 10;
    let t = std::time::Instant::now();
    trainer.train(&set, &mut sampler, n, &mut |_, _| {}).unwrap();
    let dt = t.elapsed().as_secs_f64();
    eprintln!(
        "small train step, batch 32, res 64: {:.1} ms/step, {:.1} samples/s",
        dt * 1e3 / n as f64,
        32.0 * n as f64 / dt
    );
    let model = trainer.into_model();
    let obs: Vec<Observation> =
        eps[0].steps.iter().chain(&eps[1].steps).take(32).map(|s| s.obs.clone()).collect();
    let instr = vec![eps[0].meta.instruction.as_str(); 32];
    let opts = PredictOptions { steps: 5, seed: 0, temperature: 1.0 };
    model.predict(&obs, &instr, &opts).unwrap();
    let reps = 3;
    let t = std::time::Instant::now();
    for _ in 0..reps {
        model.predict(&obs, &instr, &opts).unwrap();
    }
    let dt = t.elapsed().as_secs_f64() / reps as f64;
    eprintln!(
        "small predict, 5 steps, batch 32, res 64: {:.1} ms/batch, {:.1} samples/s",
        dt * 1e3,
        32.0 / dt
    );
    let images: Vec<Image> = obs.iter().flat_map(|o| [o.agentview.clone(), o.wrist.clone()]).collect();
    let t = std::time::Instant::now();
    let x = super::tokenizer::images_to_tensor(&images, &device).unwrap();
    model.tokenizer().decode(&model.tokenizer().encode(&x).unwrap()).unwrap();
    eprintln!(
        "  of which tokenizer encode + decode of the 64 images: {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
}
