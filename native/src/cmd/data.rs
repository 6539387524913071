//! `regen data ...`: inspecting episode files.

use std::path::PathBuf;

use clap::Subcommand;
use regen_core::data::describe;

use crate::errors::BadInput;
use crate::ui::Ui;

/// `regen data` subcommands.
#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Summarise an MCAP file: channels, message counts, time span and episode metadata.
    Info {
        /// The MCAP file.
        file: PathBuf,
    },
}

/// Runs a `data` subcommand.
pub fn run(cmd: DataCommand, ui: &Ui) -> anyhow::Result<()> {
    match cmd {
        DataCommand::Info { file } => info(&file, ui),
    }
}

/// `regen data info FILE`: a missing, unreadable or corrupt file is bad input (exit 2).
fn info(file: &std::path::Path, ui: &Ui) -> anyhow::Result<()> {
    let bytes = std::fs::read(file).map_err(|e| BadInput(format!("cannot read {}: {e}", file.display())))?;
    let summary = describe(&bytes).map_err(|e| BadInput(format!("{}: {e}", file.display())))?;
    ui.result(&summary, || {
        ui.line(None, &format!("{}", file.display()));
        ui.line(None, summary.to_string().trim_end());
    })
}
