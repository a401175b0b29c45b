//! The outcome figures of a run (metrics.json) and their digest.

use crate::faults::EventRecord;
use crate::radio::LinkStats;
use serde::Serialize;
use std::collections::BTreeMap;

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// The formation held for `hold_s`.
    Formation,
    TimeLimit,
    /// Stopped from outside (signal).
    Interrupted,
    /// A fault the run cannot go on from (a restart limit exceeded): see `failure`.
    Failed,
    /// No vehicle that is not done has come closer to its goal for
    /// `time.stall_timeout_s`: see `stalled`.
    Stalled,
}

/// A realtime world that could not keep its schedule (stopped, starved): the ticks due
/// meanwhile were skipped, not run in a burst; the simulation went on from where it was.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct WorldStall {
    /// Sim time of the tick that was late (s).
    pub t_s: f64,
    /// When that tick was due and when it ran, on the world's wall clock (s since its
    /// first tick).
    pub from_s: f64,
    pub to_s: f64,
    /// Whole periods skipped.
    pub missed_ticks: u64,
}

/// A vehicle that made no progress, where, and since when.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Stuck {
    pub vehicle: String,
    /// Sim time of its last progress: the last time it came 5 cm closer to its goal
    /// than ever before (T, V_L's neighbourhood, its slot), or got a new goal.
    pub since_s: f64,
    /// Its mission phase at the end (UGVs).
    pub phase: Option<String>,
    /// Where it was at the end.
    #[serde(default)]
    pub x_m: f64,
    #[serde(default)]
    pub y_m: f64,
}

/// The outcome figures of SPEC "Success".
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Metrics {
    pub scenario: String,
    pub model: String,
    pub seed: u64,
    pub mode: String,
    pub success: bool,
    pub end_reason: EndReason,
    pub sim_time_s: f64,
    pub ticks: u64,
    pub time_to_formation_s: Option<f64>,
    pub n_ugvs: usize,
    pub n_ugvs_alive: usize,
    pub radius_error_max_m: f64,
    pub spacing_error_max_deg: f64,
    pub heading_error_max_deg: f64,
    pub uav_hover_error_m: f64,
    pub uav_speed_mps: f64,
    pub all_parked: bool,
    /// Smallest surface-to-surface gap seen between two bodies (or a body and an obstacle);
    /// `null` in JSON (infinite) when there is no pair (one UGV, no obstacle).
    #[serde(deserialize_with = "null_is_infinite")]
    pub min_separation_m: f64,
    /// Number of contacts that began (a pair of bodies starting to overlap).
    pub overlaps: u64,
    pub links: BTreeMap<String, LinkStats>,
    /// Messages lost because a receive queue was full (after a long freeze).
    #[serde(default)]
    pub inbox_overflow: u64,
    /// How the radio handed messages out: each due message written once per tick into
    /// that tick's frame, each recipient's copy a reference to it.
    #[serde(default)]
    pub radio_frames: FrameStats,
    /// Faults applied and deadlines missed, in order.
    #[serde(default)]
    pub events: Vec<EventRecord>,
    /// Why the run failed, when it did (end_reason `failed`).
    #[serde(default)]
    pub failure: Option<String>,
    /// The vehicles without progress for `time.stall_timeout_s` when the run ended: all
    /// that were not done when it ended `stalled`; at `time_limit`, those that had stopped
    /// progressing while another had not.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stalled: Vec<Stuck>,
    /// Faults the run ended before (each is an event too: "… not applied: the run ended at
    /// t s").
    #[serde(default, skip_serializing_if = "is_zero")]
    pub faults_not_applied: usize,
    /// Samples from vehicles that were rejected (they did not decode, or their figures
    /// were not finite, not plausible or not theirs), by kind; the first of each kind per
    /// vehicle is an event too. (Left out of metrics.json when
    /// none was.)
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub rejected: BTreeMap<String, u64>,
    /// Realtime: each time the world could not keep its schedule (each is an event too).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub world_stalls: Vec<WorldStall>,
    /// Byzantine faults: the messages of each lying vehicle that the world rewrote (their
    /// copies are the links' `lies`). (Left out of metrics.json when none was.)
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lies: BTreeMap<String, u64>,
    /// Multi-process runs with CPU budgets: how each budgeted vehicle's cgroup throttled
    /// it (wall-clock figures, as the kernel counts them: left out of [`Metrics::digest`]).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cpu: BTreeMap<String, CpuStat>,
    /// XXH3-64 (hex) of the f64 bits of every body's state and applied command after every
    /// tick: equal digests mean bit-for-bit equal runs (in-process against processes, one
    /// run against another).
    #[serde(default)]
    pub state_digest: String,
    /// How a multi-process lockstep run's ticks were started and their replies collected
    /// (`null` / left out in process). Not a figure of the run: left out of [`Metrics::digest`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wakeups: Option<WakeStats>,
}

/// A vehicle's CPU budget and what it cost (its cgroup's `cpu.stat`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CpuStat {
    /// Its `[compute]` budget (share of one core), if any (`cpu_throttle` faults come on top).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub budget: Option<f64>,
    /// Quota periods it ran in, and in how many it ran out of quota.
    pub nr_periods: u64,
    pub nr_throttled: u64,
    /// How long it was held back, in total (µs).
    pub throttled_usec: u64,
}

/// How the world woke its vehicles and was woken by them (multi-process runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WakeStats {
    /// Lockstep ticks started on the futex barrier.
    pub barrier_ticks: u64,
    /// The broadcasts that started them: one per release group a tick (see
    /// `swarm_ipc::barrier::groups_for`), each once that group's inputs were out.
    pub barrier_releases: u64,
    /// The world's waits on the barrier's reply counter (one per tick when nothing is late).
    pub barrier_waits: u64,
    /// Input events sent (to vehicles that do not wait on the barrier, and in realtime).
    pub input_events: u64,
    /// The world's waits on the reply event.
    pub event_waits: u64,
}

impl Metrics {
    /// XXH3-64 (hex) of every figure but `mode` (which names the kind of run) and `wakeups`
    /// (how the transport woke the vehicles): equal for
    /// an in-process and a multi-process run of the same scenario.
    pub fn digest(&self) -> String {
        let mut m = self.clone();
        m.mode.clear();
        m.wakeups = None;
        m.cpu.clear();
        let json = serde_json::to_vec(&m).unwrap_or_default();
        format!("{:016x}", xxhash_rust::xxh3::xxh3_64(&json))
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn null_is_infinite<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let v: Option<f64> = serde::Deserialize::deserialize(d)?;
    Ok(v.unwrap_or(f64::INFINITY))
}

/// Counts of the radio frames of a run (see `World::begin_tick`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FrameStats {
    /// Ticks with at least one message due (one frame each).
    pub frames: u64,
    /// Messages written into frames (each once per frame).
    pub messages: u64,
    /// Copies handed to recipients (references into a frame).
    pub copies: u64,
    /// The largest frame (messages).
    pub max_messages: u64,
}
