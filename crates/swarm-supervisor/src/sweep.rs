//! `swarm sweep`: a grid over scenario parameters × seeds, every run a normal
//! multi-process run (its own run directory, its own iceoryx2 prefix), several at a time.
//!
//! A sweep file (TOML, unknown fields refused):
//!
//! ```toml
//! name = "kinematic-5-loss-delay"
//! description = "optional"
//! scenario = "../thesis/kinematic-5.toml"   # relative to the sweep file
//! seeds = [1, 2, 3, 4, 5]                   # or `seeds = 5`, meaning 1..=5
//! mode = "lockstep"                         # optional: "lockstep" (default) or "realtime"
//!
//! [[parameters]]
//! path = "radio.uav_to_ugv.loss"            # dotted path into the scenario's TOML
//! values = [0.0, 0.2, 0.4, 0.6]
//!
//! [[parameters]]
//! path = "faults.0.at_s"                    # an array element by its index
//! values = [10.0, 20.0]
//! ```
//!
//! Each run's scenario is the scenario file's TOML tree with the cell's values set at
//! their paths (missing tables are created; an array index must exist), deserialised and
//! validated as any scenario, with `seed` set to the run's seed. Two paths are special:
//!
//! * `model`: "kinematic" or "dynamic" (an ordinary path, checked up front);
//! * `n_ugvs`: integers; the UGV starts are regenerated for each run with
//!   [`swarm_scenario::random_starts`]`(model, n, seed)`: its `ugvs`, its UAV start (x, y;
//!   the scenario's own altitude is kept) and its d_T (unless `target.d_t_m` is swept too),
//!   all shifted to the scenario's target. Everything else (radio, time limit, gains,
//!   faults, obstacles) stays the scenario's. It cannot be combined with a path under `ugvs`.
//!
//! Every run's scenario is resolved and validated before the first run starts; an error
//! names the parameter (and value, or the run).
//!
//! Output, under `--out DIR` (default `runs/sweeps/<name>/`):
//! `runs/<cell>-s<seed>/` (a normal run directory), `results.csv` (one row per run in grid
//! order, the first parameter varying slowest, then by seed), `summary.md` (success rate
//! and median time to formation per cell), `plot.svg` and `sweep.toml` (a copy of the sweep
//! file). None of them holds a wall-clock figure: lockstep sweeps give identical files.
//!
//! Resume: a run whose directory already holds the same resolved `scenario.toml` (text),
//! a `metrics.json` of the same mode that did not end by interruption, and no `error.txt`
//! is not run again; its metrics are read back.

use crate::{Mode, RunRequest, SwarmError};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Deserialize;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_model::agent::ModelKind;
use swarm_model::radio::LinkClass;
use swarm_scenario::Scenario;
use swarm_world::{EndReason, Metrics};
use toml::Value;

/// The special parameter path that regenerates the UGV starts.
pub const N_UGVS: &str = "n_ugvs";

/// What went wrong with a sweep as a whole (a single failed run is not an error of the
/// sweep: it is a row of results.csv, and the command exits 1 at the end).
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file, its scenario or a parameter is invalid (exit 2).
    #[error("{0}")]
    Invalid(String),
    /// Reading or writing a file (exit 1).
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Drawing the plot (exit 1).
    #[error("cannot draw {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    /// SIGINT/SIGTERM (exit 130): finished runs are kept and skipped next time.
    #[error("interrupted after {done} of {total} runs; run the same command again to resume ({})", out.display())]
    Interrupted { done: usize, total: usize, out: PathBuf },
}

impl SweepError {
    pub fn exit_code(&self) -> i32 {
        match self {
            SweepError::Invalid(_) => crate::EXIT_INVALID,
            SweepError::Io { .. } | SweepError::Plot { .. } => crate::EXIT_RUNTIME,
            SweepError::Interrupted { .. } => crate::EXIT_INTERRUPTED,
        }
    }

    /// A word for the terminal, like `swarm run`'s.
    pub fn kind(&self) -> &'static str {
        match self {
            SweepError::Invalid(_) => "invalid input",
            SweepError::Io { .. } | SweepError::Plot { .. } => "sweep failed",
            SweepError::Interrupted { .. } => "stopped",
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What `swarm sweep` was asked to do.
#[derive(Debug, Clone)]
pub struct SweepRequest {
    pub sweep: PathBuf,
    /// Output directory (default `runs/sweeps/<name>/`).
    pub out: Option<PathBuf>,
    /// Runs at a time (default: the number of cores).
    pub jobs: Option<usize>,
    /// No progress bar.
    pub quiet: bool,
}

/// One swept parameter as the file gives it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    pub path: String,
    pub values: Vec<Value>,
}

/// A sweep file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// The scenario file, relative to the sweep file.
    pub scenario: String,
    /// A list of seeds, or a count N meaning 1..=N.
    pub seeds: Value,
    #[serde(default)]
    pub mode: Mode,
    #[serde(default)]
    pub parameters: Vec<Parameter>,
}

/// One run of the grid.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Index of its cell in [`Plan::cells`].
    pub cell: usize,
    pub seed: u64,
    /// `<cell>-s<seed>`, its directory under `runs/`.
    pub dir_name: String,
    pub scenario: Scenario,
    /// The resolved scenario.toml text.
    pub toml: String,
}

