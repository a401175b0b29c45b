//! Per-process profiling of swarm. Every process of a run (the world, each vehicle, the
//! supervisor) owns one [`Probe`]. Switched off (the default) it is a `None`: every call
//! is one branch and no clock is read. Switched on it costs a few clock reads per control
//! step and never allocates per step: the histograms (HdrHistogram, ns, 2 significant
//! digits, i.e. values within 1 %) and the trace buffer are allocated up front.
//!
//! At exit each process writes its fragment into the run directory
//! (`profile-<name>-<pid>.json`, `trace-<name>-<pid>.json`); the supervisor merges them
//! into `profile.json` and `trace.json` ([`report`]) and removes them. With live status
//! on, each process also rewrites `live-<name>.json` every 0.5 s ([`live`]), which
//! `swarm top` shows.
//!
//! The probe only reads the clock and the values it is handed: it never changes what the
//! world or a vehicle computes (a profiled lockstep run is bit-for-bit an unprofiled one).

pub mod live;
pub mod os;
pub mod report;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// CLOCK_MONOTONIC in ns: the time base of every process of a machine (it stamps the
/// samples too, as `swarm_ipc::clock::mono_ns`).
pub fn mono_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The median of `v` (the mean of the middle two of an even count); None when empty.
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Json {
        path: String,
        #[source]
        source: serde_json::Error,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ProfileError + '_ {
    move |source| ProfileError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes through a temporary file and a rename (a reader never sees half a file). No
/// fsync: these files are figures, rewritten often.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ProfileError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// The histograms a process may fill (each one only where it applies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum H {
    /// Start-to-start interval of consecutive control steps (ticks for the world).
    Period,
    /// Lateness of a step's start against its schedule (realtime: the process's own
    /// timer; lockstep: the world's issue of that tick's sample).
    Lag,
    /// Compute time of one step (vehicle: agent step + reply; world: the tick minus the
    /// wait for vehicles).
    Compute,
    /// Time blocked waiting (vehicle: on its input event; world: see `WaitVehicles`).
    Wait,
    /// World: `World::advance` (integration, contacts, formation).
    Physics,
    /// World: gathering and publishing the radio frame and the inputs (`World::gather`) and applying the replies.
    Radio,
    /// World: waiting for the vehicles' replies (lockstep) or for the next tick (realtime).
    WaitVehicles,
    /// Vehicle: world → vehicle input sample, send → receive (wall).
    IpcInput,
    /// World: vehicle → world reply sample, send → receive (wall).
    IpcReply,
    /// Vehicle: radio message's injected delay, delivered_s − sent_s (sim time).
    RadioDelay,
    /// Vehicle: radio message's transport, world publish → vehicle receive (wall).
    RadioTransport,
    /// Vehicle: radio message's wait for the control step that uses it, t_s − delivered_s
    /// (sim time).
    RadioWaitStep,
}

impl H {
    pub const ALL: [H; 12] = [
        H::Period,
        H::Lag,
        H::Compute,
        H::Wait,
        H::Physics,
        H::Radio,
        H::WaitVehicles,
        H::IpcInput,
        H::IpcReply,
        H::RadioDelay,
        H::RadioTransport,
        H::RadioWaitStep,
    ];
    /// Its key in profile.json's `hist`.
    pub fn key(self) -> &'static str {
        match self {
            H::Period => "period",
            H::Lag => "lag",
            H::Compute => "compute",
            H::Wait => "wait",
            H::Physics => "physics",
            H::Radio => "radio",
            H::WaitVehicles => "wait_vehicles",
            H::IpcInput => "ipc_input",
            H::IpcReply => "ipc_reply",
            H::RadioDelay => "radio_delay",
            H::RadioTransport => "radio_transport",
            H::RadioWaitStep => "radio_wait_step",
        }
    }
}

/// Largest value a histogram holds: 100 s in ns (larger values are clamped).
const HIGH_NS: u64 = 100_000_000_000;

/// Trace: every span of the first `TRACE_FULL_STEPS` control steps of a process, then
/// those of every `TRACE_EVERY`-th step, at most `TRACE_MAX_SPANS` spans per process.
pub const TRACE_FULL_STEPS: u64 = 1000;
pub const TRACE_EVERY: u64 = 10;
pub const TRACE_MAX_SPANS: usize = 20_000;

