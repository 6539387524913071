//! Output policy shared by every command: JSON or human text on stdout, progress bars and notices
//! on stderr (progress bars hidden with `--quiet` or `--json`, and by indicatif when stderr is not
//! a terminal).

use std::io::Write;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

/// How a command should talk to the user.
#[derive(Clone, Copy, Debug)]
pub struct Ui {
    /// `--json`: stdout carries exactly one JSON document.
    pub json: bool,
    /// `--quiet`: no progress bars, no notices.
    pub quiet: bool,
    /// Nothing at all, not even lines or results (a command run inside another one).
    pub silent: bool,
}

impl Ui {
    /// From the global flags.
    pub fn new(json: bool, quiet: bool) -> Ui {
        Ui { json, quiet, silent: false }
    }

    /// A Ui that prints nothing (for a command another command runs internally).
    pub fn silent() -> Ui {
        Ui { json: false, quiet: true, silent: true }
    }

    /// A progress bar over `len` items on stderr (hidden with `--quiet` or `--json`).
    pub fn progress(&self, len: u64, prefix: &str) -> ProgressBar {
        if self.quiet || self.json {
            return ProgressBar::hidden();
        }
        let style = ProgressStyle::with_template(
            "{prefix:>8} [{bar:30}] {pos}/{len} {msg} ({elapsed_precise}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr()).with_style(style);
        pb.set_prefix(prefix.to_string());
        pb.enable_steady_tick(Duration::from_millis(200));
        pb
    }

    /// A line of human output on stdout (nothing with `--json`), printed around `pb`.
    pub fn line(&self, pb: Option<&ProgressBar>, msg: &str) {
        if self.json || self.silent {
            return;
        }
        let print = || {
            let _ = writeln!(std::io::stdout(), "{msg}");
        };
        match pb {
            Some(pb) => pb.suspend(print),
            None => print(),
        }
    }

    /// A notice on stderr (nothing with `--quiet`).
    pub fn notice(&self, pb: Option<&ProgressBar>, msg: &str) {
        if self.quiet {
            return;
        }
        let print = || {
            let _ = writeln!(std::io::stderr(), "{msg}");
        };
        match pb {
            Some(pb) => pb.suspend(print),
            None => print(),
        }
    }

    /// With `--json`, prints `value` as pretty JSON on stdout; otherwise runs `human`.
    pub fn result<T: Serialize>(&self, value: &T, human: impl FnOnce()) -> anyhow::Result<()> {
        if self.silent {
            return Ok(());
        }
        if self.json {
            let text = serde_json::to_string_pretty(value)?;
            let _ = writeln!(std::io::stdout(), "{text}");
        } else {
            human();
        }
        Ok(())
    }
}
