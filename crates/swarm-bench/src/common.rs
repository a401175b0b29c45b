//! Shared plumbing of the benchmarks: histograms and their percentiles, child processes
//! that never outlive the bench, per-benchmark iceoryx2 prefixes that are always cleaned
//! up, and memory figures from `/proc`.

use anyhow::{anyhow, Context, Result};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Percentiles of a latency or tick-time distribution, in microseconds.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Pcts {
    pub n: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

/// A histogram of nanoseconds, 1 ns to 100 s, 3 significant figures.
#[derive(Clone)]
pub struct Hist(Histogram<u64>);

impl std::fmt::Debug for Hist {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Hist({} values)", self.0.len())
    }
}

impl Hist {
    pub fn new() -> Result<Self> {
        Histogram::new_with_bounds(1, 100_000_000_000, 3)
            .map(Hist)
            .map_err(|e| anyhow!("histogram: {e:?}"))
    }
    pub fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }
    pub fn record(&mut self, d: Duration) {
        self.record_ns(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    }
    /// Adds every value of `other` (same bounds, so it cannot fail).
    pub fn add(&mut self, other: &Hist) {
        let _ = self.0.add(&other.0);
    }
    pub fn len(&self) -> u64 {
        self.0.len()
    }
    pub fn pcts(&self) -> Pcts {
        let h = &self.0;
        if h.is_empty() {
            return Pcts::default();
        }
        let us = |ns: u64| ns as f64 / 1000.0;
        Pcts {
            n: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
            mean_us: h.mean() / 1000.0,
        }
    }
}

/// A signed difference of two monotonic stamps (ns), clamped at 0 (clock reads of two
/// processes on different cores can be a few ns out of order).
pub fn since(later: u64, earlier: u64) -> u64 {
    later.saturating_sub(earlier)
}

/// The executable `name` beside the running one (cargo puts every workspace binary in
/// the same target directory).
pub fn sibling_exe(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("cannot find the running executable")?;
    let p = me.with_file_name(name);
    if p.exists() {
        Ok(p)
    } else {
        Err(anyhow!(
            "cannot find `{name}` next to {} (run scripts/bench.sh, which builds every binary)",
            me.display()
        ))
    }
}

/// Starts a child that gets SIGKILL when the bench dies (so nothing outlives it).
pub fn spawn(exe: &Path, args: &[String], env: &[(&str, &str)]) -> Result<Child> {
    spawn_on(exe, args, env, None)
}

/// The CPUs the bench may run on: its affinity when first asked, which [`pin_self`] does
/// before it pins anything (so pinning never shrinks what "anywhere" means).
fn allowed() -> &'static libc::cpu_set_t {
    static SET: OnceLock<libc::cpu_set_t> = OnceLock::new();
    SET.get_or_init(|| {
        // SAFETY: cpu_set_t is plain bits; sched_getaffinity writes at most its size.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                let n = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
                (0..n).for_each(|c| libc::CPU_SET(c, &mut set));
            }
            set
        }
    })
}

/// How many CPUs the bench may run on.
pub fn n_cpus() -> usize {
    // SAFETY: CPU_COUNT only reads the set.
    unsafe { libc::CPU_COUNT(allowed()) as usize }
}

fn cpu_set(cpu: Option<usize>) -> libc::cpu_set_t {
    // SAFETY: cpu_set_t is plain bits; CPU_ZERO/CPU_SET only write into it.
    unsafe {
        match cpu {
            Some(c) => {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_ZERO(&mut set);
                libc::CPU_SET(c, &mut set);
                set
            }
            None => *allowed(),
        }
    }
}