/// How often a process rewrites its live status file.
pub const LIVE_EVERY_NS: u64 = 500_000_000;

/// What a process measures and where it writes.
#[derive(Debug, Clone)]
pub struct ProbeConfig {
    /// `world`, `uav-0`, `ugv-3`, `supervisor`.
    pub name: String,
    /// `world`, `vehicle` or `supervisor`.
    pub role: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// The run directory.
    pub dir: PathBuf,
    pub profile: bool,
    pub trace: bool,
    pub live: bool,
}

#[derive(Debug, Clone, Copy)]
struct Span {
    name: &'static str,
    start_ns: u64,
    dur_ns: u64,
}

struct Inner {
    cfg: ProbeConfig,
    pid: u32,
    t0_ns: u64,
    // 2 significant digits and u32 counts: ~16 KiB a histogram, so recording stays in cache
    hists: Vec<Histogram<u32>>,
    steps: u64,
    first_step_ns: u64,
    last_step_ns: u64,
    spans: Vec<Span>,
    trace_step: bool,
    next_live_ns: u64,
    live_prev: (u64, u64, f64),
    peak_pss_kib: u64,
    sim_t_s: f64,
    phase: &'static str,
    last_lag_ns: u64,
}

/// A process's profiler; [`Probe::off`] measures nothing.
pub struct Probe {
    inner: Option<Box<Inner>>,
}

impl Probe {
    /// Measures nothing, costs one branch per call.
    pub fn off() -> Self {
        Self { inner: None }
    }

    /// A probe doing what `cfg` asks (off when it asks for nothing).
    pub fn new(cfg: ProbeConfig) -> Self {
        if !(cfg.profile || cfg.trace || cfg.live) {
            return Self::off();
        }
        let hists = H::ALL
            .iter()
            .map(|_| Histogram::new_with_bounds(1, HIGH_NS, 2))
            .collect::<Result<Vec<_>, _>>()
            .unwrap_or_default();
        let spans = if cfg.trace {
            Vec::with_capacity(TRACE_MAX_SPANS)
        } else {
            Vec::new()
        };
        let t0_ns = mono_ns();
        Self {
            inner: Some(Box::new(Inner {
                cfg,
                pid: std::process::id(),
                t0_ns,
                hists,
                steps: 0,
                first_step_ns: 0,
                last_step_ns: 0,
                spans,
                trace_step: true,
                next_live_ns: t0_ns + LIVE_EVERY_NS,
                live_prev: (t0_ns, 0, os::cpu_s()),
                peak_pss_kib: 0,
                sim_t_s: 0.0,
                phase: "starting",
                last_lag_ns: 0,
            })),
        }
    }

    /// Whether anything is measured.
    #[inline]
    pub fn on(&self) -> bool {
        self.inner.is_some()
    }

    /// The clock when the probe is on, 0 otherwise (no clock read).
    #[inline]
    pub fn now(&self) -> u64 {
        if self.inner.is_some() {
            mono_ns()
        } else {
            0
        }
    }

    /// Records `ns` into `h`.
    #[inline]
    pub fn record(&mut self, h: H, ns: u64) {
        if let Some(i) = self.inner.as_deref_mut() {
            if let Some(x) = i.hists.get_mut(h as usize) {
                x.saturating_record(ns.min(HIGH_NS));
            }
        }
    }

    /// Records `ns` into `h` corrected for coordinated omission: a value longer than
    /// `expected_ns` (the schedule's interval) also records the samples the stall kept from
    /// being taken (`ns − expected`, `ns − 2·expected`, …). `expected_ns` = 0: uncorrected.
    #[inline]
    pub fn record_correct(&mut self, h: H, ns: u64, expected_ns: u64) {
        if let Some(i) = self.inner.as_deref_mut() {
            if let Some(x) = i.hists.get_mut(h as usize) {
                let v = ns.min(HIGH_NS);
                if expected_ns == 0 || x.record_correct(v, expected_ns).is_err() {
                    x.saturating_record(v);
                }
            }
        }
    }

