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
    /// Rewrite live-world.json in the run directory every 0.5 s (`swarm top`).
    #[arg(long)]
    live: bool,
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
            println!("fault {} {id}", a.name());
        }
        let _ = std::io::stdout().flush();
    }
    fn tick(&mut self, world: &swarm_world::World) {
        let t = world.t_s();
        if t - self.last >= 0.5 {
            self.last = t;
            println!("progress {t:.2}");
            let _ = std::io::stdout().flush();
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
        std::thread::sleep(Duration::from_millis(200));
        swarm_ipc::cleanup::remove_prefix(&args.prefix);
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
    println!("ready");
    std::io::stdout().flush()?;
    let opts = WorldOptions {
        pacing,
        startup_timeout: Duration::from_secs_f64(args.startup_timeout_s),
        ..WorldOptions::default()
    };
    ports.wait_for_vehicles(opts.startup_timeout, &shutdown)?;
    println!("running");
    std::io::stdout().flush()?;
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
            println!("done");
            std::io::stdout().flush()?;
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
