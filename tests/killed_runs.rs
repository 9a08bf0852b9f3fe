//! Killed runs leave a clean record: a tiny run killed (SIGKILL) mid-epoch, inside a
//! checkpoint write and between a checkpoint and its validation, resumed each time, ends
//! with the same final weights and the same metrics.jsonl rows, each once, as a run that
//! was never interrupted. Also: one run per folder (a lock naming the holder, released by
//! the system when the holder is killed) and a resume with other options names the keys
//! that differ.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use autograd::TensorFile;

const ARGS: [&str; 16] = [
    "train",
    "--preset",
    "tiny",
    "--maxdisp",
    "16",
    "--crop",
    "32x64",
    "--synthetic-train",
    "6",
    "--synthetic-test",
    "2",
    "--batch-size",
    "2",
    "--epochs",
    "3",
    "--threads=1",
];

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-kill-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn start(out: &Path, resume: bool, hold: &[(&str, &str)]) -> Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_scve"));
    c.args(ARGS).arg("--out").arg(out).envs(hold.iter().copied());
    if resume {
        c.arg("--resume");
    }
    c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().expect("run scve")
}

fn log_rows(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("metrics.jsonl")).unwrap_or_default().lines().map(str::to_string).collect()
}

/// Waits (at most 60 s) until `ready` holds, then kills the run with SIGKILL.
fn kill_when(mut child: Child, what: &str, ready: impl Fn() -> bool) {
    let t = Instant::now();
    while !ready() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before {what}");
        assert!(t.elapsed() < Duration::from_secs(60), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

fn has_row(out: &Path, split: &str, epoch: u64) -> bool {
    log_rows(out).iter().any(|l| {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_default();
        v["split"] == split && v["epoch"] == epoch
    })
}

#[test]
fn killed_and_resumed_runs_match_an_uninterrupted_one() {
    let (a, b) = (dir("whole"), dir("killed"));
    assert!(start(&a, false, &[]).wait().unwrap().success());

    // 1. mid-epoch 2 (the checkpoint of epoch 1 exists; held writes keep checkpoint 2 away)
    let hold = [("SCVE_TEST_HOLD_WRITE_MS", "1500")];
    kill_when(start(&b, false, &hold), "a train row of epoch 2", || has_row(&b, "train", 2));
    assert!(!b.join("checkpoint_000002.safetensors").exists());
    // 2. inside the write of checkpoint 2: its temporary file is there, the file is not
    let hold = [("SCVE_TEST_HOLD_WRITE_MS", "3000")];
    kill_when(start(&b, true, &hold), "the checkpoint write", || {
        std::fs::read_dir(&b)
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().starts_with(".checkpoint_000002"))
    });
    assert!(!b.join("checkpoint_000002.safetensors").exists());
    // 3. after checkpoint 2, before its validation
    let hold = [("SCVE_TEST_HOLD_AFTER_CHECKPOINT_MS", "3000")];
    kill_when(start(&b, true, &hold), "checkpoint 2", || b.join("checkpoint_000002.safetensors").exists());
    assert!(!has_row(&b, "val", 2), "killed before the validation of epoch 2");
    // a torn last line, as a kill inside an append leaves it
    std::fs::OpenOptions::new()
        .append(true)
        .open(b.join("metrics.jsonl"))
        .and_then(|mut f| std::io::Write::write_all(&mut f, b"{\"split\":\"train\",\"ep"))
        .unwrap();
    assert!(start(&b, true, &[]).wait().unwrap().success());

    let (fa, fb) = (
        TensorFile::read(a.join("checkpoint_000003.safetensors")).unwrap(),
        TensorFile::read(b.join("checkpoint_000003.safetensors")).unwrap(),
    );
    assert_eq!(fa.tensors, fb.tensors, "final weights and optimiser state");
    let (ra, rb) = (log_rows(&a), log_rows(&b));
    assert_eq!(ra.len(), 3 * 3 + 4, "9 train rows and 4 validations");
    assert_eq!(ra, rb, "the log of the killed run, row for row");
    assert!(lock_is_free(&a) && lock_is_free(&b), "the lock is released");
    let stray: Vec<_> = std::fs::read_dir(&b)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files of the killed writes are gone: {stray:?}");
    // the plots were rewritten from the repaired log: its curves hold each row once
    assert!(b.join("plots/curves.png").exists());
    let c = scve::plot::RunCurves::from_log(&b.join("metrics.jsonl"), "b").unwrap();
    assert_eq!((c.loss.len(), c.val_epe.len()), (9, 4));
}

/// Whether another process could take the run lock of `dir` now.
fn lock_is_free(dir: &Path) -> bool {
    let f = std::fs::OpenOptions::new().read(true).write(true).open(dir.join(".lock")).unwrap();
    f.try_lock().is_ok()
}

#[test]
fn one_run_per_folder_and_killed_holders() {
    let d = dir("lock");
    std::fs::create_dir_all(&d).unwrap();
    // a live holder: this test's own process
    let held = trainer::record::RunLock::take(&d).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_scve")).args(ARGS).arg("--out").arg(&d).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&d.display().to_string()) && err.contains(&format!("process {}", std::process::id())),
        "{err}"
    );
    drop(held);
    assert!(lock_is_free(&d), "released when its holder drops it");
    // a holder killed with SIGKILL (held in its first checkpoint write): the system releases
    // its lock, the file stays with its id, and the next run takes the folder
    let child = start(&d, false, &[("SCVE_TEST_HOLD_WRITE_MS", "3000")]);
    let pid = child.id().to_string();
    kill_when(child, "the lock", || {
        std::fs::read_to_string(d.join(".lock")).is_ok_and(|t| t.trim() == pid) && !lock_is_free(&d)
    });
    assert!(d.join(".lock").exists() && lock_is_free(&d), "a killed holder's lock is free");
    let mut args = ARGS.to_vec();
    args[14] = "1";
    let out = Command::new(env!("CARGO_BIN_EXE_scve")).args(&args).arg("--out").arg(&d).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(lock_is_free(&d));
}

