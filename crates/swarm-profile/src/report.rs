//! profile.json and trace.json: the supervisor merges the processes' fragments into them,
//! and draws the end-of-run table.

use crate::os::OsStats;
use crate::{io_err, write_atomic, HistSummary, ProfileError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One process in profile.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessEntry {
    pub name: String,
    pub pid: u32,
    /// `world`, `vehicle` or `supervisor`.
    pub role: String,
    pub mode: String,
    /// Wall time from the probe's start (first thing in `main`) to the fragment's writing.
    pub wall_s: f64,
    /// Control steps (world: ticks).
    pub steps: u64,
    /// Steps per second of wall time between the first and the last step.
    pub loop_rate_hz: f64,
    /// Sim time of the last step.
    pub sim_t_s: f64,
    /// Histogram summaries by key (see [`crate::H::key`]); only those filled.
    pub hist: BTreeMap<String, HistSummary>,
    pub os: OsStats,
    /// Why there is no fragment (a process killed by a fault writes none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub missing: Option<String>,
}

/// profile.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub version: u32,
    pub scenario: String,
    pub mode: String,
    /// CPUs of the machine (CPU times are bounded by wall × cores).
    pub cores: usize,
    /// World, vehicles (in processes.json order, restarts included), supervisor.
    pub processes: Vec<ProcessEntry>,
}

/// A process of the run as the supervisor knows it.
#[derive(Debug, Clone)]
pub struct ProcInfo {
    pub name: String,
    pub pid: u32,
    pub exit_status: String,
}

/// One Chrome trace event (`ph` `X`: a complete span; `M`: metadata). `ts`, `dur` in µs
/// of CLOCK_MONOTONIC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceEvent {
    pub name: String,
    #[serde(default)]
    pub cat: String,
    pub ph: String,
    pub ts: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dur: Option<f64>,
    pub pid: u32,
    pub tid: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub args: Option<serde_json::Value>,
}

/// A process's trace fragment (`trace-<name>-<pid>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TraceFragment {
    pub name: String,
    pub pid: u32,
    pub events: Vec<TraceEvent>,
}

/// Sort key of a process name: world, uav-0, ugv-0, ugv-1, … ugv-10, supervisor.
pub fn order_key(name: &str) -> (u8, u32, String) {
    if name == "world" {
        (0, 0, String::new())
    } else if name == "supervisor" {
        (3, 0, String::new())
    } else if let Some(k) = name.strip_prefix("ugv-").and_then(|k| k.parse().ok()) {
        (2, k, String::new())
    } else if name.starts_with("uav-") {
        (1, 0, name.to_string())
    } else {
        (2, u32::MAX, name.to_string())
    }
}

fn fragments(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(".json"))
        })
        .collect();
    v.sort();
    v
}

fn read_json<T: serde::de::DeserializeOwned>(p: &Path) -> Result<T, ProfileError> {
    let b = std::fs::read(p).map_err(io_err(p))?;
    serde_json::from_slice(&b).map_err(|source| ProfileError::Json {
        path: p.display().to_string(),
        source,
    })
}

fn write_json(p: &Path, v: &impl Serialize, pretty: bool) -> Result<(), ProfileError> {
    let r = if pretty {
        serde_json::to_vec_pretty(v)
    } else {
        serde_json::to_vec(v)
    };
    let b = r.map_err(|source| ProfileError::Json {
        path: p.display().to_string(),
        source,
    })?;
    write_atomic(p, &b)
}

