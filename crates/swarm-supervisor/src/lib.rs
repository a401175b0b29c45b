//! The supervisor of swarm, for one run: resolves a scenario, prepares the run directory,
//! runs the swarm (as processes, or in this process), watches the processes, injects the
//! process faults, cleans up and writes the results and a summary. The command line is
//! `swarm-cli`'s, sweeps are `swarm-sweep`'s (each of their runs is one [`run`] here), and
//! the other hosts of a run are `swarm-hosts`'s (this crate knows them by its traits
//! `Hosts` and `RemoteHost`).
//!
//! Its modules:
//!
//! - this file: [`run`] and [`run_and_plot`] (one run, from a [`RunRequest`]: the checks
//!   that refuse a start before anything is written, the open-files limit, the run
//!   directory, the in-process runner), the exit statuses and [`SwarmError`];
//! - [`procs`]: the processes of a run: spawning, the world's handshakes, the watch
//!   loop (`Supervision`), process faults, restarts, deaths, clean-up, processes.json;
//! - [`child`]: the world's process (`world_main`, its arguments, its typed stdout
//!   protocol `WorldLine`, the supervisor's notes on its stdin); the vehicle's process
//!   comes from the SDK `swarm-vehicle`;
//! - [`rundir`]: choosing and checking a run directory;
//! - [`progress`] and [`top`]: the progress bar and `swarm top`.

pub mod cgroup;
pub mod child;
pub mod procs;
pub mod progress;
pub mod rundir;
pub mod top;

pub use top::top;

use anyhow::Context;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use swarm_scenario::Scenario;
use swarm_world::Metrics;

/// Exit status: the run completed (whatever the mission outcome).
pub const EXIT_OK: i32 = 0;
/// Exit status: a runtime failure (a process died without a scheduled fault, a timeout).
pub const EXIT_RUNTIME: i32 = 1;
/// Exit status: invalid input (scenario file, arguments).
pub const EXIT_INVALID: i32 = 2;
/// `swarm replay`: a replayed answer differs from the recorded one.
pub const EXIT_DIVERGED: i32 = 3;
/// Exit status: stopped by SIGINT/SIGTERM (partial results flushed).
pub const EXIT_INTERRUPTED: i32 = 130;

/// An error with the exit status it maps to.
#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    #[error(transparent)]
    Invalid(Failure),
    #[error(transparent)]
    Runtime(Failure),
    #[error("{}", interrupted(.0))]
    Interrupted(PathBuf),
}

