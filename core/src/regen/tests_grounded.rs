//! Grounded-check and ReGen-dagger tests (16x16 renders): a fake WAM that knows an expert run
//! imagines exactly that run, which re-executes to a grounded success with perfect PSNR.

use super::*;
use crate::data::{Image, Observation};
use crate::error::Result;
use crate::render::Renderer;
use crate::suites::{Split, Suite, TaskId, render_states, run_expert};
use crate::wam::{CHUNK, PredictOptions, Prediction, WorldActionModel};

const RES: u32 = 16;

fn renderer() -> Renderer {
    crate::render::test_renderer(RES)
}

/// Knows one expert run (rendered observations and actions): from observation `o_t` it predicts
/// the expert's chunk from `t`, the real `o_{t+H}` and value 1 over the last 3 steps.
struct Oracle {
    obs: Vec<Observation>,
    actions: Vec<[f32; 7]>,
}

impl crate::wam::Policy for Oracle {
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

impl WorldActionModel for Oracle {
    fn predict(&self, obs: &[Observation], _: &[&str], _: &PredictOptions) -> Result<Vec<Prediction>> {
        let n = self.obs.len();
        Ok(obs
            .iter()
            .map(|o| match self.obs.iter().position(|x| x == o) {
                Some(t) => Prediction {
                    actions: (0..CHUNK).map(|h| self.actions[(t + h).min(n - 1)]).collect(),
                    future: self.obs[(t + CHUNK).min(n - 1)].clone(),
                    value: if t + 3 >= n { 1.0 } else { 0.5 },
                },
                None => Prediction { actions: vec![[0.0; 7]; CHUNK], future: o.clone(), value: 0.0 },
            })
            .collect())
    }
}

#[test]
fn an_expert_oracle_imagines_the_expert_run_which_grounds_to_success() {
    let suite = Suite::Goal;
    let prev = suite.task(TaskId(7)).unwrap();
    // The seed is a "current task" (goal task 0) scene: Goal tasks share one scene.
    let init = suite.init_state(TaskId(0), Split::Train, 2).unwrap();
    let run = run_expert(&prev, init, 300, 0.0, 3);
    assert!(run.success, "the expert turns the stove on");
    let mut r = renderer();
    let mut world = prev.build_world(init);
    let frames = pollster::block_on(render_states(&mut world, &run.states, &mut r)).unwrap();
    let obs: Vec<Observation> = frames
        .into_iter()
        .zip(&run.states)
        .map(|((agentview, wrist), s)| {
            world.set_state(s);
            Observation { agentview, wrist, proprio: world.proprio() }
        })
        .collect();
    let oracle = Oracle { obs: obs.clone(), actions: run.actions.clone() };
    let seed = Seed {
        frames: obs[..CHUNK].to_vec(),
        origin: SeedOrigin {
            task: 0,
            init: Some(init),
            state: Some(run.states[0].clone()),
            init_id: Some(2),
        },
    };
    let cfg = GenerateConfig::default();
    let seeds = [seed];
    let chains = plan_chains(suite, &[7], 2, &seeds, SeedPolicy::Shared).unwrap();
    let trajs = generate(&oracle, &cfg, &seeds, &chains, &mut |_| {}).unwrap();
    for tr in &trajs {
        assert!(tr.stopped_by_value);
        assert_eq!(tr.len(), run.len(), "stops at the expert's last step");
        assert_eq!(tr.steps.iter().map(|s| s.action).collect::<Vec<_>>(), run.actions);
        assert!(tr.steps.iter().zip(&obs).all(|(s, o)| s.obs == *o), "imagines the real frames");
    }
    let mut calls = Vec::new();
    let report = ground_blocking(suite, &trajs, &mut r, &mut |d, n| calls.push((d, n))).unwrap();
    assert_eq!(calls, vec![(1, 2), (2, 2)]);
    assert_eq!((report.count, report.grounded_success_rate, report.imagined_success_rate), (2, 1.0, 1.0));
    assert_eq!((report.agreement, report.imagined_only_rate, report.fallback_worlds), (1.0, 0.0, 0));
    let g = &report.trajectories[0];
    assert_eq!(g.seeded_from, SeededFrom::Seed);
    assert_eq!(g.grounded_step, Some(run.len() - 1));
    assert_eq!(g.psnr, Some(100.0), "re-rendered frames equal the imagined ones");
    assert_eq!(report.tasks[0].task, 7);
    assert!(g.per_step.iter().all(|c| c.ee_error < 1e-6 && c.psnr_wrist == 100.0), "no drift");
    assert_eq!((g.per_step.len(), g.diverged_at, report.diverged_rate), (run.len(), None, 0.0));
    assert_eq!(report.curve.len(), run.len());
    assert_eq!((report.curve[5].t, report.curve[5].count), (5, 2));
    let v = serde_json::to_value(&report).unwrap();
    assert_eq!(v["trajectories"][0]["seeded_from"]["kind"], "seed");
    assert_eq!(serde_json::from_value::<GroundedReport>(v).unwrap(), report);

    // The chunk loop: one query per block from the fed-back frame, every action of its chunk.
    let chunk = GenerateConfig { feedback: FeedbackLoop::Chunk, window: 1, ..cfg };
    let trajs = generate(&oracle, &chunk, &seeds, &chains, &mut |_| {}).unwrap();
    let n = run.len();
    for tr in &trajs {
        let blocks = (tr.len() - 1) / CHUNK;
        assert!(blocks * CHUNK >= n, "the oracle's blocks cover the expert run ({} steps)", tr.len());
        for (t, s) in tr.steps[..blocks * CHUNK].iter().enumerate() {
            assert_eq!(s.action, run.actions[t.min(n - 1)], "step {t}");
            assert_eq!(s.obs, obs[(t - t % CHUNK).min(n - 1)], "step {t} holds its block's frame");
        }
    }
    let report = ground_blocking(suite, &trajs, &mut r, &mut |_, _| {}).unwrap();
    assert_eq!(report.grounded_success_rate, 1.0);
    let g = &report.trajectories[0];
    assert!(g.per_step.iter().all(|c| c.t % CHUNK == 0), "only the blocks' own frames are compared");
    assert!(
        g.per_step[..g.per_step.len() - 1].iter().all(|c| c.ee_error < 1e-6 && c.psnr_agentview == 100.0)
    );

    // Rendered feedback: the oracle recognises the renders of the recorded actions, so the control
    // equals the imagined loop, action for action.
    let rendered =
        generate_rendered_blocking(&oracle, &chunk, suite, &seeds, &chains, &mut r, &mut |_| {}).unwrap();
    for (a, b) in rendered.iter().zip(&trajs) {
        assert_eq!(
            a.steps.iter().map(|s| s.action).collect::<Vec<_>>(),
            b.steps.iter().map(|s| s.action).collect::<Vec<_>>()
        );
    }
    let control = ground_blocking(suite, &rendered, &mut r, &mut |_, _| {}).unwrap();
    assert_eq!(control.grounded_success_rate, 1.0);
    assert!(control.trajectories[0].per_step.iter().all(|c| c.ee_error < 1e-6 && c.psnr_wrist == 100.0));
}

#[test]
fn a_second_seed_phase_imagines_from_half_a_chunk_in_and_grounds_from_the_state_there() {
    let suite = Suite::Goal;
    let prev = suite.task(TaskId(7)).unwrap();
    let init = suite.init_state(TaskId(0), Split::Train, 2).unwrap();
    let run = run_expert(&prev, init, 300, 0.0, 3);
    let mut r = renderer();
    let mut ep = pollster::block_on(run.clone().into_episode(&prev, &mut r)).unwrap();
    // A "current task" demonstration (goal task 0's scene, init 2) that happens to do task 7.
    ep.meta.task = 0;
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    let n = obs.len();
    let oracle = Oracle { obs: obs.clone(), actions: run.actions.clone() };
    let half = CHUNK / 2;
    let seeds = phase_seeds(&[&ep], 2).unwrap();
    assert_eq!(seeds.len(), 2);
    assert_eq!(seeds[0], Seed::from_episode(&ep).unwrap(), "phase 0 is the paper's seed");
    assert_eq!(seeds[1].frames, obs[half..half + CHUNK].to_vec());
    assert_eq!(seeds[1].origin.state.as_ref(), Some(&run.states[half]));
    assert_eq!((seeds[1].origin.init, seeds[1].origin.task), (Some(init), 0));
    assert_eq!(phase_seeds(&[&ep], 1).unwrap(), vec![seeds[0].clone()]);
    assert!(phase_seeds(&[&ep], 0).is_err() && phase_seeds(&[&ep], CHUNK + 1).is_err());

    let chains = plan_chains(suite, &[7], 2, &seeds, SeedPolicy::Shared).unwrap();
    assert_eq!(chains.iter().map(|c| c.seed).collect::<Vec<_>>(), vec![0, 1], "chains cycle the phases");
    let chunk = GenerateConfig { feedback: FeedbackLoop::Chunk, window: 1, ..GenerateConfig::default() };
    let trajs = generate(&oracle, &chunk, &seeds, &chains, &mut |_| {}).unwrap();
    let tr = &trajs[1];
    let blocks = (tr.len() - 1) / CHUNK;
    assert!(half + blocks * CHUNK >= n, "the blocks cover the run from step H/2 ({} steps)", tr.len());
    for (t, s) in tr.steps[..blocks * CHUNK].iter().enumerate() {
        assert_eq!(s.action, run.actions[(half + t).min(n - 1)], "step {t} is the run's step H/2 + {t}");
        assert_eq!(s.obs, obs[(half + t - t % CHUNK).min(n - 1)], "step {t} holds its block's frame");
    }
    // Re-executed from the simulator state at step H/2, the actions reproduce what was imagined.
    let report = ground_blocking(suite, &trajs, &mut r, &mut |_, _| {}).unwrap();
    assert_eq!(report.grounded_success_rate, 1.0);
    let g = &report.trajectories[1];
    assert_eq!(g.seeded_from, SeededFrom::Seed);
    // Blocks past the run's end hold its clamped last frame; the ones inside it match exactly.
    let inside: Vec<&StepCheck> = g.per_step.iter().filter(|c| half + c.t < n).collect();
    assert!(inside.len() >= 2, "{} blocks inside the run", inside.len());
    assert!(
        inside.iter().all(|c| c.ee_error < 1e-6 && c.psnr_agentview == 100.0),
        "the re-execution starts where the seed's frame shows the robot"
    );
}

#[test]
fn an_imagined_hand_far_from_the_re_executed_one_counts_as_diverged() {
    let suite = Suite::Goal;
    let init = suite.init_state(TaskId(0), Split::Train, 0).unwrap();
    let origin = SeedOrigin { task: 0, init: Some(init), state: None, init_id: Some(0) };
    // Proprio zero: the imagined end effector sits at the base, far from the real hand.
    let tr = still(1, origin, CHUNK + 4);
    let mut r = renderer();
    let report = ground_blocking(suite, &[tr], &mut r, &mut |_, _| {}).unwrap();
    let g = &report.trajectories[0];
    assert_eq!(g.diverged_at, Some(CHUNK), "the first imagined step is already off");
    assert!(g.per_step.iter().all(|c| c.ee_error > DIVERGE_M));
    assert_eq!((report.diverged_rate, report.median_diverged_at), (1.0, Some(CHUNK)));
}

/// A still trajectory of `len` zero-action steps of black frames for previous task `task`.
fn still(task: usize, origin: SeedOrigin, len: usize) -> PseudoTrajectory {
    let obs = Observation { agentview: Image::new(RES, RES), wrist: Image::new(RES, RES), proprio: [0.0; 9] };
    let step = PseudoStep { obs, action: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0], value: 0.2 };
    PseudoTrajectory {
        task,
        instruction: String::new(),
        replay: 0,
        seed_index: 0,
        seed: origin,
        steps: vec![step; len],
        frame_stride: 1,
        stopped_by_value: false,
    }
}

