//! Running a scenario as processes: one world process and one process per vehicle,
//! each a child of the supervisor. Start-up handshake (every process ready before t = 0),
//! watching (a vehicle that dies without a scheduled fault fails the run), signals
//! (SIGINT/SIGTERM stop every child within 2 s with partial results flushed), children
//! that never outlive the supervisor (PR_SET_PDEATHSIG), and clean-up of the run's shared
//! memory afterwards.

use crate::child::{VehicleArgs, WorldArgs, WorldLine};
use crate::{timeouts, Instrument, Mode, SwarmError};
use anyhow::{anyhow, Context};
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Instant;
use swarm_model::VehicleId;
use swarm_profile::report::{self, ProcInfo, Profile};
use swarm_profile::{Probe, ProbeConfig};
use swarm_scenario::Scenario;
use swarm_world::faults::Action;

/// One process of a run, as `processes.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessRecord {
    pub name: String,
    /// The host it ran on: `local` (the world's), or a hosts file's name (`--hosts`).
    pub host: String,
    pub pid: u32,
    /// What runs it: `swarm`, or the user controller's command (`[controllers]`).
    pub executable: String,
    /// `exited 0`, `exited 1`, `killed by signal 9`, `running`, or `unreachable: …` (its
    /// host was lost: what became of it is unknown here).
    pub exit_status: String,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    /// Ended by a scheduled fault (kill, crash), or cut off with its host.
    pub by_fault: bool,
}

pub use swarm_hosts::cluster::{HostError, Hosts, RemoteHost};

enum Handle {
    Local(Child),
    Remote {
        pid: u32,
        vehicle: VehicleId,
        host: std::sync::Arc<dyn RemoteHost>,
    },
}

struct Proc {
    name: String,
    executable: String,
    handle: Handle,
    status: Option<ExitStatus>,
    /// Killed by a scheduled fault: its exit is no failure.
    expected_exit: bool,
    /// Cut off with its host: why (no failure either; its fate is unknown).
    lost: Option<String>,
}

impl Proc {
    fn pid(&self) -> u32 {
        match &self.handle {
            Handle::Local(c) => c.id(),
            Handle::Remote { pid, .. } => *pid,
        }
    }
    fn host(&self) -> &str {
        match &self.handle {
            Handle::Local(_) => "local",
            Handle::Remote { host, .. } => host.name(),
        }
    }
    fn remote(&self) -> Option<&std::sync::Arc<dyn RemoteHost>> {
        match &self.handle {
            Handle::Local(_) => None,
            Handle::Remote { host, .. } => Some(host),
        }
    }
    fn stdin(&mut self) -> Option<&mut std::process::ChildStdin> {
        match &mut self.handle {
            Handle::Local(c) => c.stdin.as_mut(),
            Handle::Remote { .. } => None,
        }
    }
    /// Its exit status once it ended (None while it runs, or while its host is lost).
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = match &mut self.handle {
                Handle::Local(c) => c.try_wait().ok().flatten(),
                Handle::Remote { pid, host, .. } => host.exit_of(*pid).map(ExitStatus::from_raw),
            };
        }
        self.status
    }
    fn signal(&self, sig: i32) {
        if self.status.is_some() || self.lost.is_some() {
            return;
        }
        match &self.handle {
            Handle::Local(c) => {
                // SAFETY: sending a signal to our own, not yet reaped, child.
                unsafe {
                    libc::kill(c.id() as i32, sig);
                }
            }
            Handle::Remote { vehicle, host, .. } => {
                if let Err(e) = host.signal(*vehicle, sig) {
                    eprintln!(
                        "swarm: {} on host {}: cannot send signal {sig}: {e:#}",
                        self.name,
                        host.name()
                    );
                }
            }
        }
    }
    /// Waits for it to end (a remote one: until its agent reports it, at most `limit`).
    fn wait(&mut self, limit: std::time::Duration) {
        if self.status.is_some() {
            return;
        }
        match &mut self.handle {
            Handle::Local(c) => self.status = c.wait().ok(),
            Handle::Remote { .. } => {
                let until = Instant::now() + limit;
                while self.poll().is_none() && self.lost.is_none() && Instant::now() < until {
                    if let Some(why) = self.remote().and_then(|h| h.lost()) {
                        self.lost = Some(why);
                        break;
                    }
                    std::thread::sleep(timeouts::RETRY_FAST);
                }
            }
        }
    }
    fn record(&self) -> ProcessRecord {
        let (exit_status, exit_code, signal) = match (self.status, &self.lost) {
            (Some(s), _) => match (s.code(), s.signal()) {
                (Some(c), _) => (format!("exited {c}"), Some(c), None),
                (None, Some(sig)) => (format!("killed by signal {sig}"), None, Some(sig)),
                _ => ("unknown".into(), None, None),
            },
            (None, Some(why)) => (format!("unreachable: {why}"), None, None),
            (None, None) => ("running".into(), None, None),
        };
        ProcessRecord {
            name: self.name.clone(),
            host: self.host().to_string(),
            pid: self.pid(),
            executable: self.executable.clone(),
            exit_status,
            exit_code,
            signal,
            by_fault: self.expected_exit,
        }
    }
}

/// The executable that runs world and vehicles: this one, re-executed with the hidden
/// `world` / `vehicle` subcommands ([`crate::child`]). A program that embeds the
/// supervisor must dispatch those subcommands too (as `swarm`'s main does).
pub fn swarm_exe() -> Result<PathBuf, SwarmError> {
    std::env::current_exe()
        .context("cannot find the running executable (/proc/self/exe)")
        .map_err(SwarmError::runtime)
}

/// The executable of vehicle `id`: the user's command the scenario names for it
/// (`[controllers]`), else `swarm` itself.
fn vehicle_exe(s: &Scenario, id: VehicleId, swarm: &Path) -> PathBuf {
    match s.controller_for(id) {
        Some(c) => PathBuf::from(&c.command),
        None => swarm.to_path_buf(),
    }
}

