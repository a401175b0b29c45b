//! What a user reads when something goes wrong: a TOML syntax or type error names the
//! file, line, column and field; a missing controller executable names the scenario file
//! and the command's line; too few open files are said as such before anything starts;
//! an early interrupt claims partial results only where metrics.json was written; a
//! world killed by a signal is said to be, with the sim time it reached. (A full disk:
//! tests/hostile.rs, which needs root for a small file system of its own.)

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

/// The default scenario's text with `from` replaced by `to` (which must be there).
fn default_with(from: &str, to: &str) -> String {
    let text = swarm_scenario::DEFAULT_SCENARIO;
    assert!(text.contains(from), "the default scenario has no `{from}`");
    text.replacen(from, to, 1)
}

/// The 1-based line of `text` that starts with `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(needle))
        .unwrap_or_else(|| panic!("no line starts with `{needle}`"))
        + 1
}

/// `swarm run FILE -q --out DIR/run` for `text` written to DIR/NAME.toml: the output,
/// the file and the run directory.
fn run_text(name: &str, text: &str) -> (Output, PathBuf, PathBuf) {
    let dir = out_dir(&format!("msg-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let run = dir.join("run");
    let out = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", run.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (out, file, run)
}

#[test]
fn toml_syntax_and_type_errors_name_file_line_column_and_field() {
    for (name, from, to, field, col, what) in [
        (
            "type",
            "d_t_m = 1.7",
            "d_t_m = \"a\"",
            "target.d_t_m",
            9,
            "invalid type: string \"a\", expected f64",
        ),
        (
            "syntax",
            "time_limit_s = 180.0",
            "time_limit_s = 18 0",
            "time.time_limit_s",
            19,
            "expected newline",
        ),
        (
            "array-of-tables",
            "heading_deg = 60.0",
            "heading_deg = [1]",
            "ugvs[1].heading_deg",
            15,
            "invalid type: sequence",
        ),
        (
            "in-an-array",
            "start_m = [-9.0, -8.0, 3.0]",
            "start_m = [-9.0, \"x\", 3.0]",
            "uav.start_m",
            18,
            "invalid type",
        ),
    ] {
        let text = default_with(from, to);
        let line = line_of(&text, to);
        let (out, file, run) = run_text(name, &text);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(
            err.contains(&format!("{}:{line}:{col}:", file.display())),
            "{name}: the message does not name {}:{line}:{col}: {err}",
            file.display()
        );
        assert!(
            err.contains(&format!("field `{field}")),
            "{name}: no field `{field}`: {err}"
        );
        assert!(err.contains(what), "{name}: {err}");
        assert!(!run.exists(), "{name}: a refused start made its run directory");
    }
}

#[test]
fn a_missing_controller_executable_names_the_scenario_file_and_line() {
    let text = format!(
        "{}\n[controllers.ugv]\ncommand = \"no/such/controller\"\n",
        swarm_scenario::DEFAULT_SCENARIO
    );
    let line = line_of(&text, "command = ");
    let (out, file, run) = run_text("missing-controller", &text);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}:{line}:1:", file.display())),
        "the message does not name {}:{line}: {err}",
        file.display()
    );
    assert!(err.contains("field `controllers.ugv.command`"), "{err}");
    assert!(err.contains("no/such/controller: No such file or directory"), "{err}");
    assert!(!run.exists());
}

