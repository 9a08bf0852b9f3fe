//! `scve ablate --grid OPTION=V1,V2,...`: training options crossed with the rows and seeds.
//!
//! OPTION is any training option (`epochs`, `lr`, `crop`, `synthetic-train`, ...; `-` or
//! `_`), the shorthands `lambda` and `mu`, or `term=NAME:W1,W2` (the weight of one loss
//! term). Values are separated by commas, or by semicolons for the options whose values
//! are lists themselves (`lrepochs`, `scale-aug`: `--grid "lrepochs=6,7:2;20,22:2"`) and
//! wherever a semicolon appears. Several `--grid` flags cross: every combination is a
//! point. A loss-weight setting applies only to the rows that use its terms (GwcNet-GC
//! has no CE to weigh): a row that no setting of a point applies to runs once, in its
//! ordinary folder, and serves every such point.

use trainer::config::TrainOptions;

/// One axis of the grid: an option and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// `epochs`, `lambda`, `term:ce`, ...
    pub option: String,
    pub values: Vec<String>,
}

/// One setting of a point: `(option, value)`.
pub type Setting = (String, String);

/// Options whose values are comma-separated lists (`6,7:2`, `0.8,1.25`).
const COMMA_VALUED: [&str; 2] = ["lrepochs", "scale_aug"];

/// Options the rows and the ablation itself set.
const NOT_GRIDDED: [&str; 6] = ["model", "ce", "recon", "seed", "out", "term"];

impl Axis {
    /// `OPTION=V1,V2,...` or `term=NAME:W1,W2,...`; every value is checked by
    /// [`apply`] before any run starts.
    pub fn parse(spec: &str) -> Result<Axis, String> {
        let (opt, vals) = spec
            .split_once('=')
            .ok_or_else(|| format!("--grid {spec}: expected OPTION=V1,V2,... (e.g. epochs=8,24)"))?;
        let mut option = opt.trim().replace('-', "_");
        let mut vals = vals.trim();
        if option == "term" {
            let (name, ws) = vals.split_once(':').ok_or_else(|| {
                format!("--grid {spec}: a term's weights are term=NAME:W1,W2,... (e.g. term=ce:0.1,0.3,1)")
            })?;
            let name = losses::registry::find(name.trim()).map_err(|e| format!("--grid {spec}: {e}"))?.name();
            option = format!("term:{name}");
            vals = ws;
        } else if NOT_GRIDDED.contains(&option.as_str()) {
            return Err(format!("--grid {spec}: {opt} is set by the rows or the ablation itself"));
        }
        // options whose values hold commas themselves take semicolons between values
        let sep = if vals.contains(';') || COMMA_VALUED.contains(&option.as_str()) { ';' } else { ',' };
        let values: Vec<String> = vals.split(sep).map(|v| v.trim().to_string()).filter(|v| !v.is_empty()).collect();
        if values.is_empty() {
            return Err(format!("--grid {spec}: no values"));
        }
        // a value is one TOML value of its option: no line breaks to smuggle in others
        if let Some(v) = values.iter().find(|v| v.chars().any(char::is_control)) {
            return Err(format!("--grid {opt}: the value {v:?} holds a control character"));
        }
        Ok(Axis { option, values })
    }
}

/// Every point of the axes' cross product, the first axis slowest; one empty point
/// without axes.
pub fn points(axes: &[Axis]) -> Vec<Vec<Setting>> {
    let mut out: Vec<Vec<Setting>> = vec![Vec::new()];
    for a in axes {
        out = out
            .into_iter()
            .flat_map(|p| {
                a.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((a.option.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    out
}

/// The loss terms a setting weighs, if it is a loss weight.
fn weighs(option: &str) -> Option<Vec<&str>> {
    match option {
        "lambda" => Some(vec!["ce", "nll"]),
        "mu" => Some(vec!["recon"]),
        o => o.strip_prefix("term:").map(|t| vec![t]),
    }
}

/// `row`'s options with the settings of `point` that apply to it (a loss weight applies
/// where `uses(term)`), and those settings. Errors name the option and value.
pub fn apply(
    point: &[Setting],
    row: &TrainOptions,
    uses: impl Fn(&str) -> bool,
) -> Result<(TrainOptions, Vec<Setting>), String> {
    let mut o = row.clone();
    let mut applied = Vec::new();
    for (option, value) in point {
        if weighs(option).is_some_and(|terms| !terms.iter().any(|t| uses(t))) {
            continue;
        }
        let one = setting(option, value).map_err(|e| format!("--grid {}={value}: {e}", shown(option)))?;
        o = one.over(o).map_err(|e| format!("--grid {}={value}: {e}", shown(option)))?;
        applied.push((option.clone(), value.clone()));
    }
    Ok((o, applied))
}

/// The option as `--grid` names it.
fn shown(option: &str) -> String {
    match option.strip_prefix("term:") {
        Some(t) => format!("term={t}:"),
        None => option.to_string(),
    }
}

/// One setting as options: `term:NAME` as `--term NAME=W`, anything else as a TOML key
/// (a number, a boolean or a string).
fn setting(option: &str, value: &str) -> Result<TrainOptions, String> {
    if let Some(t) = option.strip_prefix("term:") {
        return Ok(TrainOptions { term: vec![format!("{t}={value}")], ..TrainOptions::default() });
    }
    let typed = toml::from_str::<TrainOptions>(&format!("{option} = {value}"));
    let quoted = || toml::from_str::<TrainOptions>(&format!("{option} = {}", toml::Value::String(value.to_string())));
    typed.or_else(|_| quoted()).map_err(|e| {
        let e = e.to_string();
        match e.find("unknown field") {
            Some(_) => format!("unknown training option '{option}'"),
            None => e.lines().last().unwrap_or_default().to_string(),
        }
    })
}

/// A point's folder name and table label: its applied settings, `+`-joined (`ce=0.3`,
/// `lambda=0.3+epochs=24`; empty for none).
pub fn label(applied: &[Setting]) -> String {
    applied.iter().map(|(o, v)| format!("{}={v}", o.strip_prefix("term:").unwrap_or(o))).collect::<Vec<_>>().join("+")
}

/// A point's folder: its label with every character outside `[A-Za-z0-9.,=+_-]` as `_`
/// (`lrepochs=6,7:2` -> `lrepochs=6,7_2`: a colon is no file-name character everywhere).
pub fn folder(label: &str) -> String {
    label.chars().map(|c| if c.is_ascii_alphanumeric() || ".,=+_-".contains(c) { c } else { '_' }).collect()
}