/// Merges the `profile-*.json` fragments of `dir` into `dir/profile.json` (one entry per
/// process of `procs`, in that order, then `supervisor`) and removes them.
pub fn merge_profiles(
    dir: &Path,
    scenario: &str,
    mode: &str,
    procs: &[ProcInfo],
    supervisor: ProcessEntry,
) -> Result<Profile, ProfileError> {
    let mut found: Vec<ProcessEntry> = Vec::new();
    for p in fragments(dir, "profile-") {
        if let Ok(e) = read_json::<ProcessEntry>(&p) {
            found.push(e);
        }
        let _ = std::fs::remove_file(&p);
    }
    let mut processes = Vec::new();
    for pi in procs {
        if let Some(k) = found.iter().position(|e| e.pid == pi.pid && e.name == pi.name) {
            processes.push(found.swap_remove(k));
        } else {
            processes.push(ProcessEntry {
                name: pi.name.clone(),
                pid: pi.pid,
                role: if pi.name == "world" { "world" } else { "vehicle" }.into(),
                mode: mode.into(),
                wall_s: 0.0,
                steps: 0,
                loop_rate_hz: 0.0,
                sim_t_s: 0.0,
                hist: BTreeMap::new(),
                os: OsStats::default(),
                missing: Some(format!("no profile: {}", pi.exit_status)),
            });
        }
    }
    processes.extend(found);
    processes.push(supervisor);
    let profile = Profile {
        version: 1,
        scenario: scenario.into(),
        mode: mode.into(),
        cores: crate::os::cores(),
        processes,
    };
    write_json(&dir.join("profile.json"), &profile, true)?;
    Ok(profile)
}

fn meta(pid: u32, key: &str, args: serde_json::Value) -> TraceEvent {
    TraceEvent {
        name: key.into(),
        cat: String::new(),
        ph: "M".into(),
        ts: 0.0,
        dur: None,
        pid,
        tid: pid,
        args: Some(args),
    }
}

/// Merges the `trace-*.json` fragments of `dir` and the supervisor's own events into
/// `dir/trace.json` (Chrome trace event format: Perfetto, chrome://tracing) and removes
/// them. Each process is its own row (pid = OS pid) named by a `process_name` event.
/// Returns the number of events written.
pub fn merge_traces(
    dir: &Path,
    procs: &[ProcInfo],
    supervisor_pid: u32,
    supervisor_events: Vec<TraceEvent>,
) -> Result<usize, ProfileError> {
    let mut events: Vec<TraceEvent> = Vec::new();
    let mut named: Vec<(String, u32)> = procs.iter().map(|p| (p.name.clone(), p.pid)).collect();
    named.push(("supervisor".into(), supervisor_pid));
    let mut body: Vec<TraceEvent> = Vec::new();
    for p in fragments(dir, "trace-") {
        if let Ok(f) = read_json::<TraceFragment>(&p) {
            if !named.iter().any(|(n, pid)| *n == f.name && *pid == f.pid) {
                named.push((f.name.clone(), f.pid));
            }
            body.extend(f.events);
        }
        let _ = std::fs::remove_file(&p);
    }
    body.extend(supervisor_events);
    for (name, pid) in &named {
        let (rank, k, _) = order_key(name);
        events.push(meta(*pid, "process_name", serde_json::json!({ "name": name })));
        events.push(meta(
            *pid,
            "process_sort_index",
            serde_json::json!({ "sort_index": u64::from(rank) * 100_000 + u64::from(k.min(99_999)) }),
        ));
        events.push(meta(*pid, "thread_name", serde_json::json!({ "name": name })));
    }
    body.sort_by(|a, b| a.ts.total_cmp(&b.ts));
    events.extend(body);
    let n = events.len();
    let doc = serde_json::json!({
        "traceEvents": events,
        "displayTimeUnit": "ms",
        "otherData": {
            "clock": "CLOCK_MONOTONIC, µs",
            "sampling": format!(
                "every span of the first {} steps of each process, then every {}th step; at most {} spans per process",
                crate::TRACE_FULL_STEPS, crate::TRACE_EVERY, crate::TRACE_MAX_SPANS
            ),
        },
    });
    write_json(&dir.join("trace.json"), &doc, false)?;
    Ok(n)
}

fn h<'a>(e: &'a ProcessEntry, key: &str) -> Option<&'a HistSummary> {
    e.hist.get(key)
}

