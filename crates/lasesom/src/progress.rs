//! Progress bars for long stages (training, simulation, geodesic batches).
//!
//! Bars go to stderr and hide themselves when stderr is not a terminal (CI, tests),
//! so they never pollute machine-readable output.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar with a label, position/length, elapsed time and ETA.
pub fn bar(len: u64, label: &str) -> ProgressBar {
    let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>14.bold} [{bar:32.cyan/blue}] {pos}/{len} {msg} ({elapsed} < {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// A spinner for stages of unknown length.
pub fn spinner(label: &str) -> ProgressBar {
    let pb = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template("{prefix:>14.bold} {spinner} {msg} ({elapsed})")
            .expect("static template"),
    );
    pb.set_prefix(label.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}
