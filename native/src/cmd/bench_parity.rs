//! `regen bench parity --model M --out DIR`: everything an independent implementation of the WAM
//! (the PyTorch twin, `native/scripts/torch_twin.py`) needs to check that it computes the same
//! function, on a fixed batch and fixed noise.
//!
//! Files written (each atomically) under `DIR`:
//! * `model.json` + `model.safetensors`: the checkpoint (as `regen train` writes it);
//! * `inputs.safetensors`: the condition (`cond_latents` `[B, 2n, token_dim]`, `cond_proprio`,
//!   `cond_text`), the flat targets `x1`, the noise `x0` and flow times `t` of the loss, the input
//!   `images` `[2B, 3, R, R]` (agentview, wrist per row) and the prediction noise `noise`;
//! * `expected.safetensors`: the `loss`, its gradient `grad.<name>` for every transformer variable,
//!   the tokenizer's `latents` of `images`, the `sample` after `steps` Euler steps from `noise` on
//!   the encoded condition, and its decoded `frames`.
//!
//! With `--time N` it then times N runs of that prediction on the dumped inputs
//! ([`FixedPrediction`], after one untimed run): the native figure `web/tests/bench_vs_ort.sh`
//! sets beside the browser's.

use std::path::PathBuf;

use candle_core::Tensor;
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use regen_core::data::{Episode, Observation};
use regen_core::rng::gaussian;
use regen_core::wam::tokenizer::images_to_tensor;
use regen_core::wam::{Condition, FixedPrediction, FlowBatch};
use serde::Serialize;

use crate::args::parse_positive;
use crate::model_io::{load_model, save_model, write_atomic};
use crate::ui::Ui;

/// `regen bench parity`.
#[derive(Debug, Args)]
pub struct ParityArgs {
    /// Model to dump (a run folder or a `models/<name>` stem).
    #[arg(long, default_value = "models/object_base")]
    model: PathBuf,
    /// Batch size of the fixed batch.
    #[arg(long, default_value_t = 4, value_parser = parse_positive)]
    batch: usize,
    /// Flow-integration (Euler) steps of the prediction.
    #[arg(long = "flow-steps", alias = "steps", default_value_t = 5, value_parser = parse_positive)]
    flow_steps: usize,
    /// Seed of the batch, noise and times.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also time this many runs of the dumped prediction (0: none).
    #[arg(long, default_value_t = 0)]
    time: usize,
}

/// What `bench parity --time N --json` prints.
#[derive(Debug, Serialize)]
struct FixedTiming {
    what: &'static str,
    batch: usize,
    flow_steps: usize,
    iters: usize,
    ms_per_iter: f64,
    predictions_per_s: f64,
    threads: usize,
}

fn save(path: PathBuf, tensors: Vec<(String, Tensor)>) -> anyhow::Result<()> {
    let bytes = safetensors::serialize(tensors.iter().map(|(k, v)| (k.as_str(), v)), None)?;
    write_atomic(&path, &bytes)
}

/// Runs `regen bench parity`.
pub fn run(a: ParityArgs, ui: &Ui) -> anyhow::Result<()> {
    let model = load_model(&a.model)?;
    std::fs::create_dir_all(&a.out)?;
    save_model(&model, &a.out, "model")?;
    let eps: Vec<Episode> = super::bench_model::episodes(model.resolution())?;
    let refs: Vec<&Episode> = eps.iter().collect();
    let set = model.sample_set(&refs)?;
    let mut sampler = set.sampler(a.batch, a.seed)?;
    let batch = sampler.next_batch(&set)?;
    let fb: FlowBatch = model.flow_batch(&batch)?;
    let loss = model.flow_loss(&fb)?;
    let grads = loss.backward()?;

    let obs: Vec<Observation> =
        eps.iter().flat_map(|e| &e.steps).step_by(7).take(a.batch).map(|s| s.obs.clone()).collect();
    let instr: Vec<&str> = (0..obs.len()).map(|k| eps[k % eps.len()].meta.instruction.as_str()).collect();
    let images: Vec<_> = obs.iter().flat_map(|o| [o.agentview.clone(), o.wrist.clone()]).collect();
    let images = images_to_tensor(&images, model.device())?;
    let latents = model.tokenizer().encode(&images)?;
    let cond: Condition = model.condition_of(&obs, &instr)?;
    let f = model.dit().layout().len();
    let b = obs.len();
    let noise = gaussian(&mut ChaCha8Rng::seed_from_u64(a.seed ^ 0x0077_696E), b * f, 1.0);
    let noise = Tensor::from_vec(noise, (b, f), model.device())?;
    let sample = model.integrate(&cond, noise.clone(), a.flow_steps)?;
    let frames = model.decode_sample(&cond, &sample)?;

    save(
        a.out.join("inputs.safetensors"),
        vec![
            ("cond_latents".into(), fb.cond.latents.contiguous()?),
            ("cond_proprio".into(), fb.cond.proprio.contiguous()?),
            ("cond_text".into(), fb.cond.text.contiguous()?),
            ("x1".into(), fb.x1.contiguous()?),
            ("x0".into(), fb.x0.contiguous()?),
            ("t".into(), fb.t.contiguous()?),
            ("images".into(), images.contiguous()?),
            ("noise".into(), noise),
            ("pred_text".into(), cond.text.contiguous()?),
            ("pred_proprio".into(), cond.proprio.contiguous()?),
        ],
    )?;
    let mut expected = vec![
        ("loss".to_string(), loss.reshape(1)?),
        ("latents".into(), latents.contiguous()?),
        ("sample".into(), sample.contiguous()?),
        ("frames".into(), frames.contiguous()?),
    ];
    for (name, var) in model.named_trainable_vars()? {
        if let Some(g) = grads.get(var.as_tensor()) {
            expected.push((format!("grad.{name}"), g.contiguous()?));
        }
    }
    let n_grads = expected.len() - 4;
    save(a.out.join("expected.safetensors"), expected)?;
    ui.line(
        None,
        &format!(
            "bench parity: batch {b}, {n_grads} gradients, {} steps -> {}",
            a.flow_steps,
            a.out.display()
        ),
    );
    if a.time > 0 {
        time_fixed(&model, &a, ui)?;
    }
    Ok(())
}

/// Times `a.time` runs of the prediction on the inputs just written, read back from the file.
fn time_fixed(model: &regen_core::wam::CandleWam, a: &ParityArgs, ui: &Ui) -> anyhow::Result<()> {
    let bytes = std::fs::read(a.out.join("inputs.safetensors"))?;
    let fixed = FixedPrediction::from_safetensors(&bytes, a.flow_steps, model.device())?;
    fixed.run(model)?;
    let t = std::time::Instant::now();
    for _ in 0..a.time {
        fixed.run(model)?;
    }
    let dt = t.elapsed().as_secs_f64();
    let timing = FixedTiming {
        what: "fixed prediction",
        batch: fixed.batch(),
        flow_steps: a.flow_steps,
        iters: a.time,
        ms_per_iter: dt * 1e3 / a.time as f64,
        predictions_per_s: a.time as f64 / dt,
        threads: rayon::current_num_threads(),
    };
    ui.result(&timing, || {
        println!(
            "fixed prediction, batch {}, {} flow steps: {:.2} ms/iter ({} threads)",
            timing.batch, timing.flow_steps, timing.ms_per_iter, timing.threads
        )
    })
}
