//! The two child processes of a run, world and vehicle, as hidden subcommands of the one
//! `swarm` executable (`swarm world …`, `swarm vehicle NAME …`). The supervisor starts its
//! children by re-executing itself ([`std::env::current_exe`]), so `cargo run`, `cargo
//! install --path .` and a copied binary all carry world and vehicle with them.
//!
//! A child's arguments are a struct ([`WorldArgs`], [`VehicleArgs`]) that builds its own
//! command line ([`WorldArgs::to_args`]) and parses it (clap): the supervisor and the child
//! share one definition of every flag, checked by a round-trip test. The world's standard
//! output speaks a typed line protocol to the supervisor ([`WorldLine`]).

use crate::Mode;
use anyhow::Context;
use std::fmt;
use std::io::Write;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;
use swarm_ipc_world::{WorldOptions, WorldPorts};
use swarm_model::VehicleId;
use swarm_world::faults::Action;
use swarm_world::output::RunDir;
use swarm_world::stepper::Observer;
use swarm_world::TrajectoryRow;

/// The hidden subcommand that runs the world process.
pub const WORLD_SUBCOMMAND: &str = "world";
use swarm_vehicle::args::{flag, seconds, spin_micros};
pub use swarm_vehicle::args::{VehicleArgs, VEHICLE_SUBCOMMAND};
pub use swarm_vehicle::vehicle_main;

/// `swarm world`: the world process of a run.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct WorldArgs {
    /// The run's iceoryx2 prefix (the supervisor gives it in the environment).
    #[arg(long, env = swarm_vehicle::args::PREFIX_ENV, hide_env_values = true)]
    pub prefix: String,
    /// The run directory (holds the resolved scenario.toml; results are written there).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Seconds the vehicles get to connect.
    #[arg(long, default_value_t = crate::timeouts::VEHICLES_CONNECT.as_secs_f64(), value_parser = seconds)]
    pub startup_timeout_s: f64,
    /// Lockstep: µs to poll for the next sample before blocking on its event.
    #[arg(long, default_value_t = 0, value_parser = spin_micros)]
    pub spin_us: u64,
    /// Measure this process; write profile-world-<pid>.json into the run directory.
    #[arg(long)]
    pub profile: bool,
    /// Record a timeline; write trace-world-<pid>.json into the run directory.
    #[arg(long)]
    pub trace: bool,
    /// Rewrite live-world.json in the run directory every 0.5 s (`swarm top`).
    #[arg(long)]
    pub live: bool,
    /// Write run.mcap into the run directory: `view` or `full` (swarm_record::Detail).
    #[arg(long, value_parser = detail)]
    pub record: Option<swarm_record::Detail>,
    /// Serve the recording to Foxglove on this address (`swarm run --live-view`).
    #[arg(long)]
    pub live_view: Option<std::net::SocketAddr>,
}

impl WorldArgs {
    /// The command line (after the executable) that starts this world process.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec![
            WORLD_SUBCOMMAND.to_string(),
            "--prefix".into(),
            self.prefix.clone(),
            "--run-dir".into(),
            self.run_dir.display().to_string(),
            "--mode".into(),
            self.mode.to_string(),
            "--startup-timeout-s".into(),
            self.startup_timeout_s.to_string(),
            "--spin-us".into(),
            self.spin_us.to_string(),
        ];
        flag(&mut v, self.profile, "--profile");
        flag(&mut v, self.trace, "--trace");
        flag(&mut v, self.live, "--live");
        if let Some(d) = self.record {
            v.push("--record".into());
            v.push(d.name().into());
        }
        if let Some(a) = self.live_view {
            v.push("--live-view".into());
            v.push(a.to_string());
        }
        v
    }
}

fn detail(v: &str) -> Result<swarm_record::Detail, String> {
    swarm_record::Detail::parse(v).ok_or_else(|| format!("`{v}`: expected view or full"))
}