/// One cell of the grid: an index into each parameter's values.
#[derive(Debug, Clone)]
pub struct Cell {
    pub values: Vec<usize>,
    pub name: String,
}

/// A validated sweep: every run resolved.
#[derive(Debug, Clone)]
pub struct Plan {
    pub file: SweepFile,
    pub sweep_path: PathBuf,
    pub sweep_text: String,
    pub mode: Mode,
    pub seeds: Vec<u64>,
    pub cells: Vec<Cell>,
    /// Cells × seeds, in grid order (first parameter slowest), then by seed.
    pub runs: Vec<RunSpec>,
}

/// How a sweep went.
#[derive(Debug, Clone)]
pub struct SweepOutcome {
    pub name: String,
    pub out: PathBuf,
    pub total: usize,
    /// Runs found finished in the output directory and not run again.
    pub resumed: usize,
    pub ran: usize,
    pub failed: usize,
    pub wall_s: f64,
    pub summary_md: String,
}

impl SweepOutcome {
    /// The lines `swarm sweep` prints at the end.
    pub fn report(&self) -> String {
        format!(
            "sweep {}: {} runs, resumed {} of {} runs, ran {}, {} failed, in {:.1} s\n  results in {}\n",
            self.name,
            self.total,
            self.resumed,
            self.total,
            self.ran,
            self.failed,
            self.wall_s,
            self.out.display()
        )
    }
}

// ---------------------------------------------------------------- the sweep file

fn show(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Integer(i) => i.to_string(),
        Value::Float(f) => format!("{f}"),
        Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    }
}

/// A short label of a path: its last segment (with the one before when that is an index).
fn label(path: &str) -> String {
    let segs: Vec<&str> = path.split('.').collect();
    match segs.as_slice() {
        [.., a, b] if b.parse::<usize>().is_ok() => format!("{a}.{b}"),
        [.., b] => b.to_string(),
        [] => path.to_string(),
    }
}

fn sanitise(s: &str, max: usize) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '+' | '_') {
                c
            } else {
                '_'
            }
        })
        .take(max)
        .collect()
}

fn value_kind(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// Sets `v` at the dotted `path` of `root`, creating missing tables.
pub fn set_path(root: &mut toml::Table, path: &str, v: Value) -> Result<(), String> {
    let segs: Vec<&str> = path.split('.').collect();
    if segs.iter().any(|s| s.trim().is_empty()) {
        return Err(format!("`{path}` has an empty segment"));
    }
    let Some((first, rest)) = segs.split_first() else {
        return Err("empty path".into());
    };
    if rest.is_empty() {
        root.insert((*first).to_string(), v);
        return Ok(());
    }
    let child = child_or_table(root, first, first, rest)?;
    set_in(child, rest, first, v)
}

/// The value at `key` of `t`, a new table where there is none (but not where the path goes
/// on with an index: an array the scenario lacks has no entries to set).
fn child_or_table<'a>(t: &'a mut toml::Table, key: &str, here: &str, rest: &[&str]) -> Result<&'a mut Value, String> {
    if !t.contains_key(key) {
        if let Some(i) = rest.first().and_then(|s| s.parse::<usize>().ok()) {
            return Err(format!("`{here}` is not in the scenario, so it has no entry {i}"));
        }
    }
    Ok(t.entry(key.to_string())
        .or_insert_with(|| Value::Table(toml::Table::new())))
}

fn set_in(node: &mut Value, segs: &[&str], at: &str, v: Value) -> Result<(), String> {
    let Some((head, rest)) = segs.split_first() else {
        *node = v;
        return Ok(());
    };
    let here = format!("{at}.{head}");
    match node {
        Value::Table(t) => {
            if rest.is_empty() {
                t.insert((*head).to_string(), v);
                return Ok(());
            }
            let child = child_or_table(t, head, &here, rest)?;
            set_in(child, rest, &here, v)
        }
        Value::Array(a) => {
            let n = a.len();
            let i: usize = head
                .parse()
                .map_err(|_| format!("`{at}` is an array: `{head}` must be an index (0..{n})"))?;
            let Some(slot) = a.get_mut(i) else {
                return Err(format!("index {i} is out of range: `{at}` has {n} entries"));
            };
            set_in(slot, rest, &here, v)
        }
        other => Err(format!(
            "`{at}` is {} in the scenario, not a table: cannot set `{here}`",
            value_kind(other)
        )),
    }
}

