//! `swarm-vehicle NAME`: one vehicle's process (`uav-0`, `ugv-3`, …), normally started by
//! `swarm run`. It runs the vehicle's onboard controller loop against the world.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;
use swarm_ipc::vehicle_loop::{self, VehicleOptions};
use swarm_model::VehicleId;
use swarm_world::vehicle::Vehicle;

#[derive(Parser)]
#[command(
    name = "swarm-vehicle",
    about = "One vehicle process of a swarm run (started by `swarm run`)"
)]
struct Args {
    /// The vehicle: uav-0, ugv-0, ugv-1, …
    name: String,
    /// The run's iceoryx2 prefix.
    #[arg(long, default_value = "swarm_manual_")]
    prefix: String,
    /// The scenario (default: the embedded kinematic-5).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// lockstep or realtime.
    #[arg(long, default_value = "lockstep")]
    mode: String,
    /// The world's pid: exit when it is gone.
    #[arg(long)]
    world_pid: Option<i32>,
    /// Seconds to look for the world's services before giving up.
    #[arg(long, default_value_t = 3.0)]
    connect_timeout_s: f64,
    /// A restart: say hello to the world, and build the controller from the body's
    /// current state on the first input.
    #[arg(long)]
    rejoin: bool,
    /// Where profile, trace and live files go (default: the current directory).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Measure this process; write profile-<name>-<pid>.json at exit.
    #[arg(long)]
    profile: bool,
    /// Record a timeline; write trace-<name>-<pid>.json at exit.
    #[arg(long)]
    trace: bool,
    /// Lockstep: µs to poll for the next sample before blocking on its event (the
    /// supervisor gives 50 when every process of the run has a core of its own).
    #[arg(long, default_value_t = 0)]
    spin_us: u64,
    /// Rewrite live-<name>.json every 0.5 s (`swarm top`).
    #[arg(long)]
    live: bool,
}

fn main() {
    let args = Args::parse();
    swarm_ipc::set_process_name(&args.name);
    let mut probe = swarm_profile::Probe::new(swarm_profile::ProbeConfig {
        name: args.name.clone(),
        role: "vehicle".into(),
        mode: args.mode.clone(),
        dir: args.run_dir.clone().unwrap_or_else(|| PathBuf::from(".")),
        profile: args.profile,
        trace: args.trace,
        live: args.live,
    });
    let r = run(&args, &mut probe);
    if let Err(e) = probe.finish() {
        eprintln!("{}: writing the profile: {e}", args.name);
    }
    if let Err(e) = r {
        eprintln!("{}: {e:#}", args.name);
        std::process::exit(1);
    }
}

fn run(args: &Args, probe: &mut swarm_profile::Probe) -> anyhow::Result<()> {
    let id = VehicleId::parse(&args.name)
        .with_context(|| format!("`{}` is not a vehicle name (uav-0, ugv-0, ugv-1, …)", args.name))?;
    let shutdown = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&shutdown)).context("signal handler")?;
    // SIGINT from a terminal reaches the whole process group: the supervisor decides.
    // SAFETY: ignoring a signal has no preconditions.
    unsafe {
        signal_hook::low_level::register(signal_hook::consts::SIGINT, || {}).context("SIGINT")?;
    }
    let s = match &args.scenario {
        Some(p) => swarm_scenario::load(p)?,
        None => swarm_scenario::default_scenario(),
    };
    if let VehicleId::Ugv(k) = id {
        anyhow::ensure!(
            (k as usize) < s.ugvs.len(),
            "the scenario has only {} UGVs",
            s.ugvs.len()
        );
    }
    // SWARM_TRIVIAL_CONTROLLER=1 (inherited from the supervisor; used by `swarm-bench`):
    // answer every input with a zero command and no radio messages, so a run measures the
    // IPC and the world alone.
    let trivial = std::env::var("SWARM_TRIVIAL_CONTROLLER").is_ok_and(|v| v == "1");
    let vehicle = if trivial {
        Some(Vehicle::Trivial)
    } else if args.rejoin {
        None // built from the first input: the body's current state
    } else {
        Some(Vehicle::build(&s, id).context("building the onboard controller")?)
    };
    let opts = VehicleOptions {
        realtime: args.mode == "realtime",
        connect_timeout: Duration::from_secs_f64(args.connect_timeout_s),
        world_pid: args.world_pid,
        rejoin: args.rejoin,
        spin: Duration::from_micros(args.spin_us),
    };
    vehicle_loop::run_profiled(&s, &args.prefix, id, vehicle, &opts, &shutdown, probe)?;
    Ok(())
}
