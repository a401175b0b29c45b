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
//! in_process = false                        # optional: every run inside this process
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
//! * `starts`: "clustered" (the default of `n_ugvs`), "line" or "ring": the layout of the
//!   regenerated starts ([`swarm_scenario::layouts`]); with the scenario's UGV count
//!   unless `n_ugvs` is swept too;
//! * `obstacles`: an integer 0..=8: the scenario's obstacles are replaced by that many
//!   seeded ones, on the way to T or beside the formation circle, placed so that the slots
//!   can rotate off them ([`swarm_scenario::layouts`]).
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
//!
//! Its modules: this file (the request, the workers, resume, the results written);
//! `file` (the sweep file, paths into the scenario, the grid, every run resolved up
//! front); `results` (results.csv, each cell's figures, summary.md); [`shard`]
//! (`--shard` and `merge`); `plot` (what the picture shows; `swarm-plot` draws it).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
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
use swarm_supervisor::{Mode, RunRequest, SwarmError};
use swarm_world::{EndReason, Metrics};
use toml::Value;

/// The special parameter path that regenerates the UGV starts.
pub const N_UGVS: &str = "n_ugvs";
/// The special parameter path that picks the layout of regenerated starts.
pub const STARTS: &str = "starts";
/// The special parameter path that generates obstacles.
pub const OBSTACLES: &str = "obstacles";

/// What went wrong with a sweep as a whole (a single failed run is not an error of the
/// sweep: it is a row of results.csv, and the command exits 1 at the end).
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file, its scenario or a parameter is invalid (exit 2): where (the file,
    /// or the option) and what.
    #[error("{at}: {message}")]
    Invalid { at: String, message: String },
    /// Reading or writing a file (exit 1).
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Drawing the plot (exit 1).
    #[error("cannot draw {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    /// SIGINT/SIGTERM (exit 130): finished runs are kept and skipped next time.
    #[error("interrupted after {done} of {total} runs; run the same command again to resume ({})", out.display())]
    Interrupted { done: usize, total: usize, out: PathBuf },
    /// `swarm sweep merge` found runs no shard finished (exit 1): how many, and the first.
    #[error("{missing} of {total} runs are in no shard's results (rerun their shards, which resume): {first}")]
    Incomplete {
        missing: usize,
        total: usize,
        first: String,
    },
}

impl SweepError {
    pub fn exit_code(&self) -> i32 {
        match self {
            SweepError::Invalid { .. } => swarm_supervisor::EXIT_INVALID,
            SweepError::Io { .. } | SweepError::Plot { .. } | SweepError::Incomplete { .. } => {
                swarm_supervisor::EXIT_RUNTIME
            }
            SweepError::Interrupted { .. } => swarm_supervisor::EXIT_INTERRUPTED,
        }
    }

