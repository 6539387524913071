//! Generation tests: the recurrence, the termination rule, block-wise == naive, best-of,
//! determinism and the episode form (fake models and a tiny untrained candle WAM; no renderer).

use super::*;
use crate::data::{Image, Observation, Source, StatsAccumulator, episode_to_bytes, read_episode};
use crate::error::{Error, Result};
use crate::rng::splitmix64 as mix;
use crate::suites::Suite;
use crate::wam::{CHUNK, PredictOptions, Prediction, WorldActionModel};

const RES: u32 = 16;

/// A value schedule of the [`Counter`] model: (instruction, step index encoded in the input, noise
/// seed) -> value.
type Schedule = fn(&str, usize, u64) -> f32;

/// A deterministic fake WAM whose predictions encode where they come from: the input's proprio[0]
/// is its step index `t` (seed frames carry `t`), and the predicted future carries `t + H` there,
/// the noise seed (mod 2^20) in proprio[2] and `t + H` in the first agentview pixel. Action `k` of
/// the chunk is `[t, seed mod 2^20, value, k, 0, 0, k / H]`.
struct Counter(Schedule);

fn seed_tag(seed: u64) -> f32 {
    (seed % (1 << 20)) as f32
}

fn seed_value(seed: u64) -> f32 {
    (mix(seed) % 1000) as f32 / 999.0
}

impl crate::wam::Policy for Counter {
    fn resolution(&self) -> u32 {
        RES
    }

    fn act(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> crate::Result<Vec<crate::wam::ActionChunk>> {
        crate::wam::act_by_predicting(self, obs, instructions, opts, seeds)
    }
}

impl WorldActionModel for Counter {
    fn predict(&self, _: &[Observation], _: &[&str], _: &PredictOptions) -> Result<Vec<Prediction>> {
        unreachable!("generation must use predict_rows")
    }

