//! The `scve` binary: the allocator, then the command line ([`scve::cli`]).

use std::process::ExitCode;

// Large tensors are allocated and freed every step; mimalloc reuses their pages instead of
// returning them to the kernel, which spares page faults and TLB shootdowns.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The allocator's memory settings: freed pages stay mapped (a training step frees and
/// reallocates the same large tensors, and returning them to the kernel would make it
/// zero them again on every touch), and pages are the small ones.
fn allocator_settings() {
    // `mi_option_purge_delay` in mimalloc v2's option enum (libmimalloc-sys names only some).
    const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    // SAFETY: options may be set at any time; -1 disables purging.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) };
    // No transparent huge pages (mimalloc asks for them on its arenas). With them, the
    // kernel keeps faulting fresh 2 MB pages in steady state, each zeroed whole: the
    // inference bench spent about 4 s of system time in 7 s, against 0.5 s with 4 KB pages
    // (which fault only once, as the process grows). SCVE_THP=1 keeps them, to compare.
    #[cfg(target_os = "linux")]
    if std::env::var_os("SCVE_THP").is_none_or(|v| v != "1") {
        // SAFETY: PR_SET_THP_DISABLE takes no pointers; it only sets a flag of this process
        unsafe { libc::prctl(libc::PR_SET_THP_DISABLE, 1, 0, 0, 0) };
    }
}

fn main() -> ExitCode {
    allocator_settings();
    scve::cli::main()
}
