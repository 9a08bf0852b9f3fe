//! `scve ablate`: the paper's ablation (Table 4) at CPU scale, on the synthetic data.
//!
//! Each (row, seed) is an ordinary training run in `DIR/ROW/seed-S/` with the shared budget
//! (preset, maxdisp, crop, pairs, epochs, lr from the flags) and the row's network and loss
//! switches. The seed moves initialisation and data order only: every run has crop seed
//! `--crop-seed` (1 by default), so all see the same crops. Finished runs (a `done.json` beside their log) are skipped, interrupted ones
//! resumed. Then `results.json` (per run, mean, std, and the difference to the first row
//! paired by seed), `table.md` and `ablation.png`.
//!
//! With `--grid OPTION=V1,V2,...` ([`grid`]) every point of the grid repeats the rows, in
//! `DIR/POINT/ROW/seed-S/`, and the difference to the first row is taken at each point.

pub mod grid;

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use trainer::config::{TrainConfig, TrainOptions};

/// One row: its name, network and loss switches (`--ce`, `--recon`), and the paper's
/// columns L_ce, L_sce, L_reconC, L_reconD.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub name: &'static str,
    pub model: &'static str,
    pub ce: &'static str,
    pub recon: &'static str,
    pub columns: [bool; 4],
}

/// The rows, in the paper's order (the first six), then the other networks of Table 3
/// without and with the head: PSMNet, MobileStereoNet-2D, PCW-Net.
pub const ROWS: [Row; 12] = [
    Row { name: "gwcnet", model: "gwcnet-gc", ce: "none", recon: "none", columns: [false, false, false, false] },
    Row {
        name: "gwcnet+sce+recond",
        model: "gwcnet-gc-th",
        ce: "sce",
        recon: "disp",
        columns: [false, true, false, true],
    },
    Row { name: "sgce+reconc", model: "scve", ce: "none", recon: "color", columns: [false, false, true, false] },
    Row { name: "sgce+recond", model: "scve", ce: "none", recon: "disp", columns: [false, false, false, true] },
    Row { name: "sgce+ce+recond", model: "scve", ce: "pixel", recon: "disp", columns: [true, false, false, true] },
    Row { name: "sgce+sce+recond", model: "scve", ce: "sce", recon: "disp", columns: [false, true, false, true] },
    Row { name: "psmnet", model: "psmnet", ce: "none", recon: "none", columns: [false, false, false, false] },
    Row { name: "psmnet-th", model: "psmnet-th", ce: "sce", recon: "disp", columns: [false, true, false, true] },
    Row { name: "msnet2d", model: "msnet2d", ce: "none", recon: "none", columns: [false, false, false, false] },
    Row { name: "msnet2d-th", model: "msnet2d-th", ce: "sce", recon: "disp", columns: [false, true, false, true] },
    Row { name: "pcwnet", model: "pcwnet", ce: "none", recon: "none", columns: [false, false, false, false] },
    Row { name: "pcwnet-th", model: "pcwnet-th", ce: "sce", recon: "disp", columns: [false, true, false, true] },
];

/// Every row's name, comma-separated (for `--help`).
pub fn row_names() -> String {
    ROWS.iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
}

/// The rows named in `names` (comma-separated; all six of the paper by default).
pub fn pick_rows(names: Option<&str>) -> Result<Vec<Row>, String> {
    let Some(names) = names else { return Ok(ROWS[..6].to_vec()) };
    names
        .split(',')
        .map(|n| {
            ROWS.iter()
                .find(|r| r.name == n.trim())
                .copied()
                .ok_or_else(|| format!("--rows: unknown row '{}' (known: {})", n.trim(), row_names()))
        })
        .collect()
}

/// The shared budget unless the flags set it: the training defaults (small preset,
/// maxdisp 64, 8 epochs) with 128 training and 32 validation pairs. `--out` is taken out:
/// it names the ablation's folder.
pub fn budget(mut o: TrainOptions) -> Result<(TrainOptions, PathBuf), String> {
    let out = o.out.take().ok_or("--out: the ablation's folder is required")?;
    for (set, flag) in [
        (o.model.is_some(), "--model"),
        (o.ce.is_some(), "--ce"),
        (o.recon.is_some(), "--recon"),
        (!o.term.is_empty(), "--term"),
        (o.lambda.is_some(), "--lambda"),
        (o.mu.is_some(), "--mu"),
        (o.seed.is_some(), "--seed (use --seeds N)"),
    ] {
        if set {
            return Err(format!("{flag}: the rows set it; ablate takes the shared budget only"));
        }
    }
    o.synthetic_train = o.synthetic_train.or(Some(128));
    o.synthetic_test = o.synthetic_test.or(Some(32));
    Ok((o, out))
}