/// One line of the world's standard output to the supervisor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WorldLine {
    /// The services that every vehicle shares exist (the barrier, the radio frame, the
    /// output); the world goes on creating each vehicle's input in vehicle order, so
    /// local vehicles may start (a vehicle looks for its input until it exists).
    Shared,
    /// The world has created all of the run's services.
    Ready,
    /// Every vehicle is connected; t = 0.
    Running,
    /// Sim time reached (s).
    Progress(f64),
    /// A process fault the supervisor carries out now.
    Fault(Action, VehicleId),
    /// The run is over and metrics.json is written.
    Done,
}

impl fmt::Display for WorldLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WorldLine::Shared => write!(f, "shared"),
            WorldLine::Ready => write!(f, "ready"),
            WorldLine::Running => write!(f, "running"),
            WorldLine::Progress(t) => write!(f, "progress {t}"),
            WorldLine::Fault(a, id) => write!(f, "fault {} {id}", a.name()),
            WorldLine::Done => write!(f, "done"),
        }
    }
}

/// A line of the world's protocol that is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not a line of the world's protocol: `{0}`")]
pub struct BadLine(pub String);

impl FromStr for WorldLine {
    type Err = BadLine;
    fn from_str(line: &str) -> Result<Self, BadLine> {
        let bad = || BadLine(line.to_string());
        let mut it = line.split_whitespace();
        let l = match (it.next(), it.next(), it.next()) {
            (Some("shared"), None, None) => WorldLine::Shared,
            (Some("ready"), None, None) => WorldLine::Ready,
            (Some("running"), None, None) => WorldLine::Running,
            (Some("done"), None, None) => WorldLine::Done,
            (Some("progress"), Some(t), None) => {
                let t: f64 = t.parse().map_err(|_| bad())?;
                if !t.is_finite() {
                    return Err(bad());
                }
                WorldLine::Progress(t)
            }
            (Some("fault"), Some(a), Some(id)) => {
                let a = Action::parse(a).ok_or_else(bad)?;
                let id = VehicleId::parse(id).ok_or_else(bad)?;
                WorldLine::Fault(a, id)
            }
            _ => return Err(bad()),
        };
        if it.next().is_some() {
            return Err(bad());
        }
        Ok(l)
    }
}

/// Writes one protocol line (stdout, a pipe to the supervisor). A supervisor that is gone
/// (SIGKILLed) is no error here: println! would panic on the broken pipe before the world
/// noticed its SIGTERM, and a panicking world left the run's files behind (found by
/// `sigkill_of_the_supervisor_takes_every_child_with_it`).
fn say(line: WorldLine) {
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
    fn actions(&mut self, actions: &[(VehicleId, Action)]) {
        for (id, a) in actions {
            say(WorldLine::Fault(*a, *id));
        }
    }
    fn tick(&mut self, world: &swarm_world::World) {
        let t = world.t_s();
        if t - self.last >= 0.5 {
            self.last = t;
            say(WorldLine::Progress(t));
        }
    }
}

/// Runs the world process; returns its exit status.
pub fn world_main(args: &WorldArgs) -> i32 {
    swarm_ipc::set_process_name("world");
    let mut probe = swarm_profile::Probe::new(swarm_profile::ProbeConfig {
        name: "world".into(),
        role: "world".into(),
        mode: args.mode.to_string(),
        dir: args.run_dir.clone(),
        profile: args.profile,
        trace: args.trace,
        live: args.live,
    });
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    let code = match run_world(args, &mut probe) {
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
        swarm_ipc::cleanup::remove_prefix_settled(&args.prefix);
        crate::cgroup::remove_run(&args.prefix);
    }
    code
}

/// The line by which the supervisor tells the world that a vehicle's process died with no
/// fault scheduled: `died <vehicle> <exit status>` on the world's standard input.
pub fn death_line(id: VehicleId, why: &str) -> String {
    format!("died {} {}\n", id.name(), why.replace('\n', " "))
}

/// The line by which the supervisor tells the world what it did to a vehicle's process
/// (started, signalled, restarted, exited), for the recording's log only: `note <vehicle>
/// <text>` on the world's standard input. It never changes the run.
pub fn note_line(id: VehicleId, text: &str) -> String {
    format!("note {} {}\n", id.name(), text.replace('\n', " "))
}

