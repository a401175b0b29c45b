//! Helpers of the end-to-end tests: run the real binaries, wait for conditions (never
//! sleep and hope), inspect processes and shared memory.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub fn swarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_swarm"))
}

/// `swarm vehicle …`: a vehicle process, as the supervisor starts it.
pub fn vehicle() -> Command {
    let mut c = swarm();
    c.arg("vehicle");
    c
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn thesis(name: &str) -> PathBuf {
    repo().join("configs/thesis").join(format!("{name}.toml"))
}

/// A fresh output directory under the target dir (removed first).
pub fn out_dir(name: &str) -> PathBuf {
    let d = repo().join("target/e2e").join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `swarm run FILE --in-process` into `dir`, which must succeed.
pub fn run_in_process(file: &Path, dir: &Path) -> Output {
    run_ok(&[
        "run",
        file.to_str().expect("utf-8 path"),
        "--in-process",
        "-q",
        "--out",
        dir.to_str().expect("utf-8 path"),
    ])
}

pub fn run_ok(args: &[&str]) -> Output {
    let out = swarm().args(args).stdin(Stdio::null()).output().expect("run swarm");
    assert!(
        out.status.success(),
        "swarm {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn metrics(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics.json parses")
}

pub fn processes(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("processes.json")).expect("processes.json");
    serde_json::from_str(&text).expect("processes.json parses")
}

/// Polls `cond` every 10 ms until it holds or `timeout` passes.
pub fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

/// Waits for `child` to exit, under a watchdog: after `limit` it is killed and the test
/// fails (a hang is a failure, never a wait forever). Returns the status and how long it
/// took (a figure to print, not to assert on: the machines are shared).
pub fn wait_exit(child: &mut Child, limit: Duration) -> (std::process::ExitStatus, Duration) {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().expect("wait") {
            return (st, t0.elapsed());
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("watchdog: the process did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether `pid` is a live (not zombie) process.
pub fn pid_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => {
            let state = s.rsplit(')').next().and_then(|r| r.split_whitespace().next());
            !matches!(state, Some("Z") | Some("X"))
        }
        Err(_) => false,
    }
}

/// Direct children of `pid` (from /proc).
pub fn children_of(pid: i32) -> Vec<i32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        if let Ok(s) = std::fs::read_to_string(format!("/proc/{p}/stat")) {
            let rest: Vec<&str> = s.rsplit(')').next().unwrap_or("").split_whitespace().collect();
            if rest.get(1).and_then(|v| v.parse::<i32>().ok()) == Some(pid) {
                out.push(p);
            }
        }
    }
    out
}

/// The process name (`comm`) of `pid`.
pub fn comm(pid: i32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .unwrap_or_default()
        .trim()
        .to_string()
}

