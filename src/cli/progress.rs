//! The progress bar of long commands (`simulate`, `eval`, `demo`): one
//! style (the command's or tracker's name, elapsed time, bar, done/total, rate, time left, a message cut to
//! the terminal's width), drawn on stderr only when stderr is a terminal
//! and `--quiet` was not given.

use indicatif::{ProgressBar, ProgressState, ProgressStyle, style::TemplateError};
use std::io::IsTerminal;
use std::time::Duration;

/// A bar named `label` over `len` items named `unit` ("frames",
/// "scenes"); hidden when `quiet` or when stderr is not a terminal. It is
/// drawn at once and then redraws on its own, so the elapsed time and the
/// message show before the first item is done (e.g. while shaders compile).
pub fn bar(label: &str, len: u64, unit: &str, quiet: bool) -> Result<ProgressBar, TemplateError> {
    if quiet || !std::io::stderr().is_terminal() {
        return Ok(ProgressBar::hidden());
    }
    let template = format!(
        "{{prefix}} [{{elapsed_precise}}] {{bar:20}} {{pos}}/{{len}} {unit}, {{rate}}/s, {{eta}} left  {{wide_msg}}"
    );
    let style = ProgressStyle::with_template(&template)?.with_key(
        "rate",
        |state: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{:.1}", state.per_sec());
        },
    );
    let bar = ProgressBar::new(len)
        .with_style(style)
        .with_prefix(label.to_string());
    bar.tick();
    bar.enable_steady_tick(Duration::from_millis(250));
    Ok(bar)
}
