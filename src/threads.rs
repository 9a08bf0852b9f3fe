//! The worker-thread count of the rayon pool, which every parallel kernel (GEMM included)
//! runs on. Results are bit-identical
//! for a given count: work is split into fixed chunks, never by timing.

/// Uses `n` threads (0: one per core). Call once, before any
/// parallel work; returns the count in force.
pub fn set_threads(n: usize) -> usize {
    let n = if n == 0 { std::thread::available_parallelism().map_or(1, |p| p.get()) } else { n };
    // A second call (tests) finds the pool built; the first count stays in force.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    rayon::current_num_threads()
}