fn get_path<'a>(root: &'a toml::Table, path: &str) -> Option<&'a Value> {
    let mut segs = path.split('.');
    let mut node = root.get(segs.next()?)?;
    for s in segs {
        node = match node {
            Value::Table(t) => t.get(s)?,
            Value::Array(a) => a.get(s.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(node)
}

/// Replaces the UGV starts with `random_starts(model, n, seed)`'s (see the module docs).
fn place_ugvs(tree: &mut toml::Table, n: usize, seed: u64, keep_d_t: bool) -> Result<(), String> {
    let model: ModelKind = tree
        .get("model")
        .cloned()
        .ok_or_else(|| "the scenario has no `model`".to_string())?
        .try_into()
        .map_err(|e: toml::de::Error| format!("model: {}", e.message()))?;
    let r = swarm_scenario::random_starts(model, n, seed);
    let coord = |k: &str| get_path(tree, k).and_then(number).unwrap_or(0.0);
    let (tx, ty) = (coord("target.x_m"), coord("target.y_m"));
    let z = get_path(tree, "uav.start_m.2")
        .and_then(number)
        .unwrap_or(r.uav.start_m[2]);
    let ugvs: Vec<Value> = r
        .ugvs
        .iter()
        .map(|u| {
            let mut t = toml::Table::new();
            t.insert("x_m".into(), Value::Float(u.x_m + tx));
            t.insert("y_m".into(), Value::Float(u.y_m + ty));
            t.insert("heading_deg".into(), Value::Float(u.heading_deg));
            Value::Table(t)
        })
        .collect();
    tree.insert("ugvs".into(), Value::Array(ugvs));
    let start = Value::Array(vec![
        Value::Float(r.uav.start_m[0] + tx),
        Value::Float(r.uav.start_m[1] + ty),
        Value::Float(z),
    ]);
    set_path(tree, "uav.start_m", start)?;
    if !keep_d_t {
        set_path(tree, "target.d_t_m", Value::Float(r.target.d_t_m))?;
    }
    Ok(())
}

/// The scenario of one run: `base` with `assignment` (parameter index → value) applied.
fn resolve(
    base: &toml::Table,
    params: &[Parameter],
    assignment: &[(usize, &Value)],
    seed: u64,
    origin: &str,
) -> Result<Scenario, String> {
    let mut tree = base.clone();
    let mut n_ugvs = None;
    for &(p, v) in assignment {
        let path = &params[p].path;
        if path == N_UGVS {
            n_ugvs = Some(v);
        } else {
            set_path(&mut tree, path, v.clone())?;
        }
    }
    if let Some(v) = n_ugvs {
        let n = v
            .as_integer()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| format!("n_ugvs must be a positive integer, got {v}"))?;
        let keep_d_t = params.iter().any(|p| p.path == "target.d_t_m");
        place_ugvs(&mut tree, n, seed, keep_d_t)?;
    }
    let mut s: Scenario = Value::Table(tree)
        .try_into()
        .map_err(|e: toml::de::Error| format!("{origin}: {}", e.message().trim_end()))?;
    s.seed = seed;
    s.validate(origin).map_err(|e| e.to_string())?;
    Ok(s)
}

fn seeds_of(v: &Value, at: &str) -> Result<Vec<u64>, String> {
    let bad = |m: String| Err(format!("{at}: field `seeds`: {m}"));
    match v {
        Value::Integer(n) if (1..=100_000).contains(n) => Ok((1..=*n as u64).collect()),
        Value::Integer(n) => bad(format!("a count must be 1..=100000, got {n}")),
        Value::Array(a) if a.is_empty() => bad("needs at least one seed".into()),
        Value::Array(a) => {
            let mut out = Vec::with_capacity(a.len());
            for (i, x) in a.iter().enumerate() {
                let Some(s) = x.as_integer().and_then(|s| u64::try_from(s).ok()) else {
                    return bad(format!("seeds[{i}] must be an integer ≥ 0, got {x}"));
                };
                if let Some(j) = out.iter().position(|&o| o == s) {
                    return bad(format!("seeds[{i}] repeats seeds[{j}] ({s})"));
                }
                out.push(s);
            }
            Ok(out)
        }
        other => bad(format!("must be a list of seeds or a count, got {}", value_kind(other))),
    }
}

/// Reads and checks a sweep file and resolves every run (nothing runs yet).
pub fn plan(sweep_path: &Path) -> Result<Plan, SweepError> {
    let at = sweep_path.display().to_string();
    let text =
        std::fs::read_to_string(sweep_path).map_err(|e| SweepError::Invalid(format!("{at}: cannot read: {e}")))?;
    let file: SweepFile =
        toml::from_str(&text).map_err(|e| SweepError::Invalid(format!("{at}: {}", e.to_string().trim_end())))?;
    let invalid = |m: String| SweepError::Invalid(m);
    if file.name.trim().is_empty() {
        return Err(invalid(format!("{at}: field `name`: must not be empty")));
    }
    let seeds = seeds_of(&file.seeds, &at).map_err(invalid)?;
    let scenario_path = sweep_path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&file.scenario);
    // The scenario file itself first (located errors).
    swarm_scenario::load(&scenario_path).map_err(|e| invalid(format!("{at}: field `scenario`: {e}")))?;
    let origin = scenario_path.display().to_string();
    let scenario_text = std::fs::read_to_string(&scenario_path)
        .map_err(|e| invalid(format!("{at}: field `scenario`: {origin}: {e}")))?;
    let base: toml::Table = toml::from_str(&scenario_text).map_err(|e| {
        invalid(format!(
            "{at}: field `scenario`: {origin}: {}",
            e.to_string().trim_end()
        ))
    })?;
    let params = &file.parameters;
    // Each parameter on its own: the path, the values, then the scenario with that value.
    for (i, p) in params.iter().enumerate() {
        let field = format!("{at}: parameters[{i}] (path `{}`)", p.path);
        if p.path.trim().is_empty() || p.path.split('.').any(|s| s.trim().is_empty()) {
            return Err(invalid(format!("{field}: the path must be dotted keys, none empty")));
        }
        if p.path == "seed" {
            return Err(invalid(format!("{field}: sweep seeds with the `seeds` field")));
        }
        if let Some(j) = params[..i].iter().position(|q| q.path == p.path) {
            return Err(invalid(format!("{field}: the same path as parameters[{j}]")));
        }
        if p.path == N_UGVS && params.iter().any(|q| q.path == "ugvs" || q.path.starts_with("ugvs.")) {
            return Err(invalid(format!(
                "{field}: cannot be combined with a parameter under `ugvs` (n_ugvs regenerates them)"
            )));
        }
        if p.values.is_empty() {
            return Err(invalid(format!("{field}: `values` needs at least one value")));
        }
        for (k, v) in p.values.iter().enumerate() {
            if let Some(j) = p.values[..k].iter().position(|w| w == v) {
                return Err(invalid(format!("{field}: values[{k}] repeats values[{j}] ({v})")));
            }
            let ok = match p.path.as_str() {
                N_UGVS => v.as_integer().is_some_and(|n| (1..=1024).contains(&n)),
                "model" => matches!(v.as_str(), Some("kinematic" | "dynamic")),
                _ => true,
            };
            if !ok {
                let want = if p.path == N_UGVS {
                    "an integer in 1..=1024"
                } else {
                    "\"kinematic\" or \"dynamic\""
                };
                return Err(invalid(format!("{field}: values[{k}] = {v}: must be {want}")));
            }
            resolve(&base, params, &[(i, v)], seeds[0], &origin)
                .map_err(|m| invalid(format!("{field}: value {v}: {m}")))?;
        }
    }
    // The grid: the first parameter varies slowest.
    let n_cells: usize = params.iter().map(|p| p.values.len()).product();
    let width = n_cells.saturating_sub(1).to_string().len().max(2);
    let mut cells = Vec::with_capacity(n_cells);
    for c in 0..n_cells {
        let mut rem = c;
        let mut values = vec![0; params.len()];
        for (i, p) in params.iter().enumerate().rev() {
            values[i] = rem % p.values.len();
            rem /= p.values.len();
        }
        let mut name = format!("{c:0width$}");
        for (p, &k) in params.iter().zip(&values) {
            let _ = write!(
                name,
                "_{}={}",
                sanitise(&label(&p.path), 24),
                sanitise(&show(&p.values[k]), 24)
            );
        }
        cells.push(Cell { values, name });
    }
    let mut runs = Vec::with_capacity(n_cells * seeds.len());
    for (ci, cell) in cells.iter().enumerate() {
        let assignment: Vec<(usize, &Value)> = cell
            .values
            .iter()
            .enumerate()
            .map(|(i, &k)| (i, &params[i].values[k]))
            .collect();
        for &seed in &seeds {
            let dir_name = format!("{}-s{seed}", cell.name);
            let s = resolve(&base, params, &assignment, seed, &origin).map_err(|m| {
                let what: Vec<String> = assignment
                    .iter()
                    .map(|(i, v)| format!("{} = {}", params[*i].path, show(v)))
                    .collect();
                invalid(format!("{at}: run {dir_name} ({}): {m}", what.join(", ")))
            })?;
            let toml = s.to_toml();
            runs.push(RunSpec {
                cell: ci,
                seed,
                dir_name,
                scenario: s,
                toml,
            });
        }
    }
    let mode = file.mode;
    Ok(Plan {
        file,
        sweep_path: sweep_path.to_path_buf(),
        sweep_text: text,
        mode,
        seeds,
        cells,
        runs,
    })
}

