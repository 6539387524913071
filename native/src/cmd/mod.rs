//! The subcommand groups.

mod bench;
mod data;
mod sim;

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
    /// Benchmarks: simulator and renderer throughput.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Runs a parsed command.
pub fn run(cmd: Command, ui: &Ui) -> anyhow::Result<()> {
    match cmd {
        Command::Sim(c) => sim::run(c, ui),
        Command::Data(c) => data::run(c, ui),
        Command::Bench(c) => bench::run(c, ui),
    }
}
