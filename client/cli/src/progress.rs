//! Progress of the long commands (`generate`, `import`, `export`, `check`) on a terminal: done
//! and total, rate, time left. Nothing is drawn with `--json` or when stderr is not a terminal.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{HumanCount, ProgressBar, ProgressState, ProgressStyle};

/// A progress bar, or nothing where none is drawn.
pub struct Progress(Option<ProgressBar>);

impl Progress {
    /// A bar of `total` `unit`s (records, elements) labelled `what`; none with `json` or when
    /// stderr is not a terminal.
    pub fn bar(what: &str, unit: &str, total: u64, json: bool) -> Progress {
        if json || !std::io::stderr().is_terminal() {
            return Progress(None);
        }
        let template = format!(
            "{{msg}} [{{bar:30}}] {{human_pos}}/{{human_len}} {unit} ({{rate}}/s, {{eta}} left)"
        );
        let style = ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .with_key(
                "rate",
                |state: &ProgressState, out: &mut dyn std::fmt::Write| {
                    let _ = write!(out, "{}", HumanCount(state.per_sec() as u64));
                },
            )
            .progress_chars("=> ");
        let bar = ProgressBar::new(total)
            .with_style(style)
            .with_message(what.to_owned());
        Progress(Some(bar))
    }

    /// A spinner for work of unknown length, labelled `what`; none as for [`Progress::bar`].
    pub fn spinner(what: &str, json: bool) -> Progress {
        if json || !std::io::stderr().is_terminal() {
            return Progress(None);
        }
        let bar = ProgressBar::new_spinner().with_message(what.to_owned());
        bar.enable_steady_tick(Duration::from_millis(120));
        Progress(Some(bar))
    }

    /// `done` units so far.
    pub fn set(&self, done: u64) {
        if let Some(bar) = &self.0 {
            bar.set_position(done);
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(bar) = &self.0 {
            bar.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}
