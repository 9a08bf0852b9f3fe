//! Memory stays flat over training: every step builds a fresh tape whose saved values are
//! freed by backward and by dropping the graph, so nothing accumulates from step to step.
//! A counting global allocator measures the live heap of the training thread (other
//! threads, such as the test harness's, are not counted).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicIsize, Ordering};

use scve::demo;
use trainer::optim::Adam;

struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

thread_local! {
    static TRACKED: Cell<bool> = const { Cell::new(false) };
}

fn count(delta: isize) {
    if TRACKED.with(|t| t.get()) {
        LIVE.fetch_add(delta, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size() as isize);
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count(-(layout.size() as isize));
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size as isize - layout.size() as isize);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn live_heap_is_flat_over_200_training_steps() {
    TRACKED.with(|t| t.set(true));
    let mut store = demo::init::<f64>(1);
    let mut opt = Adam::new(1e-2);
    let (x, y) = demo::data::<f64>(128);
    let mut live = Vec::with_capacity(200);
    let mut losses = Vec::with_capacity(200);
    for _ in 0..200 {
        losses.push(demo::step(&mut store, &mut opt, &x, &y));
        live.push(LIVE.load(Ordering::Relaxed));
    }
    // After the first step (which creates Adam's moments) the live heap must not grow.
    TRACKED.with(|t| t.set(false));
    let after_first = live[1];
    let max_later = *live[1..].iter().max().unwrap();
    assert!(
        max_later <= after_first,
        "live heap grew from {after_first} to {max_later} bytes over 200 steps: {live:?}"
    );
    assert!(losses[199] < losses[0] * 0.5, "the model must learn: {} -> {}", losses[0], losses[199]);
}
