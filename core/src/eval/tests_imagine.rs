//! Open-loop imagination metrics on synthetic episodes (no renderer needed).

use super::imagine::sample_steps;
use super::*;
use crate::data::{Episode, EpisodeMeta, Image, NormStats, Observation, Source, Step};
use crate::error::Result;
use crate::wam::value::{GAMMA, future_index, value_target};
use crate::wam::{CHUNK, PredictOptions, Prediction, WorldActionModel};

const RES: u32 = 16;

/// A frame whose bright square moves with `t` over a background tinted by `hue`.
fn frame(hue: u8, t: usize) -> Image {
    let mut img = Image::new(RES, RES);
    let x0 = (t as u32) % (RES - 4);
    for y in 0..RES {
        for x in 0..RES {
            let i = ((y * RES + x) * 3) as usize;
            let inside = (x0..x0 + 4).contains(&x) && (4..8).contains(&y);
            img.data[i..i + 3].copy_from_slice(&if inside { [250, 30, 200] } else { [hue, 90, 255 - hue] });
        }
    }
    img
}

fn episode(k: usize, task: usize, len: usize, success: bool) -> Episode {
    let steps = (0..len)
        .map(|t| {
            let s = t as f32 * 0.01;
            let obs = Observation {
                agentview: frame(40 + 50 * task as u8, t),
                wrist: frame(200 - 30 * task as u8, 2 * t),
                proprio: [0.3 + s, 0.1 * k as f32, 0.2 - s, 0.0, 0.0, 0.0, 1.0, 0.02, -0.02],
            };
            let action = [
                (s * 5.0).sin(),
                0.1 * task as f32,
                -0.3,
                0.0,
                0.05,
                0.0,
                if t > len / 2 { 1.0 } else { -1.0 },
            ];
            Step { obs, action, value: None, state: None }
        })
        .collect();
    let meta = EpisodeMeta {
        instruction: format!("task number {task}"),
        suite: "goal".into(),
        task,
        init_id: Some(task as u64),
        source: Source::Demo,
        stage: 0,
        success,
        control_hz: 20.0,
        frame_stride: 1,
    };
    Episode { meta, init_state: None, steps }
}

fn episodes() -> Vec<Episode> {
    vec![episode(0, 2, 40, true), episode(1, 0, 25, true), episode(2, 2, 9, false)]
}

/// Knows the episodes: predicts exactly the recorded future, actions and value target.
struct Truth(Vec<Episode>);

impl Truth {
    fn find(&self, o: &Observation, instr: &str) -> (&Episode, usize) {
        self.0
            .iter()
            .filter(|e| e.meta.instruction == instr)
            .find_map(|e| e.steps.iter().position(|s| s.obs == *o).map(|t| (e, t)))
            .expect("observation of a known episode")
    }
}

