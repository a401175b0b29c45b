//! The vehicle runtime: a vehicle process from its command line to its exit status, for
//! the built-in controllers ([`vehicle_main`]) and a user's ([`controller_main`]): the
//! signals, the scenario, the scheduling policy of a lockstep vehicle, then the loop of
//! `swarm_ipc::vehicle_loop` under the profile's probe.

use crate::args::VehicleArgs;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;
use swarm_controller::{BoxedController, BuildContext, BuildError, Builtin, ControllerFactory, Mode, Vehicle};
use swarm_ipc::vehicle_loop::{self, VehicleOptions};
use swarm_model::VehicleId;

/// Why a vehicle process stopped before the world stopped it.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("signal handler: {0}")]
    Signal(#[source] std::io::Error),
    #[error(transparent)]
    Scenario(#[from] swarm_scenario::ScenarioError),
    #[error("the scenario has only {0} UGVs")]
    NoSuchUgv(usize),
    #[error("SWARM_VEHICLE_TOKEN: {0}")]
    Token(#[source] swarm_wire::TokenError),
    #[error("building or running the onboard controller: {0}")]
    Run(#[source] swarm_ipc::IpcError),
}

/// Runs one vehicle process with the built-in controllers; returns its exit status.
pub fn vehicle_main(args: &VehicleArgs) -> i32 {
    // SWARM_TRIVIAL_CONTROLLER=1 (inherited from the supervisor; used by `swarm-bench`):
    // answer every input with a zero command and no radio messages, so a run measures the
    // IPC and the world alone.
    if std::env::var("SWARM_TRIVIAL_CONTROLLER").is_ok_and(|v| v == "1") {
        let mut trivial =
            |_: &BuildContext<'_>| -> Result<BoxedController, BuildError> { Ok(Box::new(Vehicle::Trivial)) };
        return vehicle_main_with(args, &mut trivial);
    }
    vehicle_main_with(args, &mut Builtin)
}

/// The `main` of a user's vehicle executable (docs/USAGE.md, "Your own controller"):
/// parses the command line the supervisor starts a vehicle with (`<exe> vehicle NAME …`,
/// as for `swarm vehicle`, with the run's prefix in `SWARM_PREFIX`) and runs the vehicle with the controllers
/// `factory` builds, under the same protocol, deadlines, faults, restarts and profiling
/// as a built-in one. Returns the exit status ([`crate::EXIT_OK`], [`crate::EXIT_FAILED`],
/// [`crate::EXIT_INVALID`]).
///
/// ```no_run
/// use swarm_vehicle::{controller_main, BoxedController, BuildContext, BuildError, Vehicle};
///
/// fn main() {
///     std::process::exit(controller_main(|ctx: &BuildContext<'_>| -> Result<BoxedController, BuildError> {
///         // the thesis's agent, as a stand-in for one's own
///         Ok(Box::new(Vehicle::build(ctx.scenario, ctx.id)?))
///     }))
/// }
/// ```
pub fn controller_main<F: ControllerFactory>(mut factory: F) -> i32 {
    #[derive(clap::Parser)]
    #[command(about = "A swarm vehicle process (started by `swarm run`)")]
    enum Cli {
        /// One vehicle process of a run.
        Vehicle(VehicleArgs),
    }
    let cli = match <Cli as clap::Parser>::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                crate::EXIT_INVALID
            } else {
                crate::EXIT_OK
            };
        }
    };
    let Cli::Vehicle(args) = cli;
    vehicle_main_with(&args, &mut factory)
}

/// Runs one vehicle process whose controller `factory` builds; returns its exit status.
pub fn vehicle_main_with(args: &VehicleArgs, factory: &mut dyn ControllerFactory) -> i32 {
    let name = args.name.name();
    swarm_ipc::set_process_name(&name);
    let mut probe = swarm_profile::Probe::new(swarm_profile::ProbeConfig {
        name: name.clone(),
        role: "vehicle".into(),
        mode: args.mode.to_string(),
        dir: args.run_dir.clone().unwrap_or_else(|| PathBuf::from(".")),
        profile: args.profile,
        trace: args.trace,
        live: args.live,
    });
    let r = run_vehicle(args, factory, &mut probe);
    if let Err(e) = probe.finish() {
        eprintln!("{name}: writing the profile: {e}");
    }
    match r {
        Ok(()) => crate::EXIT_OK,
        Err(e) => {
            eprintln!("{name}: {e}");
            crate::EXIT_FAILED
        }
    }
}

fn run_vehicle(
    args: &VehicleArgs,
    factory: &mut dyn ControllerFactory,
    probe: &mut swarm_profile::Probe,
) -> Result<(), VehicleError> {
    let id = args.name;
    let shutdown = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&shutdown)).map_err(VehicleError::Signal)?;
    // SIGINT from a terminal reaches the whole process group: the supervisor decides.
    // SAFETY: the handler does nothing, which is async-signal-safe.
    unsafe {
        signal_hook::low_level::register(signal_hook::consts::SIGINT, || {}).map_err(VehicleError::Signal)?;
    }
    let s = match &args.scenario {
        Some(p) => swarm_scenario::compact::load_any(p)?,
        None => swarm_scenario::default_scenario(),
    };
    if let VehicleId::Ugv(k) = id {
        if k as usize >= s.ugvs.len() {
            return Err(VehicleError::NoSuchUgv(s.ugvs.len()));
        }
    }
    if args.mode == Mode::Lockstep {
        lockstep_scheduling(id);
    }
    let opts = VehicleOptions {
        token: own_token()?,
        mode: args.mode,
        connect_timeout: Duration::from_secs_f64(args.connect_timeout_s),
        world_pid: args.world_pid,
        rejoin: args.rejoin,
        spin: Duration::from_micros(args.spin_us),
    };
    vehicle_loop::run_profiled(&s, &args.prefix, id, factory, &opts, &shutdown, probe).map_err(VehicleError::Run)?;
    Ok(())
}

/// This process's identity token ([`swarm_wire::TOKEN_ENV`], from the supervisor), which
/// its hello carries; zero when there is none (a vehicle started by hand).
fn own_token() -> Result<swarm_wire::Token, VehicleError> {
    match std::env::var(swarm_wire::TOKEN_ENV) {
        Ok(v) => swarm_wire::parse_token(&v).map_err(VehicleError::Token),
        Err(std::env::VarError::NotPresent) => Ok([0; 2]),
        Err(std::env::VarError::NotUnicode(v)) => Err(VehicleError::Token(swarm_wire::TokenError::Malformed(
            v.to_string_lossy().into_owned(),
        ))),
    }
}

/// A lockstep vehicle process runs under `SCHED_BATCH` ([`swarm_ipc::barrier::batch_scheduling`]):
/// a refusal is said on stderr and changes nothing else.
fn lockstep_scheduling(id: VehicleId) {
    if let Err(e) = swarm_ipc::barrier::batch_scheduling() {
        // (a sandbox may forbid it: the run is the same, only slower)
        eprintln!("{}: SCHED_BATCH refused ({e}); staying on SCHED_OTHER", id.name());
    }
}
