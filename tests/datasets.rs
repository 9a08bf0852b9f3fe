//! Datasets and loading: the four layouts read from disk (invalid disparities as 0), list
//! files checked line by line, sizes checked, training crops deterministic per epoch,
//! test-time padding undone exactly, and background prefetching equal to direct loading.

use std::path::PathBuf;

use autograd::ndarray::{Array2, Array3};
use trainer::data::dataset::{pad_to, read_list, unpad, Dataset, DatasetKind, MEAN, STD};
use trainer::data::loader::{eval_batch, train_batches, Prefetch};
use trainer::data::synth_files::write_dataset;
use trainer::data::synthetic::{generate, SynthConfig};
use trainer::data::{image_io, pfm};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-ds-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sceneflow_layout_written_by_synth_reads_back() {
    let root = dir("sf");
    let cfg = SynthConfig::new(48, 64, 32);
    let list = write_dataset(&root, 3, &cfg, 5, || {}).unwrap();
    let ds = Dataset::files(DatasetKind::SceneFlow, &root, &list).unwrap();
    assert_eq!(ds.len(), 3);
    let s = ds.get(1).unwrap();
    let want = generate(&cfg, trainer::data::synth_files::pair_seed(5, 1));
    assert_eq!(s.disp, want.disp, "PFM disparities are exact");
    // 8-bit views: within half a step
    for (a, b) in s.left.iter().zip(want.left.iter()) {
        approx::assert_abs_diff_eq!(a, b, epsilon = 0.5 / 255.0 + 1e-6);
    }
}

#[test]
fn kitti_and_middlebury_invalid_pixels_become_zero() {
    let root = dir("kitti");
    let img = Array3::from_elem((3, 4, 6), 0.5f32);
    image_io::write_rgb(&root.join("l.png"), &img).unwrap();
    image_io::write_rgb(&root.join("r.png"), &img).unwrap();
    let d = Array2::from_shape_fn((4, 6), |(y, x)| if (x + y) % 3 == 0 { 0.0 } else { 10.0 + x as f32 * 0.25 });
    image_io::write_disparity_u16(&root.join("d.png"), &d).unwrap();
    std::fs::write(root.join("list.txt"), "l.png r.png d.png\n").unwrap();
    let k = Dataset::files(DatasetKind::Kitti, &root, &root.join("list.txt")).unwrap().get(0).unwrap();
    assert_eq!(k.disp, d);
    // Middlebury: inf marks invalid
    let mut m = d.clone();
    m[[0, 0]] = f32::INFINITY;
    m[[1, 1]] = f32::NAN;
    pfm::write_pfm(&root.join("d.pfm"), &m.clone().into_dyn()).unwrap();
    std::fs::write(root.join("mb.txt"), "l.png r.png d.pfm\n").unwrap();
    let mb = Dataset::files(DatasetKind::Middlebury, &root, &root.join("mb.txt")).unwrap().get(0).unwrap();
    assert_eq!((mb.disp[[0, 0]], mb.disp[[1, 1]], mb.disp[[0, 1]]), (0.0, 0.0, m[[0, 1]]));
}

#[test]
fn bad_lists_and_mismatched_sizes_name_the_culprit() {
    let root = dir("bad");
    std::fs::write(root.join("list.txt"), "a.png b.png c.pfm\nonly two.png\n").unwrap();
    let e = read_list(&root.join("list.txt"), &root).unwrap_err().to_string();
    assert!(e.contains("list.txt") && e.contains("line 2") && e.contains("2 columns"), "{e}");
    image_io::write_rgb(&root.join("l.png"), &Array3::from_elem((3, 4, 6), 0.5)).unwrap();
    image_io::write_rgb(&root.join("r.png"), &Array3::from_elem((3, 4, 5), 0.5)).unwrap();
    pfm::write_pfm(&root.join("d.pfm"), &Array2::<f32>::zeros((4, 6)).into_dyn()).unwrap();
    std::fs::write(root.join("sizes.txt"), "l.png r.png d.pfm\n").unwrap();
    let e =
        Dataset::files(DatasetKind::SceneFlow, &root, &root.join("sizes.txt")).unwrap().get(0).unwrap_err().to_string();
    assert!(e.contains("sizes disagree") && e.contains("r.png"), "{e}");
    std::fs::write(root.join("missing.txt"), "l.png gone.png d.pfm\n").unwrap();
    let e = Dataset::files(DatasetKind::SceneFlow, &root, &root.join("missing.txt"))
        .unwrap()
        .get(0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("gone.png"), "{e}");
    let e = Dataset::files(DatasetKind::SceneFlow, &root, &root.join("no-list.txt")).unwrap_err().to_string();
    assert!(e.contains("no-list.txt"), "{e}");
}