    /// Records a sim-time duration in seconds (negative values count as 0).
    #[inline]
    pub fn record_sim_s(&mut self, h: H, s: f64) {
        if self.inner.is_some() {
            let ns = if s > 0.0 { (s * 1e9).round() as u64 } else { 0 };
            self.record(h, ns);
        }
    }

    /// Records the lag of a step (also shown live).
    #[inline]
    pub fn record_lag(&mut self, ns: u64, expected_ns: u64) {
        if let Some(i) = self.inner.as_deref_mut() {
            i.last_lag_ns = ns;
        }
        self.record_correct(H::Lag, ns, expected_ns);
    }

    /// A span on the trace timeline, when this step is traced.
    #[inline]
    pub fn span(&mut self, name: &'static str, start_ns: u64, end_ns: u64) {
        if let Some(i) = self.inner.as_deref_mut() {
            if i.cfg.trace && i.trace_step && i.spans.len() < TRACE_MAX_SPANS {
                i.spans.push(Span {
                    name,
                    start_ns,
                    dur_ns: end_ns.saturating_sub(start_ns),
                });
            }
        }
    }

    /// A span on the timeline whatever the step sampling (the supervisor's whole run).
    pub fn span_always(&mut self, name: &'static str, start_ns: u64, end_ns: u64) {
        if let Some(i) = self.inner.as_deref_mut() {
            let was = std::mem::replace(&mut i.trace_step, true);
            self.span(name, start_ns, end_ns);
            if let Some(i) = self.inner.as_deref_mut() {
                i.trace_step = was;
            }
        }
    }

    /// What the process is doing, for the live view (`running`, a vehicle's mission phase…).
    #[inline]
    pub fn set_phase(&mut self, phase: &'static str) {
        if let Some(i) = self.inner.as_deref_mut() {
            i.phase = phase;
        }
    }

    /// One control step (tick) ended: it started at `start_ns`, ends at `end_ns`, at sim
    /// time `sim_t_s`. Decides whether the next step is traced and rewrites the live file
    /// when it is due.
    #[inline]
    pub fn step_done(&mut self, start_ns: u64, end_ns: u64, sim_t_s: f64) {
        let Some(i) = self.inner.as_deref_mut() else {
            return;
        };
        if i.steps == 0 {
            i.first_step_ns = start_ns;
        }
        i.steps += 1;
        i.last_step_ns = start_ns;
        i.sim_t_s = sim_t_s;
        i.trace_step = i.steps < TRACE_FULL_STEPS || i.steps.is_multiple_of(TRACE_EVERY);
        if i.cfg.live && end_ns >= i.next_live_ns {
            i.next_live_ns = end_ns + LIVE_EVERY_NS;
            i.write_live("running", end_ns);
        }
    }

    /// Control steps so far.
    pub fn steps(&self) -> u64 {
        self.inner.as_ref().map_or(0, |i| i.steps)
    }

    /// This process's entry of profile.json, as it stands now.
    pub fn entry(&self) -> Option<report::ProcessEntry> {
        self.inner.as_deref().map(Inner::entry)
    }

    /// This process's trace events (Chrome trace event format), as they stand now.
    pub fn trace_events(&self) -> Vec<report::TraceEvent> {
        self.inner.as_deref().map_or_else(Vec::new, Inner::trace_events)
    }

    /// At exit: writes the profile and trace fragments (as configured) and the last live
    /// status.
    pub fn finish(&mut self) -> Result<(), ProfileError> {
        let Some(i) = self.inner.as_deref_mut() else {
            return Ok(());
        };
        let now = mono_ns();
        if i.cfg.live {
            i.write_live("exited", now);
        }
        if i.cfg.profile {
            let e = i.entry();
            let p = i.cfg.dir.join(format!("profile-{}-{}.json", i.cfg.name, i.pid));
            let text = serde_json::to_vec_pretty(&e).map_err(|source| ProfileError::Json {
                path: p.display().to_string(),
                source,
            })?;
            write_atomic(&p, &text)?;
        }
        if i.cfg.trace {
            let frag = report::TraceFragment {
                name: i.cfg.name.clone(),
                pid: i.pid,
                events: i.trace_events(),
            };
            let p = i.cfg.dir.join(format!("trace-{}-{}.json", i.cfg.name, i.pid));
            let text = serde_json::to_vec(&frag).map_err(|source| ProfileError::Json {
                path: p.display().to_string(),
                source,
            })?;
            write_atomic(&p, &text)?;
        }
        Ok(())
    }
}

