//! The data layer: synthetic geometry (warping the right view by the ground truth
//! reproduces the left on visible pixels, in both styles), disparity ranges, determinism,
//! the data statistics of `scve synth --stats`, and PFM / PNG round trips with errors that
//! name the file.

use std::path::PathBuf;

use autograd::ndarray::{Array2, Array3};
use trainer::data::synthetic::stats::{median, photometric_errors, spectral_slope, summarise};
use trainer::data::synthetic::{generate, Condition, Family, Style, SynthConfig};
use trainer::data::{image_io, pfm};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-data-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Linear interpolation of row `y` of channel `c` at column `x`.
fn sample(img: &Array3<f32>, c: usize, y: usize, x: f32) -> f32 {
    let x0 = x.floor() as usize;
    let x1 = (x0 + 1).min(img.dim().2 - 1);
    let t = x - x0 as f32;
    img[[c, y, x0]] * (1.0 - t) + img[[c, y, x1]] * t
}

#[test]
fn warping_the_right_view_by_the_ground_truth_reproduces_the_left_classic() {
    // Tolerance: classic textures are band-limited (wavelength >= 4 px), so linear interpolation
    // of the right view errs by at most a few hundredths; stated as mean < 0.01 and 99th
    // percentile < 0.06 of the [0, 1] range, over the visible pixels.
    for seed in 0..6 {
        let cfg = SynthConfig::classic(96, 160, 48).clean();
        let p = generate(&cfg, seed);
        let mut errs = Vec::new();
        for y in 0..96 {
            for x in 0..160 {
                if !p.visible[[y, x]] {
                    continue;
                }
                let xr = x as f32 - p.disp[[y, x]];
                for c in 0..3 {
                    errs.push((sample(&p.right, c, y, xr) - p.left[[c, y, x]]).abs());
                }
            }
        }
        assert!(errs.len() > 3 * 96 * 160 / 2, "seed {seed}: most pixels must be visible");
        errs.sort_by(f32::total_cmp);
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        let p99 = errs[errs.len() * 99 / 100];
        eprintln!("seed {seed}: warp error mean {mean:.4}, p99 {p99:.4}, max {:.3}", errs[errs.len() - 1]);
        assert!(mean < 0.01 && p99 < 0.06, "seed {seed}: mean {mean}, p99 {p99}");
    }
}

#[test]
fn natural_views_match_sharply_at_the_ground_truth() {
    // Natural textures have sharp edges, so linear interpolation of the right view errs
    // there; the median error over visible pixels stays small, and moving 1 px off the
    // ground truth raises it many times (the ratio of `scve synth --stats`).
    for seed in 0..4 {
        let p = generate(&SynthConfig::new(96, 160, 48).clean(), seed);
        let mut e = photometric_errors(&p.left, &p.right, &p.disp, Some(&p.visible));
        assert!(e[2].len() > 96 * 160 / 2, "seed {seed}: most pixels are measured");
        let (at, off) = (median(&mut e[2]), 0.5 * (median(&mut e[1]) + median(&mut e[3])));
        eprintln!("seed {seed}: median error {at:.4} at the ground truth, {off:.4} at +-1 px");
        assert!(at < 0.01 && at < 0.3 * off, "seed {seed}: {at} at the ground truth, {off} at +-1 px");
    }
    // photometric differences raise the error at the ground truth with their strength
    let ratio = |c: Condition| {
        let cfg = SynthConfig::new(64, 128, 32).with_condition(c);
        let pairs: Vec<_> = (0..4).map(|s| generate(&cfg, s)).collect();
        summarise(&pairs).ratio(2)
    };
    let r: Vec<f32> = Condition::ALL.iter().map(|&c| ratio(c)).collect();
    eprintln!("ratio at +-2 px by condition (none, mild, default, strong): {r:?}");
    assert!(r.windows(2).all(|w| w[0] < w[1]), "{r:?}");
}

#[test]
fn every_texture_family_renders_and_textureless_is_weak() {
    // the error 2 px off the ground truth measures texture: textureless surfaces have
    // next to none, dead leaves plenty
    let off = |f: Family| {
        let mut cfg = SynthConfig::new(64, 128, 32).clean();
        cfg.family = Some(f);
        let pairs: Vec<_> = (0..3).map(|s| generate(&cfg, s)).collect();
        assert!(pairs.iter().all(|p| p.left.iter().all(|v| (0.0..=1.0).contains(v))), "{f:?}");
        summarise(&pairs).median[4]
    };
    let e: Vec<(Family, f32)> = Family::ALL.iter().map(|&f| (f, off(f))).collect();
    eprintln!("median error at +2 px per family: {e:?}");
    let of = |f: Family| e.iter().find(|(g, _)| *g == f).unwrap().1;
    assert!(of(Family::Textureless) < 0.2 * of(Family::Leaves), "{e:?}");
    assert!(e.iter().filter(|(f, _)| *f != Family::Textureless).all(|(_, v)| *v > 0.01), "{e:?}");
}

#[test]
fn spectral_slope_tells_white_noise_from_natural_textures() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let white = Array3::from_shape_fn((3, 128, 128), |_| rng.random::<f32>());
    let s = spectral_slope(&white).unwrap();
    assert!(s.abs() < 0.25, "white noise: slope {s}");
    let mut cfg = SynthConfig::new(128, 256, 32).clean();
    cfg.family = Some(Family::Leaves);
    let slopes: Vec<f32> = (0..4).map(|seed| spectral_slope(&generate(&cfg, seed).left).unwrap()).collect();
    let mean = slopes.iter().sum::<f32>() / 4.0;
    eprintln!("dead-leaves slopes {slopes:?}");
    assert!((-1.5..-0.7).contains(&mean), "dead leaves: mean slope {mean}, photographs have about -1");
    assert!(spectral_slope(&Array3::zeros((3, 8, 8))).is_none(), "too small to measure");
}

