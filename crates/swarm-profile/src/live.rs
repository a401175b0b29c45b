//! Live status of a running process (`live-<name>.json` in the run directory, rewritten
//! atomically every 0.5 s by a process started with `--live` or `--profile`) and the
//! table `swarm top` draws from them.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// One process's status now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveStatus {
    pub name: String,
    pub pid: u32,
    pub role: String,
    pub mode: String,
    /// `running`, or `exited` (its last word).
    pub state: String,
    /// What it is doing: `running` (world), the mission phase of a UGV, `flying` /
    /// `on target` of the UAV.
    pub phase: String,
    /// CLOCK_MONOTONIC (ns) when written.
    pub mono_ns: u64,
    pub sim_t_s: f64,
    pub steps: u64,
    /// Control steps per second over the last interval.
    pub rate_hz: f64,
    /// Lateness of the last step against its schedule.
    pub lag_ms: f64,
    /// CPU (user + system) over the last interval, % of one core.
    pub cpu_pct: f64,
    pub rss_kib: u64,
    pub pss_kib: u64,
}

/// Every live status in `dir`, world first, then vehicles by name.
pub fn read_all(dir: &Path) -> Vec<LiveStatus> {
    let mut out: Vec<LiveStatus> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| {
            let n = e.file_name();
            let n = n.to_string_lossy();
            n.starts_with("live-") && n.ends_with(".json")
        })
        .filter_map(|e| std::fs::read(e.path()).ok())
        .filter_map(|b| serde_json::from_slice(&b).ok())
        .collect();
    out.sort_by_key(|a| crate::report::order_key(&a.name));
    out
}

/// The table of `swarm top`: one row per process.
pub fn render(dir: &Path, statuses: &[LiveStatus]) -> String {
    let now = crate::mono_ns();
    let mut s = format!("swarm top: {}\n", dir.display());
    s += &format!(
        "{:<11} {:>8} {:<8} {:<10} {:>8} {:>9} {:>9} {:>7} {:>8} {:>8} {:>6}\n",
        "process", "pid", "state", "phase", "sim s", "rate Hz", "lag ms", "CPU %", "RSS MiB", "PSS MiB", "age s"
    );
    for st in statuses {
        let age = now.saturating_sub(st.mono_ns) as f64 * 1e-9;
        s += &format!(
            "{:<11} {:>8} {:<8} {:<10} {:>8.2} {:>9.1} {:>9.3} {:>7.1} {:>8.1} {:>8.1} {:>6.1}\n",
            st.name,
            st.pid,
            st.state,
            st.phase,
            st.sim_t_s,
            st.rate_hz,
            st.lag_ms,
            st.cpu_pct,
            st.rss_kib as f64 / 1024.0,
            st.pss_kib as f64 / 1024.0,
            age
        );
    }
    s
}
