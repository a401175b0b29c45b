//! `swarm agent`: runs on each host other than the world's (cargo feature `hosts`). It
//! listens on a Zenoh endpoint, answers the supervisors' queries (`swarm/agent/<name>/ctl`:
//! hello, start a run, start or signal a vehicle, end a run), relays each run's samples
//! between the world's host and this host's iceoryx2 services
//! ([`crate::net::relay`]), reports every exit of its processes, and ends a run by
//! itself when the run's supervisor vanishes (its liveliness token goes: it died, or the
//! network is cut), so that nothing of a run outlives it on this host: its vehicles (also
//! `PR_SET_PDEATHSIG` children of the agent), their shared memory and iceoryx2 files.
//!
//! An agent runs only swarm's own vehicle processes (never a scenario's `[controllers]`
//! command), sends only stop, continue, terminate and kill, and only to processes it
//! started for that run. Anyone who reaches its endpoint can start runs: listen on a
//! trusted network (or give Zenoh TLS and authentication in `--zenoh-config`).

use crate::cluster::HostError;
use crate::net::relay::{Relay, RelaySpec};
use crate::net::Session;
use crate::proto::{self, ExitReport, RemoteProcess, Reply, Request, StartRun};
use anyhow::{anyhow, bail, Context};
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_controller::Mode;
use swarm_ipc::timeouts;
use swarm_model::VehicleId;
use swarm_vehicle::args::VehicleArgs;
use zenoh::Wait;

/// `swarm agent`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct AgentArgs {
    /// This host's name, as the hosts file calls it (a-z, 0-9, -).
    #[arg(long)]
    pub name: String,
    /// The Zenoh endpoint to listen on (tcp/ADDRESS:PORT).
    #[arg(long)]
    pub listen: String,
    /// Where each run's scenario goes (one directory per run).
    #[arg(long, default_value = "agent-runs")]
    pub dir: PathBuf,
    /// A supervisor silent this long is gone (Zenoh's lease, seconds).
    #[arg(long, default_value_t = 2.0)]
    pub lease_s: f64,
    /// A Zenoh configuration file (JSON5: TLS, authentication), applied first.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
}

struct VehicleProc {
    id: VehicleId,
    child: Child,
    status: Option<i32>,
}

struct Run {
    id: String,
    prefix: String,
    _lock: swarm_ipc::cleanup::RunLock,
    dir: PathBuf,
    scenario: PathBuf,
    mode: Mode,
    vehicles: Vec<VehicleId>,
    relay: Option<Relay>,
    procs: Vec<VehicleProc>,
    seen: Arc<AtomicBool>,
    gone: Arc<AtomicBool>,
    started: Instant,
    lease: Duration,
    _sub: zenoh::pubsub::Subscriber<()>,
}

/// How the agent starts one of its vehicle processes: the `swarm vehicle …` arguments
/// and the process's name in, the child out. The `swarm` executable gives its own spawn
/// (the process group, `PR_SET_PDEATHSIG` = SIGKILL, the output prefixed by the name).
pub type Spawn = dyn Fn(&[String], &str) -> Result<Child, HostError> + Sync;

/// Runs the agent until SIGINT/SIGTERM.
pub fn agent_main(args: &AgentArgs, shutdown: &AtomicBool, spawn: &Spawn) -> Result<(), HostError> {
    agent(args, shutdown, spawn).map_err(HostError::from)
}

/// Checks the agent's options: exit status 2 with what is wrong.
pub fn check_args(args: &AgentArgs) -> Result<(), String> {
    if !crate::valid_name(&args.name) {
        return Err(format!("--name {:?}: 1 to 32 of a-z, 0-9 and -", args.name));
    }
    crate::check_endpoint(&args.listen).map_err(|e| format!("--listen {e}"))?;
    if !(args.lease_s.is_finite() && (0.2..=60.0).contains(&args.lease_s)) {
        return Err(format!("--lease-s must be in [0.2, 60], got {}", args.lease_s));
    }
    Ok(())
}