/// What went wrong, said in words, with its causes as the
/// [`source`](std::error::Error::source) chain (`{:#}` prints them all, `: `-separated).
#[derive(Debug)]
pub struct Failure(anyhow::Error);

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if f.alternate() {
            write!(f, "{:#}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

impl std::error::Error for Failure {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl SwarmError {
    /// Invalid input (exit status [`EXIT_INVALID`]).
    pub(crate) fn invalid(e: impl Into<anyhow::Error>) -> Self {
        SwarmError::Invalid(Failure(e.into()))
    }
    /// A runtime failure (exit status [`EXIT_RUNTIME`]).
    pub(crate) fn runtime(e: impl Into<anyhow::Error>) -> Self {
        SwarmError::Runtime(Failure(e.into()))
    }
}

/// Makes sure the processes of a run of `n_vehicles` may open the files they need: raises
/// this process's soft limit of open files (which its children inherit) up to its hard
/// limit where needed, and refuses the run, before anything starts, where even that is
/// too few.
fn open_files_for(n_vehicles: usize) -> Result<(), SwarmError> {
    let need = swarm_ipc::world_open_files(n_vehicles);
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the rlimit we own.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 || lim.rlim_cur >= need {
        return Ok(());
    }
    if lim.rlim_max >= need {
        let raised = libc::rlimit {
            rlim_cur: need,
            rlim_max: lim.rlim_max,
        };
        // SAFETY: setrlimit reads the rlimit we own; a soft limit up to the hard one is
        // always allowed.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            return Ok(());
        }
    }
    Err(SwarmError::runtime(anyhow::anyhow!(
        "too many open files (limit {}): a run of {n_vehicles} vehicles needs {need} open files in its world process (its shared-memory services); raise the limit (`ulimit -n {need}`) or run fewer vehicles",
        lim.rlim_cur
    )))
}

/// What an interrupted run left: partial results only where its metrics were written.
fn interrupted(dir: &Path) -> String {
    if dir.join("metrics.json").is_file() {
        format!("interrupted; partial results are in {}", dir.display())
    } else {
        format!(
            "interrupted before any result was written (no metrics.json in {})",
            dir.display()
        )
    }
}

impl SwarmError {
    pub fn exit_code(&self) -> i32 {
        match self {
            SwarmError::Invalid(_) => EXIT_INVALID,
            SwarmError::Runtime(_) => EXIT_RUNTIME,
            SwarmError::Interrupted(_) => EXIT_INTERRUPTED,
        }
    }
}

pub use swarm_ipc::timeouts;

pub use swarm_controller::Mode;

/// Refuses a scenario that needs processes for an in-process run: a user's controller
/// executable, CPU budgets.
fn in_process_can_run(s: &swarm_scenario::Scenario) -> Result<(), SwarmError> {
    if let Some((key, c)) = s.controllers.iter().next() {
        return Err(SwarmError::invalid(anyhow::anyhow!(
            "scenario field controllers.{key}: runs the executable `{}`, and --in-process (or a sweep's in_process) has only the built-in controllers; run it as processes, or in-process from Rust with swarm_world::run_in_process_with and the controller's library",
            c.command
        )));
    }
    if swarm_scenario::compute::needs_cpu_budgets(s) {
        return Err(SwarmError::invalid(anyhow::anyhow!(
            "the scenario gives vehicles CPU budgets ([compute.*] cpu or a cpu_throttle fault), which a cgroup puts on each vehicle's own process; --in-process (or a sweep's in_process) runs them all in one: run it as processes"
        )));
    }
    Ok(())
}

/// What `swarm run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunRequest {
    pub scenario: Option<PathBuf>,
    pub mode: Mode,
    pub seed: Option<u64>,
    pub out: Option<PathBuf>,
    pub in_process: bool,
    pub quiet: bool,
    /// How many runs this process runs side by side (a sweep's jobs; 1 for `swarm run`):
    /// lockstep processes poll briefly before blocking only when each has a core.
    pub parallel_runs: usize,
    /// `--hosts FILE`: vehicles on other hosts, through their `swarm agent`s.
    pub hosts: Option<PathBuf>,
}

/// The lockstep spin (µs) of a run of `n_processes` world + vehicle processes: the
/// environment's `SWARM_SPIN_US` when set (0 turns polling off), else
/// [`swarm_ipc::auto_spin_us`]. A `SWARM_SPIN_US` that is no number of µs (at most 1 s)
/// is invalid input.
pub fn spin_us(mode: Mode, n_processes: usize, parallel_runs: usize) -> Result<u64, SwarmError> {
    let forced = match std::env::var("SWARM_SPIN_US") {
        Ok(v) => Some(parse_spin_us(&v)?),
        Err(_) => None,
    };
    if mode != Mode::Lockstep {
        return Ok(0);
    }
    Ok(forced.unwrap_or_else(|| swarm_ipc::auto_spin_us(n_processes, parallel_runs)))
}

fn parse_spin_us(v: &str) -> Result<u64, SwarmError> {
    match v.trim().parse::<u64>() {
        Ok(us) if us <= 1_000_000 => Ok(us),
        _ => Err(SwarmError::invalid(anyhow::anyhow!(
            "environment variable SWARM_SPIN_US = `{v}`: expected the µs to poll before blocking, 0 to 1000000"
        ))),
    }
}

/// What a run measures about itself (`swarm run --profile --trace --live`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Instrument {
    /// Every process measures itself; the supervisor writes profile.json and prints a table.
    pub profile: bool,
    /// Every process records a timeline; the supervisor merges them into trace.json.
    pub trace: bool,
    /// Every process rewrites live-<name>.json every 0.5 s for `swarm top`.
    pub live: bool,
    /// The world writes run.mcap with this detail (`swarm run`: the view unless
    /// --no-record, everything with --record; a sweep's runs: none).
    pub record: Option<swarm_record::Detail>,
    /// The world serves its recording to Foxglove on this address as the run goes
    /// (`swarm run --live-view`).
    pub live_view: Option<std::net::SocketAddr>,
}