/// The command line of vehicle `id` after its executable: the controller's `args`, then
/// the vehicle's own.
fn with_controller_args(s: &Scenario, id: VehicleId, args: Vec<String>) -> Vec<String> {
    match s.controller_for(id) {
        Some(c) if !c.args.is_empty() => c.args.iter().cloned().chain(args).collect(),
        _ => args,
    }
}

/// Checks every user controller's command before anything is written: it must be an
/// executable file (a path with a `/` from the current directory, a bare name in `PATH`).
/// The error names the scenario file `file` (where the scenario came from one) and the
/// command's line and column in it.
pub fn check_controllers(s: &Scenario, file: Option<&Path>) -> Result<(), SwarmError> {
    for (key, c) in &s.controllers {
        let field = format!("controllers.{key}.command");
        let path = PathBuf::from(&c.command);
        let found = if c.command.contains('/') {
            Some(path.clone())
        } else {
            std::env::var_os("PATH")
                .and_then(|p| std::env::split_paths(&p).map(|d| d.join(&path)).find(|f| f.is_file()))
        };
        let why = match &found {
            None => Some(format!("`{}` is not in PATH", c.command)),
            Some(f) => match std::fs::metadata(f) {
                Err(e) => Some(format!(
                    "{}: {e} (a relative path is taken from the current directory{})",
                    f.display(),
                    std::env::current_dir()
                        .map(|d| format!(", {}", d.display()))
                        .unwrap_or_default()
                )),
                Ok(m) if !m.is_file() => Some(format!("{} is not a file", f.display())),
                Ok(m) if m.permissions().mode() & 0o111 == 0 => Some(format!("{} is not executable", f.display())),
                Ok(_) => None,
            },
        };
        if let Some(why) = why {
            let Some(file) = file else {
                return Err(SwarmError::invalid(anyhow::anyhow!("scenario field {field}: {why}")));
            };
            let at = swarm_scenario::read_text(file, swarm_scenario::MAX_FILE_BYTES)
                .ok()
                .and_then(|text| swarm_scenario::locate::locate(&text, &field));
            return Err(SwarmError::invalid(swarm_scenario::ScenarioError::Invalid {
                path: file.display().to_string(),
                at,
                field,
                message: why,
            }));
        }
    }
    Ok(())
}

/// `SWARM_VEHICLE_WRAPPER="<vehicle>:<command…>"` (scripts/profile-vehicle.sh): that
/// vehicle's process is started as `<command…> swarm vehicle <args>`, e.g. under
/// `perf record -g -o perf.data --`.
fn wrapper_for(name: &str) -> Option<Vec<String>> {
    let w = std::env::var("SWARM_VEHICLE_WRAPPER").ok()?;
    let (who, cmd) = w.split_once(':')?;
    let words: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
    (who == name && !words.is_empty()).then_some(words)
}

/// The glibc tunable that the world and vehicle processes start with: no restartable
/// sequences (`rseq`). glibc registers one for every thread, which the kernel then
/// updates on each return to user space after a switch: with 256 vehicle processes taking
/// turns on two cores, 2.7 % of a vehicle's CPU time (perf, 256 vehicles), for a
/// `sched_getcpu` that nothing here calls. Added to the user's `GLIBC_TUNABLES`, never
/// over a `glibc.pthread.rseq` setting of theirs; None: nothing to add.
fn glibc_tunables(user: Option<&std::ffi::OsStr>) -> Option<std::ffi::OsString> {
    const NO_RSEQ: &str = "glibc.pthread.rseq=0";
    match user.map(|u| u.to_string_lossy()) {
        None => Some(NO_RSEQ.into()),
        Some(u) if u.trim().is_empty() => Some(NO_RSEQ.into()),
        Some(u) if u.contains("glibc.pthread.rseq") => None,
        Some(u) => Some(format!("{u}:{NO_RSEQ}").into()),
    }
}

/// The command that starts process `name` (the world, a vehicle) of `exe` with `args`.
fn command(exe: &Path, args: &[String], name: &str, piped: bool, env: &[(&str, String)]) -> Command {
    let mut cmd = match wrapper_for(name) {
        Some(words) if name != "world" => {
            let mut c = Command::new(&words[0]);
            c.args(&words[1..]).arg(exe);
            c
        }
        _ => Command::new(exe),
    };
    // (the prefix in the environment, off the command line that every user can read)
    let (args, prefix) = swarm_vehicle::args::prefix_off_the_command_line(args);
    cmd.args(&args);
    if let Some(p) = prefix {
        cmd.env(swarm_vehicle::args::PREFIX_ENV, p);
    }
    // (the identity tokens: readable in /proc by this user only, like the prefix)
    cmd.envs(env.iter().map(|(k, v)| (k, v)));
    if let Some(t) = glibc_tunables(std::env::var_os("GLIBC_TUNABLES").as_deref()) {
        cmd.env("GLIBC_TUNABLES", t);
    }
    if piped {
        // the world: its lines to the supervisor, and the supervisor's death reports
        cmd.stdout(Stdio::piped()).stdin(Stdio::piped());
    } else {
        cmd.stdout(Stdio::null()).stdin(Stdio::null());
    }
    cmd
}

/// Starts process `name`; with `cgroup`, the child joins that cgroup (its `cgroup.procs`)
/// before exec, so it never runs outside it.
fn spawn(
    exe: &Path,
    args: &[String],
    name: &str,
    parent_death_signal: i32,
    piped: bool,
    env: &[(&str, String)],
    cgroup: Option<std::ffi::CString>,
) -> anyhow::Result<Proc> {
    let mut cmd = command(exe, args, name, piped, env);
    // SAFETY: only async-signal-safe calls between fork and exec (open, write, close on a
    // path made before the fork).
    let parent = unsafe { libc::getpid() };
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, parent_death_signal as libc::c_ulong, 0, 0, 0);
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            if let Some(procs) = &cgroup {
                let fd = libc::open(procs.as_ptr(), libc::O_WRONLY | libc::O_CLOEXEC);
                if fd < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                let ok = libc::write(fd, b"0".as_ptr().cast(), 1) == 1;
                let err = std::io::Error::last_os_error();
                libc::close(fd);
                if !ok {
                    return Err(err);
                }
            }
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("cannot start {name} ({})", exe.display()))?;
    Ok(Proc {
        name: name.to_string(),
        executable: exe.display().to_string(),
        handle: Handle::Local(child),
        status: None,
        expected_exit: false,
        lost: None,
    })
}

