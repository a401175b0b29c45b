//! The `swarm` command line: `swarm run`, `swarm sweep`, `swarm top`, and the hidden
//! `swarm world` / `swarm vehicle NAME` that the supervisor starts its children with.
//! `bin/swarm.rs` only calls [`main`]; the work is the supervisor's (`swarm-supervisor`),
//! the sweeps' (`swarm-sweep`), the pictures' (`swarm-plot`) and the hosts' (`swarm-hosts`).

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use swarm_supervisor::child::{VehicleArgs, WorldArgs};
use swarm_supervisor::{Mode, RunRequest, SwarmError};

#[derive(Parser)]
#[command(
    name = "swarm",
    version,
    about = "Zero-copy multi-process simulator of a UAV guiding a group of ground robots"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `swarm run`.
#[derive(clap::Args)]
struct RunCli {
    /// Scenario file (TOML); see configs/.
    scenario: Option<PathBuf>,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory (default: runs/<scenario>-<time>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run every vehicle inside this process instead of one process each.
    #[arg(long)]
    in_process: bool,
    /// No progress bar or summary.
    #[arg(long, short)]
    quiet: bool,
    /// Every process measures itself (loop timing, compute, waits, IPC latency, radio
    /// message age, CPU, context switches, memory): writes profile.json and prints a
    /// table at the end. Implies --live.
    #[arg(long)]
    profile: bool,
    /// Write trace.json, a timeline of every process (Perfetto, chrome://tracing).
    #[arg(long)]
    trace: bool,
    /// Every process writes its live status for `swarm top` every 0.5 s.
    #[arg(long)]
    live: bool,
    /// Record everything in run.mcap: every input and answer of every vehicle each
    /// tick (what `swarm replay` needs) and every radio copy sent, dropped and
    /// delivered (by default run.mcap holds the scene, states, formation figures, radio
    /// counters and log at trajectory.csv's rate).
    #[arg(long, conflicts_with = "no_record")]
    record: bool,
    /// Write no run.mcap (the recording for Foxglove, `swarm plot` and `swarm replay`).
    #[arg(long)]
    no_record: bool,
    /// Serve the recording's channels to Foxglove over its WebSocket protocol while
    /// the run goes (default address 127.0.0.1:8765; port 0: any free one). Needs a
    /// swarm built with `--features live-view`; best with --mode realtime.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765", conflicts_with_all = ["no_record", "in_process"])]
    live_view: Option<std::net::SocketAddr>,
    /// Write no plots at the end (`swarm plot RUN_DIR` writes them later).
    #[arg(long)]
    no_plot: bool,
    /// Place vehicles on other hosts (TOML: each host's name, its agent's endpoint and
    /// its vehicles; see docs/HOSTS.md). Needs a swarm built with `--features hosts`
    /// and `swarm agent` running on each host.
    #[arg(long, value_name = "FILE", conflicts_with = "in_process")]
    hosts: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario (the embedded kinematic-5 when none is given).
    Run(RunCli),
    /// Serve a host's vehicles to supervisors on other hosts (`swarm run --hosts`), over
    /// Zenoh; runs until SIGINT/SIGTERM. Needs a swarm built with `--features hosts`.
    Agent(AgentCli),
    /// Live view of a running run's processes (rate, lag, CPU, phase); the run must be
    /// started with --live or --profile.
    Top {
        /// The run directory (default: the newest one under runs/ with live status).
        run_dir: Option<PathBuf>,
        /// Print the table once and exit.
        #[arg(long)]
        once: bool,
        /// Seconds between redraws (0.05 to 60).
        #[arg(long, default_value_t = 0.5, value_parser = redraw_interval)]
        interval_s: f64,
    },
    /// Run a grid of scenario parameters × seeds, several runs at a time (see
    /// configs/sweeps/); finished runs in --out are not run again.
    Sweep(SweepArgs),
    /// Draw a run's pictures (PNG and SVG) from its recording: paths in the plane, the
    /// UAV against its references, spacing and formation errors, radio traffic.
    Plot {
        /// The run directory (holds run.mcap and scenario.toml).
        run_dir: PathBuf,
    },
    /// Feed one vehicle's recorded inputs to its controller in this process and compare
    /// every answer with the recording bit for bit; exit 3 at the first difference.
    Replay {
        /// The run directory (holds run.mcap and scenario.toml).
        run_dir: PathBuf,
        /// The vehicle: uav-0, ugv-0, ugv-1, …
        vehicle: String,
        /// Build the controller from this scenario instead of the recorded one (changed
        /// gains, a changed controller).
        #[arg(long)]
        scenario: Option<PathBuf>,
    },
    /// The world process of a run (started by `swarm run`).
    #[command(hide = true)]
    World(WorldArgs),
    /// One vehicle process of a run (started by `swarm run`).
    #[command(hide = true)]
    Vehicle(VehicleArgs),
}

#[cfg(feature = "hosts")]
type AgentCli = swarm_hosts::net::agent::AgentArgs;

/// `swarm agent`'s options (the build has no multi-host feature: it says so).
#[cfg(not(feature = "hosts"))]
#[derive(clap::Args)]
struct AgentCli {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    _rest: Vec<String>,
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    merge: Option<SweepCommand>,
    /// Sweep file (TOML); see configs/sweeps/.
    #[arg(required = true)]
    sweep: Option<PathBuf>,
    /// Output directory (default: runs/sweeps/<name>/); rerun on the same one to resume.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at a time (default: the number of cores).
    #[arg(long, short, value_parser = clap::value_parser!(u32).range(1..))]
    jobs: Option<u32>,
    /// No progress bar or summary table.
    #[arg(long, short)]
    quiet: bool,
    /// Run only slice I of N of the grid (runs k with k mod N = I) and write its manifest
    /// instead of the results; `env` takes it from a Slurm job array or a Kubernetes
    /// Indexed Job. `swarm sweep merge` then writes the results.
    #[arg(long, value_parser = swarm_sweep::Shard::parse, value_name = "I/N|env")]
    shard: Option<swarm_sweep::Shard>,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Merge the shards of a sweep (`--shard`): checks that they ran the same grid and
    /// that every run is there exactly once, then writes results.csv, summary.md and
    /// plot.svg as an unsharded sweep does.
    Merge {
        /// The shards' output directories (each holds manifest-I-of-N.json files).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the results go (default: the first directory).
        #[arg(long)]
        out: Option<PathBuf>,
        /// No summary table.
        #[arg(long, short)]
        quiet: bool,
    },
}

fn redraw_interval(v: &str) -> Result<f64, String> {
    match v.trim().parse::<f64>() {
        Ok(s) if (0.05..=60.0).contains(&s) => Ok(s),
        _ => Err(format!("`{v}`: expected seconds between redraws, 0.05 to 60")),
    }
}

/// Parses the command line and runs what it asks; returns the exit status.
pub fn main() -> i32 {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(r) => run_command(r),
        Command::Top {
            run_dir,
            once,
            interval_s,
        } => {
            let every = std::time::Duration::from_secs_f64(interval_s);
            match swarm_supervisor::top(run_dir.as_deref(), once, every) {
                Ok(()) => swarm_supervisor::EXIT_OK,
                Err(e) => report(&e),
            }
        }
        Command::Sweep(a) => sweep_command(a),
        Command::Plot { run_dir } => match swarm_plot::plot_run(&run_dir) {
            Ok(p) => {
                if let Some(why) = &p.truncated {
                    eprintln!("swarm: warning: {why}: the pictures end where it does");
                }
                println!("wrote {} in {}", p.files.join(", "), run_dir.display());
                swarm_supervisor::EXIT_OK
            }
            Err(e) => {
                eprintln!("swarm: invalid input: {e}");
                swarm_supervisor::EXIT_INVALID
            }
        },
        Command::Replay {
            run_dir,
            vehicle,
            scenario,
        } => match swarm_supervisor::replay_vehicle(&run_dir, &vehicle, scenario.as_deref()) {
            Ok(r) => {
                println!("{r}");
                if r.identical() {
                    swarm_supervisor::EXIT_OK
                } else {
                    swarm_supervisor::EXIT_DIVERGED
                }
            }
            Err(e) => report(&e),
        },
        Command::Agent(args) => agent(args),
        Command::World(args) => swarm_supervisor::child::world_main(&args),
        Command::Vehicle(args) => swarm_supervisor::child::vehicle_main(&args),
    }
}