fn agent(args: &AgentArgs, shutdown: &AtomicBool, spawn: &Spawn) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.dir).with_context(|| format!("cannot create {}", args.dir.display()))?;
    // what crashed runs left on this host
    swarm_ipc::cleanup::remove_orphaned_runs();
    let lease = Duration::from_secs_f64(args.lease_s);
    let session = crate::net::open_session(Some(&args.listen), &[], lease, args.zenoh_config.as_deref())?;
    let queries = session
        .declare_queryable(proto::ctl_key(&args.name))
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    let _token = session
        .liveliness()
        .declare_token(proto::agent_alive_key(&args.name))
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    println!("swarm agent {}: listening on {}", args.name, args.listen);
    let mut runs: HashMap<String, Run> = HashMap::new();
    while !shutdown.load(Ordering::Relaxed) {
        if let Ok(Some(q)) = queries.recv_timeout(timeouts::RETRY) {
            let body = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
            let reply = match proto::parse::<Request>(&body) {
                Ok(r) => handle(args, &session, &mut runs, r, spawn).unwrap_or_else(|e| Reply::Error {
                    message: format!("{e:#}"),
                }),
                Err(e) => Reply::Error {
                    message: format!("not a request: {e}"),
                },
            };
            let bytes = serde_json::to_vec(&reply).unwrap_or_default();
            if let Err(e) = q.reply(q.key_expr().clone(), bytes).wait() {
                eprintln!("swarm agent: cannot answer a query: {e}");
            }
        }
        let mut ended = Vec::new();
        for run in runs.values_mut() {
            reap(&session, &args.name, run);
            let silent =
                !run.seen.load(Ordering::Relaxed) && run.started.elapsed() > 3 * run.lease + Duration::from_secs(2);
            if run.gone.load(Ordering::Relaxed) || silent {
                eprintln!(
                    "swarm agent {}: the supervisor of run {} is gone; ending the run here",
                    args.name, run.id
                );
                ended.push(run.id.clone());
            }
        }
        for id in ended {
            if let Some(run) = runs.remove(&id) {
                end_run(&session, &args.name, run);
            }
        }
    }
    for (_, run) in runs.drain() {
        end_run(&session, &args.name, run);
    }
    Ok(())
}

fn handle(
    args: &AgentArgs,
    session: &Session,
    runs: &mut HashMap<String, Run>,
    r: Request,
    spawn: &Spawn,
) -> anyhow::Result<Reply> {
    let run_of = |runs: &mut HashMap<String, Run>, run: &str| -> anyhow::Result<()> {
        if runs.contains_key(run) {
            Ok(())
        } else {
            bail!("no run {run:?} on host {}", args.name)
        }
    };
    match r {
        Request::Hello => Ok(Reply::Hello {
            host: args.name.clone(),
            protocol: proto::PROTOCOL,
            version: env!("CARGO_PKG_VERSION").into(),
        }),
        Request::StartRun(start) => {
            if runs.contains_key(&start.run) {
                bail!("run {:?} is already running on host {}", start.run, args.name);
            }
            let run = start_run(args, session, &start)?;
            runs.insert(start.run.clone(), run);
            Ok(Reply::Started)
        }
        Request::Spawn { run, vehicle, rejoin } => {
            run_of(runs, &run)?;
            let r = runs.get_mut(&run).ok_or_else(|| anyhow!("no run"))?;
            let id = own_vehicle(r, &vehicle)?;
            if let Some(relay) = &r.relay {
                relay.expect_hello(id.index());
            }
            let vargs = VehicleArgs {
                name: id,
                prefix: r.prefix.clone(),
                scenario: Some(r.scenario.clone()),
                mode: r.mode,
                // (the agent stands in for the world here: the vehicle exits when it is gone)
                world_pid: Some(std::process::id() as i32),
                connect_timeout_s: timeouts::WORLD_CONNECT_SUPERVISED.as_secs_f64(),
                rejoin,
                run_dir: None,
                spin_us: 0,
                profile: false,
                trace: false,
                live: false,
            }
            .to_args();
            let child = spawn(&vargs, &id.name())?;
            let pid = child.id();
            r.procs.push(VehicleProc {
                id,
                child,
                status: None,
            });
            Ok(Reply::Spawned { pid })
        }
        Request::Signal { run, vehicle, signal } => {
            run_of(runs, &run)?;
            if !proto::allowed_signal(signal) {
                bail!("signal {signal} is not one a supervisor may send (stop, continue, terminate, kill)");
            }
            let r = runs.get_mut(&run).ok_or_else(|| anyhow!("no run"))?;
            let id = own_vehicle(r, &vehicle)?;
            reap_quietly(r);
            if let Some(p) = r.procs.iter().rev().find(|p| p.id == id && p.status.is_none()) {
                // SAFETY: a signal to our own child, not yet reaped (so its pid is not reused).
                unsafe {
                    libc::kill(p.child.id() as i32, signal);
                }
            }
            Ok(Reply::Signalled)
        }
        Request::EndRun { run } => {
            run_of(runs, &run)?;
            let r = runs.remove(&run).ok_or_else(|| anyhow!("no run"))?;
            let (processes, leftovers, input_age_us) = end_run(session, &args.name, r);
            Ok(Reply::Ended {
                processes,
                leftovers,
                input_age_us,
            })
        }
    }
}