fn cell(x: Option<f64>, scale: f64, prec: usize) -> String {
    match x {
        Some(v) => format!("{:.*}", prec, v * scale),
        None => "-".into(),
    }
}

/// The end-of-run table: one row per process, then the world's per-tick breakdown and
/// each vehicle's radio message age at use.
pub fn table(p: &Profile) -> String {
    let mut s = String::new();
    s += &format!(
        "profile ({}, {} cores): times in µs unless marked\n{:<11} {:>8} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8}\n",
        p.mode,
        p.cores,
        "process",
        "pid",
        "steps",
        "rate Hz",
        "lag p99",
        "step p50",
        "step p99",
        "wait p50",
        "IPC p99",
        "user s",
        "sys s",
        "vol cs",
        "invol cs",
        "RSS MiB",
        "PSS MiB"
    );
    for e in &p.processes {
        if let Some(why) = &e.missing {
            s += &format!("{:<11} {:>8} {why}\n", e.name, e.pid);
            continue;
        }
        let ipc = h(e, "ipc_reply").or(h(e, "ipc_input")).map(|x| x.p99_us);
        let wait = h(e, "wait_vehicles").or(h(e, "wait")).map(|x| x.p50_us);
        s += &format!(
            "{:<11} {:>8} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7.2} {:>7.2} {:>8} {:>8} {:>8.1} {:>8.1}\n",
            e.name,
            e.pid,
            e.steps,
            if e.steps > 1 {
                format!("{:.1}", e.loop_rate_hz)
            } else {
                "-".into()
            },
            cell(h(e, "lag").map(|x| x.p99_us), 1.0, 0),
            cell(h(e, "compute").map(|x| x.p50_us), 1.0, 1),
            cell(h(e, "compute").map(|x| x.p99_us), 1.0, 1),
            cell(wait, 1.0, 0),
            cell(ipc, 1.0, 1),
            e.os.user_cpu_s,
            e.os.sys_cpu_s,
            e.os.voluntary_ctx_switches,
            e.os.involuntary_ctx_switches,
            e.os.peak_rss_kib as f64 / 1024.0,
            e.os.peak_pss_kib as f64 / 1024.0,
        );
    }
    if let Some(w) = p.processes.iter().find(|e| e.role == "world" && e.missing.is_none()) {
        let pair = |k: &str| {
            h(w, k)
                .map(|x| format!("p50 {:.1} / p99 {:.1}", x.p50_us, x.p99_us))
                .unwrap_or_else(|| "-".into())
        };
        s += &format!(
            "world per tick (µs): physics {}, radio {}, waiting for vehicles {}\n",
            pair("physics"),
            pair("radio"),
            pair("wait_vehicles")
        );
    }
    let radio: Vec<&ProcessEntry> = p
        .processes
        .iter()
        .filter(|e| e.hist.contains_key("radio_delay"))
        .collect();
    if !radio.is_empty() {
        s += &format!(
            "radio message age at use, p50 / p99: {:<8} {:>7} {:>17} {:>19} {:>19}\n",
            "vehicle", "msgs", "delay (sim ms)", "transport (µs)", "wait step (sim ms)"
        );
        for e in radio {
            let pair = |k: &str, scale: f64| {
                h(e, k)
                    .map(|x| format!("{:.1} / {:.1}", x.p50_us * scale, x.p99_us * scale))
                    .unwrap_or_else(|| "-".into())
            };
            s += &format!(
                "{:<37}{:<8} {:>7} {:>17} {:>19} {:>19}\n",
                "",
                e.name,
                h(e, "radio_delay").map_or(0, |x| x.count),
                pair("radio_delay", 1e-3),
                pair("radio_transport", 1.0),
                pair("radio_wait_step", 1e-3)
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(name: &str, pid: u32, role: &str, hist: &[(&str, f64)]) -> ProcessEntry {
        ProcessEntry {
            name: name.into(),
            pid,
            role: role.into(),
            mode: "lockstep".into(),
            wall_s: 1.0,
            steps: 100,
            loop_rate_hz: 250.0,
            sim_t_s: 2.0,
            hist: hist
                .iter()
                .map(|(k, p50)| {
                    (
                        k.to_string(),
                        HistSummary {
                            count: 100,
                            mean_us: *p50,
                            p50_us: *p50,
                            p90_us: p50 * 2.0,
                            p99_us: p50 * 3.0,
                            p999_us: p50 * 4.0,
                            max_us: p50 * 5.0,
                        },
                    )
                })
                .collect(),
            os: OsStats::default(),
            missing: None,
        }
    }

    #[test]
    fn processes_sort_world_uav_ugvs_by_number_then_the_supervisor() {
        let mut names = ["supervisor", "ugv-10", "ugv-2", "world", "uav-0", "ugv-0", "odd"];
        names.sort_by_key(|n| order_key(n));
        assert_eq!(
            names,
            ["world", "uav-0", "ugv-0", "ugv-2", "ugv-10", "odd", "supervisor"]
        );
    }

    #[test]
    fn fragments_merge_in_the_runs_order_and_a_missing_one_says_why() {
        let dir = crate::tests::temp_dir("merge");
        let world = entry(
            "world",
            10,
            "world",
            &[("physics", 20.0), ("radio", 5.0), ("wait_vehicles", 40.0)],
        );
        let ugv = entry("ugv-0", 12, "vehicle", &[("compute", 7.0), ("radio_delay", 100_000.0)]);
        // a stray fragment of a process the supervisor does not list is kept, after them
        let stray = entry("ugv-9", 99, "vehicle", &[]);
        for e in [&ugv, &world, &stray] {
            write_json(&dir.join(format!("profile-{}-{}.json", e.name, e.pid)), e, true).unwrap();
        }
        std::fs::write(dir.join("profile-broken-1.json"), "{").unwrap();
        let procs = [
            ProcInfo {
                name: "world".into(),
                pid: 10,
                exit_status: "exited 0".into(),
            },
            ProcInfo {
                name: "uav-0".into(),
                pid: 11,
                exit_status: "killed by signal 9".into(),
            },
            ProcInfo {
                name: "ugv-0".into(),
                pid: 12,
                exit_status: "exited 0".into(),
            },
        ];
        let sup = entry("supervisor", 1, "supervisor", &[]);
        let p = merge_profiles(&dir, "kinematic-5", "lockstep", &procs, sup).unwrap();
        let names: Vec<&str> = p.processes.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["world", "uav-0", "ugv-0", "ugv-9", "supervisor"]);
        assert_eq!(p.processes[0], world);
        assert_eq!(
            p.processes[1].missing.as_deref(),
            Some("no profile: killed by signal 9")
        );
        assert_eq!(p.processes[2], ugv);
        // the fragments are gone, profile.json holds the same
        let left: Vec<_> = fragments(&dir, "profile-");
        assert!(left.is_empty(), "{left:?}");
        let back: Profile = read_json(&dir.join("profile.json")).unwrap();
        assert_eq!(back, p);
        // the table: every process, the missing one's reason, the world's breakdown, the
        // radio's age at use
        let t = table(&p);
        for want in [
            "world",
            "uav-0",
            "no profile: killed by signal 9",
            "ugv-0",
            "supervisor",
            "world per tick (µs): physics p50 20.0 / p99 60.0, radio p50 5.0 / p99 15.0, waiting for vehicles p50 40.0 / p99 120.0",
            "radio message age at use",
        ] {
            assert!(t.contains(want), "no `{want}` in\n{t}");
        }
        let ugv_row = t.lines().find(|l| l.starts_with("ugv-0 ")).unwrap();
        assert!(
            ugv_row.contains(" 250.0 ") && ugv_row.contains(" 7.0 ") && ugv_row.contains(" 21.0 "),
            "{ugv_row}"
        );
        let age = t.lines().rev().find(|l| l.contains("ugv-0")).unwrap();
        assert!(age.contains("100.0 / 300.0"), "sim ms: {age}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