/// Starts a vehicle process of an agent's run (a child of the agent: SIGKILLed when the
/// agent dies).
#[cfg(feature = "hosts")]
pub fn spawn_child(exe: &Path, args: &[String], name: &str) -> Result<Child, SwarmError> {
    match spawn(exe, args, name, libc::SIGKILL, false, &[], None)
        .map_err(SwarmError::runtime)?
        .handle
    {
        Handle::Local(c) => Ok(c),
        Handle::Remote { .. } => Err(SwarmError::runtime(anyhow!("not a local process"))),
    }
}

/// The result of a multi-process run.
pub struct ProcsOutcome {
    pub processes: Vec<ProcessRecord>,
    pub interrupted: bool,
    pub leftovers: Vec<PathBuf>,
    /// The merged profile.json, when the run was profiled.
    pub profile: Option<Profile>,
}

/// The compact copy of the resolved scenario in a run directory, which the built-in
/// vehicle processes read ([`swarm_scenario::compact`]: decoding it and checking it is a
/// fifth of parsing the TOML, and 256 vehicles each read the whole scenario).
pub const COMPACT_SCENARIO: &str = "config/scenario.msgpack";

/// The scenario file vehicle `id` of a run in `dir` is started with: a built-in vehicle
/// reads the compact copy, a user's controller the TOML (its documented protocol:
/// `--scenario <run dir>/scenario.toml`).
fn vehicle_scenario(s: &Scenario, id: VehicleId, dir: &Path) -> PathBuf {
    match s.controller_for(id) {
        None => dir.join(COMPACT_SCENARIO),
        Some(_) => dir.join("scenario.toml"),
    }
}

fn write_compact_scenario(s: &Scenario, dir: &Path) -> Result<(), SwarmError> {
    let bytes = s.to_compact().map_err(SwarmError::runtime)?;
    let path = dir.join(COMPACT_SCENARIO);
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| SwarmError::runtime(anyhow!("creating {}: {e}", d.display())))?;
    }
    swarm_world::output::write_atomic(&path, &bytes).map_err(SwarmError::runtime)
}

/// What the supervisor's watch tells its caller while a run goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunNews {
    /// Sim time reached (s).
    Progress(f64),
    /// The world has written the run's results (metrics.json, and run.mcap when the run
    /// records): what reads them may start while the processes end.
    ResultsWritten,
}

