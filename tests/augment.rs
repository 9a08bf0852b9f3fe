//! Training augmentation: a scaled crop keeps the ground truth true (warping the right
//! view by the scaled disparity still reproduces the left), colour jitter differs per
//! view and stays in range, draws are deterministic per seed; and the `pretrain` recipe
//! resolves to its options with flags beside it taking precedence.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trainer::config::{TrainConfig, TrainOptions};
use trainer::data::augment::{crop, Augment};
use trainer::data::synthetic::stats::{median, photometric_errors};
use trainer::data::synthetic::{generate, SynthConfig};

#[test]
fn a_scaled_crop_keeps_the_ground_truth_true() {
    for (seed, s) in [(1u64, 0.8f32), (2, 1.0), (3, 1.25)] {
        // smooth textures, so that resampling itself adds little error
        let p = generate(&SynthConfig::classic(120, 200, 32).clean(), seed);
        let aug = Augment { jitter: 0.0, scale: Some((s, s)) };
        let (l, r, d) = crop((&p.left, &p.right, &p.disp), (64, 128), &aug, &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!((l.dim(), d.dim()), ((3, 64, 128), (64, 128)));
        assert!(d.iter().all(|&v| v >= 0.5 * s && v <= 31.0 * s), "scale {s}: disparities scaled with the views");
        let mut e = photometric_errors(&l, &r, &d, None);
        let (at, off) = (median(&mut e[2]), 0.5 * (median(&mut e[0]) + median(&mut e[4])));
        eprintln!("scale {s}: median error {at:.4} at the ground truth, {off:.4} at +-2 px");
        assert!(at < 0.01 && at < 0.4 * off, "scale {s}: {at} at the ground truth, {off} 2 px off");
    }
}

#[test]
fn jitter_differs_per_view_stays_in_range_and_is_deterministic() {
    let p = generate(&SynthConfig::new(80, 160, 32).clean(), 5);
    let aug = Augment { jitter: 0.3, scale: Some((0.9, 1.1)) };
    let run = |seed| crop((&p.left, &p.right, &p.disp), (64, 128), &aug, &mut ChaCha8Rng::seed_from_u64(seed));
    let (a, b) = (run(7), run(7));
    assert_eq!((&a.0, &a.1, &a.2), (&b.0, &b.1, &b.2), "same seed, same crop");
    assert!(a.0.iter().chain(a.1.iter()).all(|v| (0.0..=1.0).contains(v)));
    // the plain crop of the same draws, without jitter: the jitter moved both views, by
    // different amounts
    let plain = crop(
        (&p.left, &p.right, &p.disp),
        (64, 128),
        &Augment { jitter: 0.0, ..aug },
        &mut ChaCha8Rng::seed_from_u64(7),
    );
    let moved = |x: &autograd::ndarray::Array3<f32>, y: &autograd::ndarray::Array3<f32>| {
        x.iter().zip(y.iter()).map(|(a, b)| (a - b).abs()).sum::<f32>() / x.len() as f32
    };
    let (ml, mr) = (moved(&a.0, &plain.0), moved(&a.1, &plain.1));
    assert!(ml > 1e-3 && mr > 1e-3 && (ml - mr).abs() > 1e-4, "left moved {ml}, right {mr}");
    assert_eq!(a.2, plain.2, "jitter leaves the disparity alone");
    assert!(run(8).0 != a.0, "another seed, another crop");
}

#[test]
fn the_pretrain_recipe_resolves_and_flags_override_it() {
    let o = TrainOptions { recipe: Some("pretrain".into()), ..Default::default() };
    let c = TrainConfig::resolve(o).unwrap();
    assert_eq!((c.head.maxdisp, c.crop, c.synthetic_train, c.epochs), (96, (64, 256), 1024, 7));
    assert_eq!(c.augment, Augment { jitter: 0.2, scale: Some((0.8, 1.25)) });
    assert_eq!(c.options.recipe.as_deref(), Some("pretrain"), "config.toml records the recipe");
    assert_eq!(c.options.scale_aug.as_deref(), Some("0.8,1.25"));
    let o = TrainOptions { recipe: Some("pretrain".into()), epochs: Some(2), maxdisp: Some(64), ..Default::default() };
    let c = TrainConfig::resolve(o).unwrap();
    assert_eq!((c.epochs, c.head.maxdisp, c.crop), (2, 64, (64, 256)), "flags beside the recipe win");
    let e = TrainConfig::resolve(TrainOptions { recipe: Some("nope".into()), ..Default::default() }).unwrap_err();
    assert!(e.contains("--recipe") && e.contains("pretrain"), "{e}");
    let e = TrainConfig::resolve(TrainOptions { scale_aug: Some("2,1".into()), ..Default::default() }).unwrap_err();
    assert!(e.contains("--scale-aug"), "{e}");
    let e = TrainConfig::resolve(TrainOptions { color_jitter: Some(1.5), ..Default::default() }).unwrap_err();
    assert!(e.contains("--color-jitter"), "{e}");
}