/// Files of a supervisor's runs (prefix `swarm_<pid>_`) in /dev/shm and in this user's
/// root of runs (`/dev/shm/swarm-<uid>/`), links not followed.
pub fn shm_of_supervisor(pid: u32) -> Vec<PathBuf> {
    let prefix = format!("swarm_{pid}_");
    let mut out = Vec::new();
    // SAFETY: getuid has no preconditions.
    let root = PathBuf::from(format!("/dev/shm/swarm-{}", unsafe { libc::getuid() }));
    let mut stack = vec![(PathBuf::from("/dev/shm"), 0), (root, 4)];
    while let Some((d, depth)) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
            if is_dir && depth > 0 {
                stack.push((e.path(), depth - 1));
            } else if !is_dir && e.file_name().to_string_lossy().starts_with(&prefix) {
                out.push(e.path());
            }
        }
    }
    out
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: signalling our own child.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// Number of data rows in a trajectory.csv.
pub fn trajectory_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("trajectory.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Starts `swarm run <args> -q --out <dir>` in the background, from the repository root.
pub fn spawn_run(args: &[&str], dir: &Path) -> Child {
    swarm()
        .arg("run")
        .args(args)
        .args(["-q", "--out", dir.to_str().expect("utf-8 path")])
        .current_dir(repo())
        .stdin(Stdio::null())
        .spawn()
        .expect("start swarm")
}

/// The in-process run of `file` with the example user controller goto-slot driving the
/// UGVs and the thesis's UAV (tests/controllers.rs, tests/python.rs).
pub fn goto_slot_in_process(file: &Path) -> swarm_world::Metrics {
    let s = swarm_scenario::load(file).expect("scenario");
    swarm_world::run_in_process_with(
        &s,
        Box::new(goto_slot::with_thesis_uav),
        &std::sync::atomic::AtomicBool::new(false),
        &mut swarm_world::stepper::NullObserver,
    )
    .expect("in-process run")
}

/// Every UGV of run directory `run` died once without a scheduled fault (exit status
/// `code`) and was restarted once: two processes, the first exiting `code`, the second 0.
pub fn assert_every_ugv_restarted_once(run: &Path, n_ugvs: usize, code: i64) {
    let m = metrics(run);
    let events = m["events"].as_array().unwrap();
    let procs = processes(run);
    for k in 0..n_ugvs {
        let name = format!("ugv-{k}");
        let of = |what: &str| {
            events
                .iter()
                .filter(|e| e["vehicle"] == name.as_str() && e["event"].as_str().unwrap().starts_with(what))
                .count()
        };
        assert_eq!(
            of(&format!("died without a scheduled fault (exit status {code})")),
            1,
            "{name}: {events:?}"
        );
        assert_eq!(of("restart"), 1, "{name}: {events:?}");
        let runs: Vec<_> = procs.iter().filter(|p| p["name"] == name.as_str()).collect();
        assert_eq!(runs.len(), 2, "{runs:?}");
        assert_eq!(runs[0]["exit_code"], code);
        assert_eq!(runs[1]["exit_code"], 0);
    }
}

const SETUP: &str =
    "run `bash scripts/python-env.sh` in the repository root (it creates .venv with iceoryx2==0.10.0 and mcap==1.6.0)";

/// .venv/bin/python, checked to import iceoryx2 and mcap (the Python reader of run.mcap).
/// Where it is missing, the test sets it up first with scripts/python-env.sh (once per
/// test binary, under the script's lock when several binaries start at once: the
/// README's test command needs nothing else on a fresh clone but Python ≥ 3.11 with venv
/// and the package index); where that fails, the test fails saying how to set it up.
pub fn python() -> PathBuf {
    static SETUP_ONCE: std::sync::Once = std::sync::Once::new();
    let py = repo().join(".venv/bin/python");
    let imports = |py: &Path| {
        Command::new(py)
            .args(["-c", "import iceoryx2, mcap.reader, swarm_vehicle"])
            .stdin(Stdio::null())
            .output()
            .is_ok_and(|o| o.status.success())
    };
    SETUP_ONCE.call_once(|| {
        if !imports(&py) {
            let out = Command::new("bash")
                .arg(repo().join("scripts/python-env.sh"))
                .current_dir(repo())
                .stdin(Stdio::null())
                .output()
                .expect("run scripts/python-env.sh");
            eprintln!(
                "scripts/python-env.sh: {}\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    });
    assert!(py.is_file(), "{} is missing: {SETUP}", py.display());
    let out = Command::new(&py)
        .args(["-c", "import iceoryx2, mcap.reader"])
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("{} does not start ({e}): {SETUP}", py.display()));
    assert!(
        out.status.success(),
        "{} cannot import iceoryx2 and mcap ({}): {SETUP}",
        py.display(),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    py
}

const NODE_SETUP: &str =
    "run `bash scripts/node-env.sh` in the repository root (it needs Node.js ≥ 18 with npm and the npm registry)";

/// tests/js with its node_modules: the independent readers (the official Foxglove
/// WebSocket client, the MCAP reader, Foxglove's JSON Schemas), set up by
/// scripts/node-env.sh (once per test binary, under the script's lock; a no-op when
/// node_modules was made from the same lock file). Where that fails, the test fails
/// saying why.
pub fn node_readers() -> PathBuf {
    static SETUP: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let done = SETUP.get_or_init(|| {
        let out = Command::new("bash")
            .arg(repo().join("scripts/node-env.sh"))
            .current_dir(repo())
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("bash does not start: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    });
    if let Err(e) = done {
        panic!("scripts/node-env.sh failed: {e}\n{NODE_SETUP}");
    }
    repo().join("tests/js")
}

/// `node tests/js/<script> <args>`, after [`node_readers`].
pub fn node_script(script: &str, args: &[&str]) -> Output {
    let dir = node_readers();
    Command::new("node")
        .arg(dir.join(script))
        .args(args)
        .current_dir(&dir)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("node does not start ({e}): {NODE_SETUP}"))
}