/// Runs `s` (whose resolved scenario.toml is already in `dir`) as processes.
pub fn run_processes(
    s: &Scenario,
    dir: &Path,
    mode: Mode,
    shutdown: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<ProcsOutcome, SwarmError> {
    let mut news = |n: RunNews| {
        if let RunNews::Progress(t) = n {
            progress(t)
        }
    };
    run_processes_with(s, dir, mode, shutdown, &mut news, &Instrument::default(), 0, None)
}

/// [`run_processes`] with profiling, tracing and live status as `instr` asks: every child
/// gets the flags, and afterwards their fragments are merged into `profile.json` and
/// `trace.json` (with the supervisor's own entry) and the live files are removed. In
/// lockstep the world and the vehicles poll `spin_us` µs for their next sample before
/// they block (see [`swarm_ipc::auto_spin_us`]).
#[allow(clippy::too_many_arguments)]
pub fn run_processes_with(
    s: &Scenario,
    dir: &Path,
    mode: Mode,
    shutdown: &AtomicBool,
    news: &mut dyn FnMut(RunNews),
    instr: &Instrument,
    spin_us: u64,
    mut hosts: Option<&mut (dyn Hosts + 'static)>,
) -> Result<ProcsOutcome, SwarmError> {
    let mut probe = Probe::new(ProbeConfig {
        name: "supervisor".into(),
        role: "supervisor".into(),
        mode: mode.name().into(),
        dir: dir.to_path_buf(),
        profile: instr.profile,
        trace: instr.trace,
        live: instr.live,
    });
    let t_start = probe.now();
    swarm_ipc::cleanup::remove_orphaned_runs();
    crate::cgroup::remove_orphans();
    let budgets = swarm_scenario::compute::needs_cpu_budgets(s);
    if budgets && hosts.is_some() {
        return Err(SwarmError::invalid(anyhow!(
            "CPU budgets ([compute.*] cpu, cpu_throttle) are given on this host only: run this scenario without --hosts"
        )));
    }
    // (a sweep's parallel runs each check for their own)
    swarm_ipc::cleanup::check_shm_room(s.ugvs.len() + 1).map_err(SwarmError::runtime)?;
    // Unique per run, also for runs started from threads of one process (sweeps).
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let nonce = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
        .wrapping_add(RUNS.fetch_add(1, Ordering::Relaxed) << 48);
    let prefix = swarm_ipc::new_prefix(std::process::id(), nonce);
    // held while this supervisor lives: the run is live for every other supervisor, in
    // whatever PID namespace (released with the last descriptor when it dies)
    let lock = swarm_ipc::cleanup::RunLock::acquire(&prefix).map_err(SwarmError::runtime)?;
    // before anything starts: a run whose budgets cannot be given is refused
    let cgroup = if budgets {
        Some(std::cell::RefCell::new(
            crate::cgroup::RunCgroup::create(&prefix, s).map_err(SwarmError::runtime)?,
        ))
    } else {
        None
    };
    // `cd <run dir> && iox2 service list` shows this run's services
    swarm_ipc::write_cli_config(&prefix, dir).map_err(SwarmError::runtime)?;
    write_compact_scenario(s, dir)?;
    let exe = swarm_exe()?;
    let mut procs: Vec<Proc> = Vec::new();
    let result = Supervision {
        launch: Launch {
            s,
            dir,
            mode,
            shutdown,
            prefix: &prefix,
            exe: &exe,
            instr,
            spin_us,
            world_pid: 0,
            tokens: vehicle_tokens(s.ugvs.len() + 1).map_err(SwarmError::runtime)?,
            cgroup: cgroup.as_ref(),
        },
        procs: &mut procs,
        hosts: hosts.as_deref_mut(),
        watched: Watched::default(),
    }
    .run(news, &mut probe);
    // Whatever happened: nothing of the run survives. (Remote vehicles got the world's
    // stop; each agent kills what is left when the run ends there.)
    for p in &procs {
        if p.remote().is_none() {
            p.signal(libc::SIGKILL);
        }
    }
    for p in &mut procs {
        if p.remote().is_none() {
            p.wait(timeouts::STOP_GRACE);
        }
    }
    if let Some(h) = hosts {
        end_hosts(h, dir, &mut procs);
    }
    let mut leftovers = swarm_ipc::cleanup::remove_prefix(&prefix);
    if let Some(cg) = cgroup {
        let mut cg = cg.into_inner();
        add_cpu_figures(dir, cg.stats());
        for left in cg.remove() {
            eprintln!("swarm: WARNING: a cgroup of the run is left: {left}");
            leftovers.push(cg.dir().to_path_buf());
        }
    }
    drop(lock);
    let processes: Vec<ProcessRecord> = procs.iter().map(Proc::record).collect();
    let _ = swarm_world::output::write_atomic(
        &dir.join("processes.json"),
        serde_json::to_string_pretty(&processes).unwrap_or_default().as_bytes(),
    );
    let profile = finish_instruments(s, dir, mode, instr, &mut probe, t_start, &processes);
    let interrupted = result?;
    Ok(ProcsOutcome {
        processes,
        interrupted,
        leftovers,
        profile,
    })
}

/// The end of a run on several hosts: the agents' notes and figures (hosts.json), and what
/// became of each remote process.
fn end_hosts(h: &mut (dyn Hosts + 'static), dir: &Path, procs: &mut [Proc]) {
    let (notes, figures) = h.end();
    for note in notes {
        eprintln!("swarm: {note}");
    }
    for f in &figures {
        let a = &f.input_to_reply_us;
        eprintln!(
            "swarm: host {}: {} replies; input → reply p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms{}",
            f.host,
            f.replies,
            a.p50 / 1e3,
            a.p99 / 1e3,
            a.max / 1e3,
            if f.refused > 0 {
                format!("; {} refused", f.refused)
            } else {
                String::new()
            }
        );
    }
    let _ = swarm_world::output::write_atomic(
        &dir.join("hosts.json"),
        serde_json::to_string_pretty(&figures).unwrap_or_default().as_bytes(),
    );
    for p in procs.iter_mut() {
        p.wait(timeouts::RETRY);
        if let (None, None, Some(why)) = (p.status, &p.lost, p.remote().and_then(|r| r.lost())) {
            p.lost = Some(why);
        }
    }
}

/// Adds each budgeted vehicle's throttling figures to the run's metrics.json (the world
/// wrote it; a run that wrote none gets none).
fn add_cpu_figures(dir: &Path, cpu: std::collections::BTreeMap<String, swarm_world::metrics::CpuStat>) {
    let path = dir.join("metrics.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return;
    };
    let Ok(mut m) = serde_json::from_str::<swarm_world::Metrics>(&text) else {
        return;
    };
    m.cpu = cpu;
    if let Ok(json) = serde_json::to_string_pretty(&m) {
        if let Err(e) = swarm_world::output::write_atomic(&path, json.as_bytes()) {
            eprintln!("swarm: WARNING: cannot add the CPU figures to {}: {e}", path.display());
        }
    }
}

/// Merges the children's profile and trace fragments with the supervisor's own figures
/// and removes the live files. A profile that cannot be written is reported, not fatal.
fn finish_instruments(
    s: &Scenario,
    dir: &Path,
    mode: Mode,
    instr: &Instrument,
    probe: &mut Probe,
    t_start: u64,
    processes: &[ProcessRecord],
) -> Option<Profile> {
    if !probe.on() {
        return None;
    }
    // (the processes on this host: those on other hosts are not profiled)
    let infos: Vec<ProcInfo> = processes
        .iter()
        .filter(|p| p.host == "local")
        .map(|p| ProcInfo {
            name: p.name.clone(),
            pid: p.pid,
            exit_status: p.exit_status.clone(),
        })
        .collect();
    probe.span_always("run", t_start, probe.now());
    let mut profile = None;
    if instr.trace {
        if let Err(e) = report::merge_traces(dir, &infos, std::process::id(), probe.trace_events()) {
            eprintln!("swarm: cannot write trace.json: {e}");
        }
    }
    if instr.profile {
        if let Some(me) = probe.entry() {
            match report::merge_profiles(dir, &s.name, mode.name(), &infos, me) {
                Ok(p) => profile = Some(p),
                Err(e) => eprintln!("swarm: cannot write profile.json: {e}"),
            }
        }
    }
    if instr.live {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let n = e.file_name();
            let n = n.to_string_lossy();
            if n.starts_with("live-") && (n.ends_with(".json") || n.ends_with(".tmp")) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    profile
}

/// What a run's processes are started with.
struct Launch<'a> {
    s: &'a Scenario,
    dir: &'a Path,
    mode: Mode,
    shutdown: &'a AtomicBool,
    prefix: &'a str,
    exe: &'a Path,
    instr: &'a Instrument,
    spin_us: u64,
    /// The world's pid, once it is started (the vehicles watch it).
    world_pid: i32,
    /// Each vehicle's identity token, in vehicle order (`swarm_wire::Token`).
    tokens: Vec<swarm_wire::Token>,
    /// The run's cgroups, when it gives vehicles CPU budgets.
    cgroup: Option<&'a std::cell::RefCell<crate::cgroup::RunCgroup>>,
}

/// `n` fresh identity tokens from the kernel's random source (never all zero: that is
/// "no token").
fn vehicle_tokens(n: usize) -> anyhow::Result<Vec<swarm_wire::Token>> {
    let mut bytes = vec![0u8; 16 * n];
    getrandom::getrandom(&mut bytes).context("drawing the vehicles' identity tokens")?;
    Ok(bytes
        .chunks_exact(16)
        .map(|c| {
            let word = |b: &[u8]| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
            [word(&c[..8]), word(&c[8..]) | 1]
        })
        .collect())
}

impl Launch<'_> {
    /// A failure of supervision: an interruption if the user asked for one meanwhile.
    fn failed(&self, e: anyhow::Error) -> SwarmError {
        if self.shutdown.load(Ordering::Relaxed) {
            SwarmError::Interrupted(self.dir.to_path_buf())
        } else {
            SwarmError::runtime(e)
        }
    }

    fn live(&self) -> bool {
        self.instr.live || self.instr.profile
    }

    /// The world's environment: every vehicle's token.
    fn world_env(&self) -> Vec<(&'static str, String)> {
        let all: Vec<String> = self.tokens.iter().map(swarm_wire::token_hex).collect();
        vec![(swarm_wire::TOKENS_ENV, all.join(","))]
    }

    /// Vehicle `id`'s environment: its own token, and no other.
    fn vehicle_env(&self, id: VehicleId) -> Vec<(&'static str, String)> {
        vec![(
            swarm_wire::TOKEN_ENV,
            swarm_wire::token_hex(&self.tokens[id.index() as usize]),
        )]
    }

    /// Starts local vehicle `id` (a restart with `rejoin`).
    fn spawn_vehicle(&self, id: VehicleId, rejoin: bool) -> anyhow::Result<Proc> {
        let vexe = vehicle_exe(self.s, id, self.exe);
        let vargs = with_controller_args(self.s, id, self.vehicle_args(id, rejoin));
        let cgroup = self.cgroup.and_then(|c| c.borrow().procs_file(id).cloned());
        let joins = cgroup.is_some();
        let started = spawn(
            &vexe,
            &vargs,
            &id.name(),
            libc::SIGKILL,
            false,
            &self.vehicle_env(id),
            cgroup,
        );
        if joins {
            started.with_context(|| format!("{id} joins its cgroup (CPU budget) before it starts"))
        } else {
            started
        }
    }

    fn world_args(&self) -> Vec<String> {
        WorldArgs {
            prefix: self.prefix.to_string(),
            run_dir: self.dir.to_path_buf(),
            mode: self.mode,
            startup_timeout_s: timeouts::VEHICLES_CONNECT.as_secs_f64(),
            spin_us: self.spin_us,
            profile: self.instr.profile,
            trace: self.instr.trace,
            live: self.live(),
            record: self.instr.record,
            live_view: self.instr.live_view,
        }
        .to_args()
    }

    /// The command line of vehicle `id` (after its executable), a restart's with `rejoin`.
    fn vehicle_args(&self, id: VehicleId, rejoin: bool) -> Vec<String> {
        VehicleArgs {
            name: id,
            prefix: self.prefix.to_string(),
            scenario: Some(vehicle_scenario(self.s, id, self.dir)),
            mode: self.mode,
            world_pid: Some(self.world_pid),
            connect_timeout_s: timeouts::WORLD_CONNECT_SUPERVISED.as_secs_f64(),
            rejoin,
            run_dir: self.instr.any().then(|| self.dir.to_path_buf()),
            spin_us: self.spin_us,
            profile: self.instr.profile,
            trace: self.instr.trace,
            live: self.live(),
        }
        .to_args()
    }
}

/// What the watch loop has seen of the run so far.
#[derive(Default)]
struct Watched {
    interrupted: bool,
    stop_sent: Option<Instant>,
    world_done: bool,
    /// When a vehicle was first seen to exit 0 (the world's `done` may be on its way).
    clean_exit_seen: Option<Instant>,
    sim_t_s: f64,
}

/// One run's processes under supervision: started, then watched until the world ends,
/// a fault's process action carried out, a death handled by the restart policy or
/// ending the run.
struct Supervision<'a, 'p> {
    launch: Launch<'a>,
    procs: &'p mut Vec<Proc>,
    hosts: Option<&'p mut (dyn Hosts + 'static)>,
    watched: Watched,
}

impl Supervision<'_, '_> {
    /// Starts the world and follows its standard output (typed lines, on a thread).
    fn start_world(&mut self) -> Result<mpsc::Receiver<WorldLine>, SwarmError> {
        let l = &self.launch;
        let mut world = spawn(
            l.exe,
            &l.world_args(),
            "world",
            libc::SIGTERM,
            true,
            &l.world_env(),
            None,
        )
        .map_err(|e| l.failed(e))?;
        let stdout = match &mut world.handle {
            Handle::Local(c) => c.stdout.take(),
            Handle::Remote { .. } => None,
        };
        self.procs.push(world);
        self.launch.world_pid = self.procs[0].pid() as i32;
        let (tx, rx) = mpsc::channel::<WorldLine>();
        if let Some(out) = stdout {
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    match line.parse::<WorldLine>() {
                        Ok(l) => {
                            if tx.send(l).is_err() {
                                break;
                            }
                        }
                        // (the world writes nothing else to stdout: say so, never guess)
                        Err(e) => eprintln!("swarm: {e}"),
                    }
                }
            });
        }
        Ok(rx)
    }

    /// Waits for `line` from the world until `deadline`.
    fn expect(&mut self, rx: &mpsc::Receiver<WorldLine>, line: WorldLine, deadline: Instant) -> Result<(), SwarmError> {
        wait_line(rx, line, deadline, self.procs, self.launch.shutdown, self.launch.prefix)
            .map_err(|e| self.launch.failed(e))
    }

    /// Starts every vehicle, here or on its host, and notes each in the recording.
    fn start_vehicles(&mut self) -> Result<(), SwarmError> {
        let l = &self.launch;
        if let Some(h) = self.hosts.as_deref_mut() {
            h.start(l.s, l.mode, l.prefix, &l.tokens)
                .map_err(|e| l.failed(e.into()))?;
        }
        for i in 0..=l.s.ugvs.len() as u16 {
            let id = VehicleId::from_index(i);
            let p = match self.hosts.as_deref().and_then(|h| h.host_of(id)) {
                Some(host) => spawn_remote(host, id, false),
                None => l.spawn_vehicle(id, false),
            };
            self.procs.push(p.map_err(|e| l.failed(e))?);
            let last = &self.procs[self.procs.len() - 1];
            let text = format!(
                "started {} as pid {} on host {}",
                last.executable,
                last.pid(),
                last.host()
            );
            note(self.procs, id, &text);
        }
        Ok(())
    }

    /// The world's lines since the last look: progress, its results written, faults
    /// whose process action the supervisor carries out.
    fn read_world(&mut self, rx: &mpsc::Receiver<WorldLine>, news: &mut dyn FnMut(RunNews)) -> Result<(), SwarmError> {
        while let Ok(line) = rx.try_recv() {
            match line {
                WorldLine::Progress(t) => {
                    news(RunNews::Progress(t));
                    self.watched.sim_t_s = t;
                }
                WorldLine::Done => {
                    if !self.watched.world_done {
                        news(RunNews::ResultsWritten);
                    }
                    self.watched.world_done = true;
                }
                WorldLine::Fault(a, id) => {
                    let l = &self.launch;
                    inject(l, self.procs, a, id).map_err(|e| l.failed(e))?
                }
                WorldLine::Shared | WorldLine::Ready | WorldLine::Running => {}
            }
        }
        Ok(())
    }

    /// The world ended with `st`: the vehicles got their stop event and get a moment;
    /// then whether the run was interrupted, or why it failed.
    fn world_ended(&mut self, st: ExitStatus) -> Result<bool, SwarmError> {
        let until = Instant::now() + timeouts::STOP_GRACE;
        while Instant::now() < until
            && self
                .procs
                .iter_mut()
                .skip(1)
                .any(|p| p.poll().is_none() && p.lost.is_none())
        {
            std::thread::sleep(timeouts::RETRY_FAST);
        }
        let w = &self.watched;
        if !st.success() && !w.interrupted {
            return Err(SwarmError::runtime(anyhow!(
                "{}",
                world_failed(st, w.sim_t_s, w.world_done, self.launch.prefix)
            )));
        }
        Ok(w.interrupted)
    }

    /// Vehicle process `i` ended with `st` while the run went on: nothing to do (the
    /// world stopped it, a fault killed it, its host is lost, a clean exit whose `done`
    /// may be on its way), a restart under the restart policy, or the end of the run.
    fn vehicle_ended(&mut self, i: usize, st: ExitStatus) -> Result<(), SwarmError> {
        let w = &mut self.watched;
        let p = &self.procs[i];
        if w.interrupted || w.world_done || p.expected_exit || p.lost.is_some() {
            return Ok(());
        }
        // A vehicle exits 0 only when the world stopped it: the world's `done` may still
        // be on its way through the pipe. Give it a moment.
        if st.success() && w.clean_exit_seen.get_or_insert_with(Instant::now).elapsed() < timeouts::CLEAN_EXIT_GRACE {
            return Ok(());
        }
        // Under a restart policy a controller that dies is restarted as after a crash:
        // the world decides (its limit, its backoff) and says `restart`.
        if self.launch.s.restart.policy == swarm_scenario::faults::RestartPolicy::OnFailure && !st.success() {
            if let Some(id) = VehicleId::parse(&self.procs[i].name) {
                self.procs[i].expected_exit = true;
                let line = crate::child::death_line(id, &describe(st, self.launch.prefix));
                eprintln!(
                    "swarm: {} (pid {}) died ({}): the restart policy applies",
                    self.procs[i].name,
                    self.procs[i].pid(),
                    describe(st, self.launch.prefix)
                );
                let told = self.procs[0]
                    .stdin()
                    .map(|w| std::io::Write::write_all(w, line.as_bytes()).and_then(|()| std::io::Write::flush(w)));
                if matches!(told, Some(Ok(()))) {
                    return Ok(());
                }
            }
        }
        self.procs[0].signal(libc::SIGTERM);
        let name = self.procs[i].name.clone();
        let pid = self.procs[i].pid();
        // let the world flush its partial results
        let until = Instant::now() + timeouts::STOP_GRACE;
        while Instant::now() < until && self.procs[0].poll().is_none() {
            std::thread::sleep(timeouts::RETRY_FAST);
        }
        Err(SwarmError::runtime(anyhow!(
            "{name} (pid {pid}) died without a scheduled fault ({}); partial results are in {}",
            describe(st, self.launch.prefix),
            self.launch.dir.display()
        )))
    }

    /// Watches the run until the world ends: true when it was interrupted.
    fn watch(
        &mut self,
        rx: &mpsc::Receiver<WorldLine>,
        news: &mut dyn FnMut(RunNews),
        probe: &mut Probe,
    ) -> Result<bool, SwarmError> {
        probe.set_phase("watching");
        loop {
            // supervisor "steps": rounds of this watch loop (every 10 ms), for the live view
            let now = probe.now();
            probe.step_done(now, now, self.watched.sim_t_s);
            if let Some(h) = self.hosts.as_deref_mut() {
                for (host, why) in h.newly_lost() {
                    cut_off(self.procs, &host, &why);
                }
            }
            self.read_world(rx, news)?;
            if self.launch.shutdown.load(Ordering::Relaxed) && self.watched.stop_sent.is_none() {
                self.watched.interrupted = true;
                self.procs[0].signal(libc::SIGTERM);
                self.watched.stop_sent = Some(Instant::now());
            }
            if let Some(st) = self.procs[0].poll() {
                return self.world_ended(st);
            }
            // (one system call when no child ended since the last look, instead of one per
            // vehicle process: 257 of them every 10 ms were 1.4 % of a core)
            let scan = self.watched.clean_exit_seen.is_some()
                || a_child_ended()
                || self.procs.iter().any(|p| matches!(p.handle, Handle::Remote { .. }));
            for i in (1..self.procs.len()).filter(|_| scan) {
                if let Some(st) = self.procs[i].poll() {
                    self.vehicle_ended(i, st)?;
                }
            }
            if let Some(t0) = self.watched.stop_sent {
                if t0.elapsed() > timeouts::STOP_GRACE {
                    return Ok(true); // the caller kills what is left
                }
            }
            std::thread::sleep(timeouts::WATCH_PERIOD);
        }
    }

    /// Starts the world, then (once it has created the shared services) the vehicles,
    /// waits until every vehicle is connected, and watches: true when interrupted.
    fn run(&mut self, news: &mut dyn FnMut(RunNews), probe: &mut Probe) -> Result<bool, SwarmError> {
        let rx = self.start_world()?;
        // Handshake 1: the world has created the services the vehicles share (it goes on
        // with their inputs, which local vehicles look for until they exist); other
        // hosts' gateways open every input at once: they start when all exist.
        let deadline = Instant::now() + timeouts::WORLD_READY;
        self.expect(&rx, WorldLine::Shared, deadline)?;
        if self.hosts.is_some() {
            self.expect(&rx, WorldLine::Ready, deadline)?;
        }
        self.start_vehicles()?;
        // Handshake 2: every vehicle is connected; the world starts t = 0.
        self.expect(&rx, WorldLine::Running, Instant::now() + timeouts::ALL_RUNNING)?;
        self.watch(&rx, news, probe)
    }
}

