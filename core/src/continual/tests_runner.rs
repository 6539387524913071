//! Tests of the stage runner and the strategy plugins on a tiny model and synthetic demonstrations.

use super::*;
use crate::data::Episode;
use crate::regen::GenerateConfig;
use crate::render::Renderer;
use crate::suites::Suite;
use crate::wam::tests_model::{episode, tiny_model};

fn demos() -> Vec<Episode> {
    (0..3).flat_map(|k| [episode(20, k, true, 32), episode(18, k, true, 32)]).collect()
}

/// The quick preset cut to a tiny model's scale: 1 trial, 3 steps of batch 4, 1 replay.
fn config() -> ContinualConfig {
    let mut c = ContinualConfig::preset(Preset::Quick, Suite::Goal, &crate::wam::WamConfig::tiny());
    c.plan = StagePlan { suite: Suite::Goal, stages: vec![vec![0, 1], vec![2]] };
    c.demos_per_task = 2;
    c.eval = StageEvalConfig { trials: 1, batch: 4, step_budget: Some(8), ..c.eval };
    c.finetune = FinetuneConfig { iters: 3, batch: 4, lr: 1e-3, lora_lr: 1e-3, aug_copies: 0 };
    c.replay.per_task = 1;
    c.generate = GenerateConfig::default();
    c.ewc = EwcConfig { fisher_samples: 4, ..EwcConfig::default() };
    c.packnet = PackNetConfig { prune: Prune::Fraction(0.5), retrain: 2, retrain_lr: None, check_trials: 1 };
    c.seed = 3;
    c.validate().unwrap();
    c
}

fn renderer() -> Renderer {
    crate::render::test_renderer(32)
}

fn weights(model: &crate::wam::CandleWam) -> Vec<f32> {
    let mut vars = model.named_trainable_vars().unwrap();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars.iter().flat_map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect()
}

#[test]
fn every_method_has_a_plugin_of_its_kind() {
    let demos = demos();
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    for kind in Strategy::ALL {
        assert_eq!(kind.plugin(&config(), &model, None).unwrap().kind(), kind);
    }
}

#[test]
fn seq_ft_and_er_stages_replay_train_and_evaluate() {
    let (demos, cfg, mut r) = (demos(), config(), renderer());
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    for kind in [Strategy::SeqFt, Strategy::Er] {
        let mut s = kind.plugin(&cfg, &model, None).unwrap();
        let mut ctx = StageContext { config: &cfg, stage: 1, demos: &demos, renderer: &mut r, log: &mut log };
        let base = run_stage(s.as_mut(), model.deep_clone().unwrap(), &mut ctx).unwrap();
        assert!(!base.model_changed && base.train.is_none(), "{kind}: stage 1 keeps the base model");
        assert_eq!(weights(&base.model), weights(&model));
        ctx.stage = 2;
        let out = run_stage(s.as_mut(), base.model, &mut ctx).unwrap();
        let train = out.train.as_ref().unwrap();
        assert_eq!((train.steps, train.new_task_episodes), (3, 2));
        assert_ne!(weights(&out.model), weights(&model), "{kind}: fine-tuning moved the weights");
        match kind {
            // One stored demonstration of each previous task (0 and 1), mixed into the data.
            Strategy::Er => {
                assert_eq!(out.replay_episodes.iter().map(|e| e.meta.task).collect::<Vec<_>>(), vec![0, 1]);
                assert_eq!(out.replay.as_ref().unwrap().episodes, 2);
                assert_eq!(train.replay_episodes, 2);
            }
            _ => assert!(out.replay.is_none() && out.replay_episodes.is_empty()),
        }
        let reports = evaluate_stage(s.as_ref(), &out.model, &mut ctx).unwrap();
        assert_eq!(reports.len(), 1);
        assert_eq!(reports[0].tasks.iter().map(|t| t.task).collect::<Vec<_>>(), vec![0, 1, 2]);
    }
}

