//! Tests of the stage runner and the strategy plugins on a tiny model and synthetic demonstrations.

use super::*;
use crate::data::Episode;
use crate::regen::GenerateConfig;
use crate::render::Renderer;
use crate::suites::Suite;
use crate::wam::LoraConfig;
use crate::wam::tests_model::{episode, tiny_model};

fn demos() -> Vec<Episode> {
    (0..3).flat_map(|k| [episode(20, k, true, 32), episode(18, k, true, 32)]).collect()
}

fn config() -> ContinualConfig {
    ContinualConfig {
        suite: Suite::Goal,
        plan: StagePlan { suite: Suite::Goal, stages: vec![vec![0, 1], vec![2]] },
        trials: 1,
        eval_batch: 4,
        step_budget: Some(8),
        exec_horizon: 8,
        iters: 3,
        batch: 4,
        lr: 1e-3,
        lora_lr: 1e-3,
        aug_copies: 0,
        replays: 1,
        generate: GenerateConfig::default(),
        ewc: EwcConfig { fisher_samples: 4, ..EwcConfig::default() },
        lora: LoraConfig::default(),
        packnet_prune: 0.5,
        packnet_retrain: 2,
        seed: 3,
    }
}

fn renderer() -> Renderer {
    pollster::block_on(Renderer::new(32)).unwrap_or_else(|e| panic!("no wgpu renderer ({e})"))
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
        assert_eq!(out.trajectories.len(), 2, "{kind}: one replay of each previous task");
        assert!(out.trajectories.iter().all(|t| t.frame_stride == stride), "{kind}");
        assert!(out.replay_episodes.iter().all(|e| e.meta.frame_stride as usize == stride), "{kind}");
        assert_eq!(out.grounded.as_ref().unwrap().count, 2, "{kind}: every replay is grounded");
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
    let prune = base.prune.as_ref().unwrap();
    assert!(prune.pruned > 0 && prune.kept > 0, "{prune:?}");
    assert_eq!(base.train.as_ref().unwrap().steps, 2, "re-trained after pruning");
    ctx.stage = 2;
    let out = run_stage(s.as_mut(), base.model, &mut ctx).unwrap();
    assert_eq!(out.prune.as_ref().unwrap().stage, 1);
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