    fn predict_rows(
        &self,
        obs: &[Observation],
        instr: &[&str],
        _: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<Prediction>> {
        Ok(obs
            .iter()
            .zip(instr)
            .zip(seeds)
            .map(|((o, i), &s)| {
                let t = o.proprio[0] as usize;
                let value = (self.0)(i, t, s);
                let mut future = o.clone();
                future.proprio[0] = (t + CHUNK) as f32;
                future.proprio[2] = seed_tag(s);
                future.agentview.data[0] = (t + CHUNK) as u8;
                let mut a0 = [0.0; 7];
                a0[0] = t as f32;
                a0[1] = seed_tag(s);
                a0[2] = value;
                // Action k of the chunk: [t, seed tag, value, k, 0, 0, k / H].
                let actions = (0..CHUNK)
                    .map(|k| {
                        let mut a = a0;
                        a[3] = k as f32;
                        a[6] = k as f32 / CHUNK as f32;
                        a
                    })
                    .collect();
                Prediction { actions, future, value }
            })
            .collect())
    }
}

/// Seed `k`: frames whose proprio[0] is the step index and proprio[1] = k.
fn seed(k: usize, task: usize) -> Seed {
    let frames = (0..CHUNK)
        .map(|t| {
            let mut img = Image::new(RES, RES);
            img.data.iter_mut().enumerate().for_each(|(i, p)| *p = (i * 3 + 40 * k + t) as u8);
            let mut proprio = [0.0; 9];
            proprio[0] = t as f32;
            proprio[1] = k as f32;
            Observation { agentview: img.clone(), wrist: img, proprio }
        })
        .collect();
    let init = Suite::Goal.init_state(crate::suites::TaskId(task), crate::suites::Split::Train, k).ok();
    Seed { frames, origin: SeedOrigin { task, init, state: None, init_id: Some(k as u64) } }
}

fn seeds(n: usize) -> Vec<Seed> {
    (0..n).map(|k| seed(k, 8)).collect()
}

fn cfg(t_max: usize) -> GenerateConfig {
    GenerateConfig { t_max, max_batch: 7, ..GenerateConfig::default() }
}

fn never(_: &str, _: usize, _: u64) -> f32 {
    0.5
}

fn run(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    seeds: &[Seed],
    tasks: &[usize],
) -> Vec<PseudoTrajectory> {
    run_n(model, cfg, seeds, tasks, 2)
}

/// [`run`] with `replays` chains per task.
fn run_n(
    model: &dyn WorldActionModel,
    cfg: &GenerateConfig,
    seeds: &[Seed],
    tasks: &[usize],
    replays: usize,
) -> Vec<PseudoTrajectory> {
    let chains = plan_chains(Suite::Goal, tasks, replays, seeds, SeedPolicy::Shared).unwrap();
    let mut last = None;
    let block = generate(model, cfg, seeds, &chains, &mut |p| last = Some(p.clone())).unwrap();
    let last = last.unwrap();
    assert_eq!((last.finished, last.total), (chains.len(), chains.len()));
    assert_eq!(last.steps, block.iter().map(PseudoTrajectory::len).sum::<usize>());
    let naive = generate_naive(model, cfg, seeds, &chains, &mut |_| {}).unwrap();
    assert_same(&block, &naive, "block-wise generation equals the literal loop");
    block
}

/// Equality of two runs, reporting the first difference (not megabytes of pixels).
fn assert_same(a: &[PseudoTrajectory], b: &[PseudoTrajectory], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: chain count");
    for (c, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(
            (x.task, x.replay, x.len(), x.stopped_by_value),
            (y.task, y.replay, y.len(), y.stopped_by_value),
            "{what}: chain {c}"
        );
        if let Some(t) = (0..x.len()).find(|&t| x.steps[t] != y.steps[t]) {
            let (p, q) = (&x.steps[t], &y.steps[t]);
            panic!(
                "{what}: chain {c} step {t}: action {:?} vs {:?}, value {} vs {}",
                p.action, q.action, p.value, q.value
            );
        }
        assert!(x == y, "{what}: chain {c} metadata");
    }
}

#[test]
fn the_input_at_t_is_the_seed_frame_then_the_prediction_made_at_t_minus_h() {
    let seeds = seeds(3);
    let c = cfg(50);
    let trajs = run(&Counter(never), &c, &seeds, &[0, 4]);
    assert_eq!(trajs.len(), 4);
    for tr in &trajs {
        assert_eq!(tr.len(), 50);
        assert!(!tr.stopped_by_value);
        let seed = &seeds[tr.seed_index];
        for (t, s) in tr.steps.iter().enumerate() {
            assert_eq!(s.obs.proprio[0] as usize, t, "input of step {t}");
            assert_eq!(s.action[0] as usize, t, "the recorded action is the first of step {t}'s chunk");
            assert_eq!(s.action[1], seed_tag(step_seed(c.predict.seed, tr.task, tr.replay, t, 0)));
            if t < CHUNK {
                assert_eq!(s.obs, seed.frames[t], "step {t} reads the real seed frame");
            } else {
                let made_at = step_seed(c.predict.seed, tr.task, tr.replay, t - CHUNK, 0);
                assert_eq!(
                    s.obs.proprio[2],
                    seed_tag(made_at),
                    "step {t} reads the prediction of step {t}-H"
                );
                assert_eq!(s.obs.agentview.data[0] as usize, t % 256, "images are fed back too");
                assert_eq!(s.obs.proprio[1], seed.frames[0].proprio[1]);
            }
        }
    }
    // Shared seeds: chain c = p * N + n uses seed c mod #seeds.
    let used: Vec<usize> = trajs.iter().map(|t| t.seed_index).collect();
    assert_eq!(used, vec![0, 1, 2, 0]);
    assert_eq!(
        trajs.iter().map(|t| (t.task, t.replay)).collect::<Vec<_>>(),
        vec![(0, 0), (0, 1), (4, 0), (4, 1)]
    );
    assert_eq!(trajs[2].instruction, Suite::Goal.instructions()[4]);
}

fn chunk_cfg(t_max: usize) -> GenerateConfig {
    GenerateConfig { feedback: FeedbackLoop::Chunk, ..cfg(t_max) }
}

#[test]
fn the_chunk_loop_records_the_actions_whose_outcome_the_fed_back_frame_predicts() {
    let seeds = seeds(3);
    let c = chunk_cfg(60);
    let trajs = run(&Counter(never), &c, &seeds, &[0, 4]);
    for tr in &trajs {
        // Blocks at 0, 16, 32 (a fourth and its terminal step would pass 60), then the terminal step.
        assert_eq!((tr.len(), tr.frame_stride, tr.stopped_by_value), (3 * CHUNK + 1, CHUNK, false));
        let seed = &seeds[tr.seed_index];
        for b in 0..3 {
            let t0 = b * CHUNK;
            let query = step_seed(c.predict.seed, tr.task, tr.replay, t0, 0);
            for k in 0..CHUNK {
                let s = &tr.steps[t0 + k];
                assert_eq!(s.obs, tr.steps[t0].obs, "step {} holds its block's frame", t0 + k);
                assert_eq!(s.action[0] as usize, t0, "step {} records the chunk queried at {t0}", t0 + k);
                assert_eq!(s.action[3] as usize, k, "step {} records the chunk's action {k}", t0 + k);
                assert_eq!(s.action[1], seed_tag(query));
            }
            // The frame of the next block (or the terminal step) is the outcome this query predicted.
            let next = &tr.steps[t0 + CHUNK].obs;
            assert_eq!(next.proprio[0] as usize, t0 + CHUNK);
            assert_eq!(next.proprio[2], seed_tag(query), "block {b}'s outcome is fed back");
        }
        assert_eq!(tr.steps[0].obs, seed.frames[0], "block 0 reads the seed's first frame");
        let last = tr.steps.last().unwrap();
        assert_eq!(last.action, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (CHUNK - 1) as f32 / CHUNK as f32], "hold");
        let ep = tr.to_episode(Suite::Goal, 2);
        assert_eq!(ep.meta.frame_stride, CHUNK as u32);
        assert_eq!(read_episode(&episode_to_bytes(&ep).unwrap()).unwrap().meta.frame_stride, CHUNK as u32);
    }
    // Every step of a block carries its value: values 1.0 from t = 20 (task 0) are first read at
    // the query of t = 32, which fills the window; the trajectory ends after that block.
    let stop = run(&Counter(late_done), &chunk_cfg(200), &seeds, &[0, 3]);
    assert!(stop.iter().all(|t| t.len() == 3 * CHUNK + 1 && t.stopped_by_value));
    let one = GenerateConfig { window: 1, ..chunk_cfg(200) };
    let fast = run(&Counter(|_, t, _| if t >= 16 { 1.0 } else { 0.5 }), &one, &seeds, &[1]);
    assert!(fast.iter().all(|t| t.len() == 2 * CHUNK + 1 && t.stopped_by_value));
    // Block-wise equals the literal loop with best-of and any batch size.
    for (best_of, max_batch) in [(1, 1), (3, 5)] {
        let c = GenerateConfig { best_of, max_batch, ..chunk_cfg(120) };
        let trajs = run_n(&Counter(random_value), &c, &seeds, &[0, 2, 5], 3);
        assert!(best_of == 1 || trajs.iter().any(|t| t.stopped_by_value));
    }
    // Too short for one block and its terminal step.
    assert!(chunk_cfg(CHUNK).validate().is_err());
    assert!(chunk_cfg(CHUNK + 1).validate().is_ok());
    let short = run(&Counter(never), &chunk_cfg(CHUNK + 1), &seeds, &[1]);
    assert!(short.iter().all(|t| t.len() == CHUNK + 1 && !t.stopped_by_value));
    assert_eq!("chunk".parse::<FeedbackLoop>().unwrap(), FeedbackLoop::Chunk);
    assert!("other".parse::<FeedbackLoop>().is_err());
}

#[test]
fn termination_rule_edge_cases() {
    let t = |v: &[f32]| terminates(v, 3, 0.99, 1.0);
    assert!(t(&[0.2, 0.995, 0.995, 1.0]));
    assert!(t(&[1.0, 0.995, 0.995]));
    assert!(!t(&[0.99, 1.0, 1.0]), "0.99 is not > 0.99");
    assert!(!t(&[0.995, 0.995, 0.999]), "none reaches 1.0");
    assert!(!t(&[1.0, 1.0]), "the window is not filled");
    assert!(!t(&[]));
    assert!(t(&[1.7, 1.2, 3.0]), "values are clamped to [0, 1]");
    assert!(!t(&[1.0, f32::NAN, 1.0]), "NaN counts as 0");
    assert!(!t(&[1.0, 1.0, 1.0, 0.5]), "only the last window counts");
    assert!(terminates(&[1.0], 1, 0.99, 1.0));
    assert!(!terminates(&[1.0; 5], 0, 0.99, 1.0));
    assert_eq!(clean_value(f32::INFINITY), 0.0);
    assert_eq!(clean_value(-2.0), 0.0);
}

#[test]
fn a_fixed_horizon_runs_every_chain_to_t_max_and_value_restores_the_papers_rule() {
    let seeds = seeds(2);
    let fixed = cfg(45).with_termination(Termination::Fixed);
    assert_eq!(fixed.termination(), Termination::Fixed);
    fixed.validate().unwrap();
    // Values of 1.0 from step 20 would stop the value rule at 21 and 31 steps.
    let trajs = run(&Counter(late_done), &fixed, &seeds, &[0, 3]);
    assert!(trajs.iter().all(|t| t.len() == 45 && !t.stopped_by_value));
    assert!(!fixed.terminates(&[1.0; 10]), "no clamped value exceeds 1");
    // Back to the value rule: the paper's window, threshold and reach; a custom value rule is kept.
    let back = fixed.with_termination(Termination::Value);
    assert_eq!(
        (back.window, back.threshold, back.reach, back.t_max),
        (DEFAULT_WINDOW, DEFAULT_THRESHOLD, DEFAULT_REACH, 45)
    );
    let custom = GenerateConfig { threshold: 0.5, window: 2, ..cfg(45) };
    assert_eq!(custom.with_termination(Termination::Value), custom);
    assert_eq!(cfg(45).termination(), Termination::Value);
    assert_eq!("fixed".parse::<Termination>().unwrap(), Termination::Fixed);
    assert!("never".parse::<Termination>().is_err());
}

/// Value 1.0 from step 20 on (task 0), from step 30 on (other tasks).
fn late_done(i: &str, t: usize, _: u64) -> f32 {
    let from = if i == Suite::Goal.instructions()[0] { 20 } else { 30 };
    if t >= from { 1.0 } else { 0.995 }
}

/// 0.99 exactly from step 5, then 1.0 at step 40 and later: 0.99 never counts.
fn exactly_threshold(_: &str, t: usize, _: u64) -> f32 {
    if t >= 40 { 1.0 } else { 0.99 }
}

#[test]
fn chains_stop_at_the_step_that_completes_the_window_or_at_t_max() {
    let seeds = seeds(2);
    let trajs = run(&Counter(late_done), &cfg(60), &seeds, &[0, 3]);
    // Task 0: values reach 1.0 at step 20 and steps 18, 19 are 0.995 > 0.99: the window [18, 20]
    // is complete at step 20, which is included.
    assert_eq!(trajs.iter().map(PseudoTrajectory::len).collect::<Vec<_>>(), vec![21, 21, 31, 31]);
    assert!(trajs.iter().all(|t| t.stopped_by_value));
    assert_eq!(trajs[0].steps[20].value, 1.0);
    // t_max cuts before the window: not stopped by the value rule.
    let cut = run(&Counter(late_done), &cfg(25), &seeds, &[0, 3]);
    assert_eq!(
        cut.iter().map(|t| (t.len(), t.stopped_by_value)).collect::<Vec<_>>(),
        vec![(21, true), (21, true), (25, false), (25, false)]
    );
    // The window completes exactly at t_max: stopped by the value rule.
    let edge = run(&Counter(late_done), &cfg(21), &seeds, &[0]);
    assert!(edge.iter().all(|t| t.len() == 21 && t.stopped_by_value));
    // 0.99 is not > 0.99: the window only completes at step 42 (values 1.0 at 40, 41, 42).
    let exact = run(&Counter(exactly_threshold), &cfg(60), &seeds, &[1]);
    assert!(exact.iter().all(|t| t.len() == 43 && t.stopped_by_value), "{:?}", exact[0].len());
    // A window of 1 and a reach of 0.5: the first value > 0.3 and >= 0.5 stops.
    let loose = GenerateConfig { window: 1, threshold: 0.3, reach: 0.5, ..cfg(60) };
    let one = run(&Counter(late_done), &loose, &seeds, &[2]);
    assert!(one.iter().all(|t| t.len() == 1 && t.stopped_by_value));
}

fn random_value(i: &str, t: usize, s: u64) -> f32 {
    let v = seed_value(s);
    if t > 16 + i.len() % 7 && v > 0.6 { 1.0 } else { v.min(0.999) }
}

#[test]
fn block_wise_equals_naive_with_best_of_and_any_batch() {
    let seeds = seeds(3);
    for (best_of, max_batch) in [(1, 1), (2, 7), (3, 64)] {
        let c = GenerateConfig { best_of, max_batch, ..cfg(70) };
        let trajs = run_n(&Counter(random_value), &c, &seeds, &[0, 2, 5], 3);
        assert!(trajs.iter().any(|t| t.stopped_by_value), "some chains stop early");
        let lens: Vec<usize> = trajs.iter().map(PseudoTrajectory::len).collect();
        assert!(lens.iter().any(|&l| l < 70) && lens.iter().any(|&l| l != lens[0]), "{lens:?}");
        let other = GenerateConfig { max_batch: 5, ..c };
        assert_same(
            &run_n(&Counter(random_value), &other, &seeds, &[0, 2, 5], 3),
            &trajs,
            "batch size is irrelevant",
        );
    }
}

#[test]
fn best_of_keeps_the_highest_valued_sample() {
    let seeds = seeds(2);
    let c = GenerateConfig { best_of: 4, ..cfg(40) };
    let trajs = run(&Counter(|_, _, s| seed_value(s) * 0.9), &c, &seeds, &[1]);
    for tr in &trajs {
        for (t, s) in tr.steps.iter().enumerate() {
            let samples: Vec<u64> =
                (0..4).map(|k| step_seed(c.predict.seed, tr.task, tr.replay, t, k)).collect();
            let best =
                samples.iter().copied().max_by(|a, b| seed_value(*a).total_cmp(&seed_value(*b))).unwrap();
            assert_eq!(s.value, seed_value(best) * 0.9, "step {t}");
            assert_eq!(s.action[1], seed_tag(best), "the action comes from the kept sample");
            assert!(samples.iter().all(|&x| seed_value(x) * 0.9 <= s.value));
        }
    }
    let single = run(&Counter(|_, _, s| seed_value(s) * 0.9), &cfg(40), &seeds, &[1]);
    let mean = |v: &[PseudoTrajectory]| {
        v.iter().flat_map(|t| t.steps.iter().map(|s| s.value)).sum::<f32>() / (v.len() * 40) as f32
    };
    assert!(mean(&trajs) > mean(&single) + 0.1);
}

/// A tiny untrained candle WAM (32x32 images).
fn tiny() -> crate::wam::CandleWam {
    use crate::wam::ops::seeded_var_builder;
    use crate::wam::tokenizer::ImageTokenizer;
    use candle_core::{DType, Device};
    let cfg = crate::wam::WamConfig::tiny();
    let vm = candle_nn::VarMap::new();
    ImageTokenizer::new(cfg.tokenizer.clone(), seeded_var_builder(&vm, 7, DType::F32, &Device::Cpu)).unwrap();
    let mut stats = StatsAccumulator::new();
    stats.push(&[-1.0; 7], &[0.2, -0.4, 0.0, -1.0, -1.0, -1.0, -1.0, 0.0, -0.045]);
    stats.push(&[1.0; 7], &[0.7, 0.4, 0.6, 1.0, 1.0, 1.0, 1.0, 0.045, 0.0]);
    crate::wam::CandleWam::new(cfg, &vm, stats.finish().unwrap(), &Device::Cpu).unwrap()
}

fn tiny_seeds(res: u32) -> Vec<Seed> {
    (0..2)
        .map(|k| {
            let frames = (0..CHUNK)
                .map(|t| {
                    let mut img = Image::new(res, res);
                    img.data
                        .iter_mut()
                        .enumerate()
                        .for_each(|(i, p)| *p = ((i / 3) * 5 + 60 * k + 4 * t) as u8);
                    let s = t as f32 / CHUNK as f32;
                    Observation {
                        agentview: img.clone(),
                        wrist: img,
                        proprio: [0.4 + 0.1 * s, 0.1 * k as f32, 0.3, 0.0, 0.0, 0.0, 1.0, 0.02, -0.02],
                    }
                })
                .collect();
            Seed { frames, origin: SeedOrigin { task: 9, init: None, state: None, init_id: None } }
        })
        .collect()
}

#[test]
fn tiny_candle_wam_block_wise_equals_naive_and_is_seeded() {
    let model = tiny();
    let seeds = tiny_seeds(model.resolution());
    // One step's best-of samples per call, as the naive loop makes them: bitwise equal.
    // (Threshold 1: nothing exceeds it, every chain runs the three blocks to t_max.)
    let c =
        GenerateConfig { t_max: 34, max_batch: 2, best_of: 2, threshold: 1.0, ..GenerateConfig::default() };
    let trajs = run(&model, &c, &seeds, &[0, 3]);
    assert!(trajs.iter().all(|t| t.len() == 34 && !t.stopped_by_value));
    assert!(trajs.iter().flat_map(|t| &t.steps).all(|s| (0.0..=1.0).contains(&s.value)));
    // Predicted frames are fed back: steps t >= H are not seed frames.
    assert!(trajs.iter().all(|t| t.steps[CHUNK].obs != seeds[t.seed_index].frames[CHUNK - 1]));
    assert_same(&run(&model, &c, &seeds, &[0, 3]), &trajs, "same seed, same numbers");
    // Large batches: the candle matmuls round differently per batch shape (~1e-7), so block-wise and
    // naive agree to rounding on the first block (real inputs), not bitwise.
    let big = GenerateConfig { max_batch: 64, ..c };
    let chains = plan_chains(Suite::Goal, &[0, 3], 2, &seeds, SeedPolicy::Shared).unwrap();
    let wide = generate(&model, &big, &seeds, &chains, &mut |_| {}).unwrap();
    for (x, y) in wide.iter().zip(&trajs) {
        for (p, q) in x.steps.iter().zip(&y.steps).take(CHUNK) {
            assert!((p.value - q.value).abs() < 1e-4, "{} vs {}", p.value, q.value);
            assert!(p.action.iter().zip(&q.action).all(|(a, b)| (a - b).abs() < 1e-4));
        }
    }
    let other = GenerateConfig { predict: PredictOptions { seed: 1, ..c.predict }, ..c };
    let again = run(&model, &other, &seeds, &[0, 3]);
    assert!(again != trajs, "another seed, other numbers");
    assert_ne!(again[0].steps[0].action, trajs[0].steps[0].action);
}

#[test]
fn trajectories_become_pseudo_episodes_and_are_summarised() {
    let seeds = seeds(2);
    let trajs = run(&Counter(late_done), &cfg(25), &seeds, &[0, 3]);
    let ep = trajs[2].to_episode(Suite::Goal, 4);
    assert_eq!(ep.meta.source, Source::Pseudo);
    assert_eq!((ep.meta.task, ep.meta.stage, ep.meta.success), (3, 4, false));
    assert_eq!(ep.meta.instruction, Suite::Goal.instructions()[3]);
    assert_eq!((ep.meta.suite.as_str(), ep.meta.control_hz), ("goal", 20.0));
    assert_eq!(ep.meta.init_id, Some(0));
    assert_eq!(ep.steps.len(), 25);
    assert!(
        ep.steps.iter().zip(&trajs[2].steps).all(|(a, b)| a.value == Some(b.value) && a.action == b.action)
    );
    assert!(trajs[0].to_episode(Suite::Goal, 4).meta.success);
    let back = read_episode(&episode_to_bytes(&ep).unwrap()).unwrap();
    assert_eq!(back.meta, ep.meta);
    assert_eq!(back.steps.len(), 25);
    assert_eq!(back.steps[24].value, Some(trajs[2].steps[24].value));

    let s = GenerateSummary::of(&trajs);
    assert_eq!((s.trajectories, s.steps, s.stopped_by_value), (4, 21 + 21 + 25 + 25, 2));
    assert_eq!((s.min_length, s.max_length), (21, 25));
    assert_eq!(
        s.tasks.iter().map(|t| (t.task, t.count, t.stopped_by_value)).collect::<Vec<_>>(),
        vec![(0, 2, 2), (3, 2, 0)]
    );
    assert_eq!(s.tasks[1].lengths, vec![25, 25]);
    let v = serde_json::to_value(&s).unwrap();
    assert_eq!(v["tasks"][0]["mean_length"], 21.0);
    assert_eq!(serde_json::from_value::<GenerateSummary>(v).unwrap(), s);
    assert_eq!(GenerateSummary::of(&[]).mean_length, 0.0);
}

#[test]
fn seeds_from_episodes_pad_and_keep_the_init_state() {
    let ep = trajectories_episode();
    let s = Seed::from_episode(&ep).unwrap();
    assert_eq!(s.frames.len(), CHUNK);
    assert_eq!(s.frames[CHUNK - 1], ep.steps[ep.steps.len() - 1].obs, "padded with the last frame");
    assert_eq!(s.frames[2], ep.steps[2].obs);
    assert_eq!(s.origin.task, 3);
    assert_eq!(s.origin.init.map(|i| (i.task, i.index)), Some((3, 0)));
    let empty = crate::data::Episode { steps: vec![], ..ep };
    assert!(matches!(Seed::from_episode(&empty), Err(Error::InvalidArgument(_))));
}

/// A 10-step episode of goal task 3.
fn trajectories_episode() -> crate::data::Episode {
    let trajs = run(&Counter(never), &cfg(10), &seeds(1), &[3]);
    trajs[0].to_episode(Suite::Goal, 0)
}

#[test]
fn bad_inputs_are_rejected() {
    let seeds = seeds(2);
    let chains = plan_chains(Suite::Goal, &[0], 2, &seeds, SeedPolicy::Shared).unwrap();
    let ok = cfg(20);
    for bad in [
        GenerateConfig { t_max: 0, ..ok },
        GenerateConfig { window: 0, ..ok },
        GenerateConfig { window: 21, ..ok },
        GenerateConfig { threshold: 1.5, ..ok },
        GenerateConfig { reach: f32::NAN, ..ok },
        GenerateConfig { best_of: 0, ..ok },
        GenerateConfig { max_batch: 0, ..ok },
        GenerateConfig { predict: PredictOptions { temperature: -1.0, ..ok.predict }, ..ok },
    ] {
        let e = generate(&Counter(never), &bad, &seeds, &chains, &mut |_| {}).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{bad:?}: {e}");
        assert!(bad.validate().is_err());
    }
    assert!(GenerateConfig::default().validate().is_ok());
    let mut wrong = seeds.clone();
    wrong[1].frames[3].wrist = Image::new(32, 32);
    let e = generate(&Counter(never), &ok, &wrong, &chains, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("16x16"), "{e}");
    wrong[1].frames.pop();
    assert!(generate_naive(&Counter(never), &ok, &wrong, &chains, &mut |_| {}).is_err());
    let far = vec![Chain { seed: 5, ..chains[0].clone() }];
    assert!(generate(&Counter(never), &ok, &seeds, &far, &mut |_| {}).is_err());
    assert!(matches!(
        plan_chains(Suite::Goal, &[10], 1, &seeds, SeedPolicy::Shared),
        Err(Error::TaskOutOfRange { .. })
    ));
    assert!(plan_chains(Suite::Goal, &[0], 1, &[], SeedPolicy::Shared).is_err());
    assert!(plan_chains(Suite::Goal, &[0], 1, &seeds, SeedPolicy::OwnTask).is_err(), "no seed of task 0");
    let own = [seed(0, 2), seed(1, 0), seed(2, 2)];
    let chains = plan_chains(Suite::Goal, &[2, 0], 3, &own, SeedPolicy::OwnTask).unwrap();
    assert_eq!(chains.iter().map(|c| c.seed).collect::<Vec<_>>(), vec![0, 2, 0, 1, 1, 1]);
    assert!(generate(&Counter(never), &ok, &seeds, &[], &mut |_| {}).unwrap().is_empty());
}

#[test]
fn step_seeds_depend_on_every_coordinate() {
    let base = step_seed(0, 1, 2, 3, 0);
    for other in [
        step_seed(1, 1, 2, 3, 0),
        step_seed(0, 2, 2, 3, 0),
        step_seed(0, 1, 3, 3, 0),
        step_seed(0, 1, 2, 4, 0),
        step_seed(0, 1, 2, 3, 1),
    ] {
        assert_ne!(base, other);
    }
    assert_eq!(base, step_seed(0, 1, 2, 3, 0));
    assert_ne!(step_seed(0, 1, 2, 0, 0), step_seed(0, 2, 1, 0, 0));
}

#[test]
fn the_step_wise_generator_streams_blocks_that_add_up_to_generate() {
    let seeds = seeds(3);
    let c = cfg(70);
    let model = Counter(random_value);
    let chains = plan_chains(Suite::Goal, &[0, 2], 2, &seeds, SeedPolicy::Shared).unwrap();
    let whole = generate(&model, &c, &seeds, &chains, &mut |_| {}).unwrap();
    let mut g = Generator::new(&model, c, seeds.clone(), chains.clone()).unwrap();
    let mut blocks = 0;
    while !g.is_done() {
        let before: Vec<usize> = (0..chains.len()).map(|i| g.trajectory(i).unwrap().len()).collect();
        assert_eq!(g.next_step(), blocks * CHUNK);
        assert!(g.step(&model).unwrap());
        blocks += 1;
        for (i, b) in before.iter().enumerate() {
            let now = g.trajectory(i).unwrap().len();
            // Each block adds at most H steps to a chain, and H to every chain still running.
            assert!(now - b <= CHUNK, "chain {i}: {b} -> {now}");
            if !g.finished(i) {
                assert_eq!(now, blocks * CHUNK, "a live chain holds every step so far");
            }
        }
        assert!(blocks <= 70_usize.div_ceil(CHUNK), "stops by t_max");
    }
    assert!(!g.step(&model).unwrap(), "a finished generator does nothing");
    assert_eq!(g.progress().finished, chains.len());
    assert_same(&g.into_trajectories(), &whole, "the step-wise generator equals generate");
}

/// A chunk-loop trajectory of `blocks` blocks and its terminal step: every action moves +x at
/// `speed` (normalised), and block `b`'s frame puts the hand at x = `xs[b]`.
fn moving(xs: &[f32], speed: f32, task: usize, replay: usize) -> PseudoTrajectory {
    let steps = xs
        .iter()
        .enumerate()
        .flat_map(|(b, &x)| {
            let mut proprio = [0.0; 9];
            proprio[0] = x;
            proprio[2] = 0.2;
            let obs = Observation { agentview: Image::new(RES, RES), wrist: Image::new(RES, RES), proprio };
            let n = if b + 1 == xs.len() { 1 } else { CHUNK };
            (0..n).map(move |_| PseudoStep {
                obs: obs.clone(),
                action: [speed, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
                value: 0.5,
            })
        })
        .collect();
    PseudoTrajectory {
        task,
        instruction: String::new(),
        replay,
        seed_index: 0,
        seed: SeedOrigin { task, init: None, state: None, init_id: None },
        steps,
        frame_stride: CHUNK,
        stopped_by_value: false,
    }
}

#[test]
fn block_residuals_measure_the_imagined_hand_against_the_commanded_motion() {
    let step = crate::sim::POS_SCALE * CHUNK as f32; // one block at action 1
    // Consistent: each block's outcome is where its 16 actions at 0.5 take the hand.
    let good = moving(&[0.3, 0.3 + 0.5 * step, 0.3 + step], 0.5, 0, 0);
    let r = block_residuals(&good).unwrap();
    assert_eq!(r.len(), 2, "two blocks with an outcome frame");
    assert!(r.iter().all(|&x| x < 1e-6), "{r:?}");
    // The second block imagines the hand 10 cm short of its command; actions past 1 are clamped.
    let bad = moving(&[0.3, 0.3 + step, 0.3 + 2.0 * step - 0.1], 3.0, 0, 1);
    let r = block_residuals(&bad).unwrap();
    assert!(r[0] < 1e-6 && (r[1] - 0.1).abs() < 1e-5, "{r:?}");
    // The paper's loop records first actions of different chunks: nothing to check.
    // A hand that stops on the table (z) while its actions still push down is no inconsistency.
    let mut table = good.clone();
    table.steps.iter_mut().for_each(|s| s.action[2] = -1.0);
    assert!(block_residuals(&table).unwrap().iter().all(|&x| x < 1e-6));
    let paper = PseudoTrajectory { frame_stride: 1, ..good.clone() };
    assert_eq!(block_residuals(&paper), None);
    let s = Consistency::screen(&[good.clone(), bad.clone(), paper], DEFAULT_MAX_RESIDUAL);
    assert_eq!((s.kept, s.dropped), (2, 1));
    assert!(s.is_kept(0) && !s.is_kept(1) && s.is_kept(2) && !s.is_kept(3));
    assert_eq!((s.trajectories[1].task, s.trajectories[1].replay), (0, 1));
    assert!((s.trajectories[1].max_residual.unwrap() - 0.1).abs() < 1e-5);
    assert_eq!(s.trajectories[2].max_residual, None);
    assert_eq!(Consistency::screen(&[bad], 0.2).kept, 1, "a looser tolerance keeps it");
    let v = serde_json::to_value(&s).unwrap();
    assert_eq!(serde_json::from_value::<Consistency>(v).unwrap(), s);
}
