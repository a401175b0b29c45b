//! Onboard computers as real processes: a CPU budget through a cgroup throttles the
//! vehicle's process (figures in metrics.json), in realtime it misses its deadlines, in
//! lockstep the results stay bit for bit; a cpu_throttle fault comes and goes; no cgroup
//! is left after a run or after a killed supervisor; where cgroups cannot be written the
//! run is refused before anything starts.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

/// kinematic-5 for `time_limit_s`, with `extra` TOML appended.
fn scenario(name: &str, time_limit_s: f64, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(thesis("kinematic-5")).unwrap();
    let text = text.replace("time_limit_s = 180.0", &format!("time_limit_s = {time_limit_s}"));
    let path = out_dir(name).with_extension("toml");
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

/// The cgroups left by the runs of supervisor `pid` (none may be, once it has ended).
fn cgroups_of(pid: u32) -> Vec<PathBuf> {
    swarm_supervisor::cgroup::leftover_cgroups()
        .into_iter()
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("swarm_{pid}_"))
        })
        .collect()
}

/// `swarm run FILE -q --out DIR ARGS`: its output, and the supervisor's pid.
fn run(file: &Path, args: &[&str], dir: &Path) -> (std::process::Output, u32) {
    let mut a = vec!["run", file.to_str().unwrap(), "-q", "--out", dir.to_str().unwrap()];
    a.extend(args);
    let child = swarm()
        .args(&a)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    (child.wait_with_output().unwrap(), pid)
}

#[test]
fn a_cpu_budget_throttles_its_vehicle_and_in_realtime_it_misses_deadlines() {
    let file = scenario(
        "cpu-realtime",
        4.0,
        "[compute.\"ugv-1\"]\ncpu = 0.05\nstep_cpu_us = 3000.0\n",
    );
    let dir = out_dir("cpu-realtime");
    let (out, pid) = run(&file, &["--mode", "realtime"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    if let Err(why) = swarm_supervisor::cgroup::available() {
        // no writable cgroup here: refused before anything started (exit 1: a machine
        // that cannot take the run), saying why
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("need a writable cgroup") && stderr.contains("nothing was started"),
            "{why}: {stderr}"
        );
        assert!(!dir.join("metrics.json").exists());
        return;
    }
    // (a run that misses deadlines does not form in 4 s: exit 1, its results written)
    assert!(matches!(out.status.code(), Some(0) | Some(1)), "{stderr}");
    let m = metrics(&dir);
    let cpu = &m["cpu"]["ugv-1"];
    assert_eq!(cpu["budget"], 0.05, "{m}");
    assert!(cpu["nr_throttled"].as_u64().unwrap() > 0, "{cpu}");
    assert!(
        cpu["throttled_usec"].as_u64().unwrap() > 100_000,
        "held back for a good part of 4 s: {cpu}"
    );
    assert!(m["cpu"].get("ugv-0").is_none(), "only budgeted vehicles: {}", m["cpu"]);
    let silent = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-1" && e["event"] == "silent")
        .count();
    // (1 ms of CPU per 20 ms for a 3 ms step: it cannot answer more than one step in
    // three, however idle the machine; the others' silences depend on the machine's load)
    assert!(silent >= 5, "it misses its deadlines: {silent} silences");
    assert!(cgroups_of(pid).is_empty(), "{:?}", cgroups_of(pid));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&file);
}