#[test]
fn regen_keeps_the_papers_loop_and_regen_chunk_the_chunk_loop() {
    let (demos, mut cfg, mut r) = (demos(), config(), renderer());
    cfg.generate.t_max = 20;
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    for (kind, stride) in [(Strategy::Regen, 1), (Strategy::RegenChunk, crate::wam::CHUNK)] {
        let mut s = kind.plugin(&cfg, &model, None).unwrap();
        let mut ctx = StageContext { config: &cfg, stage: 2, demos: &demos, renderer: &mut r, log: &mut log };
        let out = run_stage(s.as_mut(), model.deep_clone().unwrap(), &mut ctx).unwrap();
        assert_eq!(out.replay_episodes.len(), 2, "{kind}: one replay of each previous task");
        assert!(out.replay_episodes.iter().all(|e| e.meta.frame_stride.max(1) as usize == stride), "{kind}");
        let grounded: crate::regen::GroundedReport = out.analyses.get(analyses::GROUNDED).unwrap().unwrap();
        assert_eq!(grounded.count, 2, "{kind}: every replay is grounded");
        let xy: XyPaths = out.analyses.get(analyses::XY).unwrap().unwrap();
        assert_eq!(xy.imagined.len(), out.replay_episodes[0].steps.len(), "{kind}: the first replay's path");
    }
}

#[test]
fn stages_are_reproducible_and_ewc_state_round_trips() {
    let (demos, cfg, mut r) = (demos(), config(), renderer());
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    let mut s = Strategy::Ewc.plugin(&cfg, &model, None).unwrap();
    let mut ctx = StageContext { config: &cfg, stage: 1, demos: &demos, renderer: &mut r, log: &mut log };
    let base = run_stage(s.as_mut(), model, &mut ctx).unwrap();
    let state = s.state_tensors().unwrap().expect("ewc keeps a state");
    // Stage 2 from the saved state (as a resumed run does) trains the same weights.
    let mut resumed = Strategy::Ewc.plugin(&cfg, &base.model, Some(state)).unwrap();
    ctx.stage = 2;
    let a = run_stage(s.as_mut(), base.model.deep_clone().unwrap(), &mut ctx).unwrap();
    let b = run_stage(resumed.as_mut(), base.model, &mut ctx).unwrap();
    assert!(a.train.as_ref().unwrap().last_penalty > 0.0, "the EWC penalty is active in stage 2");
    assert_eq!(weights(&a.model), weights(&b.model));
}

#[test]
fn packnet_prunes_in_the_base_stage_and_evaluates_per_stage_masks() {
    let (demos, cfg, mut r) = (demos(), config(), renderer());
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    let mut s = Strategy::PackNet.plugin(&cfg, &model, None).unwrap();
    let mut ctx = StageContext { config: &cfg, stage: 1, demos: &demos, renderer: &mut r, log: &mut log };
    let base = run_stage(s.as_mut(), model, &mut ctx).unwrap();
    assert!(base.model_changed);
    let check: PruneCheck = base.analyses.get(analyses::PRUNE).unwrap().unwrap();
    let prune = &check.report;
    assert!(prune.pruned > 0 && prune.kept > 0, "{prune:?}");
    assert_eq!(base.train.as_ref().unwrap().steps, 2, "re-trained after pruning");
    assert!(check.before.is_some() && check.pruned.is_some() && check.retrained.is_some(), "{check:?}");
    ctx.stage = 2;
    let out = run_stage(s.as_mut(), base.model, &mut ctx).unwrap();
    let check: PruneCheck = out.analyses.get(analyses::PRUNE).unwrap().unwrap();
    assert_eq!(check.report.stage, 1);
    let reports = evaluate_stage(s.as_ref(), &out.model, &mut ctx).unwrap();
    let groups: Vec<Vec<usize>> = reports.iter().map(|r| r.tasks.iter().map(|t| t.task).collect()).collect();
    assert_eq!(groups, vec![vec![0, 1], vec![2]]);
}