/// The training options of `row` at `seed`, in `dir`.
pub fn options(row: &Row, base: &TrainOptions, seed: u64, dir: &Path) -> TrainOptions {
    TrainOptions {
        model: Some(row.model.to_string()),
        ce: Some(row.ce.to_string()),
        recon: Some(row.recon.to_string()),
        seed: Some(seed),
        // the seed changes initialisation and data order only: every run sees the same crops
        crop_seed: Some(base.crop_seed.unwrap_or(1)),
        out: Some(dir.to_path_buf()),
        ..base.clone()
    }
}

/// The run folder of (row, seed).
pub fn run_dir(out: &Path, row: &Row, seed: u64) -> PathBuf {
    out.join(row.name).join(format!("seed-{seed}"))
}

const METRICS: [&str; 6] = ["epe", "bad1", "bad2", "bad3", "d1", "see"];

/// The validation metrics of `epoch` in a run's log.
fn final_validation(log: &Path, epoch: usize) -> Result<Value, String> {
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    text.lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["split"] == "val" && v["epoch"].as_u64() == Some(epoch as u64))
        .last()
        .ok_or_else(|| format!("{}: no validation of epoch {epoch}", log.display()))
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n.max(1.0);
    let var = if xs.len() > 1 { xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

/// One row at one grid point: its settings and its runs' resolved configurations.
struct Cell {
    row: Row,
    point: Vec<grid::Setting>,
    /// The point's settings that apply to the row.
    applied: Vec<grid::Setting>,
    /// One per seed.
    configs: Vec<TrainConfig>,
}

/// Every (point, row) with its runs resolved, before any run starts: a bad grid value
/// fails here, naming the option.
fn cells(
    base: &TrainOptions,
    rows: &[Row],
    axes: &[grid::Axis],
    seeds: usize,
    out: &Path,
) -> Result<Vec<Cell>, String> {
    let mut cells = Vec::new();
    for point in grid::points(axes) {
        for row in rows {
            let plain = TrainConfig::resolve(options(row, base, 1, out).over(TrainOptions::default())?)
                .map_err(|e| format!("row {}: {e}", row.name))?;
            let mut configs = Vec::new();
            let mut applied = Vec::new();
            for s in 0..seeds {
                let seed = s as u64 + 1;
                let (o, a) = grid::apply(&point, &options(row, base, seed, out), |t| plain.head.weight(t) != 0.0)?;
                let label = grid::label(&a);
                let dir = if label.is_empty() {
                    run_dir(out, row, seed)
                } else {
                    run_dir(&out.join(grid::folder(&label)), row, seed)
                };
                let o = TrainOptions { out: Some(dir), ..o };
                let cfg = TrainConfig::resolve(o.over(TrainOptions::default())?).map_err(|e| {
                    if point.is_empty() {
                        format!("row {}: {e}", row.name)
                    } else {
                        format!("row {} at --grid {label}: {e}", row.name)
                    }
                })?;
                configs.push(cfg);
                applied = a;
            }
            cells.push(Cell { row: *row, point: point.clone(), applied, configs });
        }
    }
    Ok(cells)
}

/// Progress of the whole ablation: `(run index, of, the run's label, event)`; the label
/// names the row, the grid point's settings that apply to it, and the seed. Each run's
/// `plots/` are drawn here, as `scve train` draws them.
pub type Progress<'a> = dyn FnMut(usize, usize, &str, &trainer::run::Event<'_>) + 'a;