/// Whether some child of this process has ended and waits to be reaped (it reaps
/// nothing: the `Child` of each still takes its own status). True when it cannot tell.
fn a_child_ended() -> bool {
    // SAFETY: a zeroed siginfo_t is a valid value of the plain C struct.
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    // SAFETY: waitid with WNOHANG | WNOWAIT only writes `info`, which we own; it blocks
    // on nothing and leaves every child as it was.
    let r = unsafe { libc::waitid(libc::P_ALL, 0, &mut info, libc::WEXITED | libc::WNOHANG | libc::WNOWAIT) };
    // SAFETY: waitid filled `info` (or left it zeroed: no child has ended).
    r != 0 || unsafe { info.si_pid() } != 0
}

/// Carries out a process fault the world scheduled.
fn inject(l: &Launch<'_>, procs: &mut Vec<Proc>, a: Action, id: VehicleId) -> anyhow::Result<()> {
    let name = id.name();
    let Some(i) = procs.iter().rposition(|p| p.name == name) else {
        return Ok(());
    };
    let pid = procs[i].pid();
    let text = match a {
        Action::Kill | Action::Crash => {
            // A crash is an abrupt death too (SIGKILL: no core file, no clean-up).
            procs[i].expected_exit = true;
            procs[i].signal(libc::SIGKILL);
            format!("SIGKILL sent to pid {pid} ({})", a.name())
        }
        Action::Freeze => {
            procs[i].signal(libc::SIGSTOP);
            format!("SIGSTOP sent to pid {pid} (freeze)")
        }
        Action::Resume => {
            procs[i].signal(libc::SIGCONT);
            format!("SIGCONT sent to pid {pid} (resume)")
        }
        Action::Throttle | Action::Unthrottle => {
            let Some(cg) = l.cgroup else {
                return Ok(());
            };
            let mut cg = cg.borrow_mut();
            let cpu = if a == Action::Throttle {
                cg.throttle(id)
            } else {
                cg.unthrottle(id)
            }
            .map_err(|e| anyhow!("{id}'s CPU budget: {e}"))?;
            match cpu {
                Some(c) => format!("CPU budget {c} of a core ({})", cg.dir().join(id.name()).display()),
                None => "no CPU budget".to_string(),
            }
        }
        Action::Restart => {
            procs[i].wait(timeouts::STOP_GRACE);
            let was = procs[i]
                .status
                .map(|st| describe(st, l.prefix))
                .unwrap_or_else(|| "status unknown".into());
            if let Some(host) = procs[i].remote().cloned() {
                procs.push(spawn_remote(host, id, true)?);
            } else {
                procs.push(l.spawn_vehicle(id, true)?);
            }
            format!(
                "restarted as pid {} (pid {pid} ended: {was})",
                procs[procs.len() - 1].pid()
            )
        }
    };
    note(procs, id, &text);
    Ok(())
}