/// The supervisor's notes ([`note_line`]) as the world's reader thread passes them on.
type Notes = std::sync::mpsc::Receiver<(VehicleId, String)>;

/// Reads the supervisor's death reports ([`death_line`]) and notes ([`note_line`]) from
/// standard input on a thread of their own; lines that are neither, or name no vehicle of
/// the scenario, are said on stderr and dropped.
fn death_reports(n_ugvs: usize) -> (swarm_ipc_world::DeathReports, Notes) {
    use std::io::BufRead;
    let (tx, rx) = std::sync::mpsc::channel();
    let (notes_tx, notes_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        for line in stdin.lock().lines() {
            let Ok(line) = line else { return };
            let mut words = line.splitn(3, ' ');
            match (words.next(), words.next().and_then(VehicleId::parse), words.next()) {
                (Some("died"), Some(id), why) if id.index() as usize <= n_ugvs => {
                    if tx.send((id, why.unwrap_or("").to_string())).is_err() {
                        return;
                    }
                }
                (Some("note"), Some(id), Some(text)) if id.index() as usize <= n_ugvs => {
                    // (nobody listens when the run records nothing)
                    let _ = notes_tx.send((id, text.to_string()));
                }
                _ => eprintln!("world: ignored a line from the supervisor: {line:?}"),
            }
        }
    });
    (std::sync::Arc::new(std::sync::Mutex::new(rx)), notes_rx)
}