/// Runs (or resumes, or skips) every (row, seed) and writes the results; returns them.
pub fn run(
    base: &TrainOptions,
    rows: &[Row],
    axes: &[grid::Axis],
    seeds: usize,
    out: &Path,
    on: &mut Progress<'_>,
) -> Result<Value, String> {
    if seeds == 0 {
        return Err("--seeds: at least 1".into());
    }
    let cells = cells(base, rows, axes, seeds, out)?;
    let total = cells.len() * seeds;
    let mut table = Vec::new();
    for (ci, cell) in cells.iter().enumerate() {
        let row = &cell.row;
        let mut runs = Vec::new();
        let mut terms = Value::Null;
        for (s, cfg) in cell.configs.iter().enumerate() {
            let seed = s as u64 + 1;
            let dir = cfg.out.clone();
            terms = json!(cfg
                .head
                .weights
                .iter()
                .filter(|(_, w)| *w != 0.0)
                .map(|(n, w)| format!("{n}={w}"))
                .collect::<Vec<_>>());
            let done = dir.join("done.json");
            let record = match std::fs::read(&done).ok().and_then(|b| serde_json::from_slice::<Value>(&b).ok()) {
                Some(v) => v,
                None => {
                    let resume = dir.join("config.toml").is_file()
                        && std::fs::read_dir(&dir)
                            .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().starts_with("checkpoint_")))
                            .unwrap_or(false);
                    let t = std::time::Instant::now();
                    let index = ci * seeds + s;
                    let name = label(row, &grid::label(&cell.applied), seed);
                    trainer::run::run(cfg, resume, |e| {
                        on(index, total, &name, &e);
                        crate::train_plots::observe(cfg, crate::train_plots::DEFAULT_PANELS, e)
                    })?;
                    let mut v = final_validation(&dir.join("metrics.jsonl"), cfg.epochs)?;
                    let keep: serde_json::Map<String, Value> =
                        METRICS.iter().map(|k| (k.to_string(), v[*k].clone())).collect();
                    v = Value::Object(keep);
                    v["seed"] = json!(seed);
                    v["seconds"] = json!(t.elapsed().as_secs_f64());
                    autograd::io::write_atomic(&done, v.to_string().as_bytes()).map_err(|e| e.to_string())?;
                    v
                }
            };
            runs.push(record);
        }
        let stat = |f: fn((f64, f64)) -> f64| -> Value {
            METRICS
                .iter()
                .map(|k| {
                    let xs: Vec<f64> = runs.iter().filter_map(|r| r[*k].as_f64()).collect();
                    (k.to_string(), if xs.is_empty() { Value::Null } else { json!(f(mean_std(&xs))) })
                })
                .collect::<serde_json::Map<_, _>>()
                .into()
        };
        let (mean, std) = (stat(|m| m.0), stat(|m| m.1));
        let point: serde_json::Map<String, Value> = cell.point.iter().map(|(o, v)| (o.clone(), json!(v))).collect();
        table.push(json!({"name": row.name, "model": row.model, "point": point, "applied": grid::label(&cell.applied),
            "terms": terms, "runs": runs, "mean": mean, "std": std}));
    }
    // differences to the first row of the same point, paired by seed
    for i in 0..table.len() {
        let first_of_point = table.iter().position(|r| r["point"] == table[i]["point"]).expect("itself");
        let first: Vec<(u64, f64)> = table[first_of_point]["runs"]
            .as_array()
            .expect("runs")
            .iter()
            .filter_map(|r| Some((r["seed"].as_u64()?, r["epe"].as_f64()?)))
            .collect();
        let row = &mut table[i];
        let diffs: Vec<f64> = row["runs"]
            .as_array()
            .expect("runs")
            .iter()
            .filter_map(|r| {
                let (seed, epe) = (r["seed"].as_u64()?, r["epe"].as_f64()?);
                first.iter().find(|f| f.0 == seed).map(|f| epe - f.1)
            })
            .collect();
        let (m, s) = mean_std(&diffs);
        row["vs_first"] = json!({"epe_diff_mean": m, "epe_diff_std": s,
            "better_in": diffs.iter().filter(|d| **d < 0.0).count(), "of": diffs.len()});
    }
    let grid: Vec<Value> = axes.iter().map(|a| json!({"option": a.option, "values": a.values})).collect();
    let results = json!({"rows": table, "seeds": seeds, "grid": grid});
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let write =
        |name: &str, bytes: &[u8]| autograd::io::write_atomic(&out.join(name), bytes).map_err(|e| e.to_string());
    write("results.json", serde_json::to_string_pretty(&results).expect("serialisable").as_bytes())?;
    write("table.md", table_md(&results).as_bytes())?;
    let img = chart(&results)?;
    trainer::data::image_io::write_rgb(&out.join("ablation.png"), &img).map_err(|e| e.to_string())?;
    Ok(results)
}

