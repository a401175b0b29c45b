//! Fault injection across real OS processes: the world schedules the faults in sim
//! time, the supervisor sends the signals (SIGKILL, SIGSTOP/SIGCONT) and restarts crashed
//! vehicles; a lockstep run with faults is still the in-process run byte for byte.

mod common;

use common::*;
use std::time::Duration;

fn faults(name: &str) -> String {
    repo()
        .join("configs/faults")
        .join(format!("{name}.toml"))
        .display()
        .to_string()
}

fn run_both(name: &str) -> (std::path::PathBuf, serde_json::Value) {
    let dir = out_dir(&format!("faults-{name}"));
    let dir_in = out_dir(&format!("faults-{name}-inproc"));
    let _ = swarm()
        .args(["run", &faults(name), "-q", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let _ = swarm()
        .args([
            "run",
            &faults(name),
            "-q",
            "--in-process",
            "--out",
            dir_in.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(dir_in.join("trajectory.csv")).unwrap();
    assert!(a == b, "{name}: processes and in-process runs differ");
    let m = metrics(&dir);
    // the faults did not push anyone off the futex barrier: a restarted vehicle joins
    // it again with its hello, a frozen or killed one is only not waited for
    let w = &m["wakeups"];
    assert!(w["barrier_ticks"].as_u64().unwrap() > 0, "{name}: {w}");
    assert_eq!(w["input_events"], 0, "{name}: {w}");
    println!("{name}: {m}");
    (dir, m)
}

fn record<'a>(procs: &'a [serde_json::Value], name: &str) -> Vec<&'a serde_json::Value> {
    procs.iter().filter(|p| p["name"] == name).collect()
}

#[test]
fn kill_ugv2_at_30_s_the_four_others_reform() {
    let (dir, m) = run_both("kinematic-5-kill-ugv2");
    assert_eq!(m["success"], true);
    assert_eq!(m["n_ugvs_alive"], 4);
    assert_eq!(m["overlaps"], 0);
    assert!(m["spacing_error_max_deg"].as_f64().unwrap() <= 5.0);
    let procs = processes(&dir);
    let ugv2 = record(&procs, "ugv-2");
    assert_eq!(ugv2.len(), 1);
    assert_eq!(ugv2[0]["signal"], 9);
    assert_eq!(ugv2[0]["by_fault"], true);
}

#[test]
fn a_frozen_ugv_is_stopped_and_continued_and_rejoins() {
    let (dir, m) = run_both("kinematic-5-freeze-ugv1");
    assert_eq!(m["success"], true);
    // The thawed UGV's backlog (up to its inbox capacity, 4·6 + 16) is due in one tick: a
    // radio frame beyond the frame's initial slice of 2·6 messages, which the world's
    // frame publisher grows for (and the run is still the in-process one).
    let frames = &m["radio_frames"];
    assert!(frames["max_messages"].as_u64().unwrap() > 12, "{frames}");
    let procs = processes(&dir);
    assert!(procs.iter().all(|p| p["exit_code"] == 0), "{procs:?}");
}

#[test]
fn a_crashed_ugv_is_restarted_and_rejoins() {
    let (dir, m) = run_both("kinematic-5-crash-restart");
    assert_eq!(m["success"], true);
    let procs = processes(&dir);
    let ugv0 = record(&procs, "ugv-0");
    assert_eq!(ugv0.len(), 2, "{ugv0:?}");
    assert_eq!(ugv0[0]["by_fault"], true);
    assert_eq!(ugv0[1]["exit_code"], 0);
    assert_ne!(ugv0[0]["pid"], ugv0[1]["pid"]);
}

#[test]
fn past_the_restart_limit_the_run_fails_with_a_clear_message() {
    let dir = out_dir("faults-limit");
    let out = swarm()
        .args([
            "run",
            &faults("kinematic-5-crash-limit"),
            "-q",
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("ugv-0 crashed 4 times") && err.contains("restart limit is 3"),
        "{err}"
    );
    let m = metrics(&dir);
    assert_eq!(m["end_reason"], "failed");
    assert_eq!(record(&processes(&dir), "ugv-0").len(), 4, "three restarts");
}

#[test]
fn a_vehicle_stopped_by_hand_is_noticed_within_two_periods_and_recovers() {
    // realtime: the world notices silence on the wall clock
    let dir = out_dir("silent");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime"], &dir);
    let sup = child.id() as i32;
    let mut ugv = None;
    assert!(wait_for(Duration::from_secs(10), || {
        ugv = children_of(sup).into_iter().find(|p| comm(*p) == "ugv-1");
        ugv.is_some() && trajectory_rows(&dir) > 0
    }));
    let pid = ugv.unwrap();
    // well into the run: about 2.7 s of trajectory (10 rows/s for each of 3 vehicles)
    assert!(wait_for(Duration::from_secs(20), || trajectory_rows(&dir) > 80));
    unsafe {
        libc::kill(pid, libc::SIGSTOP);
    }
    // the fault itself: a stop of 0.6 s wall (not a wait for anything)
    std::thread::sleep(Duration::from_millis(600));
    unsafe {
        libc::kill(pid, libc::SIGCONT);
    }
    let status = child.wait().unwrap();
    assert!(status.success());
    let m = metrics(&dir);
    let ev: Vec<(f64, String)> = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-1")
        .map(|e| (e["t_s"].as_f64().unwrap(), e["event"].as_str().unwrap().to_string()))
        .collect();
    println!("{ev:?}");
    // Pairs of silent → recovered (a loaded machine may add short ones of its own). The
    // SIGSTOP of 0.6 s wall ≈ 0.6 s sim in realtime, noticed after 2 periods (40 ms):
    // one episode lasts about 0.56 s.
    let gaps: Vec<f64> = ev
        .windows(2)
        .filter(|w| w[0].1 == "silent" && w[1].1 == "recovered")
        .map(|w| w[1].0 - w[0].0)
        .collect();
    assert!(gaps.iter().any(|g| *g > 0.3 && *g < 0.8), "episodes {gaps:?}");
    assert_eq!(m["success"], true, "{m}");
}

#[test]
fn a_lockstep_vehicle_stopped_by_hand_misses_its_deadline_recovers_and_stalls_nothing() {
    // lockstep on the futex barrier: the world waits 2 s for the stopped vehicle, records
    // a missed deadline, goes on without it, and takes it back when it answers again
    let dir = out_dir("lockstep-stopped");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("long.toml");
    let text = std::fs::read_to_string(repo().join("tests/data/short.toml"))
        .unwrap()
        .replace(
            "time_limit_s = 40.0",
            "time_limit_s = 3000.0\nstop_on_formation = false\nstall_timeout_s = 5000.0",
        );
    std::fs::write(&file, text).unwrap();
    let run = dir.join("run");
    let mut child = spawn_run(&[file.to_str().unwrap()], &run);
    let sup = child.id() as i32;
    let mut ugv = None;
    assert!(wait_for(Duration::from_secs(20), || {
        ugv = children_of(sup).into_iter().find(|p| comm(*p) == "ugv-1");
        ugv.is_some() && trajectory_rows(&run) > 30
    }));
    let pid = ugv.unwrap();
    // SAFETY: signalling a child of our child.
    unsafe {
        libc::kill(pid, libc::SIGSTOP);
    }
    // the fault itself: a stop of 2.5 s wall, past the 2 s deadline (not a wait for anything)
    std::thread::sleep(Duration::from_millis(2500));
    let rows = trajectory_rows(&run);
    // SAFETY: as above.
    unsafe {
        libc::kill(pid, libc::SIGCONT);
    }
    // the run went on without it, and goes on with it
    assert!(wait_for(Duration::from_secs(30), || trajectory_rows(&run) > rows + 300));
    signal(&child, libc::SIGINT);
    let (status, _) = wait_exit(&mut child, Duration::from_secs(20));
    println!("{status}");
    let m = metrics(&run);
    let ev: Vec<String> = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-1")
        .map(|e| e["event"].as_str().unwrap().to_string())
        .collect();
    let missed = ev.iter().position(|e| e == "missed_deadline");
    assert!(missed.is_some(), "{ev:?}");
    assert!(ev[missed.unwrap()..].iter().any(|e| e == "recovered"), "{ev:?}");
    let w = &m["wakeups"];
    assert!(w["barrier_ticks"].as_u64().unwrap() > 0, "{w}");
    assert_eq!(w["input_events"], 0, "{w}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_realtime_world_stopped_for_3_s_skips_the_missed_ticks_instead_of_a_burst() {
    let dir = out_dir("world-stopped");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime", "--trace"], &dir);
    let sup = child.id() as i32;
    let mut world = None;
    assert!(wait_for(Duration::from_secs(20), || {
        world = children_of(sup).into_iter().find(|p| comm(*p) == "world");
        world.is_some() && trajectory_rows(&dir) > 30
    }));
    let pid = world.unwrap();
    // SAFETY: signalling a child of our child.
    unsafe {
        libc::kill(pid, libc::SIGSTOP);
    }
    // the fault itself: a stop of 3 s wall (not a wait for anything)
    std::thread::sleep(Duration::from_secs(3));
    // SAFETY: as above.
    unsafe {
        libc::kill(pid, libc::SIGCONT);
    }
    let (status, _) = wait_exit(&mut child, Duration::from_secs(120));
    assert!(status.success(), "{status}");
    let m = metrics(&dir);
    let stalls = m["world_stalls"].as_array().cloned().unwrap_or_default();
    println!("stalls: {stalls:?}");
    // one stall of about 3 s: about 150 periods of 20 ms skipped (a loaded machine may
    // add short ones of its own)
    let long: Vec<&serde_json::Value> = stalls
        .iter()
        .filter(|s| s["missed_ticks"].as_u64().unwrap_or(0) >= 100)
        .collect();
    assert_eq!(long.len(), 1, "{stalls:?}");
    let (from, to) = (long[0]["from_s"].as_f64().unwrap(), long[0]["to_s"].as_f64().unwrap());
    assert!(to - from > 2.5 && to - from < 4.0, "{from} → {to}");
    assert!(
        m["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["vehicle"] == "world" && e["event"].as_str().unwrap_or("").starts_with("world_stalled")),
        "no world_stalled event"
    );
    // no burst: the world's ticks (its trace) never come more than 2 to a 20 ms window
    let trace: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("trace.json")).unwrap()).unwrap();
    let events = trace.as_array().or_else(|| trace["traceEvents"].as_array()).unwrap();
    let mut ticks: Vec<f64> = events
        .iter()
        .filter(|e| e["name"] == "tick" && e["pid"].as_i64() == Some(i64::from(pid)))
        .filter_map(|e| e["ts"].as_f64())
        .collect();
    ticks.sort_by(f64::total_cmp);
    assert!(ticks.len() > 500, "{} ticks in the trace", ticks.len());
    let most = ticks
        .iter()
        .enumerate()
        .map(|(k, &t)| ticks[k..].iter().take_while(|&&u| u - t < 20_000.0).count())
        .max()
        .unwrap();
    assert!(most <= 2, "{most} ticks in one 20 ms window");
}
