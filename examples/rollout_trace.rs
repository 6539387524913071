//! Prints a recorded episode's trajectory, one row every N steps: step, end-effector position and
//! orientation (base frame; roll, pitch, yaw in degrees), finger gap, the action's translation and
//! gripper command, every articulation, the named object's position (world frame) and what the
//! hand holds. Rollouts saved by `regen eval
//! --save-rollouts` and demonstrations both carry the simulator state it reads.
//!
//! ```sh
//! cargo run --release --example rollout_trace -- out/rollouts/goal/task3/rollout000.mcap 10 akita_black_bowl_1
//! ```
//! (arguments: MCAP episode, row stride, optional object name; default: the first free object).

use std::io::Write;

use anyhow::{Context, bail};
use regen::glam::{EulerRot, Quat};

fn main() -> anyhow::Result<()> {
    match run() {
        // A closed pipe (`| head`, `| awk '...; exit'`) ends the listing, not an error.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            Ok(())
        }
        r => r,
    }
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        bail!("usage: rollout_trace EPISODE.mcap STRIDE [OBJECT]");
    }
    let bytes = std::fs::read(&args[0]).with_context(|| format!("reading {}", args[0]))?;
    let ep = regen::data::read_episode(&bytes)?;
    let stride: usize = args[1].parse().context("STRIDE must be a positive integer")?;
    if stride == 0 {
        bail!("STRIDE must be a positive integer");
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "\"{}\" success {} ({} steps)", ep.meta.instruction, ep.meta.success, ep.steps.len())?;
    for (t, s) in ep.steps.iter().enumerate().step_by(stride) {
        let p = &s.obs.proprio;
        let a = &s.action;
        // Intrinsic z-y'-x'' angles: yaw, pitch, roll.
        let (yaw, pitch, roll) = Quat::from_xyzw(p[3], p[4], p[5], p[6]).to_euler(EulerRot::ZYX);
        let mut row = format!(
            "{t:4} ee {:6.3} {:6.3} {:6.3} rpy {:4.0} {:4.0} {:4.0} gap {:5.3} | act {:5.2} {:5.2} {:5.2} g {:5.2}",
            p[0],
            p[1],
            p[2],
            roll.to_degrees(),
            pitch.to_degrees(),
            yaw.to_degrees(),
            p[7] - p[8],
            a[0],
            a[1],
            a[2],
            a[6]
        );
        if let Some(st) = &s.state {
            for (name, v) in &st.articulations {
                row += &format!(" | {name} {v:.3}");
            }
            let obj = match args.get(2) {
                Some(n) => st.objects.iter().find(|(o, _)| o == n),
                None => st.objects.first(),
            };
            if let Some((name, pose)) = obj {
                row += &format!(" | {name} {:6.3} {:6.3} {:6.3}", pose.pos.x, pose.pos.y, pose.pos.z);
            }
            if let Some((g, _)) = &st.grasped {
                row += &format!(" | holds {g}");
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}
