//! Per-process profiling (`swarm run --profile --trace`, `swarm top`): the real binary,
//! its profile.json and trace.json, and that profiling changes nothing of the run.

mod common;

use common::*;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

fn json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn files_starting(dir: &Path, prefix: &str) -> Vec<String> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

#[test]
fn profiled_lockstep_run_has_every_process_a_trace_and_the_same_trajectory() {
    let dir = out_dir("prof-k5");
    let plain = out_dir("prof-k5-plain");
    let out = run_ok(&["run", "--profile", "--trace", "--out", dir.to_str().unwrap()]);
    run_ok(&["run", "-q", "--out", plain.to_str().unwrap()]);

    // profiling changes nothing the world or the vehicles compute
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(plain.join("trajectory.csv")).unwrap();
    assert!(a.len() > 10_000);
    assert!(a == b, "the profiled trajectory differs from the unprofiled one");
    assert!(!plain.join("profile.json").exists() && !plain.join("trace.json").exists());

    // one table at the end, one row per process
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("profile (lockstep"), "{stdout}");
    for name in ["world", "uav-0", "ugv-4", "supervisor"] {
        assert!(
            stdout.lines().any(|l| l.starts_with(name)),
            "no row for {name}:\n{stdout}"
        );
    }

    // profile.json: one entry per process
    let m = metrics(&dir);
    let ticks = m["ticks"].as_u64().unwrap();
    let p = json(&dir.join("profile.json"));
    let cores = p["cores"].as_f64().unwrap();
    let entries = p["processes"].as_array().unwrap();
    let names: Vec<&str> = entries.iter().map(|e| e["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "world",
            "uav-0",
            "ugv-0",
            "ugv-1",
            "ugv-2",
            "ugv-3",
            "ugv-4",
            "supervisor"
        ]
    );
    let procs = processes(&dir);
    for (e, pr) in entries.iter().zip(&procs) {
        assert_eq!(e["pid"], pr["pid"], "{e}");
    }
    for e in entries {
        let name = e["name"].as_str().unwrap();
        let user = e["os"]["user_cpu_s"].as_f64().unwrap();
        let sys = e["os"]["sys_cpu_s"].as_f64().unwrap();
        let wall = e["wall_s"].as_f64().unwrap();
        assert!(
            user >= 0.0 && sys >= 0.0 && user + sys > 0.0,
            "{name}: CPU {user} + {sys}"
        );
        assert!(
            user + sys <= wall * cores + 0.05,
            "{name}: CPU {user} + {sys} s in {wall} s wall"
        );
        assert!(e["os"]["peak_rss_kib"].as_u64().unwrap() > 0, "{name}");
        assert!(e["os"]["peak_pss_kib"].as_u64().unwrap() > 0, "{name}");
        if name == "supervisor" {
            continue;
        }
        // every vehicle is alive all along: one control step per tick
        assert_eq!(e["steps"].as_u64(), Some(ticks), "{name}");
        assert_eq!(e["hist"]["compute"]["count"].as_u64(), Some(ticks), "{name}");
        let h = &e["hist"]["compute"];
        assert!(h["p50_us"].as_f64().unwrap() <= h["p99_us"].as_f64().unwrap());
        assert!(h["p99_us"].as_f64().unwrap() <= h["max_us"].as_f64().unwrap());
        if name == "world" {
            for k in ["physics", "radio", "wait_vehicles"] {
                assert_eq!(e["hist"][k]["count"].as_u64(), Some(ticks), "world {k}");
            }
            assert_eq!(
                e["hist"]["ipc_reply"]["count"].as_u64(),
                Some(ticks * 6),
                "world replies"
            );
        } else {
            assert_eq!(e["hist"]["lag"]["count"].as_u64(), Some(ticks), "{name}");
            assert_eq!(e["hist"]["ipc_input"]["count"].as_u64(), Some(ticks), "{name}");
            assert!(e["loop_rate_hz"].as_f64().unwrap() > 0.0);
        }
        if name.starts_with("ugv-") {
            // UGVs hear the UAV's beacons and each other: radio age at use, split
            let n = e["hist"]["radio_delay"]["count"].as_u64().unwrap();
            assert!(n > 100, "{name}: {n} radio messages");
            assert_eq!(e["hist"]["radio_transport"]["count"].as_u64(), Some(n));
            assert_eq!(e["hist"]["radio_wait_step"]["count"].as_u64(), Some(n));
            // kinematic-5: 100 ms UGV-UGV, 500 ms UAV-UGV injected delay (histograms
            // keep 2 significant digits: within 1 %)
            let d = &e["hist"]["radio_delay"];
            assert!((d["p50_us"].as_f64().unwrap() / 100_000.0 - 1.0).abs() < 0.015, "{d}");
            assert!((d["max_us"].as_f64().unwrap() / 500_000.0 - 1.0).abs() < 0.015, "{d}");
        }
    }
    // the fragments were merged and removed
    assert!(files_starting(&dir, "profile-").is_empty());
    assert!(files_starting(&dir, "trace-").is_empty());
    assert!(files_starting(&dir, "live-").is_empty());

    // trace.json: Chrome trace event format, a named row per process
    let t = json(&dir.join("trace.json"));
    let events = t["traceEvents"].as_array().expect("traceEvents array");
    let mut named = BTreeSet::new();
    let mut spans = BTreeSet::new();
    for ev in events {
        let ph = ev["ph"].as_str().expect("ph");
        assert!(ev["ts"].is_number(), "{ev}");
        let pid = ev["pid"].as_u64().expect("pid");
        match ph {
            "M" => {
                if ev["name"] == "process_name" {
                    named.insert((pid, ev["args"]["name"].as_str().unwrap().to_string()));
                }
            }
            "X" => {
                assert!(ev["dur"].as_f64().unwrap() >= 0.0);
                spans.insert((pid, ev["name"].as_str().unwrap().to_string()));
            }
            other => panic!("unexpected ph {other}"),
        }
    }
    for e in entries {
        let pid = e["pid"].as_u64().unwrap();
        let name = e["name"].as_str().unwrap().to_string();
        assert!(named.contains(&(pid, name.clone())), "no process_name for {name}");
        assert!(spans.iter().any(|(p, _)| *p == pid), "no spans of {name}");
    }
    let world_pid = entries[0]["pid"].as_u64().unwrap();
    for k in ["tick", "physics", "radio", "wait"] {
        assert!(spans.contains(&(world_pid, k.to_string())), "world has no {k} span");
    }
    let uav_pid = entries[1]["pid"].as_u64().unwrap();
    assert!(spans.contains(&(uav_pid, "step".to_string())));
}