#[test]
fn a_stage_outside_the_plan_or_without_demos_is_an_error() {
    let (demos, cfg, mut r) = (demos(), config(), renderer());
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    let mut s = Strategy::SeqFt.plugin(&cfg, &model, None).unwrap();
    let mut ctx = StageContext { config: &cfg, stage: 3, demos: &demos, renderer: &mut r, log: &mut log };
    assert!(run_stage(s.as_mut(), model.deep_clone().unwrap(), &mut ctx).is_err());
    let only_base: Vec<Episode> = demos.iter().filter(|e| e.meta.task < 2).cloned().collect();
    let mut ctx = StageContext { config: &cfg, stage: 2, demos: &only_base, renderer: &mut r, log: &mut log };
    let e = run_stage(s.as_mut(), model, &mut ctx).err().unwrap();
    assert!(e.to_string().contains("no demonstration"), "{e}");
}

#[test]
fn packnet_retraining_recovers_what_pruning_cost() {
    // Half of a trained tiny model's entries pruned: its loss on its own data rises; re-training the
    // kept entries brings it back most of the way.
    let demos = demos();
    let mut cfg = config();
    cfg.packnet =
        PackNetConfig { prune: Prune::Fraction(0.5), retrain: 60, retrain_lr: None, check_trials: 0 };
    cfg.finetune.lr = 3e-3;
    let mut model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let own: Vec<&Episode> = demos.iter().filter(|e| e.meta.task < 2).collect();
    let set = cfg.sample_set(&model, &own, 1).unwrap();
    let mut trainer = crate::wam::Trainer::new(model, cfg.train_config(150, 3e-3)).unwrap();
    let mut sampler = set.sampler(8, 1).unwrap();
    for _ in 0..150 {
        trainer.step(&sampler.next_batch(&set).unwrap()).unwrap();
    }
    model = trainer.into_model();
    let (mut r, mut log) = (renderer(), |_: &str| {});
    let mut s = Strategy::PackNet.plugin(&cfg, &model, None).unwrap();
    let mut ctx = StageContext { config: &cfg, stage: 1, demos: &demos, renderer: &mut r, log: &mut log };
    let base = run_stage(s.as_mut(), model, &mut ctx).unwrap();
    let check: PruneCheck = base.analyses.get(analyses::PRUNE).unwrap().unwrap();
    let [before, pruned, retrained] = check.loss;
    assert!(check.before.is_none(), "no trials asked");
    assert!(pruned > before, "pruning costs: {:?}", check.loss);
    assert!(retrained < pruned, "re-training recovers: {:?}", check.loss);
    assert!(retrained - before < 0.5 * (pruned - before), "most of the way: {:?}", check.loss);
}

#[test]
fn every_batch_holds_the_replay_fraction_the_protocol_asks() {
    let demos = demos();
    let cfg = config();
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let (mut r, mut log) = (renderer(), |_: &str| {});
    let ctx = StageContext { config: &cfg, stage: 2, demos: &demos, renderer: &mut r, log: &mut log };
    let new: Vec<&Episode> = demos.iter().filter(|e| e.meta.task == 2).collect();
    let replay: Vec<&Episode> = demos.iter().filter(|e| e.meta.task < 2).collect();
    let data = ctx.stage_data(&model, &new, &replay).unwrap();
    let n_new: usize = new.iter().map(|e| e.steps.len()).sum();
    assert_eq!(data.new_samples, n_new, "the new task's samples come first");
    assert_eq!(data.replay_samples(), replay.iter().map(|e| e.steps.len()).sum::<usize>());
    let task_of = |i: usize| if i < data.new_samples { 2 } else { 0 };
    for (mix, batch, want) in [
        (ReplayMix::Fraction(0.5), 8, 4),
        (ReplayMix::Fraction(0.25), 8, 2),
        (ReplayMix::Fraction(0.0), 8, 0),
    ] {
        let mut sampler = MixedSampler::new(&data, batch, mix, 7).unwrap();
        assert_eq!(sampler.replay_per_batch(), want);
        let mut seen_replay = std::collections::BTreeSet::new();
        for _ in 0..40 {
            let idx = sampler.next_indices();
            assert_eq!(idx.len(), batch);
            assert_eq!(idx.iter().filter(|&&i| task_of(i) == 0).count(), want, "{mix:?}");
            seen_replay.extend(idx.into_iter().filter(|&i| i >= data.new_samples));
        }
        if want > 0 {
            assert_eq!(seen_replay.len(), data.replay_samples(), "every replay sample is drawn");
        }
        data.set.batch(&sampler.next_indices(), 0).unwrap();
    }
    // The union draws in proportion to the two sets' sizes; one side alone fills the batch.
    let total = data.set.len() as f64;
    let k = ReplayMix::Union.replay_per_batch(32, data.new_samples, data.replay_samples());
    assert_eq!(k, (32.0 * data.replay_samples() as f64 / total).round() as usize);
    assert_eq!(ReplayMix::Fraction(0.5).replay_per_batch(32, 0, 10), 32);
    assert_eq!(ReplayMix::Fraction(0.5).replay_per_batch(32, 10, 0), 0);
}

