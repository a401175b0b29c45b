//! The supervisor of swarm: resolves a scenario, prepares the run directory, runs the
//! swarm (as processes, or in this process) and writes the results and a summary.

pub mod procs;
pub mod progress;
pub mod rundir;
pub mod sweep;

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
/// Exit status: stopped by SIGINT/SIGTERM (partial results flushed).
pub const EXIT_INTERRUPTED: i32 = 130;

/// An error with the exit status it maps to.
#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    #[error(transparent)]
    Invalid(anyhow::Error),
    #[error(transparent)]
    Runtime(anyhow::Error),
    #[error("interrupted; partial results are in {}", .0.display())]
    Interrupted(PathBuf),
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

/// How vehicles are timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The world is the clock: every live vehicle answers each control period before the
    /// world advances. Bit-for-bit reproducible.
    Lockstep,
    /// The world steps on the wall clock; each vehicle runs its own loop.
    Realtime,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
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
}

/// Loads the scenario (or the embedded default) and applies the seed override.
pub fn resolve_scenario(path: Option<&Path>, seed: Option<u64>) -> Result<Scenario, SwarmError> {
    let mut s = match path {
        Some(p) => swarm_scenario::load(p).map_err(|e| SwarmError::Invalid(e.into()))?,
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
    let s = resolve_scenario(req.scenario.as_deref(), req.seed)?;
    let dir = rundir::choose(req.out.as_deref(), &s.name);
    let mut out = swarm_world::output::RunDir::create(&dir, &s)
        .with_context(|| format!("cannot create run directory {}", dir.display()))
        .map_err(SwarmError::Runtime)?;
    if req.in_process {
        if req.mode == Mode::Realtime {
            return Err(SwarmError::Invalid(anyhow::anyhow!(
                "--in-process runs in lockstep only (realtime needs processes)"
            )));
        }
        let mut bar = progress::Progress::new(&s, req.quiet, &mut out);
        let m = swarm_world::run_in_process(&s, shutdown, &mut bar).map_err(|e| SwarmError::Runtime(e.into()))?;
        bar.finish();
        out.write_metrics(&m)
            .with_context(|| format!("cannot write {}", dir.join("metrics.json").display()))
            .map_err(SwarmError::Runtime)?;
        return check_failed(m, dir);
    }
    // Processes: the world writes trajectory.csv and metrics.json itself.
    drop(out);
    let mut sink = swarm_world::runner::NullObserver;
    let mut bar = progress::Progress::new(&s, req.quiet, &mut sink);
    let outcome = procs::run_processes(&s, &dir, req.mode, shutdown, &mut |t| bar.update(t, ""));
    bar.finish();
    let outcome = outcome?;
    let text = std::fs::read_to_string(dir.join("metrics.json"))
        .with_context(|| format!("the world wrote no {}", dir.join("metrics.json").display()))
        .map_err(SwarmError::Runtime)?;
    let m: Metrics = serde_json::from_str(&text)
        .context("metrics.json")
        .map_err(SwarmError::Runtime)?;
    if outcome.interrupted {
        return Err(SwarmError::Interrupted(dir));
    }
    check_failed(m, dir)
}

/// A run that ended because of a fault it cannot go on from is a runtime failure (its
/// results are written all the same).
fn check_failed(m: Metrics, dir: PathBuf) -> Result<(Metrics, PathBuf), SwarmError> {
    if m.end_reason == swarm_world::EndReason::Failed {
        let why = m.failure.clone().unwrap_or_else(|| "a fault ended the run".into());
        return Err(SwarmError::Runtime(anyhow::anyhow!(
            "{why}; results are in {}",
            dir.display()
        )));
    }
    Ok((m, dir))
}

/// A short summary of a run for the terminal.
pub fn summary(m: &Metrics, dir: &Path) -> String {
    let verdict = if m.success { "SUCCESS" } else { "NO FORMATION" };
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
    s += &format!("  results in {}\n", dir.display());
    s
}