#[test]
fn in_lockstep_a_budget_and_a_throttle_cost_wall_time_only() {
    if swarm_supervisor::cgroup::available().is_err() {
        return; // (the refusal is the realtime test's)
    }
    // (200 µs of CPU a step on 1 ms per 20 ms: throttled whenever the world runs more
    // than 250 ticks a second, which lockstep does)
    let budget = "[compute.\"ugv-1\"]\ncpu = 0.05\nstep_cpu_us = 200.0\n\n[[faults]]\nkind = \"cpu_throttle\"\nvehicle = \"ugv-3\"\nat_s = 2.0\nduration_s = 4.0\ncpu = 0.05\n";
    let file = scenario("cpu-lockstep", 12.0, budget);
    let plain = scenario("cpu-lockstep-plain", 12.0, "");
    let (a, b) = (out_dir("cpu-lockstep"), out_dir("cpu-lockstep-plain"));
    let (out, pid) = run(&file, &["--record"], &a);
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (out, _) = run(&plain, &[], &b);
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (ma, mb) = (metrics(&a), metrics(&b));
    assert_eq!(
        ma["state_digest"], mb["state_digest"],
        "the world waits: the same run bit for bit"
    );
    assert!(
        ma["cpu"]["ugv-1"]["nr_throttled"].as_u64().unwrap() > 0,
        "{}",
        ma["cpu"]
    );
    assert!(ma["cpu"].get("ugv-3").is_some(), "{}", ma["cpu"]);
    let events: Vec<(f64, String)> = ma["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-3")
        .map(|e| (e["t_s"].as_f64().unwrap(), e["event"].as_str().unwrap().to_string()))
        .collect();
    assert_eq!(
        events,
        vec![
            (2.0, "cpu_throttle (0.05 of a core)".to_string()),
            (6.0, "cpu_throttle ended".to_string())
        ]
    );
    // the supervisor's account in the recording's log: the budget given and taken back
    let rec = swarm_record::Recording::open(&a.join("run.mcap")).unwrap();
    let log: Vec<String> = rec
        .decode::<serde_json::Value>("/log")
        .unwrap()
        .into_iter()
        .filter(|(_, v)| v["name"] == "ugv-3")
        .map(|(_, v)| v["message"].as_str().unwrap_or("").to_string())
        .collect();
    assert!(
        log.iter()
            .any(|l| l.starts_with("supervisor: CPU budget 0.05 of a core")),
        "{log:?}"
    );
    assert!(log.iter().any(|l| l == "supervisor: no CPU budget"), "{log:?}");
    assert!(cgroups_of(pid).is_empty(), "{:?}", cgroups_of(pid));
    // --in-process cannot give a process a budget: refused, naming why
    let (out, _) = run(&file, &["--in-process"], &out_dir("cpu-in-process"));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--in-process"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_file(&plain);
}

#[test]
fn a_killed_supervisors_run_leaves_no_cgroup() {
    if swarm_supervisor::cgroup::available().is_err() {
        return;
    }
    let file = scenario("cpu-kill", 60.0, "[compute.ugv]\ncpu = 0.5\n");
    let dir = out_dir("cpu-kill");
    let mut child = swarm()
        .args([
            "run",
            file.to_str().unwrap(),
            "--mode",
            "realtime",
            "-q",
            "--out",
            dir.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let sup = child.id();
    assert!(
        wait_for(Duration::from_secs(15), || children_of(sup as i32).len() == 7
            && !cgroups_of(sup).is_empty()),
        "the run did not start with its cgroup"
    );
    signal(&child, libc::SIGKILL);
    let _ = child.wait();
    // its world, the last of the run, removes the run's cgroups (or the next run's orphan
    // clean-up, when another test's run comes first)
    assert!(
        wait_for(Duration::from_secs(15), || cgroups_of(sup).is_empty()),
        "{:?}",
        cgroups_of(sup)
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&file);
}

#[test]
fn where_no_cgroup_can_be_written_the_run_is_refused_before_anything_starts() {
    let file = scenario("cpu-refused", 4.0, "[compute.\"ugv-1\"]\ncpu = 0.2\n");
    let dir = out_dir("cpu-refused");
    let out = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", dir.to_str().unwrap()])
        .env(swarm_supervisor::cgroup::CGROUP_ENV, "/proc")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("need a writable cgroup with the cpu controller: /proc (named by SWARM_CGROUP) is no cgroup")
            && stderr.contains("nothing was started"),
        "{stderr}"
    );
    assert!(!dir.join("metrics.json").exists() && !dir.join("processes.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&file);
}