fn own_vehicle(r: &Run, vehicle: &str) -> anyhow::Result<VehicleId> {
    VehicleId::parse(vehicle)
        .filter(|id| r.vehicles.contains(id))
        .ok_or_else(|| anyhow!("{vehicle:?} is no vehicle of run {} on this host", r.id))
}

fn start_run(args: &AgentArgs, session: &Session, st: &StartRun) -> anyhow::Result<Run> {
    if !proto::valid_run(&st.run) {
        bail!("{:?} is no run id", st.run);
    }
    if st.host != args.name {
        bail!("this is host {:?}, not {:?}", args.name, st.host);
    }
    if st.little_endian != cfg!(target_endian = "little") || st.wire_sizes != proto::wire_sizes() {
        bail!("the supervisor's wire types differ from this host's (byte order or sizes): run the same swarm on the same kind of machine");
    }
    let mode: Mode = st.mode.parse().map_err(|_| anyhow!("unknown mode {:?}", st.mode))?;
    let s = swarm_scenario::parse(&st.scenario_toml, &format!("the scenario of run {}", st.run))?;
    let n = s.ugvs.len() + 1;
    let mut vehicles = Vec::new();
    for v in &st.vehicles {
        let id = VehicleId::parse(v)
            .filter(|id| (id.index() as usize) < n && !vehicles.contains(id))
            .ok_or_else(|| anyhow!("{v:?} is no vehicle of the scenario, or named twice"))?;
        if let Some(c) = s.controller_for(id) {
            bail!(
                "{v} runs the user controller `{}`; an agent runs swarm's own vehicles only: place it beside the world",
                c.command
            );
        }
        vehicles.push(id);
    }
    if vehicles.is_empty() {
        bail!("no vehicle to run");
    }
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let prefix = swarm_ipc::new_prefix(std::process::id(), RUNS.fetch_add(1, Ordering::Relaxed));
    let lock = swarm_ipc::cleanup::RunLock::acquire(&prefix)?;
    let dir = args.dir.join(&st.run);
    let built = (|| -> anyhow::Result<Run> {
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let scenario = dir.join("scenario.toml");
        swarm_world::output::write_atomic(&scenario, st.scenario_toml.as_bytes())
            .with_context(|| format!("cannot write {}", scenario.display()))?;
        let relay = Relay::start(
            session,
            RelaySpec {
                run: st.run.clone(),
                host: args.name.clone(),
                prefix: prefix.clone(),
                vehicles: vehicles.iter().map(|id| id.index()).collect(),
                n_vehicles: n,
            },
        )?;
        let (seen, gone) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let (s2, g2) = (seen.clone(), gone.clone());
        let sub = session
            .liveliness()
            .declare_subscriber(proto::supervisor_alive_key(&st.run))
            .history(true)
            .callback(move |sample| match sample.kind() {
                zenoh::sample::SampleKind::Put => s2.store(true, Ordering::Relaxed),
                zenoh::sample::SampleKind::Delete => g2.store(true, Ordering::Relaxed),
            })
            .wait()
            .map_err(|e| anyhow!("zenoh: {e}"))?;
        eprintln!(
            "swarm agent {}: run {} ({} mode): {}",
            args.name,
            st.run,
            mode.name(),
            st.vehicles.join(", ")
        );
        Ok(Run {
            id: st.run.clone(),
            prefix: prefix.clone(),
            _lock: lock,
            dir: dir.clone(),
            scenario,
            mode,
            vehicles,
            relay: Some(relay),
            procs: Vec::new(),
            seen,
            gone,
            started: Instant::now(),
            lease: Duration::from_secs_f64(st.lease_s.clamp(0.2, 60.0)),
            _sub: sub,
        })
    })();
    if built.is_err() {
        // (a start that failed half-way leaves nothing: services, files, directory)
        swarm_ipc::cleanup::remove_prefix(&prefix);
        let _ = std::fs::remove_dir_all(&dir);
    }
    built
}

