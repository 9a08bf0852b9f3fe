//! A per-op profiler of the tape: forward time, backward time and calls by op name, on the
//! thread that runs the graph. Off unless started; then every op pays two clock reads.
//!
//! An op's forward time is measured where it computes: the interval from the end of the
//! previous op on this thread (or the last [`mark`]) to the moment the op records its
//! result, which is when its kernel has finished. Work between ops that is not an op
//! (building masks, labels) is therefore counted to the next op; call [`mark`] before a
//! forward pass so that set-up is not. Backward time is each op's backward closure plus the
//! accumulation of its input gradients.

use std::cell::RefCell;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Time and calls of one op name.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OpTime {
    pub calls: usize,
    pub forward: Duration,
    pub backward: Duration,
}

/// What a profiler collected, by op name.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    pub ops: HashMap<&'static str, OpTime>,
}

struct State {
    running: bool,
    mark: Instant,
    ops: HashMap<&'static str, OpTime>,
}

thread_local! {
    static STATE: RefCell<Option<State>> = const { RefCell::new(None) };
}

/// Starts (or restarts, empty) the profiler of this thread.
pub fn start() {
    STATE.with(|s| *s.borrow_mut() = Some(State { running: true, mark: Instant::now(), ops: HashMap::new() }));
}

/// Stops the profiler of this thread and returns what it collected (`None` if not started).
pub fn stop() -> Option<Profile> {
    STATE.with(|s| s.borrow_mut().take()).map(|st| Profile { ops: st.ops })
}

/// Suspends (`false`) or resumes (`true`) collection without losing what was collected
/// (for example around the validation passes of a training run); resuming marks.
pub fn set_running(running: bool) {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            st.running = running;
            st.mark = Instant::now();
        }
    });
}

/// The next op's forward interval starts now.
pub fn mark() {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            st.mark = Instant::now();
        }
    });
}

/// Whether this thread is collecting.
pub fn active() -> bool {
    STATE.with(|s| s.borrow().as_ref().is_some_and(|st| st.running))
}

/// Records that op `name` has just finished its forward.
pub(crate) fn forward_done(name: &'static str) {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut().filter(|st| st.running) {
            let now = Instant::now();
            let e = st.ops.entry(name).or_default();
            e.calls += 1;
            e.forward += now - st.mark;
            st.mark = now;
        }
    });
}

/// Adds one backward of op `name` that took `d`.
pub(crate) fn backward_done(name: &'static str, d: Duration) {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut().filter(|st| st.running) {
            st.ops.entry(name).or_default().backward += d;
            st.mark = Instant::now();
        }
    });
}

impl Profile {
    /// Time in ops, forward and backward.
    pub fn in_ops(&self) -> Duration {
        self.ops.values().map(|t| t.forward + t.backward).sum()
    }

    /// A table per op name, largest first: calls, forward and backward milliseconds per
    /// `per` (e.g. per step) and the share of `total` (the wall time the profile covers,
    /// per `per` likewise), then the time in ops and outside them.
    pub fn table(&self, total: Duration, per: usize, what: &str) -> String {
        let per = per.max(1) as f64;
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / per;
        let total_ms = ms(total).max(1e-9);
        let mut rows: Vec<(&&str, &OpTime)> = self.ops.iter().collect();
        rows.sort_by(|a, b| (b.1.forward + b.1.backward).cmp(&(a.1.forward + a.1.backward)).then(a.0.cmp(b.0)));
        let mut s = format!(
            "{:<24} {:>8} {:>11} {:>11} {:>11} {:>7}\n",
            "op", "calls", "forward ms", "backward ms", "total ms", "share"
        );
        for (name, t) in rows {
            let all = ms(t.forward + t.backward);
            s += &format!(
                "{:<24} {:>8.1} {:>11.2} {:>11.2} {:>11.2} {:>6.1}%\n",
                name,
                t.calls as f64 / per,
                ms(t.forward),
                ms(t.backward),
                all,
                100.0 * all / total_ms
            );
        }
        let inside = ms(self.in_ops());
        s += &format!(
            "in ops {inside:.2} ms, outside ops {:.2} ms ({}), of {total_ms:.2} ms per {what}\n",
            (total_ms - inside).max(0.0),
            "conversions, optimiser, allocation, glue"
        );
        s
    }
}