#[test]
fn presets_own_every_setting_and_take_the_models_inference_settings() {
    let mut card = crate::wam::WamConfig::small();
    card.inference = crate::wam::InferenceDefaults { exec_horizon: 4, temperature: 0.25 };
    card.flow_steps = 7;
    for preset in Preset::ALL {
        let c = ContinualConfig::preset(preset, Suite::Object, &card);
        c.validate().unwrap();
        assert_eq!((c.eval.exec_horizon, c.eval.temperature, c.eval.flow_steps), (4, 0.25, 7), "{preset}");
        let e = c.eval_config(vec![6], 2);
        assert_eq!((e.exec_horizon, e.predict.temperature, e.predict.steps, e.stage), (4, 0.25, 7, 2));
        assert_eq!(c.replay.mix, ReplayMix::Fraction(config::DEFAULT_REPLAY_FRACTION));
        assert_eq!(preset.name().parse::<Preset>().unwrap(), preset);
    }
    let paper = ContinualConfig::preset(Preset::Paper, Suite::Goal, &card);
    assert_eq!(paper.plan, StagePlan::paper(Suite::Goal));
    assert_eq!((paper.eval.trials, paper.replay.per_task, paper.generate.t_max), (50, 10, 200));
    assert_eq!(paper.finetune, config::PAPER_FINETUNE);
    let kitchen = ContinualConfig::preset(Preset::Quick, Suite::Kitchen, &card);
    assert_eq!(kitchen.plan.len(), 3);
    for bad in [
        ContinualConfig {
            replay: ReplayConfig { mix: ReplayMix::Fraction(1.5), ..paper.replay },
            ..paper.clone()
        },
        ContinualConfig { finetune: FinetuneConfig { lr: 0.0, ..paper.finetune }, ..paper.clone() },
        ContinualConfig { eval: StageEvalConfig { exec_horizon: 17, ..paper.eval }, ..paper.clone() },
        ContinualConfig { suite: Suite::Object, ..paper.clone() },
        ContinualConfig { replay: ReplayConfig { seed_phases: 0, ..paper.replay }, ..paper.clone() },
        ContinualConfig {
            replay: ReplayConfig { seed_phases: crate::wam::CHUNK + 1, ..paper.replay },
            ..paper.clone()
        },
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
    }
    assert!("fast".parse::<Preset>().is_err());
    // One seed phase is the paper's and what a plan written before the setting existed reads as.
    assert_eq!(paper.replay.seed_phases, 1);
    let mut v = serde_json::to_value(paper.replay).unwrap();
    v.as_object_mut().unwrap().remove("seed_phases");
    assert_eq!(serde_json::from_value::<ReplayConfig>(v).unwrap(), paper.replay);
}

