//! Tests of the candle WAM: shapes, gradients, training, checkpoints, samples.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

use super::dit::{patchify, unpatchify};
use super::ops::{seeded_var_builder, vars_without_grad};
use super::tokenizer::ImageTokenizer;
use super::*;
use crate::data::{Episode, EpisodeMeta, Image, NormStats, Observation, Source, Step};
use crate::error::Error;

/// A synthetic image: background tinted by `hue`, a bright square whose position moves with `t`.
fn image(res: u32, hue: u8, t: usize) -> Image {
    let mut img = Image::new(res, res);
    let (x0, y0) = ((t as u32 * 3) % (res - 8), (t as u32 * 2 + hue as u32) % (res - 8));
    for y in 0..res {
        for x in 0..res {
            let i = ((y * res + x) * 3) as usize;
            let inside = (x0..x0 + 8).contains(&x) && (y0..y0 + 8).contains(&y);
            img.data[i] = if inside { 250 } else { hue };
            img.data[i + 1] = if inside { 40 } else { (x * 4) as u8 };
            img.data[i + 2] = if inside { 200 } else { 255 - hue };
        }
    }
    img
}

/// A synthetic episode of `len` steps (`k` varies images, proprio, actions and the instruction).
pub(crate) fn episode(len: usize, k: usize, success: bool, res: u32) -> Episode {
    let steps = (0..len)
        .map(|t| {
            let s = t as f32 / len as f32;
            let proprio =
                [0.3 + 0.1 * s, -0.1 * s + k as f32 * 0.05, 0.2, 0.0, 0.0, 0.0, 1.0, 0.04 * s, 0.04 * s];
            let mut action = [0f32; 7];
            for (d, a) in action.iter_mut().enumerate() {
                *a = (s * 3.0 + d as f32 + k as f32).sin() * 0.8;
            }
            let obs = Observation {
                agentview: image(res, (40 * k + 20) as u8, t),
                wrist: image(res, (90 + 30 * k) as u8, t + 5),
                proprio,
            };
            Step { obs, action, value: None, state: None }
        })
        .collect();
    let meta = EpisodeMeta {
        instruction: ["put the bowl on the plate", "open the drawer", "turn on the stove"][k % 3].into(),
        suite: "goal".into(),
        task: k,
        init_id: Some(k as u64),
        source: Source::Demo,
        stage: 0,
        success,
        control_hz: 20.0,
    };
    Episode { meta, init_state: None, steps }
}

pub(super) fn tokenizer_vars(cfg: &WamConfig) -> VarMap {
    let vm = VarMap::new();
    ImageTokenizer::new(cfg.tokenizer.clone(), seeded_var_builder(&vm, 7, DType::F32, &Device::Cpu)).unwrap();
    vm
}

pub(crate) fn tiny_model(episodes: &[&Episode]) -> CandleWam {
    let cfg = WamConfig::tiny();
    let stats = NormStats::from_episodes(episodes).unwrap();
    CandleWam::new(cfg.clone(), &tokenizer_vars(&cfg), stats, &Device::Cpu).unwrap()
}

fn actions_of(p: &[Prediction]) -> Vec<f32> {
    p.iter().flat_map(|p| p.actions.iter().flatten().copied()).collect()
}

#[test]
fn predict_shapes_ranges_and_seeding() {
    let eps = [episode(20, 0, true, 32), episode(12, 1, false, 32)];
    let model = tiny_model(&eps.iter().collect::<Vec<_>>());
    assert_eq!(model.resolution(), 32);
    let obs: Vec<Observation> =
        [&eps[0].steps[3], &eps[1].steps[0], &eps[0].steps[19]].map(|s| s.obs.clone()).into();
    let instr = ["put the bowl on the plate", "open the drawer", "x"];
    let opts = PredictOptions { steps: 3, seed: 11, temperature: 1.0 };
    let p = model.predict(&obs, &instr, &opts).unwrap();
    assert_eq!(p.len(), 3);
    let stats = model.stats();
    for pr in &p {
        assert_eq!(pr.actions.len(), CHUNK);
        for a in &pr.actions {
            for (d, x) in a.iter().enumerate() {
                assert!(*x >= stats.action.q01[d] - 1e-5 && *x <= stats.action.q99[d] + 1e-5);
            }
        }
        assert_eq!((pr.future.agentview.width, pr.future.agentview.height), (32, 32));
        assert_eq!(pr.future.wrist.data.len(), 32 * 32 * 3);
        assert!((0.0..=1.0).contains(&pr.value));
        assert!(pr.future.proprio.iter().all(|x| x.is_finite()));
    }
    assert_eq!(model.predict(&obs, &instr, &opts).unwrap(), p);
    let other = model.predict(&obs, &instr, &PredictOptions { seed: 12, ..opts }).unwrap();
    assert_ne!(actions_of(&other), actions_of(&p));
    assert!(model.predict(&obs, &instr[..2], &opts).is_err());
    assert!(model.predict(&[], &[], &opts).unwrap().is_empty());
    let mut wrong = obs[0].clone();
    wrong.agentview = Image::new(16, 16);
    wrong.wrist = Image::new(16, 16);
    assert!(model.predict(&[wrong], &["x"], &opts).is_err());
}

