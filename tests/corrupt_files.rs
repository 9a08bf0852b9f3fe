//! Corrupted files never crash a reader: truncation anywhere, bit flips, inserted bytes and
//! header numbers made huge, zero or negative end in an error naming the file, or in a good
//! read where only pixel data changed: PFM, images and KITTI disparities, our safetensors
//! checkpoints, PyTorch zip and legacy checkpoints through `scve convert`, list files, TOML
//! configs, parity JSON. (`corrupt_alloc.rs` bounds the memory such reads take.)

use std::path::PathBuf;

mod common;

use autograd::ndarray::ArrayD;
use proptest::prelude::*;
use trainer::data::pfm;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-corrupt-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// A valid PFM's bytes (`c` channels of `h x w`).
fn pfm_bytes(c: usize, h: usize, w: usize) -> Vec<u8> {
    let p = tmp(&format!("src-{c}-{h}-{w}.pfm"));
    let img = ArrayD::from_shape_fn(autograd::ndarray::IxDyn(&[c, h, w]), |i| (i[0] * 100 + i[1] * 10 + i[2]) as f32);
    pfm::write_pfm(&p, &img).unwrap();
    std::fs::read(&p).unwrap()
}

/// Header number replacements: huge, zero, negative, not a number.
const NUMBERS: [&str; 7] =
    ["18446744073709551615", "4611686018427387904", "1152921504606846976", "0", "-3", "1e999", "x"];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn pfm_corruption_is_an_error_or_a_good_read(c in prop::sample::select(vec![1usize, 3]), h in 1usize..6, w in 1usize..6,
                                                 kind in 0u8..4, at in any::<prop::sample::Index>(), byte in any::<u8>(),
                                                 field in 0usize..3, number in 0usize..NUMBERS.len()) {
        let good = pfm_bytes(c, h, w);
        let header_len = good.len() - 4 * c * h * w;
        let bytes = match kind {
            0 => good[..at.index(good.len())].to_vec(),
            1 => { let mut b = good.clone(); let i = at.index(b.len()); b[i] ^= 1 << (byte % 8); b }
            2 => { let mut b = good.clone(); b.insert(at.index(b.len() + 1), byte); b }
            _ => {
                // replace the width, height or scale by another number
                let text = String::from_utf8_lossy(&good[..header_len]).to_string();
                let mut toks: Vec<String> = text.split_whitespace().map(str::to_string).collect();
                toks[1 + field] = NUMBERS[number].to_string();
                let mut b = format!("{}\n{} {}\n{}\n", toks[0], toks[1], toks[2], toks[3]).into_bytes();
                b.extend_from_slice(&good[header_len..]);
                b
            }
        };
        let p = tmp("case.pfm");
        std::fs::write(&p, &bytes).unwrap();
        match pfm::read_pfm(&p) {
            Ok(img) => {
                // a good read holds no more values than the file has bytes for
                prop_assert!(img.len() * 4 <= bytes.len(), "{:?} from {} bytes", img.dim(), bytes.len());
            }
            Err(e) => prop_assert!(e.to_string().contains("case.pfm"), "{}", e),
        }
    }
}

/// A header whose byte count wraps around (2^60 x 4 floats = 2^64 bytes) must not pass the
/// length check and then allocate the wrapped size's image.
#[test]
fn pfm_sizes_that_wrap_are_errors() {
    for header in ["Pf\n1152921504606846976 4\n-1\n", "PF\n4 384307168202282326\n-1\n", "Pf\n0 4\n-1\n"] {
        let p = tmp("wrap.pfm");
        let mut b = header.as_bytes().to_vec();
        b.extend_from_slice(&[0u8; 64]);
        std::fs::write(&p, &b).unwrap();
        let e = pfm::read_pfm(&p).err().unwrap_or_else(|| panic!("{header:?} read"));
        assert!(e.to_string().contains("wrap.pfm"), "{e}");
    }
}