impl Instrument {
    pub fn any(&self) -> bool {
        self.profile || self.trace || self.live
    }
}

/// Loads the scenario (or the embedded default) and applies the seed override.
pub fn resolve_scenario(path: Option<&Path>, seed: Option<u64>) -> Result<Scenario, SwarmError> {
    let mut s = match path {
        Some(p) => swarm_scenario::load(p).map_err(SwarmError::invalid)?,
        None => swarm_scenario::default_scenario(),
    };
    if let Some(seed) = seed {
        s.seed = seed;
    }
    Ok(s)
}

/// `swarm run`: runs one scenario and writes its run directory. Returns the metrics
/// and the directory.
pub fn run(req: &RunRequest, shutdown: &AtomicBool) -> Result<(Metrics, PathBuf), SwarmError> {
    run_with(req, &Instrument::default(), shutdown).map(|(m, d, _)| (m, d))
}

/// [`run`], measured as `instr` asks; returns the merged profile too when there is one.
pub fn run_with(
    req: &RunRequest,
    instr: &Instrument,
    shutdown: &AtomicBool,
) -> Result<(Metrics, PathBuf, Option<swarm_profile::report::Profile>), SwarmError> {
    run_calling(req, instr, shutdown, &mut |_| {})
}

/// The pictures of a run, or why they could not be drawn.
pub type PlotResult = Result<swarm_plot::Plotted, swarm_plot::PlotError>;

/// `swarm run`: [`run_with`], and the run's pictures drawn from its recording (when it
/// records) once the world has written the run's results — also those of a run that a
/// fault ended, which fails all the same — or when an interrupted run left its directory
/// (`swarm plot` draws what any recording holds). A multi-process run is drawn beside its
/// processes' shutdown (at 256 vehicles each took about 0.15 s of a 10 s run's 3.3 s, one
/// after the other). Returns the run's result and the plots'.
pub fn run_and_plot(
    req: &RunRequest,
    instr: &Instrument,
    shutdown: &AtomicBool,
    plot: bool,
) -> (Result<RunOutcome, SwarmError>, Option<PlotResult>) {
    let mut drawing: Option<(PathBuf, std::thread::JoinHandle<PlotResult>)> = None;
    let plot = plot && instr.record.is_some();
    let result = run_calling(req, instr, shutdown, &mut |dir| {
        if plot && drawing.is_none() {
            let d = dir.to_path_buf();
            drawing = Some((dir.to_path_buf(), std::thread::spawn(move || swarm_plot::plot_run(&d))));
        }
    });
    // (joined on every path: no picture is left half-written)
    let drawn = drawing.map(|(dir, h)| {
        h.join().unwrap_or_else(|_| {
            Err(swarm_plot::PlotError::Draw {
                path: dir,
                message: "the drawing thread panicked".into(),
            })
        })
    });
    let plots = match (drawn, &result) {
        (Some(p), _) => Some(p),
        (None, Ok((_, dir, _)) | Err(SwarmError::Interrupted(dir))) if plot => Some(swarm_plot::plot_run(dir)),
        _ => None,
    };
    (result, plots)
}

