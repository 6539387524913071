//! Error reporting: one line on stderr, exit code 2 for bad input and 1 for runtime failures,
//! and a panic hook that keeps even internal bugs to one line.

use std::fmt;
use std::io::Write;

/// A mistake in what the user asked for (a flag value, a missing or corrupt input file, an
/// unwritable output path). Reported with exit code 2.
#[derive(Debug)]
pub struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Exit code for an error: 2 when any cause is a [`BadInput`] or a regen-core argument error
/// (unknown suite, task or init state out of range, invalid argument), else 1.
pub fn exit_code(err: &anyhow::Error) -> i32 {
    use regen_core::Error as E;
    for cause in err.chain() {
        if cause.is::<BadInput>() {
            return 2;
        }
        if let Some(
            E::UnknownSuite(_) | E::TaskOutOfRange { .. } | E::InitOutOfRange { .. } | E::InvalidArgument(_),
        ) = cause.downcast_ref::<E>()
        {
            return 2;
        }
    }
    1
}

/// Collapses a message to one line (newlines and runs of blanks become single spaces).
pub fn one_line(msg: &str) -> String {
    msg.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Prints `error: <cause chain>` on one line and returns the exit code.
pub fn report(err: &anyhow::Error) -> i32 {
    let _ = writeln!(std::io::stderr(), "error: {}", one_line(&format!("{err:#}")));
    exit_code(err)
}

/// Handles a clap parse outcome: help and version go to stdout (exit 0); a missing subcommand
/// prints the help on stderr (exit 2); any other error becomes one `error:` line (exit 2).
pub fn report_clap(err: clap::Error) -> i32 {
    use clap::error::ErrorKind as K;
    match err.kind() {
        K::DisplayHelp | K::DisplayVersion => {
            let _ = write!(std::io::stdout(), "{}", err.render());
            0
        }
        K::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = write!(std::io::stderr(), "{}", err.render());
            2
        }
        _ => {
            // The message and its indented continuation (e.g. the missing arguments), not the
            // usage block that follows the blank line.
            let text = err.render().to_string();
            let msg: Vec<&str> = text
                .lines()
                .skip_while(|l| l.trim().is_empty())
                .take_while(|l| !l.trim().is_empty() && !l.starts_with("Usage:"))
                .collect();
            let msg = msg.join(" ");
            let msg = msg.trim().strip_prefix("error:").unwrap_or(&msg).trim();
            let msg = if msg.is_empty() { "invalid arguments" } else { msg };
            let _ = writeln!(std::io::stderr(), "error: {} (see --help)", one_line(msg));
            2
        }
    }
}

/// Replaces the default panic message (several lines, "panicked at") with one `error:` line and
/// exit code 1: a panic is a bug, but the CLI contract still holds.
pub fn install_panic_hook() {
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown cause".into());
        let at = info.location().map(|l| format!(" ({}:{})", l.file(), l.line())).unwrap_or_default();
        let _ = writeln!(std::io::stderr(), "error: internal error: {}{at}", one_line(&msg));
        std::process::exit(1);
    }));
}
