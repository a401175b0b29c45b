//! `swarm`: spawn a UAV-guided UGV swarm from a scenario, one OS process per vehicle,
//! and write its results. The logic lives in the `swarm-supervisor` crate.

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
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

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    /// The world is the clock; every vehicle answers each control period (reproducible).
    Lockstep,
    /// The world steps on the wall clock; each vehicle runs its own loop.
    Realtime,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario (the embedded kinematic-5 when none is given).
    Run {
        /// Scenario file (TOML); see configs/.
        scenario: Option<PathBuf>,
        /// Timing mode.
        #[arg(long, value_enum, default_value = "lockstep")]
        mode: ModeArg,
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
    },
    /// Run a grid of scenario parameters × seeds, several runs at a time (see
    /// configs/sweeps/); finished runs in --out are not run again.
    Sweep {
        /// Sweep file (TOML); see configs/sweeps/.
        sweep: PathBuf,
        /// Output directory (default: runs/sweeps/<name>/); rerun on the same one to resume.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs at a time (default: the number of cores).
        #[arg(long, short, value_parser = clap::value_parser!(u32).range(1..))]
        jobs: Option<u32>,
        /// No progress bar or summary table.
        #[arg(long, short)]
        quiet: bool,
    },
}

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Run {
            scenario,
            mode,
            seed,
            out,
            in_process,
            quiet,
        } => {
            let shutdown = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&shutdown)) {
                    eprintln!("swarm: cannot install signal handler: {e}");
                    std::process::exit(swarm_supervisor::EXIT_RUNTIME);
                }
            }
            let req = RunRequest {
                scenario,
                mode: match mode {
                    ModeArg::Lockstep => Mode::Lockstep,
                    ModeArg::Realtime => Mode::Realtime,
                },
                seed,
                out,
                in_process,
                quiet,
            };
            match swarm_supervisor::run(&req, &shutdown) {
                Ok((m, dir)) => {
                    if !quiet {
                        print!("{}", swarm_supervisor::summary(&m, &dir));
                    }
                    swarm_supervisor::EXIT_OK
                }
                Err(e) => report(&e),
            }
        }
        Command::Sweep {
            sweep,
            out,
            jobs,
            quiet,
        } => {
            let shutdown = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&shutdown)) {
                    eprintln!("swarm: cannot install signal handler: {e}");
                    std::process::exit(swarm_supervisor::EXIT_RUNTIME);
                }
            }
            let req = swarm_supervisor::sweep::SweepRequest {
                sweep,
                out,
                jobs: jobs.map(|j| j as usize),
                quiet,
            };
            match swarm_supervisor::sweep::run(&req, &shutdown) {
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
            }
        }
    };
    std::process::exit(code);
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