#[test]
fn other_scenes_fall_back_to_the_previous_tasks_init_state_and_dagger_seeds_are_own_scenes() {
    let mut r = renderer();
    // Object task 6 (butter) has other distractors than task 0 (alphabet soup).
    let init = Suite::Object.init_state(TaskId(6), Split::Train, 4).unwrap();
    let origin = SeedOrigin { task: 6, init: Some(init), state: None, init_id: Some(4) };
    let g = pollster::block_on(ground_one(Suite::Object, &still(0, origin, CHUNK + 2), &mut r)).unwrap();
    assert_eq!(g.seeded_from, SeededFrom::PreviousTaskInit { index: 4 });
    assert!(!g.grounded_success && !g.imagined_success);
    assert!(g.psnr.is_some_and(|p| p < 40.0), "black frames are far from renders: {g:?}");
    let short = pollster::block_on(ground_one(
        Suite::Object,
        &still(6, SeedOrigin { task: 6, init: Some(init), state: None, init_id: None }, 5),
        &mut r,
    ))
    .unwrap();
    assert_eq!((short.seeded_from, short.psnr), (SeededFrom::Seed, None), "no step t >= H");

    let seeds = dagger_seeds_blocking(Suite::Spatial, 2, &[0, 3], &mut r).unwrap();
    assert_eq!(seeds.len(), 2);
    for (s, index) in seeds.iter().zip([0, 3]) {
        assert_eq!(s.frames.len(), CHUNK);
        assert!(s.frames.iter().all(|f| *f == s.frames[0]));
        assert_eq!((s.origin.task, s.origin.init.map(|i| i.index)), (2, Some(index)));
        assert_eq!(s.frames[0].agentview.width, RES);
    }
    assert_ne!(seeds[0].frames[0], seeds[1].frames[0]);
    let chains = plan_chains(Suite::Spatial, &[2], 3, &seeds, SeedPolicy::OwnTask).unwrap();
    assert_eq!(chains.iter().map(|c| c.seed).collect::<Vec<_>>(), vec![0, 1, 0]);
    let tr = still(2, seeds[1].origin.clone(), CHUNK + 1);
    let g = pollster::block_on(ground_one(Suite::Spatial, &tr, &mut r)).unwrap();
    assert_eq!(g.seeded_from, SeededFrom::Seed);
    // A state without an init state is restored into the previous task's init 0 when it fits.
    let origin = SeedOrigin { init: None, ..seeds[1].origin.clone() };
    let g = pollster::block_on(ground_one(Suite::Spatial, &still(2, origin, 3), &mut r)).unwrap();
    assert_eq!(g.seeded_from, SeededFrom::SeedState);
    let err = pollster::block_on(ground_one(Suite::Spatial, &still(12, seeds[0].origin.clone(), 3), &mut r));
    assert!(err.is_err(), "task out of range");
}
