//! Onboard computers: the compute model of each vehicle, by class or vehicle.
//!
//! ```toml
//! [compute."ugv-3"]      # one vehicle ("ugv" for every UGV, "uav" for the UAV)
//! delay_s = 0.04         # its answer is applied this much later: 2 ticks of 20 ms
//! clock_offset_s = 0.2   # its clock reads 0.2 s ahead from the start
//! clock_drift_ppm = 500  # and gains 500 µs every second
//! clock_error_s = 0.01   # plus a periodic error of this amplitude
//! clock_error_period_s = 60.0
//! cpu = 0.2              # a CPU budget: a fifth of one core (multi-process runs)
//! step_cpu_us = 2000     # extra CPU work its runtime does each step (a heavier algorithm)
//! ```
//!
//! A vehicle's clock is its own view of time: the time it is given with each input, the
//! arrival times of its inbox, and the send stamps its neighbours see on its messages are
//! its clock's reading of the world's time t,
//! `t + offset + drift·t + error·sin(2πt / period) + the clock steps so far` (fault kind
//! `clock_step`). Deterministic in both modes; in realtime the vehicle's own step timer
//! runs fast or slow by its drift too.
//!
//! A CPU budget is real, not a model: the supervisor puts the vehicle's process in a
//! cgroup of its own with a CPU quota of `cpu` × the period per period ([`cpu_period_us`]);
//! fault kind `cpu_throttle` changes it for a while. In lockstep it costs only wall time
//! (the world waits); in realtime the vehicle misses its deadlines.
//!
//! The delay is a model, deterministic in both modes: the world holds each answer of the
//! vehicle (command and radio messages) for `delay_s / dt` ticks before it applies it,
//! the last command staying in force meanwhile; a lockstep run with it is reproducible
//! bit for bit. In realtime it adds to the delay the processes really have.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarm_model::VehicleId;

/// One `[compute.*]` entry.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComputeConfig {
    /// How much later the vehicle's answers are applied (s): a whole number of ticks.
    #[serde(default)]
    pub delay_s: f64,
    /// Its clock's offset from the world's at t = 0 (s).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub clock_offset_s: f64,
    /// How fast its clock gains (> 0) or loses (< 0), in parts per million.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub clock_drift_ppm: f64,
    /// The amplitude of a periodic error of its clock (s), of period `clock_error_period_s`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub clock_error_s: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub clock_error_period_s: f64,
    /// Its CPU budget: a share of one core (0.2: a fifth), enforced by a cgroup.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<f64>,
    /// CPU time (µs) a Rust vehicle's runtime works after each control step, standing for
    /// a heavier algorithm on that computer (0: none). Changes no result in lockstep.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub step_cpu_us: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The `[compute]` table, by key.
pub type Compute = BTreeMap<String, ComputeConfig>;

/// The longest compute delay accepted (s).
pub const MAX_DELAY_S: f64 = 10.0;
/// The largest clock offset, periodic error or step (s).
pub const MAX_CLOCK_OFFSET_S: f64 = 3600.0;
/// The largest clock drift (ppm): 10 %.
pub const MAX_DRIFT_PPM: f64 = 100_000.0;
/// The most extra CPU work per step (µs).
pub const MAX_STEP_CPU_US: f64 = 1e6;
/// The largest CPU budget (cores).
pub const MAX_CPU: f64 = 64.0;
/// The kernel's least CPU quota per period (µs).
pub const MIN_QUOTA_US: f64 = 1000.0;

/// The cgroup period of a CPU budget for control period `dt_s` (µs): one control period
/// (so the budget is `cpu × dt` of CPU for each step: a longer period would let a vehicle
/// spend several steps' budget at once and then stall for several steps, a shorter one
/// would stall it within a step that fits its budget), within the kernel's 1 ms to 1 s.
pub fn cpu_period_us(dt_s: f64) -> u64 {
    (dt_s * 1e6).round().clamp(1000.0, 1_000_000.0) as u64
}

/// Checks a CPU budget (a share of a core) for control period `dt_s`: the error's text.
pub fn check_cpu(cpu: f64, dt_s: f64) -> Result<(), String> {
    let period = cpu_period_us(dt_s) as f64;
    let least = MIN_QUOTA_US / period;
    if cpu.is_finite() && (least - 1e-12..=MAX_CPU).contains(&cpu) {
        Ok(())
    } else {
        Err(format!(
            "must be a share of one core from {least} (the kernel's least quota, 1 ms, per period of {} ms: one control period) to {MAX_CPU}, not {cpu}",
            period / 1000.0
        ))
    }
}

/// Whether the run needs CPU budgets (a `cpu` entry or a `cpu_throttle` fault).
pub fn needs_cpu_budgets(s: &crate::Scenario) -> bool {
    s.compute.values().any(|c| c.cpu.is_some())
        || s.faults
            .iter()
            .any(|f| matches!(f, crate::faults::Fault::CpuThrottle { .. }))
}

/// The entry that applies to `id`: its own, else its class's (`uav` / `ugv`).
pub fn compute_for(c: &Compute, id: VehicleId) -> Option<&ComputeConfig> {
    crate::controllers::entry_for(c, id)
}

/// The ticks of `dt_s` by which `id`'s answers are held (0: none).
pub fn delay_ticks(c: &Compute, id: VehicleId, dt_s: f64) -> usize {
    compute_for(c, id).map_or(0, |e| (e.delay_s / dt_s).round() as usize)
}

