//! Pure models of swarm: vehicle physics, controllers, planners and both coordination
//! models of Ulun (2013), *UAV Based Group Coordination of UGVs*.
//!
//! Nothing in this crate knows about processes, clocks or IPC: every function takes the
//! state and the time it needs and returns commands. The same code runs inside the
//! vehicle and world processes and in the in-process runner, which is what makes a
//! lockstep multi-process run bit-for-bit equal to an in-process run.
//!
//! Equation numbers in the docs are the thesis's.

pub mod agent;
pub mod avoidance;
pub mod coordination;
pub mod detour;
pub mod metrics;
pub mod planning;
pub mod quadrotor;
pub mod radio;
pub mod slots;
pub mod tracking;
pub mod unicycle;

pub use nalgebra::{Vector2, Vector3};

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// `sin(x)/x`, equal to 1 at 0 (used by Samson's tracking law).
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-6 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The index of a vehicle in a scenario: the UAV is `uav-0`, UGVs are `ugv-0` … `ugv-{n−1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum VehicleId {
    Uav,
    Ugv(u16),
}

impl VehicleId {
    /// Dense index used on the wire and in arrays: UAV = 0, `ugv-k` = k + 1.
    pub fn index(self) -> u16 {
        match self {
            VehicleId::Uav => 0,
            VehicleId::Ugv(k) => k + 1,
        }
    }
    pub fn from_index(i: u16) -> Self {
        if i == 0 {
            VehicleId::Uav
        } else {
            VehicleId::Ugv(i - 1)
        }
    }
    /// The process name a user sees in `ps`: `uav-0`, `ugv-3`.
    pub fn name(self) -> String {
        match self {
            VehicleId::Uav => "uav-0".to_string(),
            VehicleId::Ugv(k) => format!("ugv-{k}"),
        }
    }
    /// Parses `uav-0` / `ugv-3`.
    pub fn parse(s: &str) -> Option<Self> {
        if s == "uav-0" || s == "uav" {
            return Some(VehicleId::Uav);
        }
        s.strip_prefix("ugv-")?.parse().ok().map(VehicleId::Ugv)
    }
}

impl std::fmt::Display for VehicleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn wrap_pi_range() {
        for k in -20..20 {
            let a = k as f64 * 0.7;
            let w = wrap_pi(a);
            assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI + 1e-12);
            assert!(((a - w) / std::f64::consts::TAU).round() * std::f64::consts::TAU - (a - w) < 1e-9);
        }
        assert_eq!(wrap_pi(std::f64::consts::PI), std::f64::consts::PI);
        assert!((wrap_pi(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
    #[test]
    fn vehicle_names_round_trip() {
        for id in [VehicleId::Uav, VehicleId::Ugv(0), VehicleId::Ugv(11)] {
            assert_eq!(VehicleId::parse(&id.name()), Some(id));
            assert_eq!(VehicleId::from_index(id.index()), id);
        }
        assert_eq!(VehicleId::parse("ugv-x"), None);
    }
}
