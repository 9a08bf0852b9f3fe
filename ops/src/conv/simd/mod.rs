//! The 16-lane f32 vectors the convolution kernels are written in, on two instruction
//! sets: AVX-512 (one register a vector, [`Avx512`]) and AVX2 with FMA (two, [`Avx2`]).
//!
//! Every kernel is one generic body over [`Isa`], compiled once per instruction set by
//! [`run`]: the body and everything it calls are `#[inline(always)]`, so they are inlined
//! into a function compiled for that set, and the intrinsics with them. The two sets run
//! the same IEEE operations on the same lanes in the same order (an AVX2 vector is the
//! AVX-512 one's two halves, fused multiply-adds on both, the lane-sum and transpose trees
//! the same), so **results are bit-identical on both**; only the register blocks differ
//! ([`Isa::WIDE`]: 32 registers of 16 lanes against 16 of 8). CPUs with neither take the
//! general GEMM (`engine.rs`).

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(target_arch = "x86_64")]
pub use avx2::Avx2;
#[cfg(target_arch = "x86_64")]
pub use avx512::Avx512;

/// The instruction set the kernels run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Avx512,
    Avx2,
}

/// The set the kernels run on now: AVX-512 (F) where the CPU has it and
/// the `avx2_only` test switch (`knobs.rs`) is off, else AVX2 with FMA where it has those, else none.
pub fn level() -> Option<Level> {
    #[cfg(target_arch = "x86_64")]
    {
        if !super::knobs::avx2_only() && std::arch::is_x86_feature_detected!("avx512f") {
            return Some(Level::Avx512);
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return Some(Level::Avx2);
        }
    }
    None
}

/// Outputs of at least this many bytes are written past the caches where a kernel writes
/// whole aligned vectors ([`store_out`]): an output this large does not stay in cache for
/// its reader anyway, and a plain store first reads each line it writes. Measured on the
/// transposed convolution's forward (64 -> 32 channels to 48x32x64, 12.6 MB) and the 3-D
/// Winograd forward (32 -> 32 at 48x32x64), alternating in one process, median of 30:
/// 2-4% faster, the same bits.
pub const STREAM_BYTES: usize = 8 << 20;

/// How a kernel writes its output ([`streams`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Plain stores.
    Off,
    /// Whole aligned vectors past the caches.
    On,
    /// As `On`, every streamed vector negated: the tests' deliberately wrong variant.
    Broken,
}

/// How a kernel writing an output of `bytes` stores it: streamed where streaming is on
/// and the output is at least [`STREAM_BYTES`].
pub fn streams(bytes: usize) -> Stream {
    let (on, min, broken) = super::knobs::streaming();
    if !on || bytes < min {
        Stream::Off
    } else if broken {
        Stream::Broken
    } else {
        Stream::On
    }
}

/// The lanes of mask `m` (all 16 where `full`) of `v` to `p`: past the caches where
/// `stream` says so, every lane is written and `p` is 64-byte aligned, else a plain
/// (masked) store. A caller that streams calls [`fence`] before its values are read on
/// another thread.
///
/// # Safety
/// `I`'s instruction set is available; `p` is valid for writes of the lanes of `m`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub unsafe fn store_out<I: Isa>(p: *mut f32, m: I::M, full: bool, v: I::V, stream: Stream) {
    if stream != Stream::Off && full && (p as usize).is_multiple_of(64) {
        I::stream(p, if stream == Stream::Broken { I::sub(I::zero(), v) } else { v })
    } else {
        I::store_m(p, m, v)
    }
}

/// `N` vectors of consecutive values to `p` by [`store_out`], the first `left` of them
/// (the rest of a line: vectors past it masked, or not stored).
///
/// # Safety
/// As for [`store_out`], for the first `left.min(16 N)` values from `p`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub unsafe fn store_run<I: Isa, const N: usize>(p: *mut f32, left: usize, vs: [I::V; N], stream: Stream) {
    for (k, v) in vs.into_iter().enumerate() {
        let n = left.saturating_sub(16 * k);
        store_out::<I>(p.wrapping_add(16 * k), I::mask(first(n)), n >= 16, v, stream);
    }
}

/// Orders this thread's streaming stores before its later stores (the end of a group of
/// work, whose completion other threads then see).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn fence() {
    // SAFETY: SSE is part of x86-64
    unsafe { std::arch::x86_64::_mm_sfence() }
}

