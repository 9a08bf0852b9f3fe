//! `scve ablate` end to end on the tiny preset: two rows, two seeds, the files it writes,
//! and a second invocation that skips finished runs and resumes an interrupted one.

use std::process::{Command, Output};

fn scve(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(args).output().expect("run scve")
}

#[test]
fn two_rows_two_seeds_end_to_end() {
    let d = std::env::temp_dir().join(format!("scve-ablate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let args = [
        "ablate",
        "--out",
        d.to_str().unwrap(),
        "--rows",
        "gwcnet,sgce+sce+recond",
        "--seeds",
        "2",
        "--preset",
        "tiny",
        "--maxdisp",
        "16",
        "--crop",
        "32x64",
        "--synthetic_train",
        "4",
        "--synthetic_test",
        "2",
        "--epochs",
        "2",
        "-q",
    ];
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