/// `swarm run`: one run, its pictures, its summary.
fn run_command(r: RunCli) -> i32 {
    let shutdown = shutdown_flag();
    let req = RunRequest {
        scenario: r.scenario,
        mode: r.mode,
        seed: r.seed,
        out: r.out,
        in_process: r.in_process,
        quiet: r.quiet,
        parallel_runs: 1,
        hosts: r.hosts,
    };
    let instr = swarm_supervisor::Instrument {
        profile: r.profile,
        trace: r.trace,
        live: r.live,
        record: match (r.no_record, r.record) {
            (true, _) => None,
            (false, true) => Some(swarm_record::Detail::Full),
            (false, false) => Some(swarm_record::Detail::View),
        },
        live_view: r.live_view,
    };
    // the pictures are drawn from the recording (a failed run's only when its
    // world wrote its results; `swarm plot` draws what a recording holds)
    let (result, plots) = swarm_supervisor::run_and_plot(&req, &instr, &shutdown, !r.no_plot);
    match plots {
        Some(Ok(p)) if !r.quiet => println!("  plots: {}", p.files.join(", ")),
        Some(Ok(_)) | None => {}
        Some(Err(e)) => eprintln!("swarm: warning: the run's plots could not be drawn: {e:#}"),
    }
    match result {
        Ok((m, dir, prof)) => {
            if !r.quiet {
                print!("{}", swarm_supervisor::summary(&m, &dir));
                if let Some(p) = prof {
                    print!("{}", swarm_profile::report::table(&p));
                }
            }
            swarm_supervisor::EXIT_OK
        }
        Err(e) => report(&e),
    }
}