/// `good` corrupted by `kind`: truncated at `at`, one bit flipped, or a byte inserted.
fn corrupt(good: &[u8], kind: u8, at: usize, byte: u8) -> Vec<u8> {
    let mut b = good.to_vec();
    match kind % 3 {
        0 => b.truncate(at % good.len()),
        1 => {
            let i = at % b.len();
            b[i] ^= 1 << (byte % 8);
        }
        _ => b.insert(at % (b.len() + 1), byte),
    }
    b
}

/// Writes `bytes` as `name` and runs `read` on it: an error must name the file; a panic
/// fails the test.
fn check_reader<T, E: std::fmt::Display>(
    name: &str,
    bytes: &[u8],
    read: impl Fn(&std::path::Path) -> Result<T, E>,
) -> Result<(), TestCaseError> {
    let p = tmp(name);
    std::fs::write(&p, bytes).unwrap();
    if let Err(e) = read(&p) {
        prop_assert!(e.to_string().contains(name), "{} does not name {}", e, name);
    }
    Ok(())
}

fn fixture(rel: &str) -> Vec<u8> {
    std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(rel)).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// Our checkpoints (safetensors): header length, JSON header and data.
    #[test]
    fn safetensors_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let good = fixture("psmnet_tiny.safetensors");
        // most flips land in the tensor data (a good read); aim half of them at the header
        let at = if byte % 2 == 0 { at % 2048 } else { at };
        check_reader("c.safetensors", &corrupt(&good, kind, at, byte), |p| autograd::TensorFile::read(p))?;
    }

    /// PyTorch's legacy checkpoint format (pickles and raw storages), through `scve convert`.
    #[test]
    fn torch_legacy_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let good = fixture("psmnet_tiny_legacy.tar");
        let b = corrupt(&good, kind, at, byte);
        let out = tmp("c.safetensors.out");
        check_reader("c.tar", &b, |p| trainer::checkpoint::convert(p, &out, models::Kind::PsmNet, 16, None))?;
    }

    /// PyTorch's zip checkpoint format (`torch.save` since 1.6), through `scve convert`.
    #[test]
    fn torch_zip_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let good = fixture("psmnet_tiny_zip.ckpt");
        let b = corrupt(&good, kind, at, byte);
        let out = tmp("z.safetensors.out");
        check_reader("z.ckpt", &b, |p| trainer::checkpoint::convert(p, &out, models::Kind::PsmNet, 16, None))?;
    }

    /// PyTorch checkpoints read directly, as `eval`, `infer` and `predict --weights X.ckpt`
    /// read them (converted in memory, the network built and loaded strictly): zip and
    /// legacy formats.
    #[test]
    fn torch_checkpoints_read_directly(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>(),
                                       zip in any::<bool>()) {
        let (good, name) = if zip { (fixture("psmnet_tiny_zip.ckpt"), "d.ckpt") } else { (fixture("psmnet_tiny_legacy.tar"), "d.tar") };
        check_reader(name, &corrupt(&good, kind, at, byte), |p| {
            trainer::checkpoint::load_network(p, Some(models::Kind::PsmNet), Some(16)).map(|_| ())
        })?;
    }

    /// List files: a good read names only pairs of three columns, else an error naming
    /// the list.
    #[test]
    fn list_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let good = b"frames/0001_l.png frames/0001_r.png disp/0001.pfm\nframes/0002_l.png frames/0002_r.png disp/0002.pfm\n";
        let b = corrupt(good, kind, at, byte);
        check_reader("c.txt", &b, |p| trainer::data::dataset::read_list(p, std::path::Path::new("/data")))?;
    }

    /// Training configs (TOML): unknown keys, wrong types, broken syntax are errors naming
    /// the file.
    #[test]
    fn toml_config_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>(),
                              field in 0usize..3, number in 0usize..NUMBERS.len()) {
        let mut good = "model = \"scve\"\npreset = \"tiny\"\nmaxdisp = 16\nepochs = 2\nlr = 0.001\ncrop = \"32x64\"\n".to_string();
        if kind % 4 == 3 {
            // a number made huge, zero, negative or not a number
            let key = ["maxdisp", "epochs", "lr"][field];
            good = good.replace(&format!("{key} = "), &format!("{key} = {} #", NUMBERS[number]));
        }
        let b = corrupt(good.as_bytes(), kind, at, byte);
        check_reader("c.toml", &b, trainer::config::TrainOptions::read_toml)?;
        // what parses is checked value by value: an error naming the option, never a panic
        if let Ok(o) = trainer::config::TrainOptions::read_toml(&tmp("c.toml")) {
            if let Err(e) = o.over(Default::default()).and_then(trainer::config::TrainConfig::resolve) {
                prop_assert!(e.contains("--") || e.contains("term"), "{}", e);
            }
        }
    }

    /// Images and KITTI 16-bit disparities.
    #[test]
    fn png_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let p = tmp("src.png");
        let img = autograd::ndarray::Array3::from_shape_fn((3, 9, 13), |(c, y, x)| ((c * 40 + y * 7 + x) % 255) as f32 / 255.0);
        trainer::data::image_io::write_rgb(&p, &img).unwrap();
        let b = corrupt(&std::fs::read(&p).unwrap(), kind, at, byte);
        check_reader("c.png", &b, trainer::data::image_io::read_rgb)?;
        check_reader("d.png", &b, trainer::data::image_io::read_disparity_u16)?;
    }

    /// Parity case files (JSON).
    #[test]
    fn parity_json_corruption(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let good = fixture("parity/ops.json");
        let b = corrupt(&good[..good.len().min(4000)], kind, at, byte);
        check_reader("c.json", &b, |p| autograd::parity::ParityFile::read(p))?;
    }
}

