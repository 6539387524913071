//! Tests of the strategies' distinctive mechanisms.

use std::collections::HashMap;

use candle_core::Tensor;

use super::drift::Probe;
use super::*;
use crate::data::{Episode, Observation};
use crate::suites::Suite;
use crate::wam::tests_model::{episode, tiny_model};
use crate::wam::{CandleWam, LoraConfig, PredictOptions, TrainConfig, Trainer, WorldActionModel};

fn eps() -> Vec<Episode> {
    vec![episode(24, 0, true, 32), episode(20, 1, false, 32), episode(18, 2, true, 32)]
}

fn train_cfg() -> TrainConfig {
    TrainConfig { lr: 3e-3, warmup_steps: 1, total_steps: 10, weight_decay: 0.1, ..Default::default() }
}

fn weights(model: &CandleWam) -> HashMap<String, Vec<f32>> {
    model
        .named_trainable_vars()
        .unwrap()
        .into_iter()
        .map(|(k, v)| (k, v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect()
}

fn predict(model: &CandleWam, obs: &[Observation]) -> Vec<f32> {
    let instr = vec!["open the drawer"; obs.len()];
    let opts = PredictOptions { steps: 2, seed: 5, temperature: 1.0 };
    model
        .predict(obs, &instr, &opts)
        .unwrap()
        .iter()
        .flat_map(|p| p.actions.iter().flatten().copied().chain([p.value]))
        .collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn train(trainer: &mut Trainer, episodes: &[Episode], steps: usize) {
    let set = trainer.model().sample_set(&episodes.iter().collect::<Vec<_>>()).unwrap();
    let mut sampler = set.sampler(4, 3).unwrap();
    trainer.train(&set, &mut sampler, steps, &mut |_, _| {}).unwrap();
}

#[test]
fn strategy_names_and_lists() {
    assert_eq!(Strategy::parse_list("all").unwrap().len(), 9);
    assert_eq!(Strategy::parse_list("seq-ft, regen").unwrap(), vec![Strategy::SeqFt, Strategy::Regen]);
    assert!(Strategy::parse_list("regen,regen").is_err());
    assert!(Strategy::parse_list("").is_err());
    let err = "foo".parse::<Strategy>().unwrap_err().to_string();
    assert!(err.contains("packnet"), "{err}");
    for s in Strategy::ALL {
        assert_eq!(s.name().parse::<Strategy>().unwrap(), s);
        assert_eq!(serde_json::to_string(&s).unwrap(), format!("\"{}\"", s.name()));
    }
    assert!(Strategy::Er.replays() && !Strategy::Er.generates() && Strategy::RegenDagger.generates());
    assert!(Strategy::RegenChunk.replays() && Strategy::RegenChunk.generates());
    assert_eq!((Strategy::RegenChunk.name(), Strategy::RegenChunk.label()), ("regen-chunk", "ReGen-chunk"));
}

#[test]
fn stage_plans_follow_the_paper() {
    let plan = StagePlan::paper(Suite::Goal);
    assert_eq!(plan.len(), 5);
    assert_eq!(plan.stages[4], vec![9]);
    assert_eq!(plan.previous(2), vec![0, 1, 2, 3, 4, 5, 6]);
    assert_eq!(plan.stage_of(7), Some(2));
    let kitchen = StagePlan::paper(Suite::Kitchen);
    assert_eq!(kitchen.stages, vec![vec![0], vec![1], vec![2]]);
    assert_eq!(StagePlan::first_stages(Suite::Object, 3).unwrap().len(), 3);
    assert!(StagePlan::first_stages(Suite::Object, 6).is_err());
    assert!(StagePlan::first_stages(Suite::Object, 0).is_err());
}

#[test]
fn er_replays_the_first_demos_of_previous_tasks_only() {
    let mut demos = Vec::new();
    for task in 0..3 {
        for init in (0..5).rev() {
            let mut e = episode(4, task, true, 32);
            e.meta.task = task;
            e.meta.init_id = Some(init);
            demos.push(e);
        }
    }
    let chosen = select_real_replay(&demos, &[0, 2], 2);
    let picked: Vec<_> = chosen.iter().map(|e| (e.meta.task, e.meta.init_id.unwrap())).collect();
    assert_eq!(picked, vec![(0, 0), (0, 1), (2, 0), (2, 1)]);
}

#[test]
fn ewc_penalty_is_zero_at_the_anchor_and_grows_with_the_fisher() {
    let e = eps();
    let refs: Vec<_> = e.iter().collect();
    let model = tiny_model(&refs);
    let set = model.sample_set(&refs).unwrap();
    let mut ewc = Ewc::new(EwcConfig { lambda: 10.0, gamma: 0.5, fisher_samples: 4 });
    let vars = model.named_trainable_vars().unwrap();
    assert!(!ewc.is_active());
    let fisher = ewc.estimate_fisher(&model, &set, 1).unwrap();
    assert_eq!(fisher.len(), vars.len(), "every trainable tensor gets a Fisher");
    let total: f32 = fisher.values().map(|f| f.sum_all().unwrap().to_scalar::<f32>().unwrap()).sum();
    assert!(total > 0.0 && total.is_finite());
    ewc.consolidate(&model, fisher.clone()).unwrap();
    assert!(ewc.penalty(&vars).unwrap().to_scalar::<f32>().unwrap().abs() < 1e-12);
    // Move every weight by 0.01: the penalty is lambda/2 * sum(F) * 1e-4.
    for (_, v) in &vars {
        v.set(&(v.as_tensor() + 0.01).unwrap()).unwrap();
    }
    let p1 = ewc.penalty(&vars).unwrap().to_scalar::<f32>().unwrap();
    let expected = 0.5 * 10.0 * total * 1e-4;
    assert!((p1 - expected).abs() / expected < 1e-3, "{p1} vs {expected}");
    // A second consolidation with the same anchor: F = 0.5 F + 2 F = 2.5 F, so 2.5x the penalty.
    let doubled: HashMap<String, Tensor> =
        fisher.iter().map(|(k, v)| (k.clone(), (v * 2.0).unwrap())).collect();
    let anchor_then = ewc.to_tensors();
    let mut ewc2 = Ewc::from_tensors(ewc.cfg, anchor_then).unwrap();
    let restore: Vec<_> = vars.iter().map(|(_, v)| (v.as_tensor() - 0.01).unwrap()).collect();
    for ((_, v), r) in vars.iter().zip(&restore) {
        v.set(r).unwrap();
    }
    ewc2.consolidate(&model, doubled).unwrap();
    for (_, v) in &vars {
        v.set(&(v.as_tensor() + 0.01).unwrap()).unwrap();
    }
    let p2 = ewc2.penalty(&vars).unwrap().to_scalar::<f32>().unwrap();
    assert!((p2 / p1 - 2.5).abs() < 1e-3, "{p2} / {p1}");
    assert!((ewc2.fisher_total().unwrap() / f64::from(total) - 2.5).abs() < 1e-3);
}

#[test]
fn ewc_keeps_weights_near_the_anchor() {
    let e = eps();
    let refs: Vec<_> = e.iter().collect();
    // Fisher-weighted squared distance from the anchor after a few steps on other data.
    let drift = |lambda: f64| {
        let model = tiny_model(&refs);
        let mut ewc = Ewc::new(EwcConfig { lambda, gamma: 0.9, fisher_samples: 4 });
        let set = model.sample_set(&refs).unwrap();
        let f = ewc.estimate_fisher(&model, &set, 2).unwrap();
        ewc.consolidate(&model, f).unwrap();
        let hook = ewc.hook(&model).unwrap();
        let cfg = TrainConfig { weight_decay: 0.0, lr: 1e-3, ..train_cfg() };
        let mut trainer = Trainer::new(model, cfg).unwrap();
        trainer.set_hook(Box::new(hook));
        train(&mut trainer, &e[1..], 12);
        let vars = trainer.model().named_trainable_vars().unwrap();
        let mut measure = ewc.clone();
        measure.cfg.lambda = 2.0;
        measure.penalty(&vars).unwrap().to_scalar::<f32>().unwrap()
    };
    let free = drift(0.0);
    let held = drift(1e9);
    assert!(held < 0.5 * free, "EWC drift {held} vs unregularised {free}");
}

#[test]
fn packnet_prunes_freezes_and_restores_each_stage() {
    let e = eps();
    let refs: Vec<_> = e.iter().collect();
    let model = tiny_model(&refs);
    let mut net = PackNet::new(&model).unwrap();
    let r0 = net.prune_stage(&model, 0, 0.75).unwrap();
    assert_eq!(r0.kept + r0.pruned, r0.free_before);
    let expected: usize = model
        .named_trainable_vars()
        .unwrap()
        .iter()
        .filter(|(k, _)| packnet::is_prunable(k))
        .map(|(_, v)| (v.elem_count() as f64 * 0.75).round() as usize)
        .sum();
    assert_eq!(r0.pruned, expected, "75% of every layer");
    assert_eq!(net.owned_by(0), r0.kept);
    let after_prune = weights(&model);
    let zeros: usize = after_prune
        .iter()
        .filter(|(k, _)| packnet::is_prunable(k))
        .map(|(_, v)| v.iter().filter(|x| **x == 0.0).count())
        .sum();
    assert!(zeros >= r0.pruned);
    let probe: Vec<Observation> = e[0].steps[..3].iter().map(|s| s.obs.clone()).collect();
    let stage0 = predict(&model, &probe);
    // Stage 1 trains only free entries; owned entries and biases stay bit-identical.
    let hook = net.hook(&model, 1).unwrap();
    let mut trainer = Trainer::new(model, train_cfg()).unwrap();
    trainer.set_hook(Box::new(hook));
    train(&mut trainer, &e[1..], 5);
    let model = trainer.into_model();
    let trained = weights(&model);
    let state = net.to_tensors().unwrap();
    let mut changed_free = 0;
    for (name, w) in &trained {
        let old = &after_prune[name];
        if packnet::is_prunable(name) {
            let owners = state[&format!("owner.{name}")].to_vec1::<u8>().unwrap();
            for ((o, a), b) in owners.iter().zip(old).zip(w) {
                if *o == 0 {
                    assert_eq!(a.to_bits(), b.to_bits(), "{name}: owned entry moved");
                } else if a != b {
                    changed_free += 1;
                }
            }
        } else {
            assert_eq!(old, w, "{name}: non-matrix parameter moved after the base stage");
        }
    }
    assert!(changed_free > 0, "free entries trained");
    let r1 = net.prune_stage(&model, 1, 0.75).unwrap();
    assert_eq!(r1.free_before, r0.pruned);
    // Stage-0 tasks see exactly the stage-0 network.
    let masked = net.masked_for_stage(&model, 0).unwrap();
    assert!(max_diff(&predict(&masked, &probe), &stage0) < 1e-5);
    assert!(max_diff(&predict(&model, &probe), &stage0) > 1e-4, "stage 1 changed the full model");
    let back = PackNet::from_tensors(&model, &net.to_tensors().unwrap()).unwrap();
    assert_eq!(back, net);
    assert!(net.clone().prune_stage(&model, 2, 1.0).is_err());
}

#[test]
fn the_by_tasks_prune_rule_gives_every_task_the_same_share() {
    let plan = StagePlan::paper(Suite::Goal); // 6 base tasks, then one per stage
    let rule = Prune::Rule(PruneRule::ByTasks);
    let fractions: Vec<f64> = (1..=plan.len()).map(|s| rule.fraction(&plan, s)).collect();
    let want = [0.4, 0.75, 2.0 / 3.0, 0.5, 0.0];
    assert!(fractions.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{fractions:?}");
    // Kept shares of the whole network: 6/10, then 1/10 per task.
    let mut free = 1.0;
    for (s, f) in fractions.iter().enumerate() {
        let kept = free * (1.0 - f);
        let tasks = plan.stages[s].len() as f64;
        assert!((kept - tasks / 10.0).abs() < 1e-12, "stage {}: keeps {kept}", s + 1);
        free -= kept;
    }
    assert_eq!(Prune::Fraction(0.3).fraction(&plan, 4), 0.3);
    // The plan's JSON: a number or the rule's name, both ways.
    for p in [rule, Prune::Fraction(0.75)] {
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<Prune>(&json).unwrap(), p, "{json}");
        assert_eq!(p.to_string().parse::<Prune>().unwrap(), p);
    }
    assert_eq!(serde_json::to_string(&rule).unwrap(), "\"by-tasks\"");
    assert!("1.0".parse::<Prune>().is_err() && "tasks".parse::<Prune>().is_err());
}

#[test]
fn lora_starts_neutral_trains_only_adapters_and_merges_exactly() {
    let e = eps();
    let refs: Vec<_> = e.iter().collect();
    let mut model = tiny_model(&refs);
    let probe: Vec<Observation> = e[1].steps[..2].iter().map(|s| s.obs.clone()).collect();
    let base_pred = predict(&model, &probe);
    let base_w = weights(&model);
    let vars = model.attach_lora(&LoraConfig { rank: 4, alpha: 8.0, seed: 1 }).unwrap();
    assert!(vars.iter().all(|(k, _)| k.starts_with("lora.")));
    assert!(max_diff(&predict(&model, &probe), &base_pred) < 1e-6, "fresh adapters change nothing");
    // Every adapter variable receives a gradient.
    let set = model.sample_set(&refs).unwrap();
    let grads = model.loss(&set.batch(&[0, 5, 9], 1).unwrap()).unwrap().backward().unwrap();
    for (k, v) in &vars {
        assert!(grads.get(v.as_tensor()).is_some(), "{k} has no gradient");
    }
    let mut trainer = Trainer::with_vars(model, train_cfg(), vars).unwrap();
    train(&mut trainer, &e, 5);
    let mut model = trainer.into_model();
    assert_eq!(weights(&model), base_w, "base weights are frozen under LoRA");
    let adapted = predict(&model, &probe);
    assert!(max_diff(&adapted, &base_pred) > 1e-4);
    let n = model.merge_lora().unwrap();
    assert_eq!(
        n,
        model.named_trainable_vars().unwrap().iter().filter(|(k, _)| k.ends_with(".weight")).count()
    );
    assert!(max_diff(&predict(&model, &probe), &adapted) < 1e-3, "merge keeps the function");
    assert_eq!(model.merge_lora().unwrap(), 0);
    assert!(Trainer::with_vars(model, train_cfg(), Vec::new()).is_err());
}

#[test]
fn drift_is_zero_for_the_same_model_and_grows_with_fine_tuning() {
    let e = eps();
    let refs: Vec<_> = e.iter().collect();
    let model = tiny_model(&refs);
    let probes: Vec<Probe<'_>> = e
        .iter()
        .map(|ep| Probe {
            task: ep.meta.task,
            instruction: &ep.meta.instruction,
            obs: ep.steps.iter().step_by(6).map(|s| s.obs.clone()).collect(),
        })
        .collect();
    let base = task_centroids(&model, &probes, 3).unwrap();
    assert_eq!(base.len(), 3);
    let copy = model.deep_clone().unwrap();
    assert!(action_drift(&base, &task_centroids(&copy, &probes, 3).unwrap()).unwrap() < 1e-6);
    let mut trainer = Trainer::new(copy, train_cfg()).unwrap();
    train(&mut trainer, &e[2..], 5);
    let tuned = task_centroids(trainer.model(), &probes, 3).unwrap();
    assert!(action_drift(&base, &tuned).unwrap() > 1e-3);
    assert!(action_drift(&base, &Default::default()).is_err());
}