/// [`run_with`], calling `results_written(run dir)` once the run's results (metrics.json,
/// run.mcap) are complete on disk; a multi-process run's processes may still be ending.
fn run_calling(
    req: &RunRequest,
    instr: &Instrument,
    shutdown: &AtomicBool,
    results_written: &mut dyn FnMut(&Path),
) -> Result<RunOutcome, SwarmError> {
    // Every check that can refuse the run comes before anything is written.
    if req.in_process && instr.any() {
        return Err(SwarmError::invalid(anyhow::anyhow!(
            "--profile, --trace and --live measure processes; they do not go with --in-process"
        )));
    }
    if req.in_process && req.mode == Mode::Realtime {
        return Err(SwarmError::invalid(anyhow::anyhow!(
            "--in-process runs in lockstep only (--mode realtime needs processes)"
        )));
    }
    if instr.live_view.is_some() {
        if !cfg!(feature = "live-view") {
            return Err(SwarmError::invalid(swarm_record::RecordError::NoLiveView));
        }
        if req.in_process || instr.record.is_none() {
            return Err(SwarmError::invalid(anyhow::anyhow!(
                "--live-view serves the world process's recording: it goes with neither --in-process nor --no-record"
            )));
        }
    }
    if req.hosts.is_some() && req.in_process {
        return Err(SwarmError::invalid(anyhow::anyhow!(
            "--hosts places vehicle processes on other hosts: it does not go with --in-process"
        )));
    }
    let mut instr = *instr;
    // a profiled run also writes live status, so `swarm top` can follow it
    instr.live |= instr.profile;
    let s = resolve_scenario(req.scenario.as_deref(), req.seed)?;
    if !req.in_process {
        open_files_for(s.ugvs.len() + 1)?;
    }
    if req.in_process {
        in_process_can_run(&s)?;
    } else {
        procs::check_controllers(&s, req.scenario.as_deref())?;
    }
    let hosts = match &req.hosts {
        Some(p) => {
            let h = swarm_hosts::HostsFile::load(p, &s).map_err(SwarmError::invalid)?;
            for host in &h.hosts {
                for id in host.ids() {
                    if let Some(c) = s.controller_for(id) {
                        return Err(SwarmError::invalid(anyhow::anyhow!(
                            "{}: {id} is placed on host {} but runs the user controller `{}`; an agent runs swarm's own vehicles only: place it beside the world",
                            p.display(),
                            host.name,
                            c.command
                        )));
                    }
                }
            }
            if !cfg!(feature = "hosts") {
                return Err(SwarmError::invalid(anyhow::anyhow!(
                    "--hosts needs a swarm built with the multi-host feature: cargo build --release --features hosts"
                )));
            }
            Some(h)
        }
        None => None,
    };
    let spin = spin_us(req.mode, s.ugvs.len() + 2, req.parallel_runs)?;
    // (the world reads it too; refused here, before anything starts)
    swarm_ipc::barrier::groups_for_run(s.ugvs.len() + 1).map_err(|e| SwarmError::invalid(anyhow::anyhow!(e)))?;
    let dir = rundir::choose(req.out.as_deref(), &s.name).map_err(SwarmError::invalid)?;
    // From here on the run directory exists: a failure says what happened in error.txt.
    let mut out = swarm_world::output::RunDir::create(&dir, &s)
        .with_context(|| format!("cannot create run directory {}", dir.display()))
        .map_err(SwarmError::invalid)?;
    // an earlier run's results in the same --out must not pass for this run's
    for stale in [
        "metrics.json",
        ERROR_FILE,
        "processes.json",
        "hosts.json",
        swarm_record::RECORDING_FILE,
        "run.mcap.part",
    ] {
        let p = dir.join(stale);
        if p.exists() {
            std::fs::remove_file(&p)
                .with_context(|| format!("cannot remove the earlier run's {}", p.display()))
                .map_err(SwarmError::invalid)?;
        }
    }
    let ended = if req.in_process {
        let ended = run_here(&s, req, instr.record, shutdown, &mut out, &dir);
        if ended.is_ok() {
            results_written(&dir);
        }
        ended
    } else {
        drop(out);
        run_as_processes(&s, req, &instr, spin, shutdown, &dir, hosts.as_ref(), results_written)
    };
    let result = ended.and_then(|e| results(&dir, e));
    if let Err(SwarmError::Runtime(e)) = &result {
        let p = dir.join(ERROR_FILE);
        if let Err(w) = swarm_world::output::write_atomic(&p, format!("{e:#}\n").as_bytes()) {
            eprintln!("swarm: cannot write {}: {w}", p.display());
        }
    }
    result
}

