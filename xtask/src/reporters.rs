//! The command line's reporters: tables and progress bars on the terminal,
//! one JSON summary on stdout, or nothing but warnings and errors.

use std::io::Write;

use experiments::{Progress, Reporter};

/// How much a command prints (`--quiet`, `--json`, neither).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// Progress tables and summaries.
    Normal,
    /// Only warnings and errors.
    Quiet,
    /// One JSON summary on stdout, nothing else.
    Json,
}

impl Output {
    /// The reporter of this output.
    pub fn reporter(self) -> Box<dyn Reporter> {
        Box::new(Cli(self))
    }
}

struct Cli(Output);

impl Reporter for Cli {
    fn line(&self, text: &str) {
        if self.0 == Output::Normal {
            // a closed pipe (`| head`) ends the table, not the run
            let _ = writeln!(std::io::stdout().lock(), "{text}");
        }
    }

    fn warning(&self, text: &str) {
        eprintln!("{text}");
    }

    fn wants_lines(&self) -> bool {
        self.0 == Output::Normal
    }

    fn summary(&self, value: &serde_json::Value) {
        if self.0 == Output::Json {
            let _ = writeln!(std::io::stdout().lock(), "{value}");
        }
    }

    fn progress(&self, label: &str, total: u64) -> Box<dyn Progress> {
        if self.0 != Output::Normal {
            return Box::new(Silent);
        }
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "  {{bar:40}} {{pos}}/{{len}} {label}  {{elapsed_precise}}  {{msg}}"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Box::new(Bar(bar))
    }
}

struct Bar(indicatif::ProgressBar);

impl Progress for Bar {
    fn advance(&self, message: &str) {
        self.0.inc(1);
        self.0.set_message(message.to_string());
    }

    fn extend(&self, more: u64) {
        self.0.inc_length(more);
    }

    fn finish(&self) {
        self.0.finish_and_clear();
    }
}

struct Silent;

impl Progress for Silent {
    fn advance(&self, _message: &str) {}
}