/// Pins the calling thread to `cpu`, or lets it run anywhere again (`None`: every CPU it
/// was allowed at the start; an earlier version asked the then pinned thread how many
/// CPUs there are, got 1, and ran every section after the latency one on CPU 0).
pub fn pin_self(cpu: Option<usize>) {
    allowed();
    let set = cpu_set(cpu);
    // SAFETY: sched_setaffinity reads the set we own.
    unsafe {
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// As [`spawn`], the child pinned to `cpu` when given.
pub fn spawn_on(exe: &Path, args: &[String], env: &[(&str, &str)], cpu: Option<usize>) -> Result<Child> {
    let mut cmd = Command::new(exe);
    cmd.args(args).stdin(Stdio::null()).stdout(Stdio::null());
    for (k, v) in env {
        cmd.env(k, v);
    }
    // SAFETY: getpid has no preconditions.
    let parent = unsafe { libc::getpid() };
    // SAFETY: only async-signal-safe calls between fork and exec.
    let set = cpu.map(|c| cpu_set(Some(c)));
    unsafe {
        cmd.pre_exec(move || {
            if let Some(set) = &set {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
            }
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0);
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    cmd.spawn().with_context(|| format!("cannot start {}", exe.display()))
}

static NEXT_PREFIX: AtomicU32 = AtomicU32::new(0);

/// The children and the iceoryx2 prefix of one benchmark. Dropping it kills whatever
/// child is left, reaps every child and removes everything of the prefix from /dev/shm
/// and the iceoryx2 root. Declare it before the ports that use the prefix, so they are
/// dropped first.
pub struct Procs {
    pub prefix: String,
    pub kids: Vec<Child>,
}

impl Procs {
    /// A fresh prefix `swbench_<pid>_<k>_` (not `swarm_`, so a concurrent `swarm run`
    /// never mistakes it for the leftovers of a dead supervisor).
    pub fn new() -> Self {
        let k = NEXT_PREFIX.fetch_add(1, Ordering::Relaxed);
        Self {
            prefix: format!("swbench_{}_{k}_", std::process::id()),
            kids: Vec::new(),
        }
    }

    /// Waits up to `timeout` for every child to exit by itself; returns how many had to be
    /// killed.
    pub fn finish(&mut self, timeout: Duration) -> usize {
        let until = Instant::now() + timeout;
        loop {
            let running = self
                .kids
                .iter_mut()
                .map(|k| k.try_wait())
                .filter(|r| matches!(r, Ok(None)))
                .count();
            if running == 0 {
                return 0;
            }
            if Instant::now() >= until {
                self.kill_all();
                return running;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Fails if a child has already exited (it would never answer).
    pub fn check_alive(&mut self) -> Result<()> {
        for (i, k) in self.kids.iter_mut().enumerate() {
            if let Ok(Some(st)) = k.try_wait() {
                return Err(anyhow!("child {i} (pid {}) exited early: {st}", k.id()));
            }
        }
        Ok(())
    }

    fn kill_all(&mut self) {
        for k in &mut self.kids {
            let _ = k.kill();
        }
        for k in &mut self.kids {
            let _ = k.wait();
        }
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        self.kill_all();
        swarm_ipc::cleanup::remove_prefix(&self.prefix);
    }
}

/// Memory of one process from `/proc/<pid>/smaps_rollup`, in KiB.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Mem {
    pub pss_kib: u64,
    pub rss_kib: u64,
    /// Private_Clean + Private_Dirty: what the process alone costs.
    pub private_kib: u64,
}

pub fn mem(pid: u32) -> Option<Mem> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let mut m = Mem::default();
    let mut seen = false;
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let (Some(key), Some(val)) = (it.next(), it.next()) else {
            continue;
        };
        let Ok(v) = val.parse::<u64>() else {
            continue;
        };
        match key {
            "Rss:" => m.rss_kib = v,
            "Pss:" => {
                m.pss_kib = v;
                seen = true;
            }
            "Private_Clean:" | "Private_Dirty:" => m.private_kib += v,
            _ => {}
        }
    }
    seen.then_some(m)
}

/// The children of `pid` (from `/proc/<pid>/task/*/children`).
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return out;
    };
    for t in rd.flatten() {
        if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
            out.extend(s.split_whitespace().filter_map(|x| x.parse::<u32>().ok()));
        }
    }
    out
}

/// The process name (`world`, `uav-0`, `ugv-3`, …).
pub fn comm(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// An iceoryx2 error as an anyhow error with context.
pub fn ix<E: std::fmt::Debug>(context: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("{context}: {e:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cpus_now() -> usize {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }

    #[test]
    fn pinning_then_unpinning_gives_back_every_cpu() {
        let before = cpus_now();
        pin_self(Some(0));
        assert_eq!(cpus_now(), 1);
        pin_self(None);
        assert_eq!(cpus_now(), before);
        assert_eq!(n_cpus(), before);
    }
}