/// The file in a run directory that says why the run failed (a runtime failure).
pub const ERROR_FILE: &str = "error.txt";

/// A finished run: its metrics, its directory and the merged profile when it was profiled.
pub type RunOutcome = (Metrics, PathBuf, Option<swarm_profile::report::Profile>);

/// How a run's processes (or its in-process loop) ended: interrupted or not, and the
/// merged profile when there is one. The results themselves are in the run directory.
struct Ended {
    interrupted: bool,
    profile: Option<swarm_profile::report::Profile>,
}

/// The in-process run: the stepper over the in-process transport, writing metrics.json
/// as the world process does.
fn run_here(
    s: &Scenario,
    req: &RunRequest,
    record: Option<swarm_record::Detail>,
    shutdown: &AtomicBool,
    out: &mut swarm_world::output::RunDir,
    dir: &Path,
) -> Result<Ended, SwarmError> {
    let mut bar = progress::Progress::new(s, req.quiet, out);
    let m = if let Some(detail) = record {
        let mut rec = swarm_record::Recorder::create(dir, s, "in-process", detail)
            .context("starting run.mcap")
            .map_err(SwarmError::runtime)?;
        let m = {
            let mut both = swarm_world::stepper::Tee(&mut bar, &mut rec);
            swarm_world::run_in_process(s, shutdown, &mut both).map_err(SwarmError::runtime)
        };
        let finished = rec.finish();
        let m = m?;
        finished.context("writing run.mcap").map_err(SwarmError::runtime)?;
        m
    } else {
        swarm_world::run_in_process(s, shutdown, &mut bar).map_err(SwarmError::runtime)?
    };
    bar.finish();
    out.write_metrics(&m)
        .with_context(|| format!("cannot write {}", dir.join("metrics.json").display()))
        .map_err(SwarmError::runtime)?;
    Ok(Ended {
        interrupted: m.end_reason == swarm_world::EndReason::Interrupted,
        profile: None,
    })
}