/// Starts vehicle `id` through its host's agent.
fn spawn_remote(host: std::sync::Arc<dyn RemoteHost>, id: VehicleId, rejoin: bool) -> anyhow::Result<Proc> {
    let pid = host
        .spawn(id, rejoin)
        .with_context(|| format!("cannot start {id} on host {}", host.name()))?;
    Ok(Proc {
        name: id.name(),
        executable: "swarm (agent)".into(),
        handle: Handle::Remote { pid, vehicle: id, host },
        status: None,
        expected_exit: false,
        lost: None,
    })
}

/// Host `host` is lost: each of its vehicles still running is cut off from the run — the
/// world takes it out (`died <vehicle> lost: …`, see `swarm_world::LOST_PREFIX`), and it
/// is said loudly here and in processes.json. Its agent ends the processes there when it
/// misses this supervisor.
fn cut_off(procs: &mut [Proc], host: &str, why: &str) {
    let mut names = Vec::new();
    for k in 1..procs.len() {
        if procs[k].host() != host || procs[k].status.is_some() || procs[k].lost.is_some() {
            continue;
        }
        procs[k].lost = Some(why.to_string());
        procs[k].expected_exit = true;
        if let Some(id) = VehicleId::parse(&procs[k].name) {
            names.push(procs[k].name.clone());
            let line = crate::child::death_line(id, &format!("{}{why}", swarm_world::LOST_PREFIX));
            if let Some(w) = procs[0].stdin() {
                let _ = std::io::Write::write_all(w, line.as_bytes()).and_then(|()| std::io::Write::flush(w));
            }
        }
    }
    eprintln!(
        "swarm: WARNING: {why}: {} cut off from the run (lost: the others go on without them)",
        if names.is_empty() {
            "no vehicle".to_string()
        } else {
            names.join(", ")
        }
    );
}