/// 16 f32 lanes and the operations the kernels use on them.
///
/// # Safety
/// Implementors' methods may only be called where their instruction set is available
/// (inside [`run`]); `load`/`store` read and write 16 values, the masked ones only the
/// lanes of their mask (never faulting on the others).
#[cfg(target_arch = "x86_64")]
pub unsafe trait Isa: Copy + 'static {
    /// 16 lanes.
    type V: Copy;
    /// A subset of the 16 lanes.
    type M: Copy;
    /// 32 vector registers of 16 lanes (AVX-512), or 16 of 8 (AVX2): the register blocks
    /// of the wide set hold twice the vectors.
    const WIDE: bool;
    unsafe fn zero() -> Self::V;
    unsafe fn splat(x: f32) -> Self::V;
    unsafe fn load(p: *const f32) -> Self::V;
    unsafe fn store(p: *mut f32, v: Self::V);
    /// The lanes whose bits are set (lane `i` is bit `i`).
    unsafe fn mask(bits: u16) -> Self::M;
    /// The masked lanes from `p`, zeros elsewhere.
    unsafe fn load_m(m: Self::M, p: *const f32) -> Self::V;
    /// The masked lanes to `p`.
    unsafe fn store_m(p: *mut f32, m: Self::M, v: Self::V);
    /// All lanes to `p`, 64-byte aligned, past the caches (a non-temporal store; see
    /// [`store_out`]).
    unsafe fn stream(p: *mut f32, v: Self::V);
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// `a b + c`, one rounding.
    unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// `c - a b`, one rounding.
    unsafe fn fnmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// `max(a, 0)` lane by lane as the tape's `relu` computes it: `a` where `a > 0`, else
    /// `+0` (for `-0` and NaN too).
    unsafe fn relu(a: Self::V) -> Self::V;
    /// The even and odd lanes of the 32 values `lo, hi`: `(v0, v2, ..., v30)` and `(v1,
    /// v3, ..., v31)`.
    unsafe fn split_even_odd(lo: Self::V, hi: Self::V) -> (Self::V, Self::V);
    /// `a` and `b` interleaved lane by lane, the inverse of [`Isa::split_even_odd`]:
    /// `(a0, b0, ..., a7, b7)` and `(a8, b8, ..., a15, b15)`.
    unsafe fn zip(a: Self::V, b: Self::V) -> [Self::V; 2];
    /// The 16x16 transpose: lane `i` of `t[x]` is lane `x` of `r[i]`.
    unsafe fn transpose16(r: &[Self::V; 16]) -> [Self::V; 16];
    /// The lane sums of 16 vectors, four to a result: lane `j` of `s[i]` is the sum of
    /// `v[4 i + j]`'s lanes, each as `((l0 + l2) + (l1 + l3))` within a 128-bit block and
    /// `(b0 + b2) + (b1 + b3)` across the blocks.
    unsafe fn lane_sums16(v: &[Self::V; 16]) -> [std::arch::x86_64::__m128; 4];
    /// The same sums of 4 vectors, lane `j` the sum of `v[j]`.
    unsafe fn lane_sums4(v: &[Self::V; 4]) -> std::arch::x86_64::__m128;
}

/// `a` with every element written: arrays of vectors (or masks) are built so, not zeroed
/// first and then written, as a zeroed array of a kilobyte or more compiles to a call of
/// the C library's `memset` (and on AVX2 a `vzeroupper` before it) every time: once a
/// line or a block in the transforms and transposes (in the profile of the 3-D Winograd
/// weight gradient at 32 channels, 48x32x64, the outer kernel's transposes' memset alone
/// took 4.4% of the samples).
///
/// # Safety
/// Every element of `a` is written.
#[inline(always)]
pub unsafe fn assume_init<T, const N: usize>(a: [std::mem::MaybeUninit<T>; N]) -> [T; N] {
    // SAFETY: MaybeUninit<T> has T's layout, and the caller wrote every element
    unsafe { std::ptr::read(a.as_ptr().cast()) }
}

/// The first `min(n, 16)` lanes.
#[inline(always)]
pub fn first(n: usize) -> u16 {
    ((1u32 << n.min(16)) - 1) as u16
}

