//! `scve ablate` end to end on the tiny preset: two rows, two seeds, the files it writes,
//! and a second invocation that skips finished runs and resumes an interrupted one.

use std::process::{Command, Output};

fn scve(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(args).output().expect("run scve")
}

/// `scve ablate` of the two rows on the tiny preset into `d`, `seeds` seeds, then `more`.
fn tiny(d: &std::path::Path, seeds: &str, more: &[&str]) -> Vec<String> {
    let mut a = vec!["ablate", "--out", d.to_str().unwrap(), "--rows", "gwcnet,sgce+sce+recond", "--seeds", seeds];
    a.extend(["--preset", "tiny", "--maxdisp", "16", "--crop", "32x64", "--synthetic-train", "4"]);
    a.extend(["--synthetic-test", "2", "-q"]);
    a.extend(more);
    a.into_iter().map(String::from).collect()
}

#[test]
fn two_rows_two_seeds_end_to_end() {
    let d = std::env::temp_dir().join(format!("scve-ablate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let owned = tiny(&d, "2", &["--epochs", "2"]);
    let args: Vec<&str> = owned.iter().map(String::as_str).collect();
    let out = scve(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in
        ["results.json", "table.md", "ablation.png", "gwcnet/seed-1/metrics.jsonl", "sgce+sce+recond/seed-2/done.json"]
    {
        assert!(d.join(f).is_file(), "{f}");
    }
    let read = || serde_json::from_slice::<serde_json::Value>(&std::fs::read(d.join("results.json")).unwrap()).unwrap();
    let r = read();
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!((rows[0]["name"].as_str(), rows[1]["model"].as_str()), (Some("gwcnet"), Some("scve")));
    for row in rows {
        let runs = row["runs"].as_array().unwrap();
        let seeds: Vec<u64> = runs.iter().map(|r| r["seed"].as_u64().unwrap()).collect();
        assert_eq!(seeds, [1, 2]);
        let epes: Vec<f64> = runs.iter().map(|r| r["epe"].as_f64().unwrap()).collect();
        let mean = (epes[0] + epes[1]) / 2.0;
        approx::assert_abs_diff_eq!(row["mean"]["epe"].as_f64().unwrap(), mean, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(
            row["std"]["epe"].as_f64().unwrap(),
            (epes[0] - epes[1]).abs() / 2f64.sqrt(),
            epsilon = 1e-12
        );
        assert_eq!(row["vs_first"]["of"], 2);
    }
    approx::assert_abs_diff_eq!(rows[0]["vs_first"]["epe_diff_mean"].as_f64().unwrap(), 0.0, epsilon = 1e-15);
    // the runs' EPE is the last validation of each run's own log
    let log = std::fs::read_to_string(d.join("gwcnet/seed-2/metrics.jsonl")).unwrap();
    let last: serde_json::Value =
        serde_json::from_str(log.lines().filter(|l| l.contains("\"val\"")).last().unwrap()).unwrap();
    assert_eq!(last["epe"], rows[0]["runs"][1]["epe"]);
    // the seed moves initialisation and order, never the crops
    for s in [1, 2] {
        let cfg = std::fs::read_to_string(d.join(format!("gwcnet/seed-{s}/config.toml"))).unwrap();
        assert!(cfg.contains(&format!("seed = {s}")) && cfg.contains("crop_seed = 1"), "{cfg}");
    }
    let table = std::fs::read_to_string(d.join("table.md")).unwrap();
    assert!(table.contains("| sgce+sce+recond | - | yes | - | yes |") && table.contains("fewer than 3"), "{table}");

    // again: finished runs are skipped; one whose record was lost resumes from its
    // checkpoint to the same result
    std::fs::remove_file(d.join("gwcnet/seed-1/done.json")).unwrap();
    let out = scve(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let again = read();
    for (a, b) in rows.iter().zip(again["rows"].as_array().unwrap()) {
        for (ra, rb) in a["runs"].as_array().unwrap().iter().zip(b["runs"].as_array().unwrap()) {
            assert_eq!(ra["epe"], rb["epe"]);
        }
    }
    assert_eq!(rows[1]["runs"][0]["seconds"], again["rows"][1]["runs"][0]["seconds"], "skipped, not rerun");

    // flags that belong to the rows are errors
    let bad = scve(&["ablate", "--out", d.to_str().unwrap(), "--model", "scve"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--model"));
    let bad = scve(&["ablate", "--out", d.to_str().unwrap(), "--rows", "nope"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unknown row"));
}

/// `--grid`: every point repeats the rows in its own folder, a loss weight applies only to
/// the rows with that term (GwcNet-GC's runs serve every such point), the table and
/// results carry the grid, the difference to the first row is taken per point, and a bad
/// grid fails before any run, naming the option.
#[test]
fn grid_points_cross_the_rows() {
    let d = std::env::temp_dir().join(format!("scve-ablate-grid-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let owned = tiny(&d, "1", &[]);
    let common: Vec<&str> = owned.iter().map(String::as_str).collect();
    let mut args = common.to_vec();
    args.extend(["--grid", "epochs=1,2", "--grid", "term=ce:0.5,2", "--grid", "lrepochs=1,2:2"]);
    let out = scve(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "epochs=1+lrepochs=1,2_2/gwcnet/seed-1/done.json",
        "epochs=2+lrepochs=1,2_2/gwcnet/seed-1/done.json",
        "epochs=1+ce=0.5+lrepochs=1,2_2/sgce+sce+recond/seed-1/done.json",
        "epochs=2+ce=2+lrepochs=1,2_2/sgce+sce+recond/seed-1/done.json",
    ] {
        assert!(d.join(f).is_file(), "{f}");
    }
    assert!(!d.join("epochs=1+ce=0.5+lrepochs=1,2_2/gwcnet").exists(), "the CE weight does not apply to GwcNet-GC");
    let cfg =
        std::fs::read_to_string(d.join("epochs=2+ce=2+lrepochs=1,2_2/sgce+sce+recond/seed-1/config.toml")).unwrap();
    assert!(cfg.contains("epochs = 2") && cfg.contains("\"ce=2:kind=sce\""), "{cfg}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("results.json")).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8, "4 points x 2 rows");
    assert_eq!(r["grid"][1]["option"], "term:ce");
    // per point, the first row is gwcnet and its difference to itself is 0
    for pair in rows.chunks(2) {
        assert_eq!((pair[0]["name"].as_str(), pair[0]["point"].clone()), (Some("gwcnet"), pair[1]["point"].clone()));
        assert_eq!(pair[0]["vs_first"]["epe_diff_mean"], 0.0);
        let diff = pair[1]["runs"][0]["epe"].as_f64().unwrap() - pair[0]["runs"][0]["epe"].as_f64().unwrap();
        approx::assert_abs_diff_eq!(pair[1]["vs_first"]["epe_diff_mean"].as_f64().unwrap(), diff, epsilon = 1e-12);
    }
    // gwcnet at epochs=1 is one run serving both CE weights
    assert_eq!(rows[0]["runs"][0]["epe"], rows[2]["runs"][0]["epe"]);
    let table = std::fs::read_to_string(d.join("table.md")).unwrap();
    assert!(
        table.contains("| epochs | term ce |") && table.contains("| 2 | 0.5 |") && table.contains("(n/a)"),
        "{table}"
    );

    for (grid, want) in [
        ("nope=1,2", "--grid nope=1: unknown training option 'nope'"),
        ("epochs=x", "--grid epochs=x: "),
        ("crop=100x64", "row gwcnet at --grid crop=100x64: --crop"),
        ("model=scve", "set by the rows"),
        ("term=nope:1", "unknown loss term 'nope'"),
        ("epochs", "expected OPTION=V1,V2"),
    ] {
        let mut args = common.to_vec();
        args.extend(["--grid", grid]);
        let out = scve(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{grid}: {err}");
    }
}