// ---------------------------------------------------------------- running

/// The result of one run: its metrics, or why it failed.
pub type RunResult = Result<Metrics, String>;

/// The metrics of a finished run in `dir` with the resolved scenario `toml`, if any.
pub fn finished(dir: &Path, toml: &str, mode: Mode) -> Option<Metrics> {
    if dir.join("error.txt").exists() {
        return None;
    }
    let have = std::fs::read_to_string(dir.join("scenario.toml")).ok()?;
    if have != toml {
        return None;
    }
    let text = std::fs::read_to_string(dir.join("metrics.json")).ok()?;
    let m: Metrics = serde_json::from_str(&text).ok()?;
    (m.end_reason != EndReason::Interrupted && m.mode == mode.name()).then_some(m)
}

enum Ran {
    Done(Box<Metrics>),
    Failed(String),
    Interrupted,
}

fn remove_if_there(p: &Path) -> Result<(), SweepError> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err(p)(e)),
        _ => Ok(()),
    }
}

fn execute(spec: &RunSpec, dir: &Path, mode: Mode, jobs: usize, shutdown: &AtomicBool) -> Result<Ran, SweepError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    remove_if_there(&dir.join("metrics.json"))?;
    remove_if_there(&dir.join("error.txt"))?;
    let scenario = dir.join("scenario.toml");
    swarm_world::output::write_atomic(&scenario, spec.toml.as_bytes()).map_err(io_err(&scenario))?;
    let req = RunRequest {
        scenario: Some(scenario),
        mode,
        seed: None,
        out: Some(dir.to_path_buf()),
        in_process: false,
        quiet: true,
        parallel_runs: jobs,
    };
    match crate::run(&req, shutdown) {
        Ok((m, _)) => Ok(Ran::Done(Box::new(m))),
        Err(SwarmError::Interrupted(_)) => Ok(Ran::Interrupted),
        Err(_) if shutdown.load(Ordering::Relaxed) => Ok(Ran::Interrupted),
        Err(e) => {
            let msg = format!("{e:#}");
            let p = dir.join("error.txt");
            std::fs::write(&p, format!("{msg}\n")).map_err(io_err(&p))?;
            Ok(Ran::Failed(msg))
        }
    }
}

