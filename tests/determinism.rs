//! Determinism at the bit level: for every scenario under configs/, the digest of every
//! body's f64 bits at every tick (`state_digest`) and of every figure of metrics.json is
//! the same in-process and as processes, from one run to the next, and as recorded in
//! tests/data/digests.txt (the blessed results; a change of the
//! models that changes results on purpose rewrites it with SWARM_BLESS=1 and says so).

mod common;

use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;

fn scenarios() -> Vec<PathBuf> {
    let mut v = Vec::new();
    for d in ["configs/thesis", "configs/faults"] {
        for e in std::fs::read_dir(repo().join(d)).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "toml") {
                v.push(e.path());
            }
        }
    }
    v.sort();
    assert!(v.len() >= 13, "{v:?}");
    v
}

/// (state digest, metrics digest, trajectory.csv) of one lockstep run of `file`.
fn run(file: &Path, in_process: bool, tag: &str) -> (String, String, String) {
    let stem = file.file_stem().unwrap().to_string_lossy().into_owned();
    let dir = out_dir(&format!("digest-{stem}-{tag}"));
    let mut cmd = swarm();
    cmd.args(["run", file.to_str().unwrap(), "-q", "--out", dir.to_str().unwrap()]);
    if in_process {
        cmd.arg("--in-process");
    }
    let out = cmd.stdin(Stdio::null()).output().unwrap();
    // a run that a fault ends (a restart limit) exits 1 and still writes its metrics
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "{stem} {tag}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    let m: swarm_world::Metrics = serde_json::from_str(&text).unwrap();
    assert_eq!(m.state_digest.len(), 16, "{stem}: {}", m.state_digest);
    let traj = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (m.state_digest.clone(), m.digest(), traj)
}

fn recorded() -> BTreeMap<String, (String, String)> {
    let text = std::fs::read_to_string(repo().join("tests/data/digests.txt")).unwrap_or_default();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            (w[0].to_string(), (w[1].to_string(), w[2].to_string()))
        })
        .collect()
}

#[test]
fn every_scenario_is_bit_for_bit_the_same_in_process_as_processes_and_as_recorded() {
    let bless = std::env::var_os("SWARM_BLESS").is_some();
    let want = recorded();
    let mut got = BTreeMap::new();
    let mut wrong = Vec::new();
    for file in scenarios() {
        let name = file.strip_prefix(repo()).unwrap().display().to_string();
        let a = run(&file, true, "in-process");
        let b = run(&file, true, "in-process-again");
        let c = run(&file, false, "processes");
        assert_eq!(a, b, "{name}: two in-process runs differ");
        assert_eq!(
            a.0, c.0,
            "{name}: state digests differ between in-process and processes"
        );
        assert_eq!(a.1, c.1, "{name}: metrics differ between in-process and processes");
        assert!(
            a.2 == c.2,
            "{name}: trajectory.csv differs between in-process and processes"
        );
        match want.get(&name) {
            Some(w) if *w == (a.0.clone(), a.1.clone()) => {}
            w => wrong.push(format!("{name}: recorded {w:?}, now ({}, {})", a.0, a.1)),
        }
        got.insert(name, (a.0, a.1));
    }
    if bless {
        let mut text = String::from(
            "# scenario, state digest (every body's f64 bits at every tick), metrics digest: see tests/determinism.rs\n",
        );
        for (k, (s, m)) in &got {
            text += &format!("{k} {s} {m}\n");
        }
        std::fs::write(repo().join("tests/data/digests.txt"), text).unwrap();
        return;
    }
    assert!(wrong.is_empty(), "results changed:\n{}", wrong.join("\n"));
}

#[test]
fn two_multi_process_runs_are_bit_for_bit_equal() {
    let file = thesis("kinematic-5");
    let a = run(&file, false, "processes-1");
    let b = run(&file, false, "processes-2");
    assert_eq!(a, b);
}
