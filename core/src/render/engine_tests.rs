//! The CPU engine against the GPU engine (lavapipe on CI) on the suites' own scenes, along expert
//! trajectories, at the resolutions the models see.

use super::Renderer;
use super::observe::{CameraPair, render_pairs};
use crate::suites::{Split, Suite, TaskId};

/// Both cameras of worlds of every suite: a few tasks and init states, each followed along its
/// scripted expert, sampled every `every` steps.
fn scenes(per_suite: usize, steps: usize, every: usize) -> Vec<CameraPair> {
    let mut out = Vec::new();
    for suite in Suite::ALL {
        for k in 0..per_suite {
            let task = suite.task(TaskId(k * 3 % suite.num_tasks())).expect("task");
            let init = suite.init_state(TaskId(task.id), Split::Test, k).expect("init");
            let mut world = task.build_world(init);
            let mut expert = task.expert(&world, k as u64, 1.0);
            for t in 0..steps {
                if t % every == 0 {
                    out.push(CameraPair::of(&world));
                }
                let action = expert.act(&world);
                world.step(&action);
            }
        }
    }
    out
}

/// Per-channel differences between two image sets: (share of channels that differ, share that
/// differ by more than `tol`, largest difference, mean absolute difference).
fn compare(a: &[u8], b: &[u8], tol: u8) -> (f64, f64, u8, f64) {
    let n = a.len() as f64;
    let (mut any, mut big, mut max, mut sum) = (0usize, 0usize, 0u8, 0u64);
    for (x, y) in a.iter().zip(b) {
        let d = x.abs_diff(*y);
        any += usize::from(d > 0);
        big += usize::from(d > tol);
        max = max.max(d);
        sum += u64::from(d);
    }
    (any as f64 / n, big as f64 / n, max, sum as f64 / n)
}

#[test]
fn the_cpu_engine_draws_what_the_gpu_engine_draws() {
    let pairs = scenes(2, 120, 20);
    for res in [64, 128] {
        let mut gpu = super::test_wgpu_renderer(res);
        let mut cpu = Renderer::cpu(res).expect("cpu engine");
        let flat = |r: &mut Renderer| -> Vec<u8> {
            let frames = pollster::block_on(render_pairs(&pairs, r)).expect("render");
            frames.into_iter().flat_map(|(a, w)| a.data.into_iter().chain(w.data)).collect()
        };
        let (g, c) = (flat(&mut gpu), flat(&mut cpu));
        assert_eq!(g.len(), c.len());
        let (any, big, max, mean) = compare(&g, &c, 2);
        eprintln!(
            "res {res}, {} views: {:.4}% channels differ, {:.4}% by > 2, max {max}, mean {mean:.5}",
            2 * pairs.len(),
            100.0 * any,
            100.0 * big
        );
        // Measured on lavapipe: 2.8% of channels differ, by 1 nearly all (rounding), 0.01% by more
        // than 2 (pixels on silhouette edges), mean 0.03.
        assert!(big < 1e-3 && mean < 0.1, "res {res}: {big} of channels differ by more than 2, mean {mean}");
        let background = super::BACKGROUND.map(|c| (c * 255.0).round() as u8);
        let drawn = c.chunks_exact(3).filter(|p| *p != background).count();
        assert!(drawn * 4 > c.len() / 3, "only {drawn} pixels show the scene");
    }
}