/// `swarm ARGS` under `ulimit LIMIT` (a shell's), from the repository root.
fn under_ulimit(limit: &str, args: &[&str]) -> Output {
    Command::new("sh")
        .args(["-c", &format!("ulimit {limit} && exec \"$0\" \"$@\"")])
        .arg(env!("CARGO_BIN_EXE_swarm"))
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

#[test]
fn too_few_open_files_are_said_before_anything_starts() {
    let run = out_dir("msg-nofile");
    let out = under_ulimit("-n 24", &["run", "-q", "--out", run.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("too many open files (limit 24)"), "{err}");
    assert!(err.contains("ulimit -n"), "{err}");
    assert!(!err.contains("InternalFailure"), "{err}");
    assert!(!run.exists(), "a refused start made its run directory");
    // a soft limit below the need and a hard one above it: raised, and the run goes
    let run = out_dir("msg-nofile-soft");
    let out = under_ulimit(
        "-S -n 48",
        &[
            "run",
            "tests/data/short.toml",
            "-q",
            "--no-plot",
            "--out",
            run.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(metrics(&run)["success"], true);
}

#[test]
fn an_early_interrupt_claims_partial_results_only_where_metrics_were_written() {
    let mut early = 0;
    for k in 0..5 {
        let run = out_dir(&format!("msg-early-int-{k}"));
        let mut child = spawn_piped(&[], &run);
        // SIGINT as soon as the run directory exists: before the world wrote anything
        assert!(wait_for(Duration::from_secs(20), || run.exists()), "no run directory");
        signal(&child, libc::SIGINT);
        let stderr = {
            let (st, _) = wait_exit(&mut child, Duration::from_secs(30));
            assert_eq!(st.code(), Some(130), "{st}");
            let mut s = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut s).unwrap();
            s
        };
        let written = run.join("metrics.json").is_file();
        assert!(stderr.contains("interrupted"), "{stderr}");
        assert_eq!(stderr.contains("partial results are in"), written, "{stderr}");
        if !written {
            early += 1;
            assert!(
                stderr.contains(&format!(
                    "before any result was written (no metrics.json in {})",
                    run.display()
                )),
                "{stderr}"
            );
        }
        if early >= 2 {
            break;
        }
    }
    assert!(early > 0, "no interrupt came before the world wrote its metrics");
}

/// Spawns `swarm run ARGS -q --out DIR` with its standard error piped.
fn spawn_piped(args: &[&str], dir: &Path) -> std::process::Child {
    swarm()
        .arg("run")
        .args(args)
        .args(["-q", "--out", dir.to_str().unwrap()])
        .current_dir(repo())
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_world_killed_by_a_signal_is_said_to_be_with_the_sim_time_it_reached() {
    let run = out_dir("msg-world-killed");
    // realtime: the world reports its sim time as it goes, and the run lasts
    let mut child = spawn_piped(&["tests/data/short.toml", "--mode", "realtime", "--no-plot"], &run);
    let sup = child.id() as i32;
    // until the trajectory (streamed) has passed 1.5 s of sim time: the world has
    // reported its progress (every 0.5 s) by then
    let sim_time = |run: &Path| -> f64 {
        std::fs::read_to_string(run.join("trajectory.csv"))
            .ok()
            .and_then(|t| {
                t.lines()
                    .rev()
                    .find(|l| l.ends_with(",1") || l.ends_with(",0"))
                    .and_then(|l| l.split(',').next()?.parse().ok())
            })
            .unwrap_or(0.0)
    };
    assert!(
        wait_for(Duration::from_secs(60), || sim_time(&run) > 1.5),
        "the run never passed 1.5 s of sim time"
    );
    let world = children_of(sup)
        .into_iter()
        .find(|&p| comm(p) == "world")
        .expect("the world process");
    // SAFETY: signalling our child's child, a process of this test.
    unsafe {
        libc::kill(world, libc::SIGKILL);
    }
    let (st, _) = wait_exit(&mut child, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(st.code(), Some(1), "{err}");
    assert!(
        err.contains("the world process was killed by signal 9 (SIGKILL) at sim time"),
        "{err}"
    );
    assert!(err.contains("prints nothing of its own"), "{err}");
    assert!(!err.contains("see its message above"), "{err}");
    let t: f64 = err
        .split("at sim time ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .expect("a sim time");
    assert!(t > 0.0, "{err}");
    let error_txt = std::fs::read_to_string(run.join("error.txt")).unwrap_or_default();
    assert!(
        error_txt.contains("killed by signal 9 (SIGKILL)"),
        "error.txt: {error_txt}"
    );
}