#[test]
fn a_resume_with_other_options_names_the_keys() {
    let d = dir("opts");
    let mut args = ARGS.to_vec();
    args[14] = "1";
    let ok = Command::new(env!("CARGO_BIN_EXE_scve")).args(&args).arg("--out").arg(&d).output().unwrap();
    assert!(ok.status.success());
    args[14] = "2";
    let out = Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(&args)
        .args(["--out", d.to_str().unwrap(), "--resume", "--seed", "5", "--lr", "0.002", "--term", "smoothness=0.1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("seed: 1 -> 5") && err.contains("term:"), "{err}");
    assert!(
        !err.contains("epochs") && !err.contains("lr:"),
        "a longer or rescheduled run is what a resume is for: {err}"
    );
}

/// Write failures end with an error naming the path and leave the previous checkpoint
/// intact: a file where the output folder should be, a folder that vanishes, a full disk.
#[test]
fn write_failures_name_the_path_and_keep_the_last_checkpoint() {
    let run = |out: &Path, epochs: &str, resume: bool, env: &[(&str, &str)]| {
        let mut args = ARGS.to_vec();
        args[14] = epochs;
        let mut c = Command::new(env!("CARGO_BIN_EXE_scve"));
        c.args(&args).arg("--out").arg(out).envs(env.iter().copied());
        if resume {
            c.arg("--resume");
        }
        c.output().unwrap()
    };
    // a file stands where the folder should be
    let f = dir("file");
    std::fs::write(&f, b"not a folder").unwrap();
    let out = run(&f, "1", false, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains(&f.display().to_string()), "{err}");
    // a full disk while writing checkpoint 2
    let d = dir("full");
    assert!(run(&d, "1", false, &[]).status.success());
    let good = std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap();
    let out = run(&d, "2", true, &[("SCVE_TEST_FAIL_WRITES", "checkpoint_000002")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("checkpoint_000002.safetensors") && err.contains("no space left"), "{err}");
    assert_eq!(std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap(), good, "the last checkpoint is intact");
    assert!(!d.join("checkpoint_000002.safetensors").exists());
    let stray = std::fs::read_dir(&d).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().ends_with(".tmp"));
    assert!(!stray, "no temporary file left");
    // and the run goes on from there once the disk has room
    assert!(run(&d, "2", true, &[]).status.success());
    // the folder vanishes under a run (held in its first checkpoint write)
    let v = dir("vanish");
    let child = Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(ARGS)
        .arg("--out")
        .arg(&v)
        .env("SCVE_TEST_HOLD_WRITE_MS", "1500")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !v.join("metrics.jsonl").exists() {
        assert!(t.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(5));
    }
    std::fs::remove_dir_all(&v).unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains(&v.display().to_string()), "{err}");
}
