//! Corrupted headers cannot make a reader allocate what they claim: with a counting
//! allocator, reading files whose headers claim terabytes stays below a fixed bound.
//! (One test in this binary: the allocator's peak is process-wide.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// No reader may hold more than this while rejecting a header (the files are under 1 MB).
const BOUND: usize = 32 << 20;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Runs `read` on `bytes` written as `name`; returns the peak allocated above the baseline.
fn peak_of(name: &str, bytes: &[u8], read: impl Fn(&std::path::Path) -> bool) -> usize {
    let p = tmp(name);
    std::fs::write(&p, bytes).unwrap();
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let failed = read(&p);
    assert!(failed, "{name}: a header claiming more than the file holds must be an error");
    PEAK.load(Ordering::Relaxed) - base
}

#[test]
fn huge_headers_allocate_little() {
    let mut peaks = Vec::new();
    // PFM claiming 2^20 x 2^20 floats
    let mut pfm = b"Pf\n1048576 1048576\n-1\n".to_vec();
    pfm.extend_from_slice(&[0u8; 256]);
    peaks.push(("pfm", peak_of("huge.pfm", &pfm, |p| trainer::data::pfm::read_pfm(p).is_err())));

    // PNG whose IHDR claims 2^20 x 2^20 and 8193 x 8193 (past the pixel limit)
    let src = tmp("src.png");
    let img = autograd::ndarray::Array3::from_shape_fn((3, 4, 5), |(c, y, x)| (c + y + x) as f32 / 12.0);
    trainer::data::image_io::write_rgb(&src, &img).unwrap();
    for (w, h) in [(1u32 << 20, 1u32 << 20), (8193, 8193), (60000, 60000)] {
        let b = common::with_png_size(std::fs::read(&src).unwrap(), w, h);
        peaks.push(("png view", peak_of("huge.png", &b, |p| trainer::data::image_io::read_rgb(p).is_err())));
        peaks.push((
            "png disparity",
            peak_of("huge.png", &b, |p| trainer::data::image_io::read_disparity_u16(p).is_err()),
        ));
    }

    // safetensors whose header length, or one tensor's shape, claims terabytes
    let st =
        std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/psmnet_tiny.safetensors"))
            .unwrap();
    let mut b = st.clone();
    b[..8].copy_from_slice(&(1u64 << 40).to_le_bytes());
    peaks.push(("safetensors length", peak_of("huge.safetensors", &b, |p| autograd::TensorFile::read(p).is_err())));
    let n = u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(st[8..8 + n].to_vec()).unwrap();
    let at = header.find("\"shape\":[").unwrap() + 9;
    let end = at + header[at..].find([',', ']']).unwrap();
    let h = format!("{}1099511627776{}", &header[..at], &header[end..]);
    let mut b = (h.len() as u64).to_le_bytes().to_vec();
    b.extend_from_slice(h.as_bytes());
    b.extend_from_slice(&st[8 + n..]);
    peaks.push(("safetensors shape", peak_of("huge2.safetensors", &b, |p| autograd::TensorFile::read(p).is_err())));

    // a legacy PyTorch checkpoint whose first storage claims 2^40 elements
    let legacy =
        std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/psmnet_tiny_legacy.tar"))
            .unwrap();
    let out = tmp("out.safetensors");
    let mut found = false;
    for at in (0..legacy.len() - 8).rev() {
        // the storages follow the key list; the first one's element count precedes its data
        let v = u64::from_le_bytes(legacy[at..at + 8].try_into().unwrap());
        if v > 0 && v < 1 << 20 && (at + 8 + 4 * v as usize) == legacy.len() {
            let mut b = legacy.clone();
            b[at..at + 8].copy_from_slice(&(1u64 << 40).to_le_bytes());
            peaks.push((
                "torch legacy storage",
                peak_of("huge.tar", &b, |p| {
                    trainer::checkpoint::convert(p, &out, models::Kind::PsmNet, 16, None).is_err()
                }),
            ));
            found = true;
            break;
        }
    }
    assert!(found, "the legacy fixture's last storage header");

    // a PyTorch zip checkpoint whose central directory claims 4 GB, and whose first entry
    // claims 4 GB of data
    let zip =
        std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/psmnet_tiny_zip.ckpt"))
            .unwrap();
    let eocd = zip.windows(4).rposition(|w| w == b"PK\x05\x06").unwrap();
    let local = zip.windows(4).position(|w| w == b"PK\x03\x04").unwrap();
    for at in [eocd + 12, local + 18, local + 22] {
        let mut b = zip.clone();
        b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        let read = |p: &std::path::Path| trainer::checkpoint::convert(p, &out, models::Kind::PsmNet, 16, None).is_err();
        let p = tmp("huge.ckpt");
        std::fs::write(&p, &b).unwrap();
        let base = LIVE.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        // a good read is allowed here (zip keeps sizes in two places; the reader trusts the
        // data actually present): it then builds the candidate networks (the official
        // PSMNet's parameters, 21 MB), still within the bound
        let _ = read(&p);
        peaks.push(("torch zip sizes", PEAK.load(Ordering::Relaxed) - base));
    }
    for (what, peak) in &peaks {
        assert!(*peak < BOUND, "{what}: {peak} bytes allocated for a corrupted header (bound {BOUND})");
    }
    eprintln!("peak allocations: {peaks:?}");

    // Files of at most 100 bytes whose numbers claim terabytes: what a reader may hold
    // then is its own fixed buffers, nothing the header asked for.
    let mut small = Vec::new();
    let mut pfm = b"Pf\n1048576 1048576\n-1\n".to_vec();
    pfm.resize(100, 0);
    small.push(("pfm", pfm, Reader::Pfm));
    // PNG: signature, an IHDR claiming 60000 x 60000 RGB, an empty IDAT, IEND
    let png = {
        let tiny = common::with_png_size(std::fs::read(&src).unwrap(), 60000, 60000);
        let mut b = tiny[..33].to_vec();
        b.extend_from_slice(&[0, 0, 0, 0, b'I', b'D', b'A', b'T', 0x35, 0xaf, 0x06, 0x1e]);
        b.extend_from_slice(&[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82]);
        b
    };
    small.push(("png view", png.clone(), Reader::Rgb));
    small.push(("png disparity", png, Reader::Disparity));
    // safetensors: one tensor of 2^40 floats
    let header = br#"{"a":{"dtype":"F32","shape":[1099511627776],"data_offsets":[0,4398046511104]}}"#;
    let mut st = (header.len() as u64).to_le_bytes().to_vec();
    st.extend_from_slice(header);
    small.push(("safetensors", st, Reader::Safetensors));
    // a zip archive: a local header claiming 4 GB of data, an end record claiming a
    // central directory of 4 GB holding 65535 entries
    let mut z = b"PK\x03\x04".to_vec();
    z.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    z.extend_from_slice(&[0xff; 8]);
    z.extend_from_slice(&[1, 0, 0, 0, b'a']);
    z.extend_from_slice(b"PK\x05\x06");
    z.extend_from_slice(&[0, 0, 0, 0, 0xff, 0xff, 0xff, 0xff]);
    z.extend_from_slice(&[0xff, 0xff, 0xff, 0xff, 0, 0, 0, 0, 0, 0]);
    small.push(("torch zip", z, Reader::Torch("huge-small.ckpt")));
    // the legacy format's first 100 bytes (its pickles cut short)
    small.push(("torch legacy", legacy[..100].to_vec(), Reader::Torch("huge-small.tar")));
    small.push(("list", b"a.png b.png c.pfm\n".repeat(5).to_vec(), Reader::List));
    small.push(("toml", b"maxdisp = 18446744073709551615\nepochs = 4611686018427387904\n".to_vec(), Reader::Toml));
    let mut small_peaks = Vec::new();
    for (what, bytes, reader) in small {
        assert!(bytes.len() <= 100, "{what}: {} bytes", bytes.len());
        let name = match reader {
            Reader::Torch(n) => n,
            _ => "huge-small.bin",
        };
        let p = tmp(name);
        std::fs::write(&p, &bytes).unwrap();
        let base = LIVE.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let failed = match reader {
            Reader::Pfm => trainer::data::pfm::read_pfm(&p).is_err(),
            Reader::Rgb => trainer::data::image_io::read_rgb(&p).is_err(),
            Reader::Disparity => trainer::data::image_io::read_disparity_u16(&p).is_err(),
            Reader::Safetensors => autograd::TensorFile::read(&p).is_err(),
            Reader::Torch(_) => trainer::checkpoint::read_any(&p).is_err(),
            Reader::List => trainer::data::dataset::read_list(&p, std::path::Path::new("/data")).is_ok(),
            Reader::Toml => trainer::config::TrainOptions::read_toml(&p)
                .map_err(|e| e.to_string())
                .and_then(|o| o.over(Default::default()).and_then(trainer::config::TrainConfig::resolve).map(|_| ()))
                .is_err(),
        };
        assert!(failed, "{what}: the 100-byte file must be rejected (a list must read)");
        small_peaks.push((what, PEAK.load(Ordering::Relaxed) - base));
    }
    eprintln!("peak allocations, 100-byte files: {small_peaks:?}");
    for (what, peak) in &small_peaks {
        assert!(*peak < SMALL_BOUND, "{what}: {peak} bytes allocated for a 100-byte file (bound {SMALL_BOUND})");
    }
}

/// Which reader a 100-byte case goes to.
enum Reader {
    Pfm,
    Rgb,
    Disparity,
    Safetensors,
    Torch(&'static str),
    List,
    Toml,
}

/// What a reader may hold for a 100-byte file: its fixed buffers (a PNG decoder's inflate
/// window and line buffers, a file read whole), never what the header claims.
const SMALL_BOUND: usize = 256 << 10;
