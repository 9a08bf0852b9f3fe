//! Progress bars on standard error (rate and ETA) for every long job; hidden with `-q`
//! or when standard error is not a terminal, so logs and pipes stay clean.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar over `len` items labelled `label`; `quiet` hides it.
pub fn bar(len: usize, label: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::with_draw_target(Some(len as u64), ProgressDrawTarget::stderr());
    b.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len}  {per_sec}  ETA {eta}  {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    b.set_prefix(label.to_string());
    b
}

/// Prints `line` above the bar (or plainly when the bar is hidden, which drops its lines).
pub fn say(bar: &ProgressBar, line: impl Into<String>) {
    let line = line.into();
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}
