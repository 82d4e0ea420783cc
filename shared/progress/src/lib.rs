//! slosh-progress: progress bars for the commands that take more than a
//! second (slosh, slosh-bench): drawn on stderr only when it is a
//! terminal, and not with `--json` or `-q`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps (`unit`: what a step is); hidden when `hide`.
pub fn bar(len: u64, unit: &str, hide: bool) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if hide || !tracing::enabled!(tracing::Level::INFO) {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let template = format!("{{bar:30}} {{pos}}/{{len}} {unit}, {{elapsed}} {{msg}}");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style);
    }
    bar
}
