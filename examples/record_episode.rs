//! Records one scripted demonstration with both cameras, writes it as MCAP and reads it back.
//!
//! ```sh
//! cargo run --release --example record_episode -- /tmp/turn_on_stove.mcap
//! ```

use regen::data::{describe, episode_to_bytes, read_episode};
use regen::render::Renderer;
use regen::suites::{Split, Suite, TaskId, run_expert};

fn main() -> anyhow::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "episode.mcap".into());
    let suite = Suite::Goal;
    let task = suite.task(TaskId(7))?;
    let init = suite.init_state(TaskId(7), Split::Train, 0)?;
    let run = run_expert(&task, init, suite.step_budget(), 1.0, 0);
    anyhow::ensure!(run.success, "the expert failed");
    let mut renderer = pollster::block_on(Renderer::new(64))?;
    let episode = pollster::block_on(run.into_episode(&task, &mut renderer))?;
    let bytes = episode_to_bytes(&episode)?;
    std::fs::write(&out, &bytes)?;
    let back = read_episode(&bytes)?;
    assert_eq!(back, episode);
    println!("{}", describe(&bytes)?);
    println!("wrote {out}: {} steps, {} bytes", back.steps.len(), bytes.len());
    Ok(())
}
