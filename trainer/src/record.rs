//! A run folder's record: `metrics.jsonl`, written by [`MetricsLog`] from the loop's
//! events, and what keeps it clean across kills and resumes: a lock that lets one run at a
//! time write there, the repair of the log on resume (each (split, epoch, step) row once,
//! rows after the checkpoint dropped, a torn last line removed), and the check that a
//! resume asks for the options its checkpoint was trained with.
//!
//! `metrics.jsonl` holds one JSON object per line, each with `split` ("train", "val" or
//! "grad"), `epoch` and `step`: train rows the loss, `loss_TERM` for every term, `lr` and the
//! batch's metrics (`epe`, `bad1`, `bad2`, `bad3`, `d1`, `see`); val rows the metrics' means
//! over the validation images; grad rows [`crate::grad_stats::GradRow::json`].

use std::io::Write;
use std::path::{Path, PathBuf};

use losses::Metrics;
use serde_json::{json, Value};

use crate::events::Event;

/// The metrics as a JSON object (`null`s where no pixel was valid).
pub fn metrics_json(m: &Option<Metrics>) -> Value {
    match m {
        Some(m) => json!({"epe": m.epe, "bad1": m.bad1, "bad2": m.bad2, "bad3": m.bad3, "d1": m.d1, "see": m.see}),
        None => json!({"epe": null, "bad1": null, "bad2": null, "bad3": null, "d1": null, "see": null}),
    }
}

/// The writer of `metrics.jsonl`: an observer of the loop's events, appending a line per
/// logged step, statistics row and validation.
pub struct MetricsLog {
    path: PathBuf,
}

impl MetricsLog {
    /// The log of the run folder `dir`.
    pub fn new(dir: &Path) -> MetricsLog {
        MetricsLog { path: dir.join("metrics.jsonl") }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends what `event` adds to the record, if anything.
    pub fn observe(&self, event: &Event<'_>) -> Result<(), String> {
        match event {
            Event::Step { epoch, global, stats, lr, logged: true, .. } => {
                let mut line = metrics_json(&stats.metrics);
                line["epoch"] = json!(epoch);
                line["step"] = json!(global);
                line["split"] = json!("train");
                line["loss"] = json!(stats.loss);
                for (name, v) in &stats.terms {
                    line[format!("loss_{name}")] = json!(v);
                }
                line["lr"] = json!(lr);
                self.append(line)
            }
            Event::GradStats { epoch, global, rows } => {
                rows.iter().try_for_each(|r| self.append(r.json(*epoch, *global)))
            }
            Event::Validation { epoch, global, mean, .. } => {
                let mut line = metrics_json(mean);
                line["epoch"] = json!(epoch);
                line["step"] = json!(global);
                line["split"] = json!("val");
                self.append(line)
            }
            _ => Ok(()),
        }
    }

    fn append(&self, line: Value) -> Result<(), String> {
        let at = |e: std::io::Error| format!("{}: {e}", self.path.display());
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&self.path).map_err(at)?;
        writeln!(f, "{line}").map_err(at)
    }
}

/// The lock of a run folder: an exclusive lock of the operating system on `.lock`
/// (`File::try_lock`: `flock` on Unix, `LockFileEx` on Windows), held while the value
/// lives. The system releases it when the process ends however it ends, so a killed run
/// never blocks its folder, on every platform. The file holds the owner's process id, for
/// the message another run gets; it stays in the folder (removing it on release would let
/// a second run lock a new file while a third still waits on the old one).
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    /// Takes the lock of `dir`, or fails naming the folder and the process that holds it.
    pub fn take(dir: &Path) -> Result<RunLock, String> {
        use std::io::{Read, Seek, Write};
        let path = dir.join(".lock");
        let at = |e: std::io::Error| format!("{}: {e}", path.display());
        // read and write, never truncated before the lock is ours: the holder's id stays
        let mut f =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(at)?;
        match f.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = f.read_to_string(&mut text);
                let who = match text.trim().parse::<u32>() {
                    Ok(pid) => format!("process {pid}"),
                    Err(_) => "another process".to_string(),
                };
                return Err(format!(
                    "{}: another run ({who}) is training in this folder (lock {}); wait for it or choose \
                     another --out",
                    dir.display(),
                    path.display()
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(at(e)),
        }
        f.set_len(0).and_then(|()| f.rewind()).and_then(|()| writeln!(f, "{}", std::process::id())).map_err(at)?;
        remove_stale_temporaries(dir);
        Ok(RunLock { _file: f })
    }
}

/// Removes the temporary files of atomic writes a killed run left (`.NAME.PID.tmp`): with
/// the lock held, no other process writes here.
fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with('.') && name.ends_with(".tmp") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Rewrites `log` for a resume from the checkpoint of `epoch` (after global step `step`):
/// keeps each `(split, epoch, step)` row once (the first), drops train rows after `step`,
/// validation rows after `epoch` and a torn or unreadable line. Returns whether the
/// validation row of `epoch` is there (a kill between a checkpoint and its validation
/// loses it).
pub fn repair_log(log: &Path, epoch: usize, step: usize) -> Result<bool, String> {
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(format!("{}: {e}", log.display())),
    };
    let mut seen = std::collections::HashSet::new();
    let mut kept = Vec::new();
    let mut has_val = false;
    // a last line without its newline was being written when the run died
    let complete = if text.ends_with('\n') { &text[..] } else { &text[..text.rfind('\n').map_or(0, |i| i + 1)] };
    for line in complete.lines() {
        let Ok(v) = serde_json::from_str::<Value>(line) else { continue };
        let (split, e, s) = (v["split"].as_str().unwrap_or(""), v["epoch"].as_u64(), v["step"].as_u64());
        let (Some(e), Some(s)) = (e, s) else { continue };
        let keep = match split {
            "train" => s as usize <= step,
            "val" => e as usize <= epoch,
            _ => false,
        };
        if keep && seen.insert((split.to_string(), e, s)) {
            has_val |= split == "val" && e as usize == epoch;
            kept.push(line);
        }
    }
    let mut out = kept.join("\n");
    if !out.is_empty() {
        out.push('\n');
    }
    if out != text {
        autograd::io::write_atomic(log, out.as_bytes()).map_err(|e| e.to_string())?;
    }
    Ok(has_val)
}

/// The options of the checkpoint's run (its resolved configuration, as JSON) against this
/// run's: the keys that differ, as "key: checkpoint -> now". Not compared: the epoch count
/// and the learning-rate schedule (a resume may extend a run or change its schedule), the
/// output folder, and the initial weights (`loadckpt`, `allow_fresh`: a resume starts from
/// the checkpoint).
pub fn differing_options(checkpoint: &str, now: &str) -> Vec<String> {
    let (Ok(Value::Object(a)), Ok(Value::Object(b))) =
        (serde_json::from_str::<Value>(checkpoint), serde_json::from_str::<Value>(now))
    else {
        return Vec::new();
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        // what a resume may change: the budget, paths, and what is logged, saved or batched
        // for validation (none of which changes the training trajectory)
        .filter(|k| {
            !matches!(
                k.as_str(),
                "epochs"
                    | "lr"
                    | "lrepochs"
                    | "out"
                    | "loadckpt"
                    | "allow_fresh"
                    | "test_batch_size"
                    | "summary_freq"
                    | "save_freq"
            )
        })
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            let show = |v: Option<&Value>| v.map_or("(unset)".to_string(), |v| v.to_string());
            format!("{k}: {} -> {}", show(a.get(k)), show(b.get(k)))
        })
        .collect()
}