type Report = (usize, Result<Ran, SweepError>);

#[allow(clippy::too_many_arguments)]
fn worker(
    next: &AtomicUsize,
    pending: &[usize],
    plan: &Plan,
    runs_dir: &Path,
    jobs: usize,
    shutdown: &AtomicBool,
    stop: &AtomicBool,
    tx: &mpsc::Sender<Report>,
) {
    while !shutdown.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
        let k = next.fetch_add(1, Ordering::SeqCst);
        let Some(&i) = pending.get(k) else { break };
        let spec = &plan.runs[i];
        let r = execute(spec, &runs_dir.join(&spec.dir_name), plan.mode, jobs, shutdown);
        let stop = r.is_err();
        if tx.send((i, r)).is_err() || stop {
            break;
        }
    }
}

/// The default output directory of a sweep named `name`.
pub fn default_out(name: &str) -> PathBuf {
    PathBuf::from("runs/sweeps").join(sanitise(name, 80))
}

/// `swarm sweep`: plans, runs what is not finished yet, writes results.csv, summary.md
/// and plot.svg.
pub fn run(req: &SweepRequest, shutdown: &AtomicBool) -> Result<SweepOutcome, SweepError> {
    let t0 = Instant::now();
    let plan = plan(&req.sweep)?;
    let out = req.out.clone().unwrap_or_else(|| default_out(&plan.file.name));
    let jobs = match req.jobs {
        Some(0) => return Err(SweepError::Invalid("--jobs must be at least 1".into())),
        Some(j) => j,
        None => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    let runs_dir = out.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(io_err(&runs_dir))?;
    let copy = out.join("sweep.toml");
    swarm_world::output::write_atomic(&copy, plan.sweep_text.as_bytes()).map_err(io_err(&copy))?;
    let total = plan.runs.len();
    let mut results: Vec<Option<RunResult>> = plan
        .runs
        .iter()
        .map(|r| finished(&runs_dir.join(&r.dir_name), &r.toml, plan.mode).map(Ok))
        .collect();
    let resumed = results.iter().filter(|r| r.is_some()).count();
    let pending: Vec<usize> = (0..total).filter(|&i| results[i].is_none()).collect();
    let bar = if req.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(pending.len() as u64), ProgressDrawTarget::stderr_with_hz(4));
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} sweep {prefix} [{bar:30}] {pos}/{len} runs, {elapsed} elapsed, ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_prefix(plan.file.name.clone());
        b.enable_steady_tick(Duration::from_millis(250));
        b
    };
    if !req.quiet {
        bar.suspend(|| {
            eprintln!(
                "sweep {}: {} cells × {} seeds = {total} runs, resumed {resumed} of {total} runs, {} to run with {jobs} jobs",
                plan.file.name,
                plan.cells.len(),
                plan.seeds.len(),
                pending.len()
            )
        });
    }
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<Report>();
    let mut first_error: Option<SweepError> = None;
    let mut ran = 0;
    std::thread::scope(|scope| {
        let parallel = jobs.min(pending.len());
        for _ in 0..parallel {
            let tx = tx.clone();
            let (next, stop, pending, plan, runs_dir) = (&next, &stop, &pending, &plan, &runs_dir);
            // (each run gets its own iceoryx2 prefix from procs.rs: pid, clock and a counter)
            scope.spawn(move || worker(next, pending, plan, runs_dir, parallel, shutdown, stop, &tx));
        }
        drop(tx);
        for (i, r) in rx {
            match r {
                Ok(Ran::Done(m)) => {
                    results[i] = Some(Ok(*m));
                    ran += 1;
                    bar.inc(1);
                }
                Ok(Ran::Failed(msg)) => {
                    bar.suspend(|| eprintln!("swarm: run {} failed: {msg}", plan.runs[i].dir_name));
                    results[i] = Some(Err(msg));
                    ran += 1;
                    bar.inc(1);
                }
                Ok(Ran::Interrupted) => {}
                Err(e) => {
                    // A file error stops the sweep: the runs under way finish, no new one starts.
                    stop.store(true, Ordering::Relaxed);
                    first_error.get_or_insert(e);
                }
            }
        }
    });
    bar.finish_and_clear();
    if let Some(e) = first_error {
        return Err(e);
    }
    let done: Vec<RunResult> = results.iter().flatten().cloned().collect();
    if done.len() < total || shutdown.load(Ordering::Relaxed) {
        return Err(SweepError::Interrupted {
            done: done.len(),
            total,
            out,
        });
    }
    let failed = done.iter().filter(|r| r.is_err()).count();
    let csv_path = out.join("results.csv");
    let csv = results_csv(&plan, &done);
    swarm_world::output::write_atomic(&csv_path, csv.as_bytes()).map_err(io_err(&csv_path))?;
    let stats = cell_stats(&plan, &done);
    let md_path = out.join("summary.md");
    let md = summary_md(&plan, &stats);
    swarm_world::output::write_atomic(&md_path, md.as_bytes()).map_err(io_err(&md_path))?;
    let svg_path = out.join("plot.svg");
    plot(&svg_path, &plan, &stats).map_err(|message| SweepError::Plot {
        path: svg_path.clone(),
        message,
    })?;
    Ok(SweepOutcome {
        name: plan.file.name.clone(),
        out,
        total,
        resumed,
        ran,
        failed,
        wall_s: t0.elapsed().as_secs_f64(),
        summary_md: md,
    })
}