/// The bytes of a small PNG with its IHDR width and height replaced (CRC recomputed).
fn png_with_size(w: u32, h: u32) -> Vec<u8> {
    let p = tmp("ihdr-src.png");
    let img = autograd::ndarray::Array3::from_shape_fn((3, 4, 5), |(c, y, x)| (c + y + x) as f32 / 12.0);
    trainer::data::image_io::write_rgb(&p, &img).unwrap();
    common::with_png_size(std::fs::read(&p).unwrap(), w, h)
}

/// PNG header sizes made huge, zero or past the pixel limit: errors naming the file.
#[test]
fn png_header_sizes_are_checked() {
    for (w, h) in [(u32::MAX, u32::MAX), (0x7fff_ffff, 1), (1 << 20, 1 << 20), (0, 4), (4, 0), (8193, 8193)] {
        let p = tmp("ihdr.png");
        std::fs::write(&p, png_with_size(w, h)).unwrap();
        for e in [trainer::data::image_io::read_rgb(&p).err(), trainer::data::image_io::read_disparity_u16(&p).err()] {
            let e = e.unwrap_or_else(|| panic!("{w}x{h} read"));
            assert!(e.to_string().contains("ihdr.png"), "{e}");
        }
    }
}

/// A safetensors file whose header length or tensor shapes and offsets are made huge, zero
/// or negative.
#[test]
fn safetensors_header_numbers_are_checked() {
    let good = fixture("psmnet_tiny.safetensors");
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(good[8..8 + n].to_vec()).unwrap();
    let mut cases: Vec<Vec<u8>> = [u64::MAX, 1 << 62, 0, (good.len() as u64) + 1]
        .iter()
        .map(|len| {
            let mut b = good.clone();
            b[..8].copy_from_slice(&len.to_le_bytes());
            b
        })
        .collect();
    // the first shape's and offsets' numbers replaced
    let shape_at = header.find("\"shape\":[").unwrap() + 9;
    let offs_at = header.find("\"data_offsets\":[").unwrap() + 16;
    for at in [shape_at, offs_at] {
        let end = at + header[at..].find([',', ']']).unwrap();
        for number in NUMBERS {
            let h = format!("{}{number}{}", &header[..at], &header[end..]);
            let mut b = (h.len() as u64).to_le_bytes().to_vec();
            b.extend_from_slice(h.as_bytes());
            b.extend_from_slice(&good[8 + n..]);
            cases.push(b);
        }
    }
    for b in cases {
        let p = tmp("hdr.safetensors");
        std::fs::write(&p, &b).unwrap();
        if let Err(e) = autograd::TensorFile::read(&p) {
            assert!(e.to_string().contains("hdr.safetensors"), "{e}");
        }
    }
}