fn reap_quietly(run: &mut Run) -> Vec<(VehicleId, u32, i32)> {
    use std::os::unix::process::ExitStatusExt;
    let mut out = Vec::new();
    for p in &mut run.procs {
        if p.status.is_none() {
            if let Ok(Some(st)) = p.child.try_wait() {
                p.status = Some(st.into_raw());
                out.push((p.id, p.child.id(), st.into_raw()));
            }
        }
    }
    out
}

/// Reaps the run's ended processes and reports each exit to the supervisor.
fn reap(session: &Session, host: &str, run: &mut Run) {
    for (id, pid, ws) in reap_quietly(run) {
        let r = ExitReport {
            vehicle: id.name(),
            pid,
            wait_status: ws,
        };
        let body = serde_json::to_vec(&r).unwrap_or_default();
        if let Err(e) = session.put(proto::exit_key(&run.id, host), body).wait() {
            eprintln!("swarm agent: cannot report {}'s exit: {e}", id.name());
        }
    }
}

/// Ends a run here: terminates what still runs (killing it after the grace), reaps
/// every process, stops the relay and removes the run's files.
fn end_run(
    session: &Session,
    host: &str,
    mut run: Run,
) -> (Vec<RemoteProcess>, Vec<String>, Option<crate::Percentiles>) {
    reap(session, host, &mut run);
    for p in run.procs.iter().filter(|p| p.status.is_none()) {
        // SAFETY: a signal to our own child, not yet reaped.
        unsafe {
            libc::kill(p.child.id() as i32, libc::SIGTERM);
        }
    }
    let until = Instant::now() + timeouts::STOP_GRACE;
    while run.procs.iter().any(|p| p.status.is_none()) && Instant::now() < until {
        reap(session, host, &mut run);
        std::thread::sleep(timeouts::RETRY_FAST);
    }
    for p in run.procs.iter_mut().filter(|p| p.status.is_none()) {
        let _ = p.child.kill();
        let _ = p.child.wait();
    }
    reap(session, host, &mut run);
    for p in run.procs.iter_mut().filter(|p| p.status.is_none()) {
        use std::os::unix::process::ExitStatusExt;
        p.status = p.child.wait().ok().map(|s| s.into_raw());
    }
    let input_age = run.relay.as_ref().and_then(|r| r.stats.input_age());
    run.relay.take();
    // (what could not be removed: normally nothing)
    let leftovers: Vec<String> = swarm_ipc::cleanup::remove_prefix(&run.prefix)
        .iter()
        .filter(|p| p.exists())
        .map(|p| p.display().to_string())
        .collect();
    let _ = std::fs::remove_file(&run.scenario);
    let _ = std::fs::remove_dir(&run.dir);
    eprintln!(
        "swarm agent {host}: run {} ended ({} processes{})",
        run.id,
        run.procs.len(),
        if leftovers.is_empty() {
            String::new()
        } else {
            format!(", left {}", leftovers.join(", "))
        }
    );
    let processes = run
        .procs
        .iter()
        .map(|p| RemoteProcess {
            vehicle: p.id.name(),
            pid: p.child.id(),
            wait_status: p.status,
        })
        .collect();
    (processes, leftovers, input_age)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start_request(run: &str) -> StartRun {
        StartRun {
            run: run.into(),
            host: "b".into(),
            scenario_toml: swarm_scenario::default_scenario().to_toml(),
            mode: "lockstep".into(),
            vehicles: vec!["ugv-3".into()],
            little_endian: cfg!(target_endian = "little"),
            wire_sizes: proto::wire_sizes(),
            lease_s: 2.0,
        }
    }

    fn refused(r: anyhow::Result<Reply>, what: &str) -> String {
        match r {
            Err(e) => format!("{e:#}"),
            Ok(r) => panic!("{what}: accepted ({r:?})"),
        }
    }

    #[test]
    fn an_agent_refuses_what_it_must_not_do_and_keeps_serving() {
        let dir = std::env::temp_dir().join(format!("swarm-agent-test-{}", std::process::id()));
        let args = AgentArgs {
            name: "b".into(),
            listen: "tcp/127.0.0.1:1".into(),
            dir: dir.clone(),
            lease_s: 2.0,
            zenoh_config: None,
        };
        let session = crate::net::open_session(None, &[], Duration::from_secs(2), None).unwrap();
        let mut runs = HashMap::new();
        let spawn = |_: &[String], name: &str| -> Result<Child, HostError> {
            Err(HostError::new(format!("{name}: no process is started in this test")))
        };
        let mut ask = |r: Request| handle(&args, &session, &mut runs, r, &spawn);
        // nothing of an unknown run
        let e = refused(
            ask(Request::Spawn {
                run: "r1".into(),
                vehicle: "ugv-3".into(),
                rejoin: false,
            }),
            "spawn in no run",
        );
        assert!(e.contains("no run \"r1\""), "{e}");
        // a start that is not this host's, of other wire types, an invalid scenario, a
        // user controller, a vehicle the scenario lacks, a run id that is no key
        let mut bad = vec![];
        let mut r = start_request("r1");
        r.host = "c".into();
        bad.push((r, "this is host \"b\""));
        let mut r = start_request("r1");
        r.wire_sizes[0] += 8;
        bad.push((r, "wire types differ"));
        let mut r = start_request("r1");
        r.scenario_toml = r.scenario_toml.replace("time_limit_s = 180.0", "time_limit_s = nan");
        bad.push((r, "time_limit_s"));
        let mut r = start_request("r1");
        r.scenario_toml.push_str("\n[controllers.ugv]\ncommand = \"/bin/sh\"\n");
        bad.push((r, "user controller `/bin/sh`"));
        let mut r = start_request("r1");
        r.vehicles = vec!["ugv-9".into()];
        bad.push((r, "no vehicle of the scenario"));
        let mut r = start_request("r/*");
        r.run = "r/*".into();
        bad.push((r, "no run id"));
        for (r, why) in bad {
            let e = refused(ask(Request::StartRun(r)), why);
            assert!(e.contains(why), "{why}: {e}");
        }
        // a good start; then what it refuses within it
        assert_eq!(ask(Request::StartRun(start_request("r1"))).unwrap(), Reply::Started);
        let e = refused(ask(Request::StartRun(start_request("r1"))), "the same run twice");
        assert!(e.contains("already running"), "{e}");
        let e = refused(
            ask(Request::Spawn {
                run: "r1".into(),
                vehicle: "ugv-2".into(),
                rejoin: false,
            }),
            "a vehicle placed elsewhere",
        );
        assert!(e.contains("no vehicle of run r1 on this host"), "{e}");
        let e = refused(
            ask(Request::Signal {
                run: "r1".into(),
                vehicle: "ugv-3".into(),
                signal: libc::SIGSEGV,
            }),
            "SIGSEGV",
        );
        assert!(e.contains("is not one a supervisor may send"), "{e}");
        // (no process of it yet: a kill sent to none is no error)
        assert_eq!(
            ask(Request::Signal {
                run: "r1".into(),
                vehicle: "ugv-3".into(),
                signal: libc::SIGKILL,
            })
            .unwrap(),
            Reply::Signalled
        );
        match ask(Request::EndRun { run: "r1".into() }).unwrap() {
            Reply::Ended {
                processes, leftovers, ..
            } => {
                assert!(processes.is_empty());
                assert!(leftovers.is_empty(), "{leftovers:?}");
            }
            r => panic!("{r:?}"),
        }
        assert!(runs.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