fn run_world(args: &WorldArgs, probe: &mut swarm_profile::Probe) -> anyhow::Result<()> {
    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&shutdown)).context("signal handler")?;
    }
    let s = swarm_scenario::compact::load_compact(&args.run_dir.join(crate::procs::COMPACT_SCENARIO))
        .context("scenario")?;
    let (deaths, notes) = death_reports(s.ugvs.len());
    // the vehicles start while the inputs are created (256 of them took 0.1 s, the other
    // core idle): each looks for its own until it exists
    let mut ports = WorldPorts::create_then(&args.prefix, s.ugvs.len() + 1, || say(WorldLine::Shared))
        .context("creating the run's services")?;
    // every hello must carry its vehicle's token (from the supervisor, which gave each
    // vehicle's process its own); a world started by hand believes every hello
    match std::env::var(swarm_wire::TOKENS_ENV) {
        Ok(list) => {
            let tokens = swarm_wire::parse_tokens(&list, s.ugvs.len() + 1).context(swarm_wire::TOKENS_ENV)?;
            ports.check_identity(tokens).context("identity tokens")?;
        }
        Err(_) => eprintln!(
            "world: no {} in the environment: every vehicle's hello is believed",
            swarm_wire::TOKENS_ENV
        ),
    }
    say(WorldLine::Ready);
    let opts = WorldOptions {
        mode: args.mode,
        startup_timeout: Duration::from_secs_f64(args.startup_timeout_s),
        spin: Duration::from_micros(args.spin_us),
        deaths: Some(deaths),
        ..WorldOptions::default()
    };
    ports.wait_for_vehicles(opts.startup_timeout, &shutdown)?;
    say(WorldLine::Running);
    let mut dir = RunDir::open_existing(&args.run_dir).context("run directory")?;
    let mut recorder = match args.record {
        Some(d) => {
            let addr = args.live_view.map(|a| a.to_string());
            let (r, live) =
                swarm_record::Recorder::create_with_live_view(&args.run_dir, &s, args.mode.name(), d, addr.as_deref())
                    .context("starting run.mcap")?;
            if let Some(a) = live {
                // (stderr: stdout is the protocol pipe to the supervisor)
                eprintln!("swarm: live view on ws://{a} (Foxglove: Open connection → Foxglove WebSocket)");
            }
            let mut r = r;
            r.set_notes(notes);
            Some(r)
        }
        None => None,
    };
    let result = {
        let mut rep = Reporter {
            dir: &mut dir,
            last: 0.0,
        };
        match recorder.as_mut() {
            Some(r) => {
                let mut both = swarm_world::stepper::Tee(&mut rep, r);
                swarm_ipc_world::run(&s, &mut ports, &opts, &shutdown, &mut both, probe)
            }
            None => swarm_ipc_world::run(&s, &mut ports, &opts, &shutdown, &mut rep, probe),
        }
    };
    // the recording is finished whatever the result: a failed run's is what it did
    let recorded = recorder.map(swarm_record::Recorder::finish);
    match result {
        Ok(m) => {
            if let Some(r) = recorded {
                r.context("writing run.mcap")?;
            }
            dir.write_metrics(&m).context("writing metrics.json")?;
            say(WorldLine::Done);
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    enum Cli {
        World(WorldArgs),
        Vehicle(VehicleArgs),
    }

    fn parse(args: &[String]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("swarm".to_string()).chain(args.iter().cloned()))
    }

    #[test]
    fn world_arguments_round_trip() {
        let a = WorldArgs {
            prefix: "swarm_1_2_".into(),
            run_dir: PathBuf::from("/tmp/a run"),
            mode: Mode::Realtime,
            startup_timeout_s: 12.5,
            spin_us: 50,
            profile: true,
            trace: false,
            live: true,
            record: Some(swarm_record::Detail::Full),
            live_view: Some("127.0.0.1:8765".parse().unwrap()),
        };
        match parse(&a.to_args()).unwrap() {
            Cli::World(b) => assert_eq!(a, b),
            Cli::Vehicle(_) => panic!("parsed as a vehicle"),
        }
    }

    #[test]
    fn vehicle_arguments_round_trip() {
        for (rejoin, scenario, run_dir) in [(false, None, None), (true, Some("/x/s.toml"), Some("/x"))] {
            let a = VehicleArgs {
                name: VehicleId::Ugv(3),
                prefix: "swarm_1_2_".into(),
                scenario: scenario.map(PathBuf::from),
                mode: Mode::Lockstep,
                world_pid: Some(42),
                connect_timeout_s: 10.0,
                rejoin,
                run_dir: run_dir.map(PathBuf::from),
                spin_us: 0,
                profile: false,
                trace: true,
                live: false,
            };
            match parse(&a.to_args()).unwrap() {
                Cli::Vehicle(b) => assert_eq!(a, b),
                Cli::World(_) => panic!("parsed as the world"),
            }
        }
    }

    #[test]
    fn a_child_refuses_an_unknown_mode_and_bad_numbers() {
        // (the old vehicle binary treated any unknown mode as lockstep)
        let base = ["vehicle", "ugv-0", "--prefix", "p_"];
        for extra in [
            &["--mode", "fast"][..],
            &["--connect-timeout-s", "nan"],
            &["--connect-timeout-s", "-1"],
            &["--spin-us", "2000000"],
        ] {
            let args: Vec<String> = base.iter().chain(extra).map(|s| s.to_string()).collect();
            assert!(parse(&args).is_err(), "{args:?} was accepted");
        }
        let args: Vec<String> = ["vehicle", "car-1", "--prefix", "p_"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let e = parse(&args).err().expect("a bad name is refused").to_string();
        assert!(e.contains("car-1"), "{e}");
    }

    #[test]
    fn protocol_lines_round_trip() {
        for l in [
            WorldLine::Shared,
            WorldLine::Ready,
            WorldLine::Running,
            WorldLine::Done,
            WorldLine::Progress(12.5),
            WorldLine::Progress(0.1 + 0.2),
            WorldLine::Fault(Action::Kill, VehicleId::Ugv(2)),
            WorldLine::Fault(Action::Restart, VehicleId::Uav),
        ] {
            assert_eq!(l.to_string().parse::<WorldLine>(), Ok(l), "{l}");
        }
        for bad in [
            "",
            "readyy",
            "progress",
            "progress nan",
            "progress 1 2",
            "fault kill",
            "fault fly ugv-1",
            "done now",
        ] {
            assert!(bad.parse::<WorldLine>().is_err(), "`{bad}` was accepted");
        }
    }
}