/// `swarm sweep`: a sweep, or the merge of its shards.
fn sweep_command(a: SweepArgs) -> i32 {
    let report = |r: Result<swarm_sweep::SweepOutcome, swarm_sweep::SweepError>, quiet: bool| match r {
        Ok(o) => {
            if !quiet {
                print!("{}", o.summary_md);
            }
            print!("{}", o.report());
            if o.failed > 0 {
                eprintln!(
                    "swarm: run failed: {} of {} runs failed (see error.txt in their run directories)",
                    o.failed, o.total
                );
                swarm_supervisor::EXIT_RUNTIME
            } else {
                swarm_supervisor::EXIT_OK
            }
        }
        Err(e) => {
            eprintln!("swarm: {}: {e}", e.kind());
            e.exit_code()
        }
    };
    match (a.merge, a.sweep) {
        (Some(SweepCommand::Merge { dirs, out, quiet }), _) => {
            report(swarm_sweep::merge(&swarm_sweep::MergeRequest { dirs, out }), quiet)
        }
        (None, Some(sweep)) => {
            let shutdown = shutdown_flag();
            let req = swarm_sweep::SweepRequest {
                sweep,
                out: a.out,
                jobs: a.jobs.map(|j| j as usize),
                quiet: a.quiet,
                shard: a.shard,
            };
            report(swarm_sweep::run(&req, &shutdown), a.quiet)
        }
        (None, None) => {
            eprintln!("swarm: invalid input: swarm sweep needs a sweep file (or `merge DIR…`)");
            swarm_supervisor::EXIT_INVALID
        }
    }
}

#[cfg(feature = "hosts")]
fn agent(args: AgentCli) -> i32 {
    if let Err(e) = swarm_hosts::net::agent::check_args(&args) {
        eprintln!("swarm agent: invalid input: {e}");
        return swarm_supervisor::EXIT_INVALID;
    }
    let shutdown = shutdown_flag();
    let spawn = |args: &[String], name: &str| {
        let exe = swarm_supervisor::procs::swarm_exe().map_err(swarm_hosts::cluster::HostError::new)?;
        swarm_supervisor::procs::spawn_child(&exe, args, name).map_err(swarm_hosts::cluster::HostError::new)
    };
    match swarm_hosts::net::agent::agent_main(&args, &shutdown, &spawn) {
        Ok(()) => swarm_supervisor::EXIT_OK,
        Err(e) => {
            eprintln!("swarm agent: {e}");
            swarm_supervisor::EXIT_RUNTIME
        }
    }
}

#[cfg(not(feature = "hosts"))]
fn agent(_: AgentCli) -> i32 {
    eprintln!("swarm agent: invalid input: this swarm was built without the multi-host feature: cargo build --release --features hosts");
    swarm_supervisor::EXIT_INVALID
}

/// SIGINT/SIGTERM set the returned flag (the run stops cleanly and keeps its results).
fn shutdown_flag() -> Arc<AtomicBool> {
    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&shutdown)) {
            eprintln!("swarm: cannot install signal handler: {e}");
            std::process::exit(swarm_supervisor::EXIT_RUNTIME);
        }
    }
    shutdown
}

fn report(e: &SwarmError) -> i32 {
    let kind = match e {
        SwarmError::Invalid(_) => "invalid input",
        SwarmError::Runtime(_) => "run failed",
        SwarmError::Interrupted(_) => "stopped",
    };
    eprintln!("swarm: {kind}: {e:#}");
    e.exit_code()
}
