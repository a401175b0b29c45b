//! What the OS says about this process: getrusage(RUSAGE_SELF) and /proc/self/smaps_rollup.

use serde::{Deserialize, Serialize};

/// CPU, scheduling, paging and memory figures of one process (cumulative since it started).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct OsStats {
    pub user_cpu_s: f64,
    pub sys_cpu_s: f64,
    /// Context switches the process asked for (it blocked: waits, sleeps, I/O).
    pub voluntary_ctx_switches: u64,
    /// Context switches the scheduler forced on it (preempted: too few cores).
    pub involuntary_ctx_switches: u64,
    pub minor_page_faults: u64,
    pub major_page_faults: u64,
    /// Peak resident set size (getrusage ru_maxrss).
    pub peak_rss_kib: u64,
    /// Resident set size now (smaps_rollup `Rss`).
    pub rss_kib: u64,
    /// Proportional set size now (smaps_rollup `Pss`: shared pages divided among their users).
    pub pss_kib: u64,
    /// Largest PSS seen (the kernel keeps no peak PSS: sampled at each live update and at exit).
    pub peak_pss_kib: u64,
}

fn tv_s(t: libc::timeval) -> f64 {
    t.tv_sec as f64 + t.tv_usec as f64 * 1e-6
}

/// getrusage(RUSAGE_SELF).
pub fn rusage() -> libc::rusage {
    // SAFETY: an all-zero rusage is a valid value; getrusage writes into the one we own.
    let mut r: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    unsafe {
        libc::getrusage(libc::RUSAGE_SELF, &mut r);
    }
    r
}

/// User + system CPU seconds of this process so far.
pub fn cpu_s() -> f64 {
    let r = rusage();
    tv_s(r.ru_utime) + tv_s(r.ru_stime)
}

/// (Rss, Pss) in KiB from /proc/self/smaps_rollup; zeros where it cannot be read.
pub fn rss_pss_kib() -> (u64, u64) {
    let Ok(text) = std::fs::read_to_string("/proc/self/smaps_rollup") else {
        return (0, 0);
    };
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    (field("Rss:"), field("Pss:"))
}

impl OsStats {
    /// The figures now; `peak_pss_kib` is the larger of `prev_peak_pss_kib` and PSS now.
    pub fn read(prev_peak_pss_kib: u64) -> Self {
        let r = rusage();
        let (rss, pss) = rss_pss_kib();
        Self {
            user_cpu_s: tv_s(r.ru_utime),
            sys_cpu_s: tv_s(r.ru_stime),
            voluntary_ctx_switches: r.ru_nvcsw as u64,
            involuntary_ctx_switches: r.ru_nivcsw as u64,
            minor_page_faults: r.ru_minflt as u64,
            major_page_faults: r.ru_majflt as u64,
            peak_rss_kib: r.ru_maxrss as u64,
            rss_kib: rss,
            pss_kib: pss,
            peak_pss_kib: prev_peak_pss_kib.max(pss),
        }
    }
}

/// Number of CPUs this process may run on.
pub fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
