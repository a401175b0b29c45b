//! Onboard computers: the compute model of each vehicle, by class or vehicle.
//!
//! ```toml
//! [compute."ugv-3"]      # one vehicle ("ugv" for every UGV, "uav" for the UAV)
//! delay_s = 0.04         # its answer is applied this much later: 2 ticks of 20 ms
//! ```
//!
//! The delay is a model, deterministic in both modes: the world holds each answer of the
//! vehicle (command and radio messages) for `delay_s / dt` ticks before it applies it,
//! the last command staying in force meanwhile; a lockstep run with it is reproducible
//! bit for bit. In realtime it adds to the delay the processes really have.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarm_model::VehicleId;

/// One `[compute.*]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComputeConfig {
    /// How much later the vehicle's answers are applied (s): a whole number of ticks.
    #[serde(default)]
    pub delay_s: f64,
}

/// The `[compute]` table, by key.
pub type Compute = BTreeMap<String, ComputeConfig>;

/// The longest compute delay accepted (s).
pub const MAX_DELAY_S: f64 = 10.0;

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