/// Tells the world (its stdin) what the supervisor did to a vehicle's process, for the
/// recording's log; a world that is gone is no error here.
fn note(procs: &mut [Proc], id: VehicleId, text: &str) {
    let line = crate::child::note_line(id, text);
    if let Some(w) = procs.first_mut().and_then(|p| p.stdin()) {
        let _ = std::io::Write::write_all(w, line.as_bytes()).and_then(|()| std::io::Write::flush(w));
    }
}

/// How a process of the run of `prefix` ended, in words; a SIGBUS names its cause: the
/// run's barrier file cut short (by another process), or /dev/shm full.
fn describe(st: ExitStatus, prefix: &str) -> String {
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(libc::SIGBUS)) => {
            let barrier = swarm_ipc::barrier::path(prefix);
            let size = std::fs::symlink_metadata(&barrier).map(|m| m.len()).ok();
            if let Some(len) = size.filter(|&l| l != swarm_ipc::barrier::SIZE as u64) {
                return format!(
                    "killed by SIGBUS: the run's wake-up barrier {} is {len} bytes, not {}: another process cut it short",
                    barrier.display(),
                    swarm_ipc::barrier::SIZE
                );
            }
            let room = swarm_ipc::cleanup::shm_free_bytes()
                .map(|(free, total)| format!("{} KiB free of {} KiB", free / 1024, total / 1024))
                .unwrap_or_else(|| "its free space unknown".into());
            format!("killed by SIGBUS: shared memory ran out, /dev/shm has {room}")
        }
        (None, Some(s)) => match signal_name(s) {
            Some(name) => format!("killed by signal {s} ({name})"),
            None => format!("killed by signal {s}"),
        },
        _ => "unknown status".into(),
    }
}