    /// A word for the terminal, like `swarm run`'s.
    pub fn kind(&self) -> &'static str {
        match self {
            SweepError::Invalid { .. } => "invalid input",
            SweepError::Io { .. } | SweepError::Plot { .. } => "sweep failed",
            SweepError::Incomplete { .. } => "merge incomplete",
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
    /// Run only this slice of the grid and write its manifest ([`shard`]).
    pub shard: Option<Shard>,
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
    /// Every run inside the sweep's process, vehicles and all (lockstep only): a lockstep
    /// run in-process is bit-for-bit the multi-process one (tests/determinism.rs), at a
    /// fraction of the cost, which is what a sweep of thousands of runs wants.
    #[serde(default)]
    pub in_process: bool,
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

impl Plan {
    /// The mode its runs' metrics.json name (`in-process` for an in-process sweep):
    /// a run of another mode is not one of this sweep's.
    pub fn run_mode(&self) -> &'static str {
        if self.file.in_process {
            "in-process"
        } else {
            self.mode.name()
        }
    }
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
    /// A shard's run: its manifest (the results are written by `swarm sweep merge`).
    pub manifest: Option<PathBuf>,
}

impl SweepOutcome {
    /// The lines `swarm sweep` prints at the end.
    pub fn report(&self) -> String {
        if let Some(m) = &self.manifest {
            return format!(
                "sweep {}: this shard's {} runs, resumed {}, ran {}, {} failed, in {:.1} s\n  manifest {}; `swarm sweep merge` the shards' directories for the results\n",
                self.name,
                self.total,
                self.resumed,
                self.ran,
                self.failed,
                self.wall_s,
                m.display()
            );
        }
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

mod file;
mod plot;
mod results;
pub mod shard;
pub mod stats;

use file::*;
pub use file::{plan, set_path};
use plot::*;
pub use results::{cell_stats, cells_csv, results_csv, summary_md, CellStats};
pub use shard::{merge, Manifest, MergeRequest, Shard};

/// The result of one run: its metrics, or why it failed.
pub type RunResult = Result<Metrics, String>;

/// The metrics of a finished run in `dir` with the resolved scenario `toml`, if any.
pub fn finished(dir: &Path, toml: &str, mode: &str) -> Option<Metrics> {
    if dir.join("error.txt").exists() {
        return None;
    }
    let have = std::fs::read_to_string(dir.join("scenario.toml")).ok()?;
    if have != toml {
        return None;
    }
    let text = std::fs::read_to_string(dir.join("metrics.json")).ok()?;
    let m: Metrics = serde_json::from_str(&text).ok()?;
    (m.end_reason != EndReason::Interrupted && m.mode == mode).then_some(m)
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

fn execute(
    spec: &RunSpec,
    dir: &Path,
    mode: Mode,
    in_process: bool,
    jobs: usize,
    shutdown: &AtomicBool,
) -> Result<Ran, SweepError> {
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
        in_process,
        quiet: true,
        parallel_runs: jobs,
        hosts: None,
    };
    match swarm_supervisor::run(&req, shutdown) {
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
        let r = execute(
            spec,
            &runs_dir.join(&spec.dir_name),
            plan.mode,
            plan.file.in_process,
            jobs,
            shutdown,
        );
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
        Some(0) => {
            return Err(SweepError::Invalid {
                at: "--jobs".into(),
                message: "must be at least 1".into(),
            })
        }
        Some(j) => j,
        None => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    let runs_dir = out.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(io_err(&runs_dir))?;
    let copy = out.join("sweep.toml");
    swarm_world::output::write_atomic(&copy, plan.sweep_text.as_bytes()).map_err(io_err(&copy))?;
    let mine = |k: usize| req.shard.is_none_or(|sh| sh.owns(k));
    let total = (0..plan.runs.len()).filter(|&k| mine(k)).count();
    let mut results: Vec<Option<RunResult>> = plan
        .runs
        .iter()
        .enumerate()
        .map(|(k, r)| {
            mine(k)
                .then(|| finished(&runs_dir.join(&r.dir_name), &r.toml, plan.run_mode()).map(Ok))
                .flatten()
        })
        .collect();
    let resumed = results.iter().filter(|r| r.is_some()).count();
    let pending: Vec<usize> = (0..plan.runs.len())
        .filter(|&i| mine(i) && results[i].is_none())
        .collect();
    let bar = progress_bar(req.quiet, pending.len(), &plan.file.name);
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
    let (ran, first_error) = run_pending(&plan, &pending, &runs_dir, jobs, shutdown, &bar, &mut results);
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
    let (summary_md, manifest) = match req.shard {
        Some(sh) => {
            let m = shard::manifest(&plan, sh)?;
            let p = out.join(sh.manifest_name());
            let text = serde_json::to_string_pretty(&m).unwrap_or_default();
            swarm_world::output::write_atomic(&p, text.as_bytes()).map_err(io_err(&p))?;
            (String::new(), Some(p))
        }
        None => (write_results(&plan, &done, &out)?, None),
    };
    Ok(SweepOutcome {
        name: plan.file.name.clone(),
        out,
        total,
        resumed,
        ran,
        failed,
        wall_s: t0.elapsed().as_secs_f64(),
        summary_md,
        manifest,
    })
}

/// The progress bar of a sweep's `pending` runs (hidden when `quiet`).
fn progress_bar(quiet: bool, pending: usize, name: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::with_draw_target(Some(pending as u64), ProgressDrawTarget::stderr_with_hz(4));
    b.set_style(
        ProgressStyle::with_template(
            "{spinner} sweep {prefix} [{bar:30}] {pos}/{len} runs, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b.set_prefix(name.to_string());
    b.enable_steady_tick(Duration::from_millis(250));
    b
}

/// Runs the `pending` runs of `plan` on up to `jobs` workers, each result into
/// `results`: how many ran, and the first file error (which stops the sweep: the runs
/// under way finish, no new one starts).
fn run_pending(
    plan: &Plan,
    pending: &[usize],
    runs_dir: &Path,
    jobs: usize,
    shutdown: &AtomicBool,
    bar: &ProgressBar,
    results: &mut [Option<RunResult>],
) -> (usize, Option<SweepError>) {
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
    (ran, first_error)
}

/// Writes `results.csv`, `cells.csv`, `summary.md`, `plot.svg` and `plot.png` of a whole grid's results (grid
/// order) into `out`; returns the summary.
fn write_results(plan: &Plan, done: &[RunResult], out: &Path) -> Result<String, SweepError> {
    let csv_path = out.join("results.csv");
    let csv = results_csv(plan, done);
    swarm_world::output::write_atomic(&csv_path, csv.as_bytes()).map_err(io_err(&csv_path))?;
    let stats = cell_stats(plan, done);
    let cells_path = out.join("cells.csv");
    let cells = cells_csv(plan, &stats);
    swarm_world::output::write_atomic(&cells_path, cells.as_bytes()).map_err(io_err(&cells_path))?;
    let md_path = out.join("summary.md");
    let md = summary_md(plan, &stats);
    swarm_world::output::write_atomic(&md_path, md.as_bytes()).map_err(io_err(&md_path))?;
    let svg_path = out.join("plot.svg");
    plot(&svg_path, &out.join("plot.png"), plan, &stats).map_err(|message| SweepError::Plot {
        path: svg_path.clone(),
        message,
    })?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::results::*;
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
