//! Scratch memory of a conv3d forward + backward stays within 2x (input + output): the
//! im2col runs in tiles, never materialising the full column matrix (113 MB here).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::Graph;

struct Peak;

static LIVE: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicIsize = AtomicIsize::new(0);

fn count(delta: isize) {
    let now = LIVE.fetch_add(delta, Ordering::SeqCst) + delta;
    PEAK.fetch_max(now, Ordering::SeqCst);
}

unsafe impl GlobalAlloc for Peak {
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
static GLOBAL: Peak = Peak;

#[test]
fn conv3d_forward_backward_scratch_is_bounded() {
    scve::threads::set_threads(2);
    let x = ArrayD::<f32>::from_elem(IxDyn(&[1, 32, 16, 32, 64]), 0.5);
    let w = ArrayD::<f32>::from_elem(IxDyn(&[32, 32, 3, 3, 3]), 0.01);
    let dy = ArrayD::<f32>::from_elem(IxDyn(&[1, 32, 16, 32, 64]), 1.0);
    let bytes = |n: usize| (n * 4) as isize;
    let g = Graph::new();
    let (xv, wv) = (g.param(x), g.param(w));
    let base = LIVE.load(Ordering::SeqCst);
    PEAK.store(base, Ordering::SeqCst);
    let y = ops::conv3d(&xv, &wv, None, [1; 3], [1; 3], [1; 3]);
    let grads = y.backward_with(dy);
    let peak = PEAK.load(Ordering::SeqCst);
    let (nx, ny) = (xv.len(), y.len());
    // the results that must exist anyway: y, dx, dw (dy was allocated before `base`)
    let results = bytes(ny) + bytes(nx) + bytes(wv.len());
    let scratch = peak - base - results;
    let limit = 2 * (bytes(nx) + bytes(ny));
    assert!(grads.get(&xv).is_some() && grads.get(&wv).is_some());
    eprintln!("conv3d fwd+bwd scratch: {:.1} MB (limit {:.1} MB)", scratch as f64 / 1e6, limit as f64 / 1e6);
    assert!(scratch <= limit, "scratch {scratch} bytes exceeds 2 x (input + output) = {limit}");
}