/// The name of the signals a process is commonly ended by.
fn signal_name(s: i32) -> Option<&'static str> {
    Some(match s {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGHUP => "SIGHUP",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGILL => "SIGILL",
        libc::SIGFPE => "SIGFPE",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGXCPU => "SIGXCPU",
        _ => return None,
    })
}

/// What is known of a world that ended badly while the run went on: how it ended, the
/// last sim time it reported, and whether its results were written. A world killed by a
/// signal printed nothing of its own; one that exited with a status said why on stderr.
fn world_failed(st: ExitStatus, sim_t_s: f64, results_written: bool, prefix: &str) -> String {
    let when = format!("at sim time {sim_t_s:.1} s (the last it reported)");
    let results = if results_written {
        "after it wrote metrics.json"
    } else {
        "before it wrote its results"
    };
    if st.signal().is_some() {
        format!(
            "the world process was {} {when}, {results}; a process killed by a signal prints nothing of its own (another process or the kernel's OOM killer sent it: see `dmesg` for the latter)",
            describe(st, prefix)
        )
    } else {
        format!(
            "the world process failed ({}) {when}, {results}; see its message above",
            describe(st, prefix)
        )
    }
}

fn wait_line(
    rx: &mpsc::Receiver<WorldLine>,
    want: WorldLine,
    deadline: Instant,
    procs: &mut [Proc],
    shutdown: &AtomicBool,
    prefix: &str,
) -> anyhow::Result<()> {
    loop {
        match rx.recv_timeout(timeouts::RETRY) {
            Ok(line) if line == want => return Ok(()),
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                procs[0].wait(timeouts::STOP_GRACE);
                let st = procs[0].status;
                return Err(match st {
                    Some(st) if st.signal().is_some() => anyhow!(
                        "the world process was {} during start-up; a process killed by a signal prints nothing of its own",
                        describe(st, prefix)
                    ),
                    Some(st) => anyhow!(
                        "the world process exited during start-up ({}); see its message above",
                        describe(st, prefix)
                    ),
                    None => anyhow!("the world process closed its output during start-up and did not exit"),
                });
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        for p in procs.iter_mut().skip(1) {
            if let Some(st) = p.poll() {
                return Err(anyhow!("{} exited during start-up ({})", p.name, describe(st, prefix)));
            }
        }
        if shutdown.load(Ordering::Relaxed) {
            return Err(anyhow!("interrupted during start-up"));
        }
        if Instant::now() >= deadline {
            return Err(anyhow!("start-up timed out waiting for the world to report `{want}`"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_vehicles_read_the_compact_copy_and_user_controllers_the_toml() {
        let mut text = swarm_scenario::DEFAULT_SCENARIO.to_string();
        text.push_str("\n[controllers.ugv]\ncommand = \"/bin/true\"\n");
        let s = swarm_scenario::parse(&text, "t.toml").unwrap();
        let dir = std::env::temp_dir().join(format!("swarm-compact-run-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_compact_scenario(&s, &dir).unwrap();
        let uav = vehicle_scenario(&s, VehicleId::Uav, &dir);
        assert_eq!(uav, dir.join(COMPACT_SCENARIO));
        assert_eq!(swarm_scenario::compact::load_any(&uav).unwrap(), s);
        assert_eq!(vehicle_scenario(&s, VehicleId::Ugv(2), &dir), dir.join("scenario.toml"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_look_for_an_ended_child_reaps_none() {
        use std::time::Duration;
        let mut child = Command::new("/bin/true").spawn().unwrap();
        let t0 = std::time::Instant::now();
        while !a_child_ended() {
            assert!(t0.elapsed() < Duration::from_secs(20), "the child's end was not seen");
            std::thread::sleep(Duration::from_millis(1));
        }
        // the status is still the child's own to take
        let st = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break st;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        assert!(st.success());
    }

    #[test]
    fn the_world_and_the_vehicles_start_without_rseq_and_keep_the_users_tunables() {
        use std::ffi::{OsStr, OsString};
        let t = |u: Option<&str>| glibc_tunables(u.map(OsStr::new));
        assert_eq!(t(None), Some(OsString::from("glibc.pthread.rseq=0")));
        assert_eq!(t(Some("")), Some(OsString::from("glibc.pthread.rseq=0")));
        assert_eq!(
            t(Some("glibc.malloc.check=3")),
            Some(OsString::from("glibc.malloc.check=3:glibc.pthread.rseq=0"))
        );
        assert_eq!(t(Some("glibc.pthread.rseq=1")), None, "the user's own setting stands");
        // and the command of every child carries it (the test's environment has none)
        if std::env::var_os("GLIBC_TUNABLES").is_none() {
            for name in ["world", "ugv-3"] {
                let cmd = command(Path::new("/bin/true"), &[], name, name == "world", &[]);
                let env: Vec<_> = cmd.get_envs().collect();
                assert!(
                    env.contains(&(OsStr::new("GLIBC_TUNABLES"), Some(OsStr::new("glibc.pthread.rseq=0")))),
                    "{name}: {env:?}"
                );
            }
        }
    }
}