// ---------------------------------------------------------------- results

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn end_reason(e: EndReason) -> String {
    // Its snake_case name, as metrics.json writes it.
    match serde_json::to_value(e) {
        Ok(serde_json::Value::String(s)) => s,
        _ => format!("{e:?}"),
    }
}

/// results.csv: one row per run, in grid order then by seed. (`done` is in plan order.)
pub fn results_csv(plan: &Plan, done: &[RunResult]) -> String {
    let params = &plan.file.parameters;
    let mut classes: BTreeSet<String> = LinkClass::ALL.iter().map(|c| c.name().to_string()).collect();
    for m in done.iter().flatten() {
        classes.extend(m.links.keys().cloned());
    }
    let mut head: Vec<String> = vec!["cell".into()];
    head.extend(params.iter().map(|p| p.path.clone()));
    head.extend(
        [
            "seed",
            "status",
            "success",
            "time_to_formation_s",
            "radius_error_max_m",
            "spacing_error_max_deg",
            "heading_error_max_deg",
            "min_separation_m",
            "sent",
            "delivered",
            "dropped",
        ]
        .map(String::from),
    );
    for c in &classes {
        for k in ["sent", "delivered", "dropped"] {
            head.push(format!("{c}.{k}"));
        }
    }
    head.extend(["end_reason", "sim_time_s", "n_ugvs_alive", "overlaps"].map(String::from));
    let mut out = head.iter().map(|h| csv_field(h)).collect::<Vec<_>>().join(",") + "\n";
    for (spec, r) in plan.runs.iter().zip(done) {
        let cell = &plan.cells[spec.cell];
        let mut row: Vec<String> = vec![cell.name.clone()];
        row.extend(params.iter().zip(&cell.values).map(|(p, &k)| show(&p.values[k])));
        row.push(spec.seed.to_string());
        match r {
            Ok(m) => {
                let sum = |f: fn(&swarm_world::radio::LinkStats) -> u64| m.links.values().map(f).sum::<u64>();
                row.extend([
                    "ok".to_string(),
                    m.success.to_string(),
                    m.time_to_formation_s.map(|t| format!("{t}")).unwrap_or_default(),
                    format!("{}", m.radius_error_max_m),
                    format!("{}", m.spacing_error_max_deg),
                    format!("{}", m.heading_error_max_deg),
                    format!("{}", m.min_separation_m),
                    sum(|l| l.sent).to_string(),
                    sum(|l| l.delivered).to_string(),
                    sum(|l| l.dropped).to_string(),
                ]);
                for c in &classes {
                    let l = m.links.get(c).copied().unwrap_or_default();
                    row.extend([l.sent, l.delivered, l.dropped].map(|n| n.to_string()));
                }
                row.extend([
                    end_reason(m.end_reason),
                    format!("{}", m.sim_time_s),
                    m.n_ugvs_alive.to_string(),
                    m.overlaps.to_string(),
                ]);
            }
            Err(_) => {
                row.push("failed".into());
                row.resize(head.len(), String::new());
            }
        }
        out += &(row.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(",") + "\n");
    }
    out
}

/// The figures of one grid cell.
#[derive(Debug, Clone, PartialEq)]
pub struct CellStats {
    pub runs: usize,
    pub failed: usize,
    pub successes: usize,
    /// Median over the successful runs.
    pub median_ttf_s: Option<f64>,
}