#[test]
fn disparities_stay_in_range_and_scenes_are_deterministic() {
    for (seed, (h, w, d), style) in [
        (1, (64, 128, 16), Style::Natural),
        (2, (128, 256, 64), Style::Natural),
        (3, (32, 48, 192), Style::Natural),
        (4, (64, 128, 16), Style::Classic),
        (5, (128, 256, 96), Style::Classic),
    ] {
        let cfg = SynthConfig::of_style(style, h, w, d);
        let a = generate(&cfg, seed);
        assert!(
            a.disp.iter().all(|&v| v >= 0.5 && v <= d as f32 - 1.0),
            "seed {seed}: disparity out of [0.5, {}]",
            d - 1
        );
        assert!(a.left.iter().chain(a.right.iter()).all(|v| (0.0..=1.0).contains(v)));
        let b = generate(&cfg, seed);
        assert_eq!(a.left, b.left);
        assert_eq!(a.right, b.right);
        assert_eq!(a.disp, b.disp);
        let c = generate(&cfg, seed + 100);
        assert_ne!(a.disp, c.disp, "different seeds give different scenes");
    }
}

#[test]
fn occluded_pixels_exist_next_to_foreground_objects() {
    for cfg in [SynthConfig::new(128, 256, 64), SynthConfig::classic(128, 256, 64)] {
        let p = generate(&cfg, 4);
        let hidden = p.visible.iter().filter(|v| !**v).count();
        assert!(hidden > 0 && hidden < 128 * 256 / 2, "{:?}: {hidden} occluded pixels", cfg.style);
    }
}

#[test]
fn pfm_round_trips_and_stores_rows_bottom_to_top() {
    let d = Array2::from_shape_fn((5, 7), |(y, x)| y as f32 * 10.0 + x as f32 + 0.25);
    let path = tmp("d.pfm");
    pfm::write_pfm(&path, &d.clone().into_dyn()).unwrap();
    let back = pfm::read_pfm(&path).unwrap();
    assert_eq!(back.index_axis(autograd::ndarray::Axis(0), 0), d);
    let bytes = std::fs::read(&path).unwrap();
    let header = b"Pf\n7 5\n-1.0\n".len();
    // the first stored row is the bottom one (y = 4)
    assert_eq!(f32::from_le_bytes(bytes[header..header + 4].try_into().unwrap()), 40.25);
    // big endian (positive scale) reads too
    let mut be = b"Pf\n2 1\n1.0\n".to_vec();
    be.extend_from_slice(&3.5f32.to_be_bytes());
    be.extend_from_slice(&(-1.0f32).to_be_bytes());
    let p = tmp("be.pfm");
    std::fs::write(&p, be).unwrap();
    let v = pfm::read_pfm(&p).unwrap();
    assert_eq!((v[[0, 0, 0]], v[[0, 0, 1]]), (3.5, -1.0));
    // a colour PFM
    let rgb = Array3::from_shape_fn((3, 2, 3), |(c, y, x)| (c * 100 + y * 10 + x) as f32);
    let p = tmp("rgb.pfm");
    pfm::write_pfm(&p, &rgb.clone().into_dyn()).unwrap();
    assert_eq!(pfm::read_pfm(&p).unwrap(), rgb);
}

#[test]
fn png_round_trips_rgb_and_kitti_disparity() {
    let img = Array3::from_shape_fn((3, 4, 5), |(c, y, x)| ((c * 60 + y * 20 + x * 3) as f32) / 255.0);
    let p = tmp("v.png");
    image_io::write_rgb(&p, &img).unwrap();
    let back = image_io::read_rgb(&p).unwrap();
    for (a, b) in back.iter().zip(img.iter()) {
        approx::assert_abs_diff_eq!(a, b, epsilon = 1e-6);
    }
    let d = Array2::from_shape_fn((3, 4), |(y, x)| if x == 0 { 0.0 } else { y as f32 * 7.5 + x as f32 / 256.0 });
    let p = tmp("d.png");
    image_io::write_disparity_u16(&p, &d).unwrap();
    let back = image_io::read_disparity_u16(&p).unwrap();
    assert_eq!(back, d, "values on the 1/256 grid survive exactly, 0 stays invalid");
}

#[test]
fn bad_files_name_the_file() {
    let missing = tmp("nope.pfm");
    let e = pfm::read_pfm(&missing).unwrap_err().to_string();
    assert!(e.contains("nope.pfm"), "{e}");
    let trunc = tmp("short.pfm");
    std::fs::write(&trunc, b"Pf\n100 100\n-1.0\n\x00\x00").unwrap();
    let e = pfm::read_pfm(&trunc).unwrap_err().to_string();
    assert!(e.contains("short.pfm") && e.contains("truncated"), "{e}");
    let text = tmp("text.png");
    std::fs::write(&text, b"hello").unwrap();
    let e = image_io::read_rgb(&text).unwrap_err().to_string();
    assert!(e.contains("text.png") && e.contains("PNG"), "{e}");
    let e = pfm::read_pfm(&text).unwrap_err().to_string();
    assert!(e.contains("not a PFM"), "{e}");
    // an 8-bit image is not a KITTI disparity
    let img = Array3::from_elem((3, 2, 2), 0.5f32);
    let p = tmp("rgb.png");
    image_io::write_rgb(&p, &img).unwrap();
    let e = image_io::read_disparity_u16(&p).unwrap_err().to_string();
    assert!(e.contains("16-bit"), "{e}");
}