#[test]
fn two_seed_phases_start_every_other_regen_chain_half_a_chunk_into_a_demonstration() {
    let (demos, mut cfg, mut r) = (demos(), config(), renderer());
    cfg.generate.t_max = 20;
    cfg.replay.per_task = 2;
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let half = crate::wam::CHUNK / 2;
    let new: Vec<&Episode> = demos.iter().filter(|e| e.meta.task == 2).collect();
    let firsts = |c: &ContinualConfig, r: &mut Renderer| {
        let mut log = |_: &str| {};
        let mut s = Strategy::RegenChunk.plugin(c, &model, None).unwrap();
        let mut ctx = StageContext { config: c, stage: 2, demos: &demos, renderer: r, log: &mut log };
        let out = run_stage(s.as_mut(), model.deep_clone().unwrap(), &mut ctx).unwrap();
        out.replay_episodes.iter().map(|e| e.steps[0].obs.clone()).collect::<Vec<_>>()
    };
    let one = firsts(&cfg, &mut r);
    cfg.replay.seed_phases = 2;
    let two = firsts(&cfg, &mut r);
    // Chains c = 0..4 (tasks 0, 1 x 2 replays) take seed c of [demo 0 at 0, demo 0 at H/2, demo 1
    // at 0, demo 1 at H/2] with two phases, and demo c mod 2 at step 0 with one.
    assert_eq!(
        one,
        vec![
            new[0].steps[0].obs.clone(),
            new[1].steps[0].obs.clone(),
            new[0].steps[0].obs.clone(),
            new[1].steps[0].obs.clone()
        ]
    );
    assert_eq!(
        two,
        vec![
            new[0].steps[0].obs.clone(),
            new[0].steps[half].obs.clone(),
            new[1].steps[0].obs.clone(),
            new[1].steps[half].obs.clone()
        ]
    );
}

#[test]
fn the_residual_screen_keeps_inconsistent_chunk_replays_out_and_files_what_it_did() {
    let (demos, mut cfg, mut r) = (demos(), config(), renderer());
    cfg.generate.t_max = 40;
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let mut log = |_: &str| {};
    let mut run = |c: &ContinualConfig, r: &mut Renderer| {
        let mut s = Strategy::RegenChunk.plugin(c, &model, None).unwrap();
        let mut ctx = StageContext { config: c, stage: 2, demos: &demos, renderer: r, log: &mut log };
        run_stage(s.as_mut(), model.deep_clone().unwrap(), &mut ctx).unwrap()
    };
    let all = run(&cfg, &mut r);
    assert_eq!(all.replay_episodes.len(), 2);
    assert!(all.analyses.get::<crate::regen::Consistency>(analyses::CONSISTENCY).unwrap().is_none());
    // An untrained model's imagined hand is nowhere near its commands: a 1 micron tolerance keeps
    // nothing, a 100 m one everything; the screen is filed either way.
    for (tol, kept) in [(1e-6, 0), (100.0, 2)] {
        cfg.replay.max_residual = Some(tol);
        let out = run(&cfg, &mut r);
        let s: crate::regen::Consistency = out.analyses.get(analyses::CONSISTENCY).unwrap().unwrap();
        assert_eq!((s.kept, s.dropped, out.replay_episodes.len()), (kept, 2 - kept, kept), "tolerance {tol}");
        let grounded: crate::regen::GroundedReport = out.analyses.get(analyses::GROUNDED).unwrap().unwrap();
        assert_eq!(grounded.count, 2, "every generated replay is still grounded");
    }
    cfg.replay.max_residual = Some(-1.0);
    assert!(cfg.validate().is_err());
}

#[test]
fn rar_keeps_only_successes_when_asked() {
    let demos = demos();
    let mut cfg = config();
    cfg.replay.per_task = 2;
    let model = tiny_model(&demos.iter().collect::<Vec<_>>());
    let (mut r, mut log) = (renderer(), |_: &str| {});
    for only in [false, true] {
        cfg.replay.rar_success_only = only;
        let mut s = Strategy::Rar.plugin(&cfg, &model, None).unwrap();
        let mut ctx = StageContext { config: &cfg, stage: 2, demos: &demos, renderer: &mut r, log: &mut log };
        let replay = s.replay(&model, &mut ctx).unwrap();
        // A tiny untrained model succeeds at nothing in 8 steps.
        assert_eq!(replay.successes, 0);
        assert_eq!(replay.episodes.len(), if only { 0 } else { 4 }, "success only: {only}");
    }
}
