//! Tests of the candle WAM: shapes, gradients, training, checkpoints, samples.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

use super::dit::{patchify, unpatchify};
use super::ops::{seeded_var_builder, vars_without_grad};
use super::tokenizer::ImageTokenizer;
use super::*;
use crate::data::{Episode, EpisodeMeta, Image, NormMode, NormStats, Observation, Source, Step};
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
        frame_stride: 1,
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
fn acting_returns_the_predictions_chunks_without_decoding_frames() {
    let eps = [episode(20, 0, true, 32), episode(12, 1, false, 32)];
    let model = tiny_model(&eps.iter().collect::<Vec<_>>());
    let obs: Vec<Observation> = [&eps[0].steps[3], &eps[1].steps[5]].map(|s| s.obs.clone()).into();
    let instr = ["put the bowl on the plate", "open the drawer"];
    let opts = PredictOptions { steps: 3, seed: 0, temperature: 1.0 };
    let seeds = [4, 9];
    let chunks = model.act(&obs, &instr, &opts, &seeds).unwrap();
    let want = act_by_predicting(&model, &obs, &instr, &opts, &seeds).unwrap();
    assert_eq!(chunks, want, "the same samples, bit for bit");
    assert_ne!(chunks[0].actions, chunks[1].actions);
    assert!(model.act(&obs, &instr[..1], &opts, &seeds).is_err());
    assert!(model.act(&[], &[], &opts, &[]).unwrap().is_empty());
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
        // Min-max actions are not clamped to the data's range (a fine-tuned task may lie beyond
        // it; `docs/wam-recipe.md`): only finite. This untrained model's seeded samples reach
        // beyond the range (checked below), so a clamp would show.
        assert_eq!(stats.action.mode, NormMode::MinMax);
        for a in &pr.actions {
            assert!(a.iter().all(|x| x.is_finite()), "{a:?}");
        }
        assert_eq!((pr.future.agentview.width, pr.future.agentview.height), (32, 32));
        assert_eq!(pr.future.wrist.data.len(), 32 * 32 * 3);
        assert!((0.0..=1.0).contains(&pr.value));
        assert!(pr.future.proprio.iter().all(|x| x.is_finite()));
    }
    let outside = |a: &[f32; 7]| {
        a.iter().enumerate().any(|(d, x)| {
            let (lo, hi) = stats.action.bounds(d);
            *x < lo - 1e-3 || *x > hi + 1e-3
        })
    };
    assert!(p.iter().any(|pr| pr.actions.iter().any(outside)), "no sample beyond the range");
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

#[test]
fn a_frame_stride_keeps_only_the_steps_that_hold_their_own_frame() {
    // A chunk-loop pseudo-trajectory: 2 blocks of H steps and the terminal step (2H + 1 steps).
    let mut ep = episode(2 * CHUNK + 1, 0, true, 32);
    ep.meta.frame_stride = CHUNK as u32;
    let model = tiny_model(&[&ep]);
    let set = model.sample_set(&[&ep]).unwrap();
    assert_eq!(set.len(), 3, "samples at steps 0, H and 2H only");
    let latents = set.frame_latents().unwrap();
    let frame = |i: usize| latents.get(i).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = set.batch(&[0, 1, 2], 0).unwrap();
    let stats = model.stats();
    let acts = b.actions.to_vec3::<f32>().unwrap();
    for (i, t) in [0, CHUNK, 2 * CHUNK].into_iter().enumerate() {
        assert_eq!(acts[i][0], stats.normalize_action(&ep.steps[t].action), "sample {i} starts at step {t}");
    }
    // Sample 0 (step 0): the chunk 0..H-1, the future is the frame of step H (the next block's).
    assert_eq!(acts[0][CHUNK - 1], stats.normalize_action(&ep.steps[CHUNK - 1].action));
    let fut = |i: usize| b.future_latents.get(i).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(fut(0), frame(CHUNK));
    assert_eq!(fut(1), frame(2 * CHUNK));
    // The terminal step looks at itself and targets value 1; the blocks before it discount.
    assert_eq!(fut(2), frame(2 * CHUNK));
    let v = b.value.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(v[1..], [1.0, 1.0]);
    assert!((v[0] - 0.99f32.powi(CHUNK as i32)).abs() < 1e-6);
}

