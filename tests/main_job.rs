//! The main job (README's first command, `scve train` with no flags): SCVE, small preset,
//! maxdisp 64, synthetic data. Its validation EPE after training must be at most half the
//! untrained network's. It takes about 9 minutes on 2 cores, so it is `#[ignore]`d in the
//! ordinary test run; `.ci/run` runs it on its own:
//! `cargo test --release --test main_job -- --ignored --nocapture`.

use std::time::Instant;

#[test]
#[ignore = "the 9-minute main job; .ci/run runs it with --ignored"]
fn the_default_training_run_halves_the_validation_epe() {
    let out = std::env::temp_dir().join(format!("scve-main-job-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let t0 = Instant::now();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(["train", "--out", out.to_str().unwrap()])
        .status()
        .expect("scve runs");
    assert!(status.success(), "scve train failed: {status}");
    eprintln!("main job took {:.0} s", t0.elapsed().as_secs_f64());
    let log = std::fs::read_to_string(out.join("metrics.jsonl")).expect("metrics.jsonl");
    let val: Vec<(u64, f64)> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("a JSON line"))
        .filter(|v| v["split"] == "val")
        .map(|v| (v["epoch"].as_u64().unwrap(), v["epe"].as_f64().unwrap()))
        .collect();
    let (first, last) = (val[0], *val.last().unwrap());
    eprintln!("validation EPE: untrained {:.3}, after epoch {} {:.3}", first.1, last.0, last.1);
    assert_eq!(first.0, 0);
    assert!(last.0 >= 1);
    assert!(last.1 <= 0.5 * first.1, "validation EPE {:.3} -> {:.3} is not halved", first.1, last.1);
    assert!(trainer::run::newest_checkpoint(&out).is_some());
    for png in ["curves.png", "epoch_000/pair_000.png", "epoch_001/pair_003.png"] {
        assert!(out.join("plots").join(png).exists(), "plots/{png} missing");
    }
    let _ = std::fs::remove_dir_all(&out);
}
