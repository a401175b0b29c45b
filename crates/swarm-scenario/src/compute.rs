//! Onboard computers: the compute model of each vehicle, by class or vehicle.
//!
//! ```toml
//! [compute."ugv-3"]      # one vehicle ("ugv" for every UGV, "uav" for the UAV)
//! delay_s = 0.04         # its answer is applied this much later: 2 ticks of 20 ms
//! clock_offset_s = 0.2   # its clock reads 0.2 s ahead from the start
//! clock_drift_ppm = 500  # and gains 500 µs every second
//! clock_error_s = 0.01   # plus a periodic error of this amplitude
//! clock_error_period_s = 60.0
//! ```
//!
//! A vehicle's clock is its own view of time: the time it is given with each input, the
//! arrival times of its inbox, and the send stamps its neighbours see on its messages are
//! its clock's reading of the world's time t,
//! `t + offset + drift·t + error·sin(2πt / period) + the clock steps so far` (fault kind
//! `clock_step`). Deterministic in both modes; in realtime the vehicle's own step timer
//! runs fast or slow by its drift too.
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
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl ComputeConfig {
    /// Whether its clock is the world's.
    pub fn ideal_clock(&self) -> bool {
        self.clock_offset_s == 0.0 && self.clock_drift_ppm == 0.0 && self.clock_error_s == 0.0
    }
}

/// The `[compute]` table, by key.
pub type Compute = BTreeMap<String, ComputeConfig>;

/// The longest compute delay accepted (s).
pub const MAX_DELAY_S: f64 = 10.0;
/// The largest clock offset, periodic error or step (s).
pub const MAX_CLOCK_OFFSET_S: f64 = 3600.0;
/// The largest clock drift (ppm): 10 %.
pub const MAX_DRIFT_PPM: f64 = 100_000.0;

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
            toml::from_str::<Compute>("[ugv]\ncpu = 0.2\n").is_err(),
            "unknown fields refused"
        );
    }
}
