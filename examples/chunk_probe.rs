//! Prints a WAM's predicted action chunk at every step of a recorded episode beside the action the
//! episode recorded there: the open-loop check of "does the model know what to do in this state?"
//! that separates a state the model handles from one no demonstration shows.
//!
//! ```sh
//! cargo run --release --example chunk_probe -- models/goal_base out/demos/goal/task3/ep001.mcap 18 42 1
//! ```
//! (arguments: model stem, MCAP episode, first and last step (exclusive), action dimension to
//! print (0-6; 1 = y); optional temperature, default 0; optional instruction, default the episode's:
//! another task's instruction shows how much the chunk depends on it). Each row: step, recorded action, the first
//! eight predicted actions of that dimension, every second predicted gripper command, the value.

use anyhow::{Context, bail};
use regen::wam::{CandleWam, PredictOptions, WorldActionModel};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 5 {
        bail!("usage: chunk_probe MODEL EPISODE.mcap FIRST LAST DIM [TEMPERATURE [INSTRUCTION]]");
    }
    let model = CandleWam::load(args[0].as_ref())?;
    let bytes = std::fs::read(&args[1]).with_context(|| format!("reading {}", args[1]))?;
    let ep = regen::data::read_episode(&bytes)?;
    let lo: usize = args[2].parse().context("FIRST must be a step index")?;
    let hi: usize = args[3].parse().context("LAST must be a step index")?;
    let dim: usize = args[4].parse().context("DIM must be 0-6")?;
    let temperature: f32 =
        args.get(5).map_or(Ok(0.0), |s| s.parse()).context("TEMPERATURE must be a number")?;
    if dim > 6 || lo >= hi || hi > ep.steps.len() {
        bail!("need DIM <= 6 and FIRST < LAST <= {} (the episode's steps)", ep.steps.len());
    }
    let obs: Vec<_> = ep.steps[lo..hi].iter().map(|s| s.obs.clone()).collect();
    let instruction = args.get(6).unwrap_or(&ep.meta.instruction);
    let instructions: Vec<&str> = obs.iter().map(|_| instruction.as_str()).collect();
    let opts = PredictOptions { temperature, ..PredictOptions::default() };
    let predictions = model.predict(&obs, &instructions, &opts)?;
    println!("\"{instruction}\" (dimension {dim}, T = {temperature})");
    for (i, p) in predictions.iter().enumerate() {
        let t = lo + i;
        let chunk: Vec<String> = p.actions.iter().take(8).map(|a| format!("{:5.2}", a[dim])).collect();
        let grip: Vec<String> = p.actions.iter().step_by(2).map(|a| format!("{:3.0}", a[6])).collect();
        println!(
            "{t:4}  recorded {:5.2} | predicted {} | gripper {} | value {:.2}",
            ep.steps[t].action[dim],
            chunk.join(" "),
            grip.join(""),
            p.value
        );
    }
    Ok(())
}