/// The run as processes: the world process writes trajectory.csv and metrics.json.
#[allow(clippy::too_many_arguments)]
fn run_as_processes(
    s: &Scenario,
    req: &RunRequest,
    instr: &Instrument,
    spin: u64,
    shutdown: &AtomicBool,
    dir: &Path,
    hosts: Option<&swarm_hosts::HostsFile>,
    results_written: &mut dyn FnMut(&Path),
) -> Result<Ended, SwarmError> {
    #[cfg(feature = "hosts")]
    let mut cluster = match hosts {
        Some(h) => Some(
            swarm_hosts::net::remote::Cluster::connect(h)
                .context("connecting to the hosts")
                .map_err(SwarmError::runtime)?,
        ),
        None => None,
    };
    #[cfg(feature = "hosts")]
    let hosts: Option<&mut (dyn procs::Hosts + 'static)> =
        cluster.as_mut().map(|c| c as &mut (dyn procs::Hosts + 'static));
    #[cfg(not(feature = "hosts"))]
    let hosts: Option<&mut (dyn procs::Hosts + 'static)> = {
        let _ = hosts;
        None
    };
    let mut sink = swarm_world::stepper::NullObserver;
    let mut bar = progress::Progress::new(s, req.quiet, &mut sink);
    let outcome = procs::run_processes_with(
        s,
        dir,
        req.mode,
        shutdown,
        &mut |n| match n {
            procs::RunNews::Progress(t) => bar.update(t, ""),
            procs::RunNews::ResultsWritten => results_written(dir),
        },
        instr,
        spin,
        hosts,
    );
    bar.finish();
    let outcome = outcome?;
    Ok(Ended {
        interrupted: outcome.interrupted,
        profile: outcome.profile,
    })
}

/// One path for both kinds of run: the results as the run directory holds them.
fn results(dir: &Path, ended: Ended) -> Result<RunOutcome, SwarmError> {
    let metrics = dir.join("metrics.json");
    let text = std::fs::read_to_string(&metrics)
        .with_context(|| format!("the run wrote no {}", metrics.display()))
        .map_err(SwarmError::runtime)?;
    let m: Metrics = serde_json::from_str(&text)
        .with_context(|| format!("{} does not parse", metrics.display()))
        .map_err(SwarmError::runtime)?;
    if ended.interrupted {
        return Err(SwarmError::Interrupted(dir.to_path_buf()));
    }
    check_failed(m, dir.to_path_buf()).map(|(m, d)| (m, d, ended.profile))
}

/// A run that ended because of a fault it cannot go on from is a runtime failure (its
/// results are written all the same).
fn check_failed(m: Metrics, dir: PathBuf) -> Result<(Metrics, PathBuf), SwarmError> {
    if m.end_reason == swarm_world::EndReason::Failed {
        let why = m.failure.clone().unwrap_or_else(|| "a fault ended the run".into());
        return Err(SwarmError::runtime(anyhow::anyhow!(
            "{why}; results are in {}",
            dir.display()
        )));
    }
    Ok((m, dir))
}

/// `swarm replay RUN_DIR VEHICLE`: replays one vehicle of a recorded run with the
/// built-in controllers of `scenario` (default: the run's own scenario.toml).
pub fn replay_vehicle(
    dir: &Path,
    vehicle: &str,
    scenario: Option<&Path>,
) -> Result<swarm_record::ReplayReport, SwarmError> {
    let invalid = |e: anyhow::Error| SwarmError::invalid(e);
    let sp = scenario.map_or_else(|| dir.join("scenario.toml"), Path::to_path_buf);
    let s = swarm_scenario::load(&sp)
        .with_context(|| format!("scenario {}", sp.display()))
        .map_err(invalid)?;
    let id = swarm_model::VehicleId::parse(vehicle)
        .filter(|id| (id.index() as usize) <= s.ugvs.len())
        .ok_or_else(|| {
            invalid(anyhow::anyhow!(
                "vehicle `{vehicle}`: the scenario has uav-0 and ugv-0 … ugv-{}",
                s.ugvs.len().saturating_sub(1)
            ))
        })?;
    if let Some(c) = s.controller_for(id) {
        return Err(invalid(anyhow::anyhow!(
            "{vehicle} runs the executable `{}`: `swarm replay` has the built-in controllers; replay a user's controller from Rust with swarm_record::replay and its library",
            c.command
        )));
    }
    // In realtime a vehicle steps on its own clock, on whatever input it last got: its
    // answers are not one per recorded input, and a replay could only diverge.
    if let Ok(text) = std::fs::read_to_string(dir.join("metrics.json")) {
        if let Ok(m) = serde_json::from_str::<serde_json::Value>(&text) {
            if m["mode"] == "realtime" {
                return Err(invalid(anyhow::anyhow!(
                    "{} is a realtime run: replay needs a lockstep (or in-process) recording, where every answer is to one recorded input",
                    dir.display()
                )));
            }
        }
    }
    let rec = swarm_record::Recording::open_run(dir)
        .context("reading the recording (was the run made with --no-record?)")
        .map_err(invalid)?;
    if let Some(why) = &rec.truncated {
        eprintln!("swarm: warning: {why}: the replay ends where it does");
    }
    swarm_record::replay(&rec, &s, id, &mut swarm_controller::Builtin)
        .context("replay")
        .map_err(invalid)
}

/// A short summary of a run for the terminal.
pub fn summary(m: &Metrics, dir: &Path) -> String {
    let verdict = if m.success {
        "SUCCESS"
    } else if m.end_reason == swarm_world::EndReason::Stalled {
        "FAILED: STALLED"
    } else {
        "NO FORMATION"
    };
    let ttf = m
        .time_to_formation_s
        .map(|t| format!("{t:.1} s"))
        .unwrap_or_else(|| "-".into());
    let mut s = format!(
        "{} [{}] {verdict}: {} of {} UGVs alive, sim {:.1} s ({:?}), formation at {ttf}\n  radius error {:.3} m, spacing error {:.2}°, heading error {:.2}°, UAV hover error {:.3} m\n  min separation {:.3} m, overlaps {}\n",
        m.scenario,
        m.mode,
        m.n_ugvs_alive,
        m.n_ugvs,
        m.sim_time_s,
        m.end_reason,
        m.radius_error_max_m,
        m.spacing_error_max_deg,
        m.heading_error_max_deg,
        m.uav_hover_error_m,
        m.min_separation_m,
        m.overlaps
    );
    for (k, l) in &m.links {
        s += &format!(
            "  {k}: sent {}, delivered {}, dropped {}\n",
            l.sent, l.delivered, l.dropped
        );
    }
    for st in &m.stalled {
        s += &format!(
            "  stuck: {} made no progress since {:.1} s{}\n",
            st.vehicle,
            st.since_s,
            st.phase.as_ref().map(|p| format!(" (phase {p})")).unwrap_or_default()
        );
    }
    for e in m.events.iter().filter(|e| e.event.contains("not applied")) {
        s += &format!("  fault {}: {} (scheduled at {:.1} s)\n", e.vehicle, e.event, e.t_s);
    }
    if !m.rejected.is_empty() {
        s += &format!(
            "  rejected from vehicles: {:?} (see events in metrics.json)\n",
            m.rejected
        );
    }
    s += &format!("  results in {}\n", dir.display());
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn a_failure_keeps_its_causes_as_the_source_chain() {
        let io = std::io::Error::other("disk full");
        let e = SwarmError::runtime(anyhow::Error::new(io).context("writing metrics.json"));
        assert_eq!(e.exit_code(), EXIT_RUNTIME);
        assert_eq!(e.to_string(), "writing metrics.json");
        assert_eq!(format!("{e:#}"), "writing metrics.json: disk full");
        let cause = e.source().expect("the io error is the cause");
        assert_eq!(cause.to_string(), "disk full");
        assert_eq!(SwarmError::invalid(anyhow::anyhow!("bad")).exit_code(), EXIT_INVALID);
    }

    #[test]
    fn only_lockstep_runs_with_a_core_per_process_poll() {
        // (SWARM_SPIN_US is not set in the test environment)
        if std::env::var_os("SWARM_SPIN_US").is_none() {
            assert_eq!(
                spin_us(Mode::Realtime, 1, 1).unwrap(),
                0,
                "realtime vehicles wait for their timer"
            );
            assert_eq!(spin_us(Mode::Lockstep, 1_000_000, 1).unwrap(), 0);
            assert_eq!(spin_us(Mode::Lockstep, 1, 1).unwrap(), swarm_ipc::SPIN_US);
        }
        assert_eq!(parse_spin_us(" 50 ").unwrap(), 50);
        assert_eq!(parse_spin_us("0").unwrap(), 0);
        for bad in ["fast", "-1", "2000000", ""] {
            let e = parse_spin_us(bad).unwrap_err().to_string();
            assert!(e.contains("SWARM_SPIN_US"), "{e}");
        }
    }
}