impl CellStats {
    /// Successes over runs that completed (failed runs do not count either way).
    pub fn success_rate(&self) -> Option<f64> {
        let n = self.runs - self.failed;
        (n > 0).then(|| self.successes as f64 / n as f64)
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

pub fn cell_stats(plan: &Plan, done: &[RunResult]) -> Vec<CellStats> {
    (0..plan.cells.len())
        .map(|c| {
            let rs: Vec<&RunResult> = plan
                .runs
                .iter()
                .zip(done)
                .filter(|(s, _)| s.cell == c)
                .map(|(_, r)| r)
                .collect();
            let ok: Vec<&Metrics> = rs.iter().filter_map(|r| r.as_ref().ok()).collect();
            CellStats {
                runs: rs.len(),
                failed: rs.len() - ok.len(),
                successes: ok.iter().filter(|m| m.success).count(),
                median_ttf_s: median(ok.iter().filter_map(|m| m.time_to_formation_s).collect()),
            }
        })
        .collect()
}

fn rate_text(c: &CellStats) -> String {
    let n = c.runs - c.failed;
    match c.success_rate() {
        Some(r) => format!("{}/{n} ({:.0} %)", c.successes, r * 100.0),
        None => "-".into(),
    }
}

fn ttf_text(c: &CellStats) -> String {
    c.median_ttf_s
        .map(|t| format!("{t:.1} s"))
        .unwrap_or_else(|| "-".into())
}

/// summary.md: success rate and median time to formation per cell.
pub fn summary_md(plan: &Plan, stats: &[CellStats]) -> String {
    let params = &plan.file.parameters;
    let mut s = format!("# Sweep `{}`\n\n", plan.file.name);
    if !plan.file.description.trim().is_empty() {
        s += &format!("{}\n\n", plan.file.description.trim());
    }
    let seeds = if plan.seeds.len() == 1 {
        format!("seed {}", plan.seeds[0])
    } else {
        format!("{} seeds", plan.seeds.len())
    };
    let cells = match plan.cells.len() {
        1 => "1 cell".to_string(),
        n => format!("{n} cells"),
    };
    s += &format!(
        "Scenario `{}`, {cells} × {seeds} = {} runs, {} mode. Success: runs that succeeded \
         out of those that completed; time to formation: the median over the successful runs.\n\n",
        plan.file.scenario,
        plan.runs.len(),
        plan.mode.name()
    );
    let any_failed = stats.iter().any(|c| c.failed > 0);
    let mut head: Vec<String> = params.iter().map(|p| format!("`{}`", p.path)).collect();
    head.extend(["success", "median time to formation"].map(String::from));
    if any_failed {
        head.push("failed runs".into());
    }
    s += &format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for (cell, c) in plan.cells.iter().zip(stats) {
        let mut row: Vec<String> = params
            .iter()
            .zip(&cell.values)
            .map(|(p, &k)| show(&p.values[k]))
            .collect();
        row.push(rate_text(c));
        row.push(ttf_text(c));
        if any_failed {
            row.push(c.failed.to_string());
        }
        s += &format!("| {} |\n", row.join(" | "));
    }
    if let [p0, p1] = params.as_slice() {
        s += &format!(
            "\nSuccess and median time to formation, `{}` down, `{}` across:\n\n| `{}` \\ `{}` |",
            p0.path,
            p1.path,
            label(&p0.path),
            label(&p1.path)
        );
        for v in &p1.values {
            s += &format!(" {} |", show(v));
        }
        s += &format!("\n|{}\n", "---|".repeat(p1.values.len() + 1));
        for (i, v0) in p0.values.iter().enumerate() {
            s += &format!("| {} |", show(v0));
            for j in 0..p1.values.len() {
                let c = &stats[i * p1.values.len() + j];
                let n = c.runs - c.failed;
                s += &format!(" {}/{n}, {} |", c.successes, ttf_text(c));
            }
            s += "\n";
        }
    }
    s
}

// ---------------------------------------------------------------- the plot

const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One line of a panel: its label and a y (or a gap) per value of the first parameter.
struct Series {
    label: String,
    ys: Vec<Option<f64>>,
}

fn plot(path: &Path, plan: &Plan, stats: &[CellStats]) -> Result<(), String> {
    let params = &plan.file.parameters;
    // x: the first parameter's values (numbers where they all are, positions otherwise).
    let (xs, x_names, x_desc): (Vec<f64>, Vec<String>, String) = match params.first() {
        Some(p) => {
            let nums: Option<Vec<f64>> = p.values.iter().map(number).collect();
            let names = p.values.iter().map(show).collect();
            match nums {
                Some(n) => (n, Vec::new(), p.path.clone()),
                None => ((0..p.values.len()).map(|i| i as f64).collect(), names, p.path.clone()),
            }
        }
        None => (vec![0.0], vec!["all runs".into()], String::new()),
    };
    let per_line = params.first().map_or(1, |p| p.values.len());
    let n_lines = (stats.len() / per_line.max(1)).max(1);
    // Lines: one per combination of the other parameters (cells are first-parameter-slowest,
    // so line j takes cells j, j + n_lines, …).
    let line_label = |j: usize| -> String {
        if params.len() < 2 {
            return params.first().map(|p| p.path.clone()).unwrap_or_default();
        }
        let cell = &plan.cells[j];
        params
            .iter()
            .zip(&cell.values)
            .skip(1)
            .map(|(p, &k)| format!("{} = {}", label(&p.path), show(&p.values[k])))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let series = |f: &dyn Fn(&CellStats) -> Option<f64>| -> Vec<Series> {
        (0..n_lines)
            .map(|j| Series {
                label: line_label(j),
                ys: (0..per_line).map(|i| f(&stats[i * n_lines + j])).collect(),
            })
            .collect()
    };
    let success = series(&|c| c.success_rate().map(|r| r * 100.0));
    let ttf = series(&|c| c.median_ttf_s);
    let root = SVGBackend::new(path, (1200, 480)).into_drawing_area();
    let e = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root
        .titled(&format!("sweep {}", plan.file.name), ("sans-serif", 20))
        .map_err(e)?;
    let (left, right) = root.split_horizontally(600);
    let ttf_max = ttf
        .iter()
        .flat_map(|s| s.ys.iter().flatten())
        .fold(0.0f64, |a, &b| a.max(b));
    panel(
        &left,
        "success rate",
        "success (%)",
        (0.0, 105.0),
        &xs,
        &x_names,
        &x_desc,
        &success,
    )?;
    panel(
        &right,
        "median time to formation (successful runs)",
        "time to formation (s)",
        (0.0, if ttf_max > 0.0 { ttf_max * 1.15 } else { 1.0 }),
        &xs,
        &x_names,
        &x_desc,
        &ttf,
    )?;
    root.present().map_err(e)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    caption: &str,
    y_desc: &str,
    y: (f64, f64),
    xs: &[f64],
    x_names: &[String],
    x_desc: &str,
    lines: &[Series],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = if hi > lo { (hi - lo) * 0.06 } else { 0.5 };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((lo - pad)..(hi + pad), y.0..y.1)
        .map_err(e)?;
    let name_of = |x: &f64| -> String {
        if x_names.is_empty() {
            return format!("{}", (x * 1e6).round() / 1e6);
        }
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < x_names.len() {
            x_names[i as usize].clone()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    let y_fmt = |y: &f64| format!("{y:.0}");
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&name_of)
        .y_label_formatter(&y_fmt)
        .light_line_style(RGBColor(238, 238, 238));
    if !x_names.is_empty() {
        mesh.x_labels(x_names.len() * 2 + 1);
    }
    mesh.draw().map_err(e)?;
    for (j, s) in lines.iter().enumerate() {
        let colour = COLOURS[j % COLOURS.len()];
        let style = colour.stroke_width(2);
        // The legend entry.
        chart
            .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), style))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        // Lines with gaps where a cell has no figure.
        let mut segment: Vec<(f64, f64)> = Vec::new();
        for (x, v) in xs.iter().zip(&s.ys) {
            match v {
                Some(v) => segment.push((*x, *v)),
                None if !segment.is_empty() => {
                    chart
                        .draw_series(LineSeries::new(std::mem::take(&mut segment), style))
                        .map_err(e)?;
                }
                None => {}
            }
        }
        if !segment.is_empty() {
            chart.draw_series(LineSeries::new(segment, style)).map_err(e)?;
        }
        let points = xs.iter().zip(&s.ys).filter_map(|(x, v)| v.map(|v| (*x, v)));
        chart
            .draw_series(PointSeries::of_element(points, 4, colour.filled(), &|c, s, st| {
                Circle::new(c, s, st)
            }))
            .map_err(e)?;
    }
    if lines.len() > 1 || lines.first().is_some_and(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_set_creating_tables() {
        let mut t: toml::Table = toml::from_str("a = 1\n[b]\nc = 2\n[[d]]\ne = 3\n[[d]]\ne = 4\n").unwrap();
        set_path(&mut t, "b.c", Value::Integer(5)).unwrap();
        set_path(&mut t, "x.y.z", Value::Float(0.5)).unwrap();
        set_path(&mut t, "d.1.e", Value::Integer(9)).unwrap();
        assert_eq!(get_path(&t, "b.c"), Some(&Value::Integer(5)));
        assert_eq!(get_path(&t, "x.y.z"), Some(&Value::Float(0.5)));
        assert_eq!(get_path(&t, "d.1.e"), Some(&Value::Integer(9)));
        assert!(set_path(&mut t, "d.2.e", Value::Integer(1))
            .unwrap_err()
            .contains("out of range"));
        assert!(set_path(&mut t, "d.x", Value::Integer(1))
            .unwrap_err()
            .contains("index"));
        assert!(set_path(&mut t, "a.b", Value::Integer(1))
            .unwrap_err()
            .contains("not a table"));
        assert!(set_path(&mut t, "a..b", Value::Integer(1)).is_err());
        assert!(set_path(&mut t, "f.0.g", Value::Integer(1))
            .unwrap_err()
            .contains("no entry 0"));
    }

    #[test]
    fn medians_and_labels() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(vec![]), None);
        assert_eq!(label("radio.uav_to_ugv.loss"), "loss");
        assert_eq!(label("faults.0"), "faults.0");
        assert_eq!(show(&Value::Float(1.0)), "1");
        assert_eq!(show(&Value::Float(0.2)), "0.2");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
    }