/// A histogram's summary in profile.json (µs; sim-time histograms in sim µs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HistSummary {
    pub count: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl HistSummary {
    pub fn of(h: &Histogram<u32>) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Self {
            count: h.len(),
            mean_us: h.mean() / 1000.0,
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

impl Inner {
    fn entry(&self) -> report::ProcessEntry {
        let now = mono_ns();
        let mut hist = BTreeMap::new();
        for (h, x) in H::ALL.iter().zip(&self.hists) {
            if !x.is_empty() {
                hist.insert(h.key().to_string(), HistSummary::of(x));
            }
        }
        let span_s = self.last_step_ns.saturating_sub(self.first_step_ns) as f64 * 1e-9;
        let loop_rate_hz = if self.steps > 1 && span_s > 0.0 {
            (self.steps - 1) as f64 / span_s
        } else {
            0.0
        };
        report::ProcessEntry {
            name: self.cfg.name.clone(),
            pid: self.pid,
            role: self.cfg.role.clone(),
            mode: self.cfg.mode.clone(),
            wall_s: now.saturating_sub(self.t0_ns) as f64 * 1e-9,
            steps: self.steps,
            loop_rate_hz,
            sim_t_s: self.sim_t_s,
            hist,
            os: os::OsStats::read(self.peak_pss_kib),
            missing: None,
        }
    }

    fn trace_events(&self) -> Vec<report::TraceEvent> {
        self.spans
            .iter()
            .map(|s| report::TraceEvent {
                name: s.name.to_string(),
                cat: self.cfg.role.clone(),
                ph: "X".into(),
                ts: s.start_ns as f64 / 1000.0,
                dur: Some(s.dur_ns as f64 / 1000.0),
                pid: self.pid,
                tid: self.pid,
                args: None,
            })
            .collect()
    }

    fn write_live(&mut self, state: &str, now: u64) {
        let cpu = os::cpu_s();
        let (t_prev, steps_prev, cpu_prev) = self.live_prev;
        let dt_s = now.saturating_sub(t_prev) as f64 * 1e-9;
        let (rss, pss) = os::rss_pss_kib();
        self.peak_pss_kib = self.peak_pss_kib.max(pss);
        let st = live::LiveStatus {
            name: self.cfg.name.clone(),
            pid: self.pid,
            role: self.cfg.role.clone(),
            mode: self.cfg.mode.clone(),
            state: state.to_string(),
            phase: self.phase.to_string(),
            mono_ns: now,
            sim_t_s: self.sim_t_s,
            steps: self.steps,
            rate_hz: if dt_s > 0.0 {
                (self.steps - steps_prev) as f64 / dt_s
            } else {
                0.0
            },
            lag_ms: self.last_lag_ns as f64 * 1e-6,
            cpu_pct: if dt_s > 0.0 {
                100.0 * (cpu - cpu_prev) / dt_s
            } else {
                0.0
            },
            rss_kib: rss,
            pss_kib: pss,
        };
        self.live_prev = (now, self.steps, cpu);
        let p = self.cfg.dir.join(format!("live-{}.json", self.cfg.name));
        if let Ok(text) = serde_json::to_vec(&st) {
            // a live file that cannot be written is no reason to disturb the run
            let _ = write_atomic(&p, &text);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory of this test process.
    pub(crate) fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("swarm-profile-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn probe(dir: &Path, profile: bool, trace: bool) -> Probe {
        Probe::new(ProbeConfig {
            name: "ugv-3".into(),
            role: "vehicle".into(),
            mode: "lockstep".into(),
            dir: dir.to_path_buf(),
            profile,
            trace,
            live: false,
        })
    }

    #[test]
    fn a_probe_asked_for_nothing_measures_nothing() {
        let mut p = probe(Path::new("/nonexistent"), false, false);
        assert!(!p.on());
        assert_eq!(p.now(), 0);
        p.record(H::Compute, 5);
        p.step_done(1, 2, 0.1);
        assert_eq!(p.steps(), 0);
        assert!(p.entry().is_none());
        assert!(p.finish().is_ok(), "nothing is written, so nothing fails");
    }

    #[test]
    fn histograms_give_their_quantiles_within_two_significant_digits() {
        let mut p = probe(Path::new("."), true, false);
        // 1 µs … 1000 µs, once each
        for us in 1..=1000u64 {
            p.record(H::Compute, us * 1000);
        }
        p.record_sim_s(H::RadioDelay, 0.25);
        p.record_sim_s(H::RadioDelay, -1.0);
        let e = p.entry().unwrap();
        let c = e.hist["compute"];
        assert_eq!(c.count, 1000);
        let near = |got: f64, want: f64| (got - want).abs() <= want * 0.01 + 1e-9;
        assert!(near(c.p50_us, 500.0), "{c:?}");
        assert!(near(c.p90_us, 900.0), "{c:?}");
        assert!(near(c.p99_us, 990.0), "{c:?}");
        assert!(near(c.max_us, 1000.0), "{c:?}");
        assert!(near(c.mean_us, 500.5), "{c:?}");
        // sim time in sim µs; a negative duration counts as 0
        let d = e.hist["radio_delay"];
        assert_eq!(d.count, 2);
        assert!(near(d.max_us, 250_000.0), "{d:?}");
        // only the histograms filled are written
        assert_eq!(e.hist.keys().collect::<Vec<_>>(), ["compute", "radio_delay"]);
    }

    #[test]
    fn a_stall_is_corrected_for_the_samples_it_kept_from_being_taken() {
        let mut p = probe(Path::new("."), true, false);
        // a 10 ms step on a 1 ms schedule: the 9 steps it delayed count too
        p.record_lag(10_000_000, 1_000_000);
        let lag = p.entry().unwrap().hist["lag"];
        assert_eq!(lag.count, 10, "{lag:?}");
        assert!((lag.max_us - 10_000.0).abs() < 100.0, "{lag:?}");
        // uncorrected: one sample; a value past 100 s is clamped, not lost
        let mut p = probe(Path::new("."), true, false);
        p.record_correct(H::Wait, 10_000_000, 0);
        p.record(H::Wait, u64::MAX);
        let w = p.entry().unwrap().hist["wait"];
        assert_eq!(w.count, 2);
        assert!(w.max_us <= 100e6 * 1.01 && w.max_us >= 99e6, "{w:?}");
    }

    #[test]
    fn steps_and_their_rate_and_the_written_fragment() {
        let dir = temp_dir("fragment");
        let mut p = probe(&dir, true, true);
        // 11 steps 10 ms apart: 100 Hz
        for k in 0..11u64 {
            let t = 1_000_000_000 + k * 10_000_000;
            p.span("step", t, t + 1000);
            p.step_done(t, t + 1000, k as f64 * 0.01);
        }
        assert_eq!(p.steps(), 11);
        let e = p.entry().unwrap();
        assert!((e.loop_rate_hz - 100.0).abs() < 1e-6, "{}", e.loop_rate_hz);
        assert!((e.sim_t_s - 0.1).abs() < 1e-12);
        assert_eq!(p.trace_events().iter().filter(|t| t.name == "step").count(), 11);
        p.finish().unwrap();
        let pid = std::process::id();
        let text = std::fs::read_to_string(dir.join(format!("profile-ugv-3-{pid}.json"))).unwrap();
        let back: report::ProcessEntry = serde_json::from_str(&text).unwrap();
        assert_eq!((back.name.as_str(), back.steps, back.pid), ("ugv-3", 11, pid));
        let trace = std::fs::read_to_string(dir.join(format!("trace-ugv-3-{pid}.json"))).unwrap();
        let frag: report::TraceFragment = serde_json::from_str(&trace).unwrap();
        assert_eq!(frag.events.len(), 11);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
