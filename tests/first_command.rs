//! A new user's first command, and starts that are refused: every refusal exits 2 with a
//! message naming the option or path, and leaves no run directory; a failure after the
//! processes started leaves a run directory whose error.txt says what happened.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

/// A fresh, empty working directory: a run with no --out would create `runs/` here.
fn cwd(name: &str) -> PathBuf {
    let d = out_dir(&format!("first-{name}"));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn swarm_in(dir: &Path, args: &[&str]) -> Output {
    swarm()
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .output()
        .expect("run swarm")
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Exit status 2, the message holds every one of `names`, and `dir` holds no more than
/// `before`.
fn refused(out: &Output, names: &[&str], dir: &Path, before: &[String]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("invalid input"), "{err}");
    for n in names {
        assert!(err.contains(n), "the message does not name `{n}`: {err}");
    }
    assert_eq!(entries(dir), before, "a refused start wrote something");
}

#[test]
fn option_combinations_are_refused_before_a_run_directory_is_made() {
    let d = cwd("options");
    for (args, names) in [
        (
            &["run", "--in-process", "--mode", "realtime"][..],
            &["--in-process", "realtime"][..],
        ),
        (&["run", "--in-process", "--profile"], &["--in-process", "--profile"]),
        (&["run", "--in-process", "--trace"], &["--in-process", "--trace"]),
    ] {
        let out = swarm_in(&d, args);
        refused(&out, names, &d, &[]);
        assert!(!d.join("runs").exists(), "{args:?} made runs/");
    }
}

#[test]
fn an_out_that_is_a_file_under_a_file_or_in_proc_is_refused_naming_it() {
    let d = cwd("out");
    let file = d.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let before = entries(&d);
    for (out_arg, reason) in [
        (file.clone(), "is a file"),
        (file.join("run"), "is a file"),
        (file.join("deeper/run"), "is a file"),
        (PathBuf::from("/proc/swarm-run"), "proc"),
        (PathBuf::from("/sys/kernel/swarm-run"), "sysfs"),
    ] {
        let o = out_arg.to_str().unwrap();
        let out = swarm_in(&d, &["run", "-q", "--out", o]);
        refused(&out, &[o, reason], &d, &before);
        assert!(!out_arg.exists() || out_arg == file);
        // the same for an in-process run
        let out = swarm_in(&d, &["run", "-q", "--in-process", "--out", o]);
        refused(&out, &[o], &d, &before);
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "not a directory");
}

#[test]
fn a_scenario_name_too_long_for_a_directory_is_refused() {
    let d = cwd("long-name");
    let text = std::fs::read_to_string(thesis("kinematic-3")).unwrap();
    let long = "k".repeat(201);
    let text = text.replace("name = \"kinematic-3\"", &format!("name = \"{long}\""));
    assert!(text.contains(&long), "the thesis file names its scenario");
    std::fs::write(d.join("long.toml"), text).unwrap();
    let before = entries(&d);
    let out = swarm_in(&d, &["run", "-q", "long.toml"]);
    refused(&out, &["long.toml", "name", "200"], &d, &before);
    // and an --out whose own name is too long
    let o = "o".repeat(300);
    let out = swarm_in(&d, &["run", "-q", "--out", &o]);
    refused(&out, &["longer than"], &d, &before);
}

/// `swarm run -q --out DIR` with a vehicle wrapper, under a watchdog: (exit code, stderr).
fn run_watched(d: &Path, wrapper: &str) -> (Option<i32>, String) {
    let mut child = swarm()
        .args(["run", "-q", "--out", d.to_str().unwrap()])
        .env("SWARM_VEHICLE_WRAPPER", wrapper)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (st, _) = wait_exit(&mut child, std::time::Duration::from_secs(60));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (st.code(), err)
}

#[test]
fn a_failure_after_the_processes_started_is_said_in_error_txt() {
    // ugv-1's process is replaced by `false`: it exits 1 during start-up
    let d = out_dir("first-error-txt");
    let (code, err) = run_watched(&d, "ugv-1:false");
    assert_eq!(code, Some(1), "{err}");
    let said = std::fs::read_to_string(d.join("error.txt")).expect("error.txt says what happened");
    assert!(said.contains("ugv-1") && said.contains("start-up"), "{said}");
    assert!(err.contains("ugv-1"), "{err}");
    assert!(!d.join("metrics.json").exists());
}

#[test]
fn a_rerun_into_the_same_out_does_not_keep_the_earlier_results() {
    let d = out_dir("first-rerun");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("metrics.json"), "{\"success\": true}").unwrap();
    let (code, err) = run_watched(&d, "ugv-0:false");
    assert_eq!(code, Some(1), "{err}");
    assert!(
        !d.join("metrics.json").exists(),
        "an earlier run's metrics.json passes for this run's"
    );
    assert!(d.join("error.txt").exists());
}

#[test]
fn the_child_processes_are_the_same_executable() {
    // `cargo run` builds one binary: world and vehicles must be in it
    let help = swarm().args(["world", "--help"]).output().unwrap();
    assert!(help.status.success(), "{}", String::from_utf8_lossy(&help.stderr));
    let help = swarm().args(["vehicle", "--help"]).output().unwrap();
    assert!(help.status.success());
    // hidden from the user's help
    let top = String::from_utf8_lossy(&swarm().arg("--help").output().unwrap().stdout).into_owned();
    assert!(top.contains("run") && !top.contains("world"), "{top}");
}

#[test]
fn swarm_top_refuses_an_interval_that_is_no_number_of_seconds() {
    // (regression: `--interval-s nan` panicked)
    for bad in ["nan", "inf", "-1", "0", "1e9"] {
        let out = swarm()
            .args(["top", "--once", &format!("--interval-s={bad}")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {err}");
        assert!(
            err.contains("--interval-s") && !err.contains("panicked"),
            "{bad}: {err}"
        );
    }
}