#[cfg(not(target_arch = "wasm32"))]
#[test]
fn trains_and_predicts_on_a_rendered_expert_episode() {
    use crate::suites::{Split, Suite, TaskId, run_expert};
    let mut r = crate::render::test_renderer(32);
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
fn augmented_inputs_and_future_targets_share_their_variant() {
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
    for seed in 0..6 {
        let a = set.batch(&idx, seed).unwrap();
        let c = clean.batch(&idx, seed).unwrap();
        assert_eq!(a.actions.to_vec3::<f32>().unwrap(), c.actions.to_vec3::<f32>().unwrap());
        for i in 0..12 {
            let (ai, ci) = (a.latents.get(i).unwrap(), c.latents.get(i).unwrap());
            let (af, cf) = (a.future_latents.get(i).unwrap(), c.future_latents.get(i).unwrap());
            // The input and the future frame are both clean or both of the same augmented copy.
            assert_eq!(flat(&ai) == flat(&ci), flat(&af) == flat(&cf), "sample {i}, seed {seed}");
            if flat(&ai) == flat(&ci) { same += 1 } else { differs += 1 }
        }
        // The last step is its own future frame: input and target must then be identical.
        assert_eq!(flat(&a.latents.get(11).unwrap()), flat(&a.future_latents.get(11).unwrap()));
        // Seeded: the same batch seed picks the same variants.
        assert_eq!(flat(&a.latents), flat(&set.batch(&idx, seed).unwrap().latents));
    }
    assert!(differs > 0 && same > 0, "variants picked: {differs} augmented, {same} clean");
}

#[test]
fn residual_future_target_round_trips_and_zero_is_the_copy() {
    let ep = episode(20, 1, true, 32);
    let base = tiny_model(&[&ep]);
    let scale = config::RESIDUAL_SCALE;
    let cfg = WamConfig { future_target: FutureTarget::Residual { scale }, ..base.config().clone() };
    let model = CandleWam::from_parts(
        cfg,
        base.tokenizer_tensors().clone(),
        base.stats().clone(),
        None,
        &Device::Cpu,
    )
    .unwrap();
    let set = model.sample_set(&[&ep]).unwrap();
    let batch = set.batch(&[0, 3, 9, 19], 2).unwrap();
    let fb = model.flow_batch(&batch).unwrap();
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let tokens = |z: &Tensor| {
        let (b, two, c, l, _) = z.dims5().unwrap();
        let p = model.config().patch;
        patchify(&z.reshape((b * two, c, l, l)).unwrap(), p)
            .unwrap()
            .reshape((b, two * (l / p) * (l / p), c * p * p))
            .unwrap()
    };
    // Target -> future tokens gives back the real future latents.
    let back = flat(&model.future_tokens(&fb.cond, &fb.x1).unwrap());
    let real = flat(&tokens(&batch.future_latents).clamp(-1f32, 1f32).unwrap());
    assert!(back.iter().zip(&real).all(|(a, b)| (a - b).abs() < 1e-5));
    // The latent part of the target is (future - current) / scale.
    let l = model.dit().layout();
    let part = flat(&fb.x1.narrow(1, l.action_len(), l.latent_len()).unwrap());
    let now = flat(&tokens(&batch.latents));
    for ((p, f), c) in part.iter().zip(&real).zip(&now) {
        assert!((p * scale - (f - c)).abs() < 1e-4);
    }
    // A zero latent prediction is the copy of the current frame.
    let zero = fb.x1.zeros_like().unwrap();
    let copy = flat(&model.future_tokens(&fb.cond, &zero).unwrap());
    assert!(copy.iter().zip(&now).all(|(a, b)| (a - b.clamp(-1.0, 1.0)).abs() < 1e-6));
}

#[test]
fn loss_parts_weighted_mean_is_the_loss() {
    let eps = [episode(12, 0, true, 32), episode(9, 2, true, 32)];
    let mut model = tiny_model(&eps.iter().collect::<Vec<_>>());
    let set = model.sample_set(&eps.iter().collect::<Vec<_>>()).unwrap();
    for weights in
        [LossWeights::default(), LossWeights { action: 2.0, latent: 0.1, proprio: 0.0, value: 1.0 }]
    {
        let mut cfg = model.config().clone();
        cfg.loss_weights = weights.clone();
        model = CandleWam::from_parts(
            cfg,
            model.tokenizer_tensors().clone(),
            model.stats().clone(),
            None,
            &Device::Cpu,
        )
        .unwrap();
        let batch = set.batch(&[0, 4, 7, 15, 20], 3).unwrap();
        let (loss, parts) = model.loss_parts(&batch).unwrap();
        let loss = loss.to_scalar::<f32>().unwrap();
        assert!((parts.total(&weights) - loss).abs() < 1e-5 * loss.max(1.0), "{parts:?} vs {loss}");
        assert!([parts.action, parts.latent, parts.proprio, parts.value].iter().all(|p| *p > 0.0));
        assert_eq!(model.loss(&batch).unwrap().to_scalar::<f32>().unwrap(), loss);
    }
}

#[test]
fn failures_teach_value_zero_without_their_actions() {
    let (ok, failed) = (episode(12, 0, true, 32), episode(9, 2, false, 32));
    let eps = [&ok, &failed];
    let model = tiny_model(&eps);
    let mut set = model.sample_set(&eps).unwrap();
    assert_eq!(set.failed_samples(), 9);
    // Samples 12.. are the failure's: value target 0, and by default their actions are imitated.
    let rows = [12, 15, 20];
    let b = set.batch(&rows, 5).unwrap();
    assert!(b.action_weight.is_none());
    assert!(b.value.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().all(|&v| v == 0.0));
    let (full, parts) = model.loss_parts(&b).unwrap();
    set.set_failure_targets(FailureTargets::ValueAndDynamics);
    let masked = set.batch(&rows, 5).unwrap();
    assert!(masked.dynamics_weight.is_none());
    assert_eq!(
        masked.action_weight.as_ref().unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        [0.0; 3]
    );
    let (loss, same_parts) = model.loss_parts(&masked).unwrap();
    assert_eq!(parts, same_parts, "the parts stay unweighted means");
    // Without its action term the loss is the total of the other parts.
    let w = &model.config().loss_weights;
    let expect = parts.total(&LossWeights { action: 0.0, ..w.clone() }) * (w.latent + w.proprio + w.value)
        / (w.action + w.latent + w.proprio + w.value);
    let loss = loss.to_scalar::<f32>().unwrap();
    assert!((loss - expect).abs() < 1e-5 * expect.max(1.0), "{loss} vs {expect}");
    assert!(loss < full.to_scalar::<f32>().unwrap());
    // A successful sample keeps its action loss.
    let mixed = set.batch(&[0, 12], 5).unwrap();
    assert_eq!(mixed.action_weight.unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap(), [1.0, 0.0]);
    // The value alone: the loss is its weighted part.
    set.set_failure_targets(FailureTargets::Value);
    let (loss, _) = model.loss_parts(&set.batch(&rows, 5).unwrap()).unwrap();
    let expect = parts.value * w.value / (w.action + w.latent + w.proprio + w.value);
    let loss = loss.to_scalar::<f32>().unwrap();
    assert!((loss - expect).abs() < 1e-5 * expect.max(1.0), "{loss} vs {expect}");
    assert_eq!("value+dynamics".parse::<FailureTargets>().unwrap(), FailureTargets::ValueAndDynamics);
    assert!("actions".parse::<FailureTargets>().is_err());
}

#[test]
fn trainer_keeps_an_ema_that_resumes_and_evaluates() {
    let ep = episode(10, 2, true, 32);
    let model = tiny_model(&[&ep]);
    let set = model.sample_set(&[&ep]).unwrap();
    let cfg = TrainConfig { lr: 3e-3, warmup_steps: 1, total_steps: 8, ..TrainConfig::default() };
    let mut trainer = Trainer::new(model.deep_clone().unwrap(), cfg.clone()).unwrap();
    let mut sampler = set.sampler(4, 1).unwrap();
    trainer.train(&set, &mut sampler, 4, &mut |_, _| {}).unwrap();
    assert_eq!(trainer.ema().unwrap().updates(), 4);
    // The evaluation model holds the EMA weights, which differ from the trained ones.
    let ema = trainer.ema().unwrap().weights();
    let eval = trainer.eval_model().unwrap();
    let eval_vars: std::collections::HashMap<_, _> =
        eval.named_trainable_vars().unwrap().into_iter().collect();
    let mut moved = false;
    for (name, var) in trainer.model().named_trainable_vars().unwrap() {
        let e = ema[&name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(eval_vars[&name].flatten_all().unwrap().to_vec1::<f32>().unwrap(), e);
        moved |= var.flatten_all().unwrap().to_vec1::<f32>().unwrap() != e;
    }
    assert!(moved, "after 4 steps the EMA lags the weights");
    // Resuming from the saved state continues the same average.
    let state: std::collections::HashMap<_, _> = trainer.optimizer_state().unwrap().into_iter().collect();
    let mut resumed = Trainer::new(trainer.model().deep_clone().unwrap(), cfg.clone()).unwrap();
    resumed.load_optimizer_state(&state).unwrap();
    let mut s2 = sampler.clone();
    trainer.train(&set, &mut sampler, 2, &mut |_, _| {}).unwrap();
    resumed.train(&set, &mut s2, 2, &mut |_, _| {}).unwrap();
    let (a, b) = (trainer.ema().unwrap().weights(), resumed.ema().unwrap().weights());
    for (name, t) in &a {
        let (x, y) = (
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            b[name].flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert!(x.iter().zip(&y).all(|(p, q)| (p - q).abs() < 1e-6), "{name}");
    }
    // A state without the EMA is refused with a clear error.
    let mut bare = state.clone();
    bare.retain(|k, _| !k.starts_with("ema"));
    let mut t3 = Trainer::new(model, cfg).unwrap();
    let err = t3.load_optimizer_state(&bare).unwrap_err().to_string();
    assert!(err.contains("EMA"), "{err}");
}

#[test]
fn checkpoints_without_the_new_settings_load_as_before() {
    // A config written before residual targets, flow-time sampling, the 2-D cell embedding and
    // min/max normalisation existed: it loads, and behaves as it did.
    let ep = episode(10, 2, true, 32);
    let model = tiny_model(&[&ep]);
    let mut v: serde_json::Value = serde_json::from_str(&model.config_json().unwrap()).unwrap();
    let wam = v["wam"].as_object_mut().unwrap();
    for key in ["future_target", "time_sampling", "shared_pos_2d"] {
        assert!(wam.remove(key).is_some(), "{key}");
    }
    for part in ["action", "proprio"] {
        v["stats"][part].as_object_mut().unwrap().remove("mode");
    }
    let old = CandleWam::from_bytes(&model.to_bytes().unwrap(), &v.to_string()).unwrap();
    assert_eq!(old.config().future_target, FutureTarget::Absolute);
    assert_eq!(old.config().time_sampling, TimeSampling::Uniform);
    assert!(!old.config().shared_pos_2d);
    assert_eq!(old.stats().action.mode, crate::data::NormMode::Quantile);
    let obs = [ep.steps[2].obs.clone()];
    let p = old.predict(&obs, &[ep.meta.instruction.as_str()], &PredictOptions::default()).unwrap();
    assert_eq!(p[0].actions.len(), CHUNK);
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