#[test]
fn every_transformer_variable_receives_a_gradient() {
    let eps = [episode(20, 0, true, 32), episode(20, 2, true, 32)];
    let model = tiny_model(&eps.iter().collect::<Vec<_>>());
    let set = model.sample_set(&eps.iter().collect::<Vec<_>>()).unwrap();
    let batch = set.batch(&[0, 5, 19, 20, 39], 3).unwrap();
    let grads = model.loss(&batch).unwrap().backward().unwrap();
    assert_eq!(vars_without_grad(model.varmap(), &grads).unwrap(), Vec::<String>::new());
    assert_eq!(model.trainable_vars().unwrap().len(), model.varmap().all_vars().len());
    // The frozen tokenizer's weights are not variables: nothing of it is in the gradient store.
    for t in model.tokenizer_tensors().values() {
        assert!(grads.get(t).is_none());
    }
    let n = model.num_params().unwrap();
    assert!(n > 10_000 && n < 200_000, "{n}");
}

#[test]
fn dit_patchify_round_trip() {
    let x = Tensor::arange(0f32, 2.0 * 3.0 * 4.0 * 4.0, &Device::Cpu).unwrap().reshape((2, 3, 4, 4)).unwrap();
    let p = patchify(&x, 2).unwrap();
    assert_eq!(p.dims(), &[2, 4, 12]);
    // First token = the top-left 2x2 patch of every channel.
    assert_eq!(p.get(0).unwrap().get(0).unwrap().to_vec1::<f32>().unwrap()[..4], [0.0, 1.0, 4.0, 5.0]);
    let back = unpatchify(&p, 2, 3, 4).unwrap();
    assert_eq!(
        back.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        x.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    assert!(patchify(&x, 3).is_err());
}

#[test]
fn tiny_model_overfits_a_handful_of_samples() {
    let ep = episode(6, 1, true, 32);
    let model = tiny_model(&[&ep]);
    let set = model.sample_set(&[&ep]).unwrap();
    let eval = |m: &CandleWam| -> f32 {
        let all: Vec<usize> = (0..set.len()).collect();
        (0..8)
            .map(|s| m.loss(&set.batch(&all, 1000 + s).unwrap()).unwrap().to_scalar::<f32>().unwrap())
            .sum::<f32>()
            / 8.0
    };
    let before = eval(&model);
    let cfg = TrainConfig { lr: 4e-3, warmup_steps: 10, total_steps: 200, ..TrainConfig::default() };
    let mut trainer = Trainer::new(model, cfg).unwrap();
    let mut sampler = set.sampler(6, 5).unwrap();
    let last = trainer.train(&set, &mut sampler, 200, &mut |_, _| {}).unwrap();
    assert_eq!(trainer.steps_done(), 200);
    assert!(last.is_finite() && trainer.last_grad_norm().is_finite());
    let after = eval(trainer.model());
    assert!(after * 5.0 < before, "loss {before} -> {after}");
}

#[test]
fn training_is_reproducible() {
    let ep = episode(10, 0, true, 32);
    let run = || {
        let model = tiny_model(&[&ep]);
        let set = model.sample_set(&[&ep]).unwrap();
        let mut trainer =
            Trainer::new(model, TrainConfig { warmup_steps: 2, ..TrainConfig::default() }).unwrap();
        let mut sampler = set.sampler(4, 9).unwrap();
        let mut losses = Vec::new();
        trainer.train(&set, &mut sampler, 3, &mut |_, l| losses.push(l)).unwrap();
        losses
    };
    assert_eq!(run(), run());
}

#[test]
fn lr_schedule_warms_up_and_decays() {
    let c = TrainConfig {
        lr: 1.0,
        warmup_steps: 10,
        total_steps: 110,
        min_lr_ratio: 0.1,
        ..TrainConfig::default()
    };
    assert!((c.lr_at(0) - 0.1).abs() < 1e-12);
    assert!((c.lr_at(9) - 1.0).abs() < 1e-12);
    assert!((c.lr_at(10) - 1.0).abs() < 1e-12);
    assert!((c.lr_at(60) - 0.55).abs() < 1e-9);
    assert!((c.lr_at(110) - 0.1).abs() < 1e-12);
    assert!((c.lr_at(10_000) - 0.1).abs() < 1e-12);
    assert!((10..110).all(|s| c.lr_at(s + 1) <= c.lr_at(s)));
}

#[test]
fn checkpoint_round_trip_gives_identical_predictions() {
    let ep = episode(10, 2, true, 32);
    let model = tiny_model(&[&ep]);
    let set = model.sample_set(&[&ep]).unwrap();
    let mut trainer = Trainer::new(model, TrainConfig::default()).unwrap();
    let mut sampler = set.sampler(4, 1).unwrap();
    trainer.train(&set, &mut sampler, 2, &mut |_, _| {}).unwrap();
    let model = trainer.into_model();
    let (bytes, json) = (model.to_bytes().unwrap(), model.config_json().unwrap());
    assert_eq!(model.to_bytes().unwrap(), bytes, "checkpoint bytes are deterministic");
    let loaded = CandleWam::from_bytes(&bytes, &json).unwrap();
    assert_eq!(loaded.to_bytes().unwrap(), bytes);
    let obs = [ep.steps[2].obs.clone(), ep.steps[7].obs.clone()];
    let instr = [ep.meta.instruction.as_str(); 2];
    let opts = PredictOptions { steps: 2, seed: 4, temperature: 0.7 };
    assert_eq!(model.predict(&obs, &instr, &opts).unwrap(), loaded.predict(&obs, &instr, &opts).unwrap());
    assert_eq!(loaded.stats(), model.stats());
    assert_eq!(loaded.config(), model.config());
    // A deep clone predicts the same and does not share weights.
    let copy = model.deep_clone().unwrap();
    assert_eq!(copy.predict(&obs, &instr, &opts).unwrap(), model.predict(&obs, &instr, &opts).unwrap());
    for v in copy.trainable_vars().unwrap() {
        v.set(&v.zeros_like().unwrap()).unwrap();
    }
    assert_eq!(model.to_bytes().unwrap(), bytes);
}

fn model_error(r: crate::error::Result<CandleWam>) -> String {
    match r {
        Err(Error::Model(m)) => {
            assert!(!m.contains('\n'), "multi-line message: {m}");
            m
        }
        Err(e) => panic!("expected a model error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn bad_checkpoints_give_clear_errors() {
    let ep = episode(8, 0, true, 32);
    let model = tiny_model(&[&ep]);
    let (bytes, json) = (model.to_bytes().unwrap(), model.config_json().unwrap());
    for cut in [0, 4, 20, bytes.len() / 2, bytes.len() - 1] {
        let m = model_error(CandleWam::from_bytes(&bytes[..cut], &json));
        assert!(m.contains("safetensors"), "{m}");
    }
    let m = model_error(CandleWam::from_bytes(&bytes, &json.replace("candle-flow-dit", "other-model")));
    assert!(m.contains("other-model"), "{m}");
    let m = model_error(CandleWam::from_bytes(&bytes, &json.replace("regen-wam", "something")));
    assert!(m.contains("format"), "{m}");
    model_error(CandleWam::from_bytes(&bytes, "{not json"));
    // A safetensors file from another model (other tags / a tensor missing / an extra tensor).
    let mut tensors = model
        .tokenizer_tensors()
        .iter()
        .map(|(k, v)| (format!("tokenizer.{k}"), v.clone()))
        .collect::<Vec<_>>();
    let meta = |model: &str| Some([("format".to_string(), format!("regen-wam/{model}"))].into());
    let other = safetensors::serialize(tensors.clone(), meta("vae")).unwrap();
    assert!(model_error(CandleWam::from_bytes(&other, &json)).contains("vae"));
    let missing = safetensors::serialize(tensors.clone(), meta("candle-flow-dit")).unwrap();
    assert!(model_error(CandleWam::from_bytes(&missing, &json)).contains("missing tensor `dit."));
    let all = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).unwrap();
    let mut with_extra: Vec<(String, Tensor)> = all.clone().into_iter().collect();
    with_extra.push(("dit.bogus".into(), Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap()));
    let extra = safetensors::serialize(with_extra, meta("candle-flow-dit")).unwrap();
    assert!(model_error(CandleWam::from_bytes(&extra, &json)).contains("dit.bogus"));
    // Mis-shaped: the same file under a config with another width.
    let mut cfg = model.checkpoint_config();
    cfg.wam.d_model = 64;
    let m = model_error(CandleWam::from_bytes(&bytes, &serde_json::to_string(&cfg).unwrap()));
    assert!(m.contains("shape"), "{m}");
    tensors.truncate(1);
    let tok_missing: Vec<(String, Tensor)> =
        all.into_iter().filter(|(k, _)| k.starts_with("dit.") || *k == tensors[0].0).collect();
    let tok_missing = safetensors::serialize(tok_missing, meta("candle-flow-dit")).unwrap();
    assert!(model_error(CandleWam::from_bytes(&tok_missing, &json)).contains("missing tensor `tokenizer."));
}

#[test]
fn sample_set_targets_and_sampler() {
    let ep = episode(20, 0, true, 32);
    let fail = episode(5, 1, false, 32);
    let model = tiny_model(&[&ep, &fail]);
    let set = model.sample_set(&[&ep, &fail, &episode(0, 2, true, 32)]).unwrap();
    assert_eq!(set.len(), 25);
    assert_eq!(set.instructions().len(), 2);
    assert_eq!(set.frame_latents().unwrap().dims(), &[25, 2, 8, 8, 8]);
    // Sample 10 of `ep`: future frame 19, chunk 10..19 then the last action repeated, value 1.
    let b = set.batch(&[10, 1, 22], 0).unwrap();
    assert_eq!(b.len(), 3);
    let acts = b.actions.to_vec3::<f32>().unwrap();
    let stats = model.stats();
    assert_eq!(acts[0][0], stats.normalize_action(&ep.steps[10].action));
    assert_eq!(acts[0][15], stats.normalize_action(&ep.steps[19].action));
    assert_eq!(acts[0][9], acts[0][15]);
    let fut = b.future_latents.get(0).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let frame19 =
        set.frame_latents().unwrap().get(19).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(fut, frame19);
    let fp = b.future_proprio.to_vec2::<f32>().unwrap();
    assert_eq!(fp[1], stats.normalize_proprio(&ep.steps[17].obs.proprio).to_vec());
    let v = b.value.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(v[0], 1.0);
    assert!((v[1] - 0.99f32.powi(2)).abs() < 1e-6);
    assert_eq!(v[2], 0.0);
    assert!(set.batch(&[25], 0).is_err());
    assert!(set.batch(&[], 0).is_err());
    // Sampler: seeded, every sample once per epoch.
    let mut s1 = set.sampler(10, 3).unwrap();
    let mut s2 = set.sampler(10, 3).unwrap();
    let mut seen: Vec<usize> = (0..5).flat_map(|_| s1.next_indices()).take(25).collect();
    assert_eq!((0..5).flat_map(|_| s2.next_indices()).take(25).collect::<Vec<_>>(), seen);
    seen.sort();
    assert_eq!(seen, (0..25).collect::<Vec<_>>());
    assert!(set.sampler(0, 3).is_err());
}

#[cfg(not(target_arch = "wasm32"))]
#[test]
fn trains_and_predicts_on_a_rendered_expert_episode() {
    use crate::suites::{Split, Suite, TaskId, run_expert};
    let Ok(mut r) = pollster::block_on(crate::render::Renderer::new(32)) else {
        eprintln!("no wgpu adapter; skipping");
        return;
    };
    let suite = Suite::Goal;
    let task = suite.task(TaskId(7)).unwrap();
    let run = run_expert(&task, suite.init_state(TaskId(7), Split::Train, 0).unwrap(), 400, 0.0, 0);
    let ep = pollster::block_on(run.into_episode(&task, &mut r)).unwrap();
    assert!(ep.meta.success && ep.steps.len() > 2 * CHUNK);
    let model = tiny_model(&[&ep]);
    let set = model.sample_set(&[&ep]).unwrap();
    assert_eq!(set.len(), ep.steps.len());
    let mut trainer = Trainer::new(model, TrainConfig::default()).unwrap();
    let mut sampler = set.sampler(8, 0).unwrap();
    assert!(trainer.train(&set, &mut sampler, 3, &mut |_, _| {}).unwrap().is_finite());
    let obs = [ep.steps[0].obs.clone()];
    let p = trainer.model().predict(&obs, &[task.instruction], &PredictOptions::default()).unwrap();
    assert_eq!((p[0].actions.len(), p[0].future.agentview.width), (CHUNK, 32));
}

#[test]
fn augmented_inputs_vary_but_targets_stay_clean() {
    use super::augment::AugmentConfig;
    let ep = episode(12, 0, true, 32);
    let model = tiny_model(&[&ep]);
    let aug = AugmentConfig { copies: 2, ..AugmentConfig::default() };
    let set = SampleSet::build_augmented(
        &[&ep],
        model.stats(),
        model.tokenizer(),
        model.text_encoder(),
        model.device(),
        &aug,
        5,
    )
    .unwrap();
    assert_eq!((set.len(), set.augment_copies()), (12, 2));
    let clean = model.sample_set(&[&ep]).unwrap();
    let flat = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let idx: Vec<usize> = (0..12).collect();
    let (mut differs, mut same) = (0, 0);
    for seed in 0..4 {
        let a = set.batch(&idx, seed).unwrap();
        let c = clean.batch(&idx, seed).unwrap();
        assert_eq!(flat(&a.future_latents), flat(&c.future_latents), "targets must stay clean");
        assert_eq!(a.actions.to_vec3::<f32>().unwrap(), c.actions.to_vec3::<f32>().unwrap());
        for i in 0..12 {
            let (ai, ci) = (a.latents.get(i).unwrap(), c.latents.get(i).unwrap());
            if flat(&ai) == flat(&ci) { same += 1 } else { differs += 1 }
        }
        // Seeded: the same batch seed picks the same variants.
        assert_eq!(flat(&a.latents), flat(&set.batch(&idx, seed).unwrap().latents));
    }
    assert!(differs > 0 && same > 0, "variants picked: {differs} augmented, {same} clean");
}

/// The fused CPU kernels change nothing but float rounding: a fixed-seed `tiny` training run's loss
/// curve with them agrees with the composed-candle-ops run to 1e-3, and so does a prediction.
#[test]
fn fused_kernels_leave_training_and_prediction_unchanged() {
    let (fused, curve_fused) = fused_run(true);
    let (composed, curve_composed) = fused_run(false);
    for (i, (a, b)) in curve_fused.iter().zip(&curve_composed).enumerate() {
        assert!((a - b).abs() <= 1e-3 * (1.0 + b.abs()), "step {i}: fused {a} vs composed {b}");
    }
    assert!(curve_fused.first().unwrap() > curve_fused.last().unwrap(), "the run learns: {curve_fused:?}");
    let (obs, instr) = fused_obs();
    let opts = PredictOptions { steps: 3, seed: 5, temperature: 1.0 };
    let a = fused.predict(&obs, &instr, &opts).unwrap();
    let b = composed.predict(&obs, &instr, &opts).unwrap();
    for (p, q) in a.iter().zip(&b) {
        for (x, y) in p.actions.iter().flatten().zip(q.actions.iter().flatten()) {
            assert!((x - y).abs() < 1e-3, "action {x} vs {y}");
        }
        assert!((p.value - q.value).abs() < 1e-3);
    }
}

/// A `tiny` model trained 40 fixed-seed steps with the fused kernels or the composed ones, and its
/// loss curve.
fn fused_run(fused: bool) -> (CandleWam, Vec<f32>) {
    let ep = episode(12, 2, true, 32);
    let mut model = tiny_model(&[&ep]);
    model.set_fused_kernels(fused);
    let set = model.sample_set(&[&ep]).unwrap();
    let cfg = TrainConfig { lr: 3e-3, warmup_steps: 5, total_steps: 40, ..TrainConfig::default() };
    let mut trainer = Trainer::new(model, cfg).unwrap();
    let mut sampler = set.sampler(6, 3).unwrap();
    let mut losses = Vec::new();
    trainer.train(&set, &mut sampler, 40, &mut |_, l| losses.push(l)).unwrap();
    (trainer.into_model(), losses)
}

fn fused_obs() -> (Vec<Observation>, Vec<&'static str>) {
    let ep = episode(12, 2, true, 32);
    let obs = ep.steps.iter().step_by(4).map(|s| s.obs.clone()).collect::<Vec<_>>();
    let instr = vec!["put the bowl on the plate"; obs.len()];
    (obs, instr)
}