/// Checks the keys (a class or a vehicle of the scenario) and each delay (finite, 0 to
/// [`MAX_DELAY_S`], a whole number of ticks of `dt_s`): the field and what is wrong.
pub fn validate(c: &Compute, n_ugvs: usize, dt_s: f64) -> Result<(), (String, String)> {
    for (key, e) in c {
        let field = format!("compute.{key}");
        if let Some(why) = crate::controllers::unknown_key(key, n_ugvs) {
            return Err((field, why));
        }
        let d = e.delay_s;
        if !d.is_finite() || !(0.0..=MAX_DELAY_S).contains(&d) {
            return Err((
                format!("{field}.delay_s"),
                format!("must be 0 to {MAX_DELAY_S} s, not {d}"),
            ));
        }
        check_clock(&field, e)?;
        if !(e.step_cpu_us.is_finite() && (0.0..=MAX_STEP_CPU_US).contains(&e.step_cpu_us)) {
            return Err((
                format!("{field}.step_cpu_us"),
                format!(
                    "must be a CPU time (µs) from 0 to {MAX_STEP_CPU_US}, not {}",
                    e.step_cpu_us
                ),
            ));
        }
        if let Some(cpu) = e.cpu {
            check_cpu(cpu, dt_s).map_err(|why| (format!("{field}.cpu"), why))?;
        }
        let ticks = d / dt_s;
        if (ticks - ticks.round()).abs() > 1e-6 {
            return Err((
                format!("{field}.delay_s"),
                format!("{d} s is not a whole number of ticks of {dt_s} s (the answer is applied a whole tick later)"),
            ));
        }
    }
    Ok(())
}

/// A clock's figures: finite, in range, a period for a periodic error.
fn check_clock(field: &str, e: &ComputeConfig) -> Result<(), (String, String)> {
    let range = |k: &str, v: f64, lim: f64, what: &str| {
        if v.is_finite() && v.abs() <= lim {
            Ok(())
        } else {
            Err((format!("{field}.{k}"), format!("must be {what} within ±{lim}, not {v}")))
        }
    };
    range("clock_offset_s", e.clock_offset_s, MAX_CLOCK_OFFSET_S, "an offset (s)")?;
    range("clock_drift_ppm", e.clock_drift_ppm, MAX_DRIFT_PPM, "a drift (ppm)")?;
    range("clock_error_s", e.clock_error_s, MAX_CLOCK_OFFSET_S, "an amplitude (s)")?;
    let p = e.clock_error_period_s;
    if e.clock_error_s != 0.0 && !(p.is_finite() && p > 0.0 && p <= 1e6) {
        return Err((
            format!("{field}.clock_error_period_s"),
            format!("a periodic clock error needs its period: a time (s) in (0, 1e6], not {p}"),
        ));
    }
    if e.clock_error_s == 0.0 && p != 0.0 {
        return Err((
            format!("{field}.clock_error_period_s"),
            "is the period of clock_error_s, which is 0: leave it out".into(),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Compute {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn a_vehicle_takes_its_own_entry_then_its_class() {
        let c = table("[ugv]\ndelay_s = 0.02\n[\"ugv-3\"]\ndelay_s = 0.06\n");
        assert_eq!(delay_ticks(&c, VehicleId::Ugv(3), 0.02), 3);
        assert_eq!(delay_ticks(&c, VehicleId::Ugv(0), 0.02), 1);
        assert_eq!(delay_ticks(&c, VehicleId::Uav, 0.02), 0);
        assert_eq!(validate(&c, 5, 0.02), Ok(()));
    }

    #[test]
    fn bad_keys_and_delays_are_refused_naming_the_field() {
        for (text, field, says) in [
            ("[\"ugv-9\"]\ndelay_s = 0.02\n", "compute.ugv-9", "neither a class"),
            ("[ugv]\ndelay_s = -0.02\n", "compute.ugv.delay_s", "must be 0 to 10"),
            ("[ugv]\ndelay_s = 11.0\n", "compute.ugv.delay_s", "must be 0 to 10"),
            (
                "[ugv]\ndelay_s = 0.03\n",
                "compute.ugv.delay_s",
                "not a whole number of ticks",
            ),
            ("[ugv]\nclock_offset_s = nan\n", "compute.ugv.clock_offset_s", "±3600"),
            (
                "[uav]\nclock_drift_ppm = 2e5\n",
                "compute.uav.clock_drift_ppm",
                "±100000",
            ),
            (
                "[uav]\nclock_drift_ppm = inf\n",
                "compute.uav.clock_drift_ppm",
                "±100000",
            ),
            (
                "[uav]\nclock_error_s = 0.1\n",
                "compute.uav.clock_error_period_s",
                "needs its period",
            ),
            (
                "[uav]\nclock_error_s = 0.1\nclock_error_period_s = -1.0\n",
                "compute.uav.clock_error_period_s",
                "needs its period",
            ),
            (
                "[uav]\nclock_error_period_s = 5.0\n",
                "compute.uav.clock_error_period_s",
                "leave it out",
            ),
        ] {
            let (f, why) = validate(&table(text), 5, 0.02).unwrap_err();
            assert_eq!(f, field, "{text}");
            assert!(why.contains(says), "{text}: {why}");
        }
        assert!(
            toml::from_str::<Compute>("[ugv]\ncpus = 0.2\n").is_err(),
            "unknown fields refused"
        );
        assert_eq!(validate(&table("[ugv]\ncpu = 0.05\n"), 5, 0.02), Ok(()));
        assert_eq!(cpu_period_us(0.02), 20_000);
        assert_eq!(cpu_period_us(0.0001), 1000);
    }
}