    #[test]
    fn every_sweep_file_in_configs_plans() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/sweeps");
        let mut seen = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let plan = plan(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(!plan.runs.is_empty());
                seen += 1;
            }
        }
        assert!(seen >= 2);
        let k5 = plan(&dir.join("kinematic-5-loss-delay.toml")).unwrap();
        assert_eq!((k5.cells.len(), k5.runs.len()), (12, 60));
        assert_eq!(k5.runs[5].dir_name, "01_loss=0_delay_s=1-s1");
        assert_eq!(k5.runs[5].scenario.radio.uav_to_ugv.delay_s, 1.0);
    }

    #[test]
    fn n_ugvs_regenerates_the_starts_around_the_target() {
        let base: toml::Table = toml::from_str(swarm_scenario::DEFAULT_SCENARIO).unwrap();
        let params = vec![Parameter {
            path: N_UGVS.into(),
            values: vec![Value::Integer(8)],
        }];
        let s = resolve(&base, &params, &[(0, &params[0].values[0])], 3, "k5").unwrap();
        assert_eq!(s.ugvs.len(), 8);
        assert_eq!(s.seed, 3);
        let r = swarm_scenario::random_starts(ModelKind::Kinematic, 8, 3);
        assert_eq!(s.ugvs, r.ugvs);
        assert_eq!(s.target.d_t_m, r.target.d_t_m);
        // everything else is the scenario's
        assert_eq!(s.radio.uav_to_ugv.delay_s, 0.5);
        assert_eq!(s.time.time_limit_s, 180.0);
    }
}