/// The register block of the lane and outer-product kernels for `$vecs` channel vectors:
/// `$body` with the consts `$C` (vectors) and `$N` (positions or rows) set, keeping 24
/// accumulators on AVX-512 (4 by 6, 3 by 8, 2 by 12, 1 by 16) and one vector by 6 (12 of
/// AVX2's 16 registers) where `$wide` is false. On AVX2, on the strided convolution of
/// `conv_transpose3d_fwd_bwd` (32 -> 64 channels at 48x32x64, min of 20 alternating), one
/// vector by 6 took 16.9 ms (forward) and 13.3 ms (weight gradient) at 2 threads, against
/// 22.7 and 22.9 by two vectors by 3.
macro_rules! register_block {
    ($wide:expr, $vecs:expr, |$C:ident, $N:ident| $body:expr) => {
        match $vecs {
            4 if $wide => {
                const $C: usize = 4;
                const $N: usize = 6;
                $body
            }
            3 if $wide => {
                const $C: usize = 3;
                const $N: usize = 8;
                $body
            }
            2 if $wide => {
                const $C: usize = 2;
                const $N: usize = 12;
                $body
            }
            _ if $wide => {
                const $C: usize = 1;
                const $N: usize = 16;
                $body
            }
            _ => {
                const $C: usize = 1;
                const $N: usize = 6;
                $body
            }
        }
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use register_block;

/// `$body` with the const `$R` set to `$left` (below 16 and below `$block`; nothing for
/// 0): the last register block of a row of blocks, of its own count.
macro_rules! block_tail {
    ($left:expr, $block:expr, |$R:ident| $body:expr) => {
        match $left {
            0 => {}
            1 => {
                const $R: usize = 1;
                $body
            }
            2 => {
                const $R: usize = 2;
                $body
            }
            3 if $block > 3 => {
                const $R: usize = 3;
                $body
            }
            4 if $block > 4 => {
                const $R: usize = 4;
                $body
            }
            5 if $block > 5 => {
                const $R: usize = 5;
                $body
            }
            6 if $block > 6 => {
                const $R: usize = 6;
                $body
            }
            7 if $block > 7 => {
                const $R: usize = 7;
                $body
            }
            8 if $block > 8 => {
                const $R: usize = 8;
                $body
            }
            9 if $block > 9 => {
                const $R: usize = 9;
                $body
            }
            10 if $block > 10 => {
                const $R: usize = 10;
                $body
            }
            11 if $block > 11 => {
                const $R: usize = 11;
                $body
            }
            12 if $block > 12 => {
                const $R: usize = 12;
                $body
            }
            13 if $block > 13 => {
                const $R: usize = 13;
                $body
            }
            14 if $block > 14 => {
                const $R: usize = 14;
                $body
            }
            15 if $block > 15 => {
                const $R: usize = 15;
                $body
            }
            r => unreachable!("{r} left of blocks of {}", $block),
        }
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use block_tail;

/// A kernel body for any [`Isa`]: its arguments are the implementor's fields.
#[cfg(target_arch = "x86_64")]
pub trait Kernel {
    type Out;
    /// The body on `I`. Implement it `#[inline(always)]`, and everything generic it calls
    /// too, so that all of it is compiled for `I` (see the module docs).
    ///
    /// # Safety
    /// `I`'s instruction set is available, and the kernel's own contract holds.
    unsafe fn run<I: Isa>(self) -> Self::Out;
}

/// `k` run on [`level`]'s instruction set.
///
/// # Safety
/// The CPU has AVX2 and FMA at least ([`level`] is some), and `k`'s contract holds.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub unsafe fn run<K: Kernel>(k: K) -> K::Out {
    match level() {
        Some(Level::Avx512) => on_avx512(k),
        Some(Level::Avx2) => on_avx2(k),
        None => unreachable!("a vector kernel called without AVX2: callers check `kernel::enabled` first"),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn on_avx512<K: Kernel>(k: K) -> K::Out {
    k.run::<Avx512>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn on_avx2<K: Kernel>(k: K) -> K::Out {
    k.run::<Avx2>()
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use std::arch::x86_64::_mm_storeu_ps;

    /// Every operation of [`Isa`] on fixed values, as one list: each mask's load and
    /// store, the arithmetic, both permutes, the transpose and both lane-sum trees.
    struct Probe<'a>(&'a [f32]);

    /// The masks the probe tries: none, all, prefixes and inner ranges, each half alone.
    const MASKS: [u16; 8] = [0, 0xffff, 0x0001, 0x00ff, 0x01ff, 0x7ffe, 0xff00, 0x0ff0];

    impl Kernel for Probe<'_> {
        type Out = Vec<f32>;
        #[inline(always)]
        unsafe fn run<I: Isa>(self) -> Vec<f32> {
            let x = self.0.as_ptr();
            let mut out = vec![0f32; 16];
            let put = |out: &mut Vec<f32>, v: I::V| {
                let n = out.len();
                out.resize(n + 16, 0.0);
                I::store(out[n..].as_mut_ptr(), v);
            };
            let (a, b, c) = (I::load(x), I::load(x.add(16)), I::load(x.add(32)));
            for bits in MASKS {
                let m = I::mask(bits);
                put(&mut out, I::load_m(m, x.add(48)));
                let mut dst = [-9f32; 16];
                I::store_m(dst.as_mut_ptr(), m, a);
                out.extend(dst);
            }
            let odd = I::load(x.add(64));
            for v in [I::add(a, b), I::sub(a, b), I::mul(a, b), I::fmadd(a, b, c), I::fnmadd(a, b, c), I::splat(0.25)] {
                put(&mut out, v);
            }
            for v in [I::relu(a), I::relu(odd)] {
                put(&mut out, v);
            }
            let (e, o) = I::split_even_odd(a, b);
            let [z0, z1] = I::zip(a, b);
            for v in [e, o, z0, z1] {
                put(&mut out, v);
            }
            let mut r = [I::zero(); 16];
            for (i, v) in r.iter_mut().enumerate() {
                *v = I::load(x.add(16 * i));
            }
            for v in I::transpose16(&r) {
                put(&mut out, v);
            }
            let mut s = [0f32; 4];
            for q in I::lane_sums16(&r) {
                _mm_storeu_ps(s.as_mut_ptr(), q);
                out.extend(s);
            }
            _mm_storeu_ps(s.as_mut_ptr(), I::lane_sums4(&[r[3], r[7], r[8], r[15]]));
            out.extend(s);
            out
        }
    }

    /// The probe's list computed lane by lane.
    fn expected(x: &[f32]) -> Vec<f32> {
        let v = |i: usize| &x[16 * i..16 * i + 16];
        let (a, b, c) = (v(0), v(1), v(2));
        let mut out = vec![0f32; 16];
        for bits in MASKS {
            let on = |l: usize| bits >> l & 1 == 1;
            out.extend((0..16).map(|l| if on(l) { x[48 + l] } else { 0.0 }));
            out.extend((0..16).map(|l| if on(l) { a[l] } else { -9.0 }));
        }
        out.extend((0..16).map(|l| a[l] + b[l]));
        out.extend((0..16).map(|l| a[l] - b[l]));
        out.extend((0..16).map(|l| a[l] * b[l]));
        out.extend((0..16).map(|l| a[l].mul_add(b[l], c[l])));
        out.extend((0..16).map(|l| (-a[l]).mul_add(b[l], c[l])));
        out.extend([0.25; 16]);
        let relu = |v: f32| if v > 0.0 { v } else { 0.0 };
        out.extend((0..16).map(|l| relu(a[l])));
        out.extend((0..16).map(|l| relu(x[64 + l])));
        let ab: Vec<f32> = a.iter().chain(b).copied().collect();
        out.extend((0..16).map(|l| ab[2 * l]));
        out.extend((0..16).map(|l| ab[2 * l + 1]));
        out.extend((0..32).map(|l| if l % 2 == 0 { a[l / 2] } else { b[l / 2] }));
        out.extend((0..256).map(|q| v(q % 16)[q / 16]));
        let tree = |w: &[f32]| {
            let block = |k: usize| (w[4 * k] + w[4 * k + 2]) + (w[4 * k + 1] + w[4 * k + 3]);
            (block(0) + block(2)) + (block(1) + block(3))
        };
        out.extend((0..16).map(|i| tree(v(i))));
        out.extend([3, 7, 8, 15].map(|i| tree(v(i))));
        out
    }

    /// On every instruction set this CPU has, bit for bit the lane-by-lane values (the
    /// lane sums in the tree's order, which rounds differently from other orders).
    #[test]
    fn every_operation_on_every_set_this_cpu_has() {
        let mut x: Vec<f32> = (0..256).map(|i| ((i * 7919) % 211) as f32 / 13.0 - 8.0 + 1e-3 * i as f32).collect();
        // the ReLU's edge cases: zeros of both signs, NaN, infinities, the smallest values
        x[64..72].copy_from_slice(&[0.0, -0.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e-45, -1e-45, f32::MIN]);
        let want = expected(&x);
        let mut sets = 0;
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: detected; the probe reads 256 values of x
            let got = unsafe { on_avx2(Probe(&x)) };
            assert!(got.iter().zip(&want).all(|(g, w)| g.to_bits() == w.to_bits()), "AVX2: {got:?}");
            assert_eq!(got.len(), want.len());
            sets += 1;
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: as above
            let got = unsafe { on_avx512(Probe(&x)) };
            assert!(got.iter().zip(&want).all(|(g, w)| g.to_bits() == w.to_bits()), "AVX-512: {got:?}");
            assert_eq!(got.len(), want.len());
            sets += 1;
        }
        if sets < 2 {
            eprintln!("notice: {sets} of the 2 instruction sets on this CPU; the others untested here");
        }
    }
}
