//! Progress bars on stderr (`indicatif`): none when stderr is not a terminal or with `--quiet`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// A bar of `len` steps labelled `prefix` counting `unit`s, drawn on stderr at most 10 times a
/// second; `None` when `quiet` or stderr is not a terminal. The length can be set later
/// ([`ProgressBar::set_length`]) when it is not known up front.
pub fn bar(prefix: &str, unit: &str, len: u64, quiet: bool) -> Option<ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr_with_hz(10));
    let template = format!("{{prefix}}: [{{bar:40}}] {{pos}}/{{len}} {unit} ({{percent}}%, {{elapsed}})");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(prefix.to_string());
    Some(bar)
}
