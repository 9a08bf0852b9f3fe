//! `scve infer` and `scve predict` on one's own pairs: every output format (.png colour
//! map, .pfm, .npy, --kitti), the colour map and range, --size, folders and patterns,
//! depth and the point cloud, the same `-o` in both commands, and every misuse an error
//! naming its flag before anything is written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use autograd::ndarray::{Array2, Ix2};
use scve::colormap::Colormap;
use trainer::data::{image_io, pfm};

fn scve(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(["--threads", "2", "-q"]).args(args).output().expect("run scve")
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn fails(o: Output, wanted: &[&str]) {
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "expected a failure naming {wanted:?}");
    for w in wanted {
        assert!(e.contains(w), "'{w}' not in: {e}");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Three synthetic pairs of 48x96 (left/, right/) in a fresh folder.
fn pairs(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-infer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    ok(scve(&["synth", "--out", s(&d.join("pairs")), "--count", "3", "--size", "48x96", "--maxdisp", "32"]));
    d
}

fn read_pfm2(p: &Path) -> Array2<f32> {
    pfm::read_pfm(p).unwrap().index_axis_move(autograd::ndarray::Axis(0), 0).into_dimensionality::<Ix2>().unwrap()
}

#[test]
fn one_pair_writes_each_format_by_extension() {
    let d = pairs("formats");
    let (l, r) = (d.join("pairs/left/000000.png"), d.join("pairs/right/000000.png"));
    let infer = |extra: &[&str]| scve(&[&["infer", s(&l), s(&r)], extra].concat());
    ok(infer(&["-o", s(&d.join("d.pfm"))]));
    let raw = read_pfm2(&d.join("d.pfm"));
    assert_eq!(raw.dim(), (48, 96));
    // .npy: the same values, float32 [H, W]
    ok(infer(&["-o", s(&d.join("d.npy"))]));
    let npy: Array2<f32> = ndarray_npy::read_npy(d.join("d.npy")).unwrap();
    assert_eq!(npy, raw);
    // --kitti: uint16 of d x 256
    ok(infer(&["-o", s(&d.join("k.png")), "--kitti"]));
    let k = image_io::read_disparity_u16(&d.join("k.png")).unwrap();
    for (a, b) in k.iter().zip(raw.iter()) {
        assert!((a - b.max(0.0)).abs() <= 0.5 / 256.0 + 1e-6, "{a} against {b}");
    }
    // a fixed range in inferno: each pixel's colour is the map's at (d - min) / (max - min)
    ok(infer(&["-o", s(&d.join("c.png")), "--colormap", "inferno", "--range", "0:40"]));
    let c = image_io::read_rgb(&d.join("c.png")).unwrap();
    assert_eq!((c.dim().1 >= 48, c.dim().2), (true, 96 + 130), "the map and its colour bar");
    for (y, x) in [(5, 5), (30, 70), (47, 95)] {
        let want = Colormap::Inferno.colour(raw[[y, x]] / 40.0);
        for ch in 0..3 {
            assert!((c[[ch, y, x]] - want[ch]).abs() <= 0.5 / 255.0 + 1e-6, "({y}, {x}): {want:?}");
        }
    }
    // --size at the views' own size changes nothing; at half, the disparity comes back at
    // the views' size, in their px (about as large: the scene is the same)
    ok(infer(&["-o", s(&d.join("same.npy")), "--size", "48x96"]));
    assert_eq!(ndarray_npy::read_npy::<_, Array2<f32>>(d.join("same.npy")).unwrap(), raw);
    ok(infer(&["-o", s(&d.join("half.npy")), "--size", "32x64"]));
    let half: Array2<f32> = ndarray_npy::read_npy(d.join("half.npy")).unwrap();
    assert_eq!(half.dim(), (48, 96));
    let mean = |a: &Array2<f32>| a.mean().unwrap();
    assert!((mean(&half) / mean(&raw) - 1.0).abs() < 0.35, "{} against {}", mean(&half), mean(&raw));
    // predict takes -o the same way
    ok(scve(&["predict", s(&l), s(&r), "-o", s(&d.join("p.npy"))]));
    assert_eq!(ndarray_npy::read_npy::<_, Array2<f32>>(d.join("p.npy")).unwrap(), raw);
}

#[test]
fn depth_and_the_point_cloud_follow_the_disparity() {
    let d = pairs("depth");
    let (l, r) = (d.join("pairs/left/000001.png"), d.join("pairs/right/000001.png"));
    let out = d.join("d.pfm");
    ok(scve(&["infer", s(&l), s(&r), "-o", s(&out), "--focal", "400", "--baseline", "0.25"]));
    let (disp, depth) = (read_pfm2(&out), read_pfm2(&d.join("d.depth.pfm")));
    let mut valid = 0;
    for (dv, z) in disp.iter().zip(depth.iter()) {
        if *dv > 0.0 {
            valid += 1;
            assert!((z - 100.0 / dv).abs() <= 1e-4 * z.abs(), "{z} against 400 * 0.25 / {dv}");
        } else {
            assert_eq!(*z, 0.0);
        }
    }
    let ply = std::fs::read(d.join("d.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply);
    let end = text.find("end_header\n").unwrap() + "end_header\n".len();
    assert!(text[..end].contains(&format!("element vertex {valid}\n")), "{}", &text[..end]);
    assert_eq!(ply.len() - end, valid * 15, "three floats and three bytes a point");
    fails(scve(&["infer", s(&l), s(&r), "-o", s(&out), "--focal", "400"]), &["--focal", "--baseline"]);
    fails(scve(&["infer", s(&l), s(&r), "-o", s(&out), "--focal", "0", "--baseline", "1"]), &["--focal 0"]);
}

#[test]
fn folders_and_patterns_run_a_set_into_a_folder() {
    let d = pairs("sets");
    let (lf, rf) = (d.join("pairs/left"), d.join("pairs/right"));
    let out = d.join("out");
    let text = ok(scve(&[
        "infer",
        s(&lf),
        s(&rf),
        "-o",
        s(&out),
        "--format",
        "npy,color",
        "--superpixels",
        s(&d.join("sp")),
        "--confidence",
        s(&d.join("conf")),
    ]));
    assert!(text.contains("3 pairs"), "{text}");
    for n in ["000000", "000001", "000002"] {
        let npy: Array2<f32> = ndarray_npy::read_npy(out.join(format!("npy/{n}.npy"))).unwrap();
        assert_eq!(npy.dim(), (48, 96));
        assert!(out.join(format!("color/{n}.png")).is_file());
        assert!(!out.join(format!("pfm/{n}.pfm")).exists(), "only the formats asked for");
        assert_eq!(image_io::read_rgb(&d.join(format!("sp/{n}.png"))).unwrap().dim(), (3, 48, 96));
        // a colour map with its bar on the right (at least 200 rows tall), the view in the corner
        let conf = image_io::read_rgb(&d.join(format!("conf/{n}.png"))).unwrap();
        assert_eq!(conf.dim(), (3, 200, 96 + 130));
    }
    // the same pairs through patterns, and through predict's list: the same numbers
    let pat = d.join("pat");
    ok(scve(&["infer", s(&lf.join("*.png")), s(&rf.join("0000*.png")), "-o", s(&pat), "--format", "npy"]));
    let a: Array2<f32> = ndarray_npy::read_npy(out.join("npy/000002.npy")).unwrap();
    assert_eq!(ndarray_npy::read_npy::<_, Array2<f32>>(pat.join("npy/000002.npy")).unwrap(), a);
    let list = std::fs::read_to_string(d.join("pairs/list.txt")).unwrap();
    let two: String = list.lines().map(|l| l.split_whitespace().take(2).collect::<Vec<_>>().join(" ") + "\n").collect();
    std::fs::write(d.join("two.txt"), two).unwrap();
    let pred = d.join("pred");
    let (root, two) = (d.join("pairs"), d.join("two.txt"));
    let args = ["predict", "--datapath", s(&root), "--testlist", s(&two)];
    ok(scve(&[&args[..], &["-o", s(&pred), "--format", "npy"]].concat()));
    assert_eq!(ndarray_npy::read_npy::<_, Array2<f32>>(pred.join("npy/000002.npy")).unwrap(), a);
    // a set cannot go to one file, and its side outputs are folders
    fails(scve(&["infer", s(&lf), s(&rf), "-o", s(&d.join("x.png"))]), &["x.png", "3 pairs go to a folder"]);
    let e = scve(&["infer", s(&lf), s(&rf), "-o", s(&out), "--superpixels", s(&d.join("sp.png"))]);
    fails(e, &["--superpixels", "sp.png", "folder"]);
    fails(scve(&["infer", s(&lf), s(&rf), "-o", s(&out), "--kitti"]), &["--kitti", "--format kitti"]);
    fails(scve(&["infer", s(&lf), s(&rf.join("000000.png")), "-o", s(&out)]), &["is a folder", "is a file"]);
}

#[test]
fn misused_flags_are_errors_naming_them_before_any_work() {
    let d = pairs("misuse");
    let (l, r) = (d.join("pairs/left/000000.png"), d.join("pairs/right/000000.png"));
    let o = d.join("o.png");
    let infer = |extra: &[&str]| scve(&[&["infer", s(&l), s(&r), "-o", s(&o)], extra].concat());
    fails(infer(&["--range", "40:2"]), &["--range", "below"]);
    fails(infer(&["--range", "7"]), &["--range", "MIN:MAX"]);
    fails(infer(&["--colormap", "jet"]), &["--colormap", "turbo, inferno, kitti"]);
    fails(infer(&["--size", "0x64"]), &["--size", "at least 1 px"]);
    fails(infer(&["--format", "npy"]), &["--format", "one file"]);
    fails(infer(&["--format", "tiff"]), &["--format", "tiff"]);
    fails(scve(&["infer", s(&l), s(&r), "-o", s(&d.join("o.pfm")), "--kitti"]), &["--kitti"]);
    fails(scve(&["infer", s(&l), s(&r), "-o", s(&d.join("o.tif"))]), &["o.tif", ".npy"]);
    assert!(!o.exists() && !d.join("o.tif").exists(), "nothing written");
}