/// `table.md`: the paper's columns (and the grid's: the settings that apply to each row),
/// metrics as mean ± std over the seeds, and with a grid the EPE difference to the first
/// row of the same point, paired by seed.
pub fn table_md(results: &Value) -> String {
    let seeds = results["seeds"].as_u64().unwrap_or(0);
    let grid: Vec<String> = results["grid"]
        .as_array()
        .map(|g| g.iter().filter_map(|a| a["option"].as_str().map(|o| o.replace("term:", "term "))).collect())
        .unwrap_or_default();
    let mut head = String::from("| row | L_ce | L_sce | L_reconC | L_reconD |");
    for g in &grid {
        head += &format!(" {g} |");
    }
    head += " EPE | 1 px | 2 px | 3 px | SEE |";
    if !grid.is_empty() {
        head += " EPE - first row |";
    }
    let ncols = head.matches('|').count() - 1;
    let mut s = head + "\n" + &"|---".repeat(ncols) + "|\n";
    for r in results["rows"].as_array().expect("rows") {
        let row = ROWS.iter().find(|row| Some(row.name) == r["name"].as_str());
        let mark = |i: usize| if row.is_some_and(|row| row.columns[i]) { "yes" } else { "-" };
        let cell = |k: &str| match (r["mean"][k].as_f64(), r["std"][k].as_f64()) {
            (Some(m), Some(d)) => format!("{m:.3} ± {d:.3}"),
            _ => "-".into(),
        };
        s += &format!(
            "| {} | {} | {} | {} | {} |",
            r["name"].as_str().unwrap_or(""),
            mark(0),
            mark(1),
            mark(2),
            mark(3)
        );
        for a in results["grid"].as_array().into_iter().flatten() {
            let option = a["option"].as_str().unwrap_or("");
            let applied = r["applied"].as_str().unwrap_or("");
            let name = option.strip_prefix("term:").unwrap_or(option);
            let on = applied.split('+').find_map(|kv| kv.strip_prefix(&format!("{name}=")));
            s += &format!(" {} |", on.unwrap_or("(n/a)"));
        }
        s += &format!(" {} | {} | {} | {} | {} |", cell("epe"), cell("bad1"), cell("bad2"), cell("bad3"), cell("see"));
        if !grid.is_empty() {
            let v = &r["vs_first"];
            s += &format!(
                " {:+.3} ± {:.3} (better in {} of {}) |",
                v["epe_diff_mean"].as_f64().unwrap_or(f64::NAN),
                v["epe_diff_std"].as_f64().unwrap_or(f64::NAN),
                v["better_in"],
                v["of"]
            );
        }
        s += "\n";
    }
    s.push_str(&format!(
        "\nMean ± standard deviation over {seeds} seed(s) (1 px, 2 px, 3 px: % of pixels off by more).\n"
    ));
    if !grid.is_empty() {
        s.push_str("(n/a): the grid's loss weight does not apply to the row (it has no such term); its runs serve every such point.\n");
    }
    if seeds < 3 {
        s.push_str(&format!("Only {seeds} seed(s): fewer than 3, so the spreads say little.\n"));
    }
    s
}

/// EPE per row with error bars (± one standard deviation over the seeds).
fn chart(results: &Value) -> Result<autograd::ndarray::Array3<f32>, String> {
    use plotters::prelude::*;
    let rows: Vec<(String, f64, f64)> = results["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| {
            let name = match r["applied"].as_str().filter(|a| !a.is_empty()) {
                Some(a) => format!("{} @ {a}", r["name"].as_str().unwrap_or("")),
                None => r["name"].as_str().unwrap_or("").to_string(),
            };
            (name, r["mean"]["epe"].as_f64().unwrap_or(f64::NAN), r["std"]["epe"].as_f64().unwrap_or(0.0))
        })
        .collect();
    let hi = rows.iter().map(|r| r.1 + r.2).filter(|v| v.is_finite()).fold(0.0, f64::max).max(1e-3) * 1.15;
    let n = rows.len();
    crate::plot::render(900, 460, |root| {
        let err = |e| format!("plot: {e}");
        let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        let mut c = ChartBuilder::on(root)
            .caption("validation EPE per ablation row (mean ± std over seeds)", (crate::plot::FAMILY, 18))
            .margin(14)
            .x_label_area_size(60)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5f64..n as f64 - 0.5, 0.0..hi)
            .map_err(err)?;
        c.configure_mesh()
            .disable_x_mesh()
            .x_labels(n.max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    names.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .x_desc("row")
            .y_desc("EPE (px)")
            .label_style((crate::plot::FAMILY, 12))
            .axis_desc_style((crate::plot::FAMILY, 14))
            .draw()
            .map_err(err)?;
        let blue = RGBColor(49, 54, 149);
        c.draw_series(
            rows.iter()
                .enumerate()
                .filter(|(_, r)| r.1.is_finite())
                .map(|(i, r)| Rectangle::new([(i as f64 - 0.3, 0.0), (i as f64 + 0.3, r.1)], blue.mix(0.6).filled())),
        )
        .map_err(err)?;
        c.draw_series(
            rows.iter()
                .enumerate()
                .filter(|(_, r)| r.1.is_finite())
                .map(|(i, r)| ErrorBar::new_vertical(i as f64, r.1 - r.2, r.1, r.1 + r.2, BLACK.stroke_width(2), 12)),
        )
        .map_err(err)?;
        Ok(())
    })
}

/// Where (row, seed) runs sit, for the progress bar's message.
pub fn label(row: &Row, point: &str, seed: u64) -> String {
    if point.is_empty() {
        format!("{} seed {seed}", row.name)
    } else {
        format!("{} @ {point} seed {seed}", row.name)
    }
}
