//! `swarm-world`: the world process of a run (started by `swarm run`). It owns the run's
//! iceoryx2 services, integrates every body and is the radio medium. Its standard output
//! speaks a line protocol to the supervisor: `ready`, `running`, `progress <t_s>`, `done`.

use anyhow::Context;
use clap::Parser;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;
use swarm_ipc::world_loop::{self, Pacing, WorldOptions, WorldPorts};
use swarm_world::output::RunDir;
use swarm_world::runner::Observer;
use swarm_world::world::TrajectoryRow;

#[derive(Parser)]
#[command(
    name = "swarm-world",
    about = "The world process of a swarm run (started by `swarm run`)"
)]
struct Args {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The run directory (holds the resolved scenario.toml; results are written there).
    #[arg(long)]
    run_dir: PathBuf,
    /// lockstep or realtime.
    #[arg(long, default_value = "lockstep")]
    mode: String,
    /// Seconds the vehicles get to connect.
    #[arg(long, default_value_t = 20.0)]
    startup_timeout_s: f64,
    /// Measure this process; write profile-world-<pid>.json into the run directory at exit.
    #[arg(long)]
    profile: bool,
    /// Record a timeline; write trace-world-<pid>.json into the run directory at exit.
    #[arg(long)]
    trace: bool,
    /// Lockstep: µs to poll for the next sample before blocking on its event (the
    /// supervisor gives 50 when every process of the run has a core of its own).
    #[arg(long, default_value_t = 0)]
    spin_us: u64,
    /// Rewrite live-world.json in the run directory every 0.5 s (`swarm top`).
    #[arg(long)]
    live: bool,
}

/// One line of the protocol to the supervisor (stdout, a pipe). A supervisor that is gone
/// (SIGKILLed) is no error here: println! would panic on the broken pipe before the world
/// noticed its SIGTERM, and a panicking world left the run's files behind (found by
/// `sigkill_of_the_supervisor_takes_every_child_with_it`).
fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

struct Reporter<'a> {
    dir: &'a mut RunDir,
    last: f64,
}

impl Observer for Reporter<'_> {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        self.dir.rows(rows)
    }
    fn actions(&mut self, actions: &[(swarm_model::VehicleId, swarm_world::faults::Action)]) {
        for (id, a) in actions {
            say(&format!("fault {} {id}", a.name()));
        }
    }
    fn tick(&mut self, world: &swarm_world::World) {
        let t = world.t_s();
        if t - self.last >= 0.5 {
            self.last = t;
            say(&format!("progress {t:.2}"));
        }
    }
}

fn main() {
    let args = Args::parse();
    swarm_ipc::set_process_name("world");
    let mut probe = swarm_profile::Probe::new(swarm_profile::ProbeConfig {
        name: "world".into(),
        role: "world".into(),
        mode: args.mode.clone(),
        dir: args.run_dir.clone(),
        profile: args.profile,
        trace: args.trace,
        live: args.live,
    });
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    let code = match run(&args, &mut probe) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("world: {e:#}");
            1
        }
    };
    if let Err(e) = probe.finish() {
        eprintln!("world: writing the profile: {e}");
    }
    // The supervisor normally cleans up. If it died (SIGKILL), the world is the last of
    // the run: its vehicles died with the supervisor, so remove what they left.
    // SAFETY: as above.
    if unsafe { libc::getppid() } != parent {
        // Again after a while: under load a file of the prefix (iceoryx2's global_mgmt
        // counter) was seen to reappear after the first pass, about one full test run in
        // ten (`sigkill_of_the_supervisor_takes_every_child_with_it`).
        for wait_ms in [200, 300, 700] {
            std::thread::sleep(Duration::from_millis(wait_ms));
            swarm_ipc::cleanup::remove_prefix(&args.prefix);
        }
    }
    std::process::exit(code);
}

fn run(args: &Args, probe: &mut swarm_profile::Probe) -> anyhow::Result<()> {
    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&shutdown)).context("signal handler")?;
    }
    let s = swarm_scenario::load(&args.run_dir.join("scenario.toml")).context("scenario")?;
    let pacing = match args.mode.as_str() {
        "lockstep" => Pacing::Lockstep,
        "realtime" => Pacing::Realtime,
        m => anyhow::bail!("unknown mode `{m}`"),
    };
    let mut ports = WorldPorts::create(&args.prefix, s.ugvs.len() + 1).context("creating the run's services")?;
    say("ready");
    let opts = WorldOptions {
        pacing,
        startup_timeout: Duration::from_secs_f64(args.startup_timeout_s),
        spin: Duration::from_micros(args.spin_us),
        ..WorldOptions::default()
    };
    ports.wait_for_vehicles(opts.startup_timeout, &shutdown)?;
    say("running");
    let mut dir = RunDir::open_existing(&args.run_dir).context("run directory")?;
    let result = {
        let mut rep = Reporter {
            dir: &mut dir,
            last: 0.0,
        };
        world_loop::run_profiled(&s, &mut ports, &opts, &shutdown, &mut rep, probe)
    };
    match result {
        Ok(m) => {
            dir.write_metrics(&m).context("writing metrics.json")?;
            say("done");
            ports.stop_all();
            Ok(())
        }
        Err(e) => {
            ports.stop_all();
            dir.flush()?;
            Err(e.into())
        }
    }
}