#[test]
fn training_batches_are_normalised_crops_fixed_by_seed_and_epoch() {
    let ds = Dataset::synthetic(SynthConfig::new(64, 96, 32), 5, 7);
    let a: Vec<_> = train_batches(ds.clone(), 2, (32, 48), (1, 1), 0).map(|b| b.unwrap()).collect();
    assert_eq!(a.len(), 3);
    assert_eq!(a[0].left.shape(), [2, 3, 32, 48]);
    assert_eq!(a[2].disp.shape(), [1, 32, 48]);
    let b: Vec<_> = train_batches(ds.clone(), 2, (32, 48), (1, 1), 0).map(|b| b.unwrap()).collect();
    assert!(a.iter().zip(&b).all(|(x, y)| x.left == y.left && x.disp == y.disp && x.names == y.names));
    let c: Vec<_> = train_batches(ds.clone(), 2, (32, 48), (1, 1), 1).map(|b| b.unwrap()).collect();
    assert!(a.iter().zip(&c).any(|(x, y)| x.names != y.names || x.left != y.left), "another epoch reshuffles");
    // normalised: a raw value v in [0, 1] maps into [(0 - mean)/std, (1 - mean)/std]
    let lo = (0..3).map(|c| -MEAN[c] / STD[c]).fold(f32::INFINITY, f32::min);
    assert!(a[0].left.iter().all(|&v| v >= lo - 1e-5));
    let e = train_batches(ds.clone(), 2, (128, 48), (1, 1), 0).next().unwrap().err().unwrap().to_string();
    assert!(e.contains("smaller than the crop"), "{e}");
}

/// The crop seed alone fixes each sample's crop: another order seed reorders the same
/// crops, another crop seed moves them.
#[test]
fn the_crop_seed_fixes_crops_whatever_the_order_seed() {
    let ds = Dataset::synthetic(SynthConfig::new(64, 96, 32), 6, 7);
    let crops = |seeds| {
        let mut v: Vec<(String, Vec<f32>)> = train_batches(ds.clone(), 1, (32, 48), seeds, 0)
            .map(|b| b.unwrap())
            .map(|b| (b.names[0].clone(), b.left.iter().copied().collect()))
            .collect();
        let order: Vec<String> = v.iter().map(|c| c.0.clone()).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        (order, v)
    };
    let (order_a, a) = crops((1, 9));
    let (order_b, b) = crops((2, 9));
    assert_ne!(order_a, order_b, "another order seed reorders");
    assert_eq!(a, b, "the same crop seed gives every sample the same crop");
    let (_, c) = crops((1, 10));
    assert_ne!(a, c, "another crop seed moves the crops");
}

#[test]
fn test_time_padding_is_top_and_right_and_undone_exactly() {
    let img = Array3::from_shape_fn((3, 37, 50), |(c, y, x)| (c + y + x) as f32);
    let (p, top, right) = pad_to(&img, (16, 0));
    assert_eq!((p.dim(), top, right), ((3, 48, 64), 11, 14));
    assert_eq!(p[[0, 0, 0]], 0.0);
    assert_eq!(p[[1, 11, 0]], img[[1, 0, 0]]);
    let pred = p.index_axis(autograd::ndarray::Axis(0), 1).to_owned();
    assert_eq!(unpad(&pred, top, right), img.index_axis(autograd::ndarray::Axis(0), 1));
    let ds = Dataset::synthetic(SynthConfig::new(40, 70, 16), 1, 3);
    let b = eval_batch(&ds, 0, (16, 0)).unwrap();
    assert_eq!((b.left.shape(), b.pad), ([1, 3, 48, 80].as_slice(), (8, 10)));
    assert_eq!(b.disp.shape(), [1, 40, 70]);
    // PCW-Net's rule: multiples of 32; MSNet2D's adds a smallest width
    let b = eval_batch(&ds, 0, (32, 0)).unwrap();
    assert_eq!(
        (b.left.shape(), b.right.shape(), b.pad),
        ([1, 3, 64, 96].as_slice(), [1, 3, 64, 96].as_slice(), (24, 26))
    );
    let b = eval_batch(&ds, 0, (16, 192)).unwrap();
    assert_eq!((b.left.shape(), b.pad), ([1, 3, 48, 192].as_slice(), (8, 122)));
    assert_eq!(b.disp.shape(), [1, 40, 70], "the ground truth keeps its size");
}

#[test]
fn prefetching_yields_the_same_batches_and_measures_waiting() {
    let ds = Dataset::synthetic(SynthConfig::new(32, 48, 16), 6, 2);
    let direct: Vec<_> = train_batches(ds.clone(), 2, (32, 32), (4, 4), 0).map(|b| b.unwrap().left).collect();
    let d2 = ds.clone();
    let mut pf = Prefetch::new(2, move || Box::new(train_batches(d2, 2, (32, 32), (4, 4), 0)));
    let fetched: Vec<_> = pf.by_ref().map(|b| b.unwrap().left).collect();
    assert_eq!(direct, fetched);
    assert!(pf.waited().as_secs_f64() >= 0.0);
}