/// A PyTorch zip checkpoint whose archive numbers (the central directory's size, offset
/// and entry count; the first entry's sizes) are made huge or zero: an error naming the
/// file, or a good read.
#[test]
fn torch_zip_header_numbers_are_checked() {
    let good = fixture("psmnet_tiny_zip.ckpt");
    let eocd = good.windows(4).rposition(|w| w == b"PK\x05\x06").expect("end of central directory");
    let local = good.windows(4).position(|w| w == b"PK\x03\x04").expect("a local header");
    let out = tmp("zh.safetensors.out");
    // (position, width in bytes)
    for (at, width) in [(eocd + 10, 2), (eocd + 12, 4), (eocd + 16, 4), (local + 18, 4), (local + 22, 4)] {
        for value in [u32::MAX, 0x7fff_ffff, 0] {
            let mut b = good.clone();
            b[at..at + width].copy_from_slice(&value.to_le_bytes()[..width]);
            let p = tmp("zh.ckpt");
            std::fs::write(&p, &b).unwrap();
            if let Err(e) = trainer::checkpoint::convert(&p, &out, models::Kind::PsmNet, 16, None) {
                assert!(e.contains("zh.ckpt"), "{e}");
            }
        }
    }
}

/// A run folder (tiny SCVE, one epoch) made once for the resume cases.
fn trained_run() -> PathBuf {
    static RUN: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let d = tmp("run");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_scve"))
            .args(["train", "--preset", "tiny", "--maxdisp", "16", "--crop", "32x64", "--synthetic-train", "4"])
            .args(["--synthetic-test", "2", "--batch-size", "2", "--epochs", "1", "--threads=1", "-q", "--out"])
            .arg(&d)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        d
    })
    .clone()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// `scve train --config RUN/config.toml --resume` with that file corrupted: an error
    /// naming the file (or, where the corruption still parses, naming the options that
    /// differ from the checkpoint's), or a resume that runs; never a panic, and the
    /// checkpoint stays as it was.
    #[test]
    fn run_config_corruption_on_resume(kind in any::<u8>(), at in any::<usize>(), byte in any::<u8>()) {
        let run = trained_run();
        let case = tmp("resume-case");
        let _ = std::fs::remove_dir_all(&case);
        std::fs::create_dir_all(&case).unwrap();
        for e in std::fs::read_dir(&run).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), case.join(e.file_name())).unwrap();
            }
        }
        let good = std::fs::read(run.join("config.toml")).unwrap();
        let bad = corrupt(&good, kind, at, byte);
        let config = case.join("config.toml");
        std::fs::write(&config, &bad).unwrap();
        // a corruption that parses into a longer run would train it: at most one epoch more
        if let Ok(o) = trainer::config::TrainOptions::read_toml(&config) {
            prop_assume!(o.epochs.is_none_or(|e| e <= 2));
        }
        let ckpt = std::fs::read(case.join("checkpoint_000001.safetensors")).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_scve"))
            .args(["train", "--resume", "-q", "--threads=1", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&case)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        prop_assert!(!err.contains("panicked"), "{}", err);
        if !out.status.success() {
            prop_assert!(err.contains(&config.display().to_string()) || err.contains("--resume"), "{}", err);
            prop_assert_eq!(std::fs::read(case.join("checkpoint_000001.safetensors")).unwrap(), ckpt);
        }
    }
}
