//! The subcommand groups.

mod bench;
mod bench_model;
mod bench_parity;
mod continual;
mod data;
mod eval;
mod generate;
mod sim;
mod tokenizer;
mod train;
mod xarm;

use clap::Subcommand;

use crate::ui::Ui;

/// Top-level subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulator: record expert demonstrations, render frames.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Data files: inspect MCAP episodes.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Train the WAM on demonstrations (resumable).
    Train(train::TrainArgs),
    /// Train the frozen image tokenizer on random scene renders (once, before any WAM).
    TrainTokenizer(tokenizer::TokenizerArgs),
    /// Evaluate a WAM: closed-loop success rates in the simulator, or open-loop imagination quality.
    Eval(eval::EvalArgs),
    /// ReGen: imagine pseudo-trajectories of previous tasks with a WAM (paper Algorithm 1).
    Generate(generate::GenerateArgs),
    /// Continual learning: every strategy's stages, evaluations, metrics and analyses (resumable).
    Continual(continual::ContinualArgs),
    /// Benchmarks: simulator and renderer throughput.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// xArm7 bridge: a simulated controller, and a probe of a (real or simulated) controller.
    #[command(subcommand)]
    Xarm(xarm::XarmCommand),
}

/// Runs a parsed command.
pub fn run(cmd: Command, ui: &Ui) -> anyhow::Result<()> {
    match cmd {
        Command::Sim(c) => sim::run(c, ui),
        Command::Data(c) => data::run(c, ui),
        Command::Eval(a) => eval::run(a, ui),
        Command::Generate(a) => generate::run(a, ui),
        Command::Bench(c) => bench::run(c, ui),
        Command::Continual(a) => continual::run(a, ui),
        Command::Xarm(c) => xarm::run(c, ui),
        Command::Train(a) => train::run(a, ui),
        Command::TrainTokenizer(a) => tokenizer::run(a, ui),
    }
}