impl crate::wam::Policy for Truth {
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

impl WorldActionModel for Truth {
    fn predict(&self, obs: &[Observation], instr: &[&str], _: &PredictOptions) -> Result<Vec<Prediction>> {
        Ok(obs
            .iter()
            .zip(instr)
            .map(|(o, i)| {
                let (ep, t) = self.find(o, i);
                let len = ep.steps.len();
                Prediction {
                    actions: (0..CHUNK).map(|h| ep.steps[(t + h).min(len - 1)].action).collect(),
                    future: ep.steps[future_index(t, len, CHUNK)].obs.clone(),
                    value: value_target(t, len, ep.meta.success, CHUNK, GAMMA),
                }
            })
            .collect())
    }
}

/// Predicts that nothing changes (and zero actions, value 0.5).
struct Copy;

impl crate::wam::Policy for Copy {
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

impl WorldActionModel for Copy {
    fn predict(&self, obs: &[Observation], _: &[&str], _: &PredictOptions) -> Result<Vec<Prediction>> {
        Ok(obs
            .iter()
            .map(|o| Prediction { actions: vec![[0.0; 7]; CHUNK], future: o.clone(), value: 0.5 })
            .collect())
    }
}

fn stats(eps: &[Episode]) -> NormStats {
    NormStats::from_episodes(&eps.iter().collect::<Vec<_>>()).unwrap()
}

#[test]
fn samples_are_strided_and_evenly_thinned() {
    let eps = episodes();
    let all = sample_steps(&eps, 8, 1000);
    assert_eq!(all.len(), 5 + 4 + 2);
    assert_eq!(&all[..6], &[(0, 0), (0, 8), (0, 16), (0, 24), (0, 32), (1, 0)]);
    let thin = sample_steps(&eps, 8, 4);
    assert_eq!(thin, vec![all[0], all[2], all[5], all[8]]);
    assert_eq!(sample_steps(&eps, 1, 10_000).len(), 74);
}

#[test]
fn a_perfect_model_scores_perfectly_and_a_copy_model_scores_the_baseline() {
    let eps = episodes();
    let st = stats(&eps);
    let cfg = ImagineConfig { max_batch: 3, ..ImagineConfig::default() };
    let mut calls = Vec::new();
    let r = imagine(&Truth(eps.clone()), &eps, &st, &cfg, &mut |d, n| calls.push((d, n))).unwrap();
    assert_eq!(calls, vec![(3, 11), (6, 11), (9, 11), (11, 11)]);
    let m = r.metrics;
    assert_eq!((r.episodes, m.samples, r.suite.as_str()), (3, 11, "goal"));
    assert_eq!((m.psnr_agentview, m.psnr_wrist, m.psnr), (100.0, 100.0, 100.0));
    assert_eq!((m.proprio_error_m, m.action_mse, m.action_mse_chunk), (0.0, 0.0, 0.0));
    assert!(m.value_mae < 1e-7, "{m:?}");
    assert!(m.psnr_copy < 40.0, "the square moves between t and t+H: {m:?}");
    assert_eq!(
        r.tasks.iter().map(|t| (t.task, t.episodes, t.metrics.samples)).collect::<Vec<_>>(),
        vec![(0, 1, 4), (2, 2, 7)]
    );

    let c = imagine(&Copy, &eps, &st, &cfg, &mut |_, _| {}).unwrap().metrics;
    assert!((c.psnr - c.psnr_copy).abs() < 1e-5, "{c:?}");
    assert!((c.psnr_copy - m.psnr_copy).abs() < 1e-12);
    assert!(c.proprio_error_m > 0.0 && c.action_mse > 0.0 && c.value_mae > 0.0);
    // Sample 0 of episode 0: the future frame is t = 16, 0.16 m away along x and z.
    let one =
        imagine(&Copy, &eps[..1], &st, &ImagineConfig { max_samples: 1, ..cfg }, &mut |_, _| {}).unwrap();
    assert!((one.metrics.proprio_error_m - (2.0f64 * 0.16 * 0.16).sqrt()).abs() < 1e-5, "{:?}", one.metrics);
    let target = f64::from(value_target(0, 40, true, CHUNK, GAMMA));
    assert!((one.metrics.value_mae - (0.5 - target).abs()).abs() < 1e-6);
}

#[test]
fn imagine_report_json_and_errors() {
    let eps = episodes();
    let st = stats(&eps);
    let r = imagine(&Copy, &eps, &st, &ImagineConfig::default(), &mut |_, _| {}).unwrap();
    let v = serde_json::to_value(&r).unwrap();
    for key in
        ["psnr", "psnr_agentview", "psnr_wrist", "proprio_error_m", "action_mse", "value_mae", "samples"]
    {
        assert!(v[key].is_number(), "{key}: {v}");
        assert!(v["tasks"][0][key].is_number(), "{key}: {v}");
    }
    assert_eq!(v["config"]["every"], 8);
    assert_eq!(serde_json::from_value::<ImagineReport>(v).unwrap(), r);

    struct Big;
    impl crate::wam::Policy for Big {
        fn resolution(&self) -> u32 {
            32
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

    impl WorldActionModel for Big {
        fn predict(&self, _: &[Observation], _: &[&str], _: &PredictOptions) -> Result<Vec<Prediction>> {
            unreachable!()
        }
    }
    let e = imagine(&Big, &eps, &st, &ImagineConfig::default(), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("16x16"), "{e}");
    assert!(imagine(&Copy, &[], &st, &ImagineConfig::default(), &mut |_, _| {}).is_err());
    let zero = ImagineConfig { max_batch: 0, ..ImagineConfig::default() };
    assert!(imagine(&Copy, &eps, &st, &zero, &mut |_, _| {}).is_err());
}
