//! Users' own controllers (README, "Your own controller"): the example crate
//! examples/goto-slot drives the UGVs of configs/controllers/goto-slot.toml as its own
//! vehicle executable while the UAV stays the thesis's. Its lockstep run as processes is
//! bit-for-bit its in-process run (the controller linked in as a library), a controller
//! that panics is restarted under the scenario's restart policy, and a scenario naming a
//! command that is not there, or a user controller in-process, is refused before anything
//! is written.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::Stdio;

/// target/<profile>/goto-slot, the example controller's executable: built beside the
/// test binary by `cargo test --workspace` (the goto-slot crate's own tests need it), and
/// built here when this test binary runs alone (`--test controllers`), once, under
/// cargo's own lock of the target directory.
fn goto_slot_exe() -> PathBuf {
    static BUILT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let swarm = Path::new(env!("CARGO_BIN_EXE_swarm"));
    let exe = swarm.with_file_name("goto-slot");
    let built = BUILT.get_or_init(|| {
        if exe.is_file() {
            return Ok(());
        }
        let profile_dir = swarm.parent().expect("the profile's directory");
        let target = profile_dir.parent().expect("the target directory");
        let profile = profile_dir.file_name().and_then(|p| p.to_str()).unwrap_or("debug");
        let profile = if profile == "debug" { "dev" } else { profile };
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = std::process::Command::new(cargo)
            .args(["build", "-p", "goto-slot", "--bin", "goto-slot", "--profile", profile])
            .arg("--target-dir")
            .arg(target)
            .current_dir(repo())
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("cargo does not start: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    });
    if let Err(e) = built {
        panic!("cannot build {}: {e}", exe.display());
    }
    assert!(exe.is_file(), "{} is missing after its build", exe.display());
    exe
}

/// configs/controllers/goto-slot.toml with the command made absolute and `extra` appended
/// to the controller's params, written into `dir`.
fn scenario(dir: &Path, params_extra: &str, tail: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/controllers/goto-slot.toml")).unwrap();
    let exe = goto_slot_exe();
    let text = text.replace(
        "command = \"target/release/goto-slot\"",
        &format!("command = {:?}", exe.display().to_string()),
    );
    assert!(text.contains(&exe.display().to_string()));
    let text = format!("{text}{params_extra}\n{tail}");
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("goto-slot.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn the_example_controller_runs_as_processes_and_equals_its_in_process_run() {
    let dir = out_dir("goto-slot");
    let file = scenario(&dir, "", "");
    let run = dir.join("run");
    run_ok(&["run", file.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()]);
    let m = metrics(&run);
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(m["end_reason"], "formation");
    // the UGVs were goto-slot's processes, the UAV and the world swarm's
    let procs = processes(&run);
    for p in &procs {
        let name = p["name"].as_str().unwrap();
        let exe = p["executable"].as_str().unwrap();
        if name.starts_with("ugv-") {
            assert!(exe.ends_with("/goto-slot"), "{p}");
        } else {
            assert!(exe.ends_with("/swarm"), "{p}");
        }
    }
    assert_eq!(procs.len(), 7);
    // user radio messages went over the air: the consensus (one per UGV per 0.1 s) on top
    // of the statuses, both counted on the UGV → UGV link
    let sent = m["links"]["ugv_to_ugv"]["sent"].as_u64().unwrap();
    let sim = m["sim_time_s"].as_f64().unwrap();
    assert!(
        sent as f64 > 2.0 * 5.0 * 4.0 * (sim - 20.0) * 10.0 * 0.9,
        "sent {sent} in {sim} s"
    );
    let here = goto_slot_in_process(&file);
    assert!(here.success);
    assert_eq!(
        m["state_digest"].as_str().unwrap(),
        here.state_digest,
        "processes vs in-process"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_user_controller_that_panics_is_restarted_under_the_restart_policy() {
    let dir = out_dir("goto-slot-panic");
    let file = scenario(
        &dir,
        "panic_at_s = 20.0",
        "[restart]\npolicy = \"on-failure\"\nmax_restarts = 1\nwindow_s = 60.0\nbackoff_s = 0.5\n",
    );
    let run = dir.join("run");
    let out = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let m = metrics(&run);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}\n{m}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(m["success"], true, "{m}");
    assert_every_ugv_restarted_once(&run, 5, 101);
    // without a restart policy the same panic fails the run, loudly
    let file = scenario(&dir, "panic_at_s = 20.0", "");
    let run = dir.join("run-never");
    let out = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("died without a scheduled fault"), "{err}");
    assert!(run.join("error.txt").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_command_or_a_user_controller_in_process_is_refused_before_anything_is_written() {
    let dir = out_dir("goto-slot-refused");
    let file = scenario(&dir, "", "");
    let text = std::fs::read_to_string(&file).unwrap();
    let missing = dir.join("missing.toml");
    std::fs::write(
        &missing,
        text.replace(&goto_slot_exe().display().to_string(), "/nonexistent/goto-slot"),
    )
    .unwrap();
    for (args, want) in [
        (vec!["run", missing.to_str().unwrap()], "controllers.ugv.command"),
        (vec!["run", file.to_str().unwrap(), "--in-process"], "in-process"),
    ] {
        let run = dir.join("out");
        let mut a = args.clone();
        a.extend(["--out", run.to_str().unwrap()]);
        let out = swarm().args(&a).stdin(Stdio::null()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!run.exists(), "{args:?}: something was written");
    }
    // a parameter the controller does not know fails its build, naming it
    let bad = scenario(&dir, "galn = 2.0", "");
    let run = dir.join("bad-param");
    let out = swarm()
        .args(["run", bad.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown parameter `galn`"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_user_controller_that_hangs_misses_its_deadline_and_the_run_still_ends_cleanly() {
    let dir = out_dir("goto-slot-hang");
    let exe = goto_slot_exe();
    let file = scenario(
        &dir,
        "",
        &format!(
            "[controllers.\"ugv-2\"]\ncommand = {:?}\n[controllers.\"ugv-2\".params]\nhang_at_s = 20.0\n",
            exe.display().to_string()
        ),
    );
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("time_limit_s = 120.0", "time_limit_s = 120.0\nstall_timeout_s = 10.0");
    std::fs::write(&file, text).unwrap();
    let run = dir.join("run");
    let child = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    // the run completed (its mission failed): exit 0, the outcome in metrics.json
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let m = metrics(&run);
    assert_eq!(m["success"], false);
    assert_eq!(m["end_reason"], "stalled", "{m}");
    let stalled = m["stalled"].as_array().unwrap();
    assert!(stalled.iter().any(|s| s["vehicle"] == "ugv-2"), "{stalled:?}");
    let events = m["events"].as_array().unwrap();
    let missed = events
        .iter()
        .find(|e| e["vehicle"] == "ugv-2" && e["event"] == "missed_deadline")
        .unwrap_or_else(|| panic!("no missed deadline: {events:?}"));
    assert!((missed["t_s"].as_f64().unwrap() - 20.0).abs() < 0.05, "{missed}");
    // the deadline held on the futex barrier (the user's Rust vehicles join it too)
    let w = &m["wakeups"];
    assert!(w["barrier_ticks"].as_u64().unwrap() > 0, "{w}");
    assert_eq!(w["input_events"], 0, "{w}");
    // the others went on: parked in their slots
    assert!(m["sim_time_s"].as_f64().unwrap() > 30.0);
    // the hung process was killed at the end, nothing of the run is left
    for p in processes(&run) {
        let pid = p["pid"].as_i64().unwrap() as i32;
        assert!(!pid_alive(pid), "{p} still alive");
        if p["name"] == "ugv-2" {
            assert_eq!(p["signal"], 9, "{p}");
        }
    }
    assert!(shm_of_supervisor(pid).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
