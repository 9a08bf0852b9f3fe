//! The worker-thread count, for rayon and for the GEMM kernel. Results are bit-identical
//! for a given count: work is split into fixed chunks, never by timing.

/// Uses `n` threads (0: one per core) for rayon and GEMM. Call once, before any
/// parallel work; returns the count in force.
pub fn set_threads(n: usize) -> usize {
    let n = if n == 0 { std::thread::available_parallelism().map_or(1, |p| p.get()) } else { n };
    // matrixmultiply reads this once, at its first threaded call.
    std::env::set_var("MATMUL_NUM_THREADS", n.to_string());
    // A second call (tests) finds the pool built; the first count stays in force.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    rayon::current_num_threads()
}