#[test]
fn swarm_top_shows_a_live_realtime_run_and_the_profile_is_written_on_interrupt() {
    let dir = out_dir("prof-top");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime", "--profile"], &dir);
    let live = wait_for(Duration::from_secs(15), || {
        let n = files_starting(&dir, "live-");
        // every process whose row the table must show (ugv-0 was missing here once: the
        // test waited for the others only)
        [
            "live-world.json",
            "live-uav-0.json",
            "live-ugv-0.json",
            "live-ugv-1.json",
        ]
        .iter()
        .all(|f| n.iter().any(|x| x == f))
    });
    let top = swarm()
        .args(["top", "--once", dir.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    signal(&child, libc::SIGINT);
    let st = child.wait().unwrap();
    assert!(live, "no live status files in {}", dir.display());
    let text = String::from_utf8_lossy(&top.stdout);
    assert!(
        top.status.success(),
        "swarm top failed: {}",
        String::from_utf8_lossy(&top.stderr)
    );
    for name in ["world", "uav-0", "ugv-0", "ugv-1"] {
        assert!(text.lines().any(|l| l.starts_with(name)), "no row for {name}:\n{text}");
    }
    assert_eq!(st.code(), Some(130), "interrupted run");
    let p = json(&dir.join("profile.json"));
    let names: Vec<&str> = p["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["world", "uav-0", "ugv-0", "ugv-1", "supervisor"]);
    assert_eq!(p["mode"], "realtime");
    // realtime: the world ticks near the control rate (50 Hz)
    let w = &p["processes"][0];
    let rate = w["loop_rate_hz"].as_f64().unwrap();
    assert!(rate > 40.0 && rate < 60.0, "world rate {rate}");
    assert!(
        files_starting(&dir, "live-").is_empty(),
        "live files are removed at the end"
    );
}

#[test]
fn profiling_needs_processes() {
    let dir = out_dir("prof-inproc");
    let out = swarm()
        .args(["run", "--in-process", "--profile", "-q", "--out", dir.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
