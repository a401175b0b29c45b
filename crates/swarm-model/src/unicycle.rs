//! Unicycle UGV kinematics (2.1) and wheel speeds (2.2), with the speed limits of
//! chapter 5 (|u1| ≤ 1 m/s, |u2| ≤ π/3 rad/s) and a body radius for contacts.

use serde::{Deserialize, Serialize};

/// Physical parameters of one UGV.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UgvParams {
    /// |u1| limit (chapter 5: 1 m/s).
    pub max_speed_mps: f64,
    /// |u2| limit (chapter 5: π/3 rad/s).
    pub max_turn_radps: f64,
    /// L_G of (2.2): half the wheel axis.
    pub half_axle_m: f64,
    /// Body radius used for contacts (SPEC default 0.2 m).
    pub radius_m: f64,
    /// The motor drivers' watchdog: with no fresh command for this long the wheels stop
    /// (a frozen or dead controller does not drive on blindly).
    pub command_timeout_s: f64,
}

impl Default for UgvParams {
    fn default() -> Self {
        Self {
            max_speed_mps: 1.0,
            max_turn_radps: std::f64::consts::FRAC_PI_3,
            half_axle_m: 0.1,
            radius_m: 0.2,
            command_timeout_s: 0.2,
        }
    }
}

/// Pose of a UGV: position of its centre and orientation α.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UgvState {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

/// Linear and angular velocity inputs (u1, u2) of (2.1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UgvCommand {
    pub u1_mps: f64,
    pub u2_radps: f64,
}

impl UgvCommand {
    pub const STOP: UgvCommand = UgvCommand {
        u1_mps: 0.0,
        u2_radps: 0.0,
    };
    /// Clamps to the vehicle's limits; NaN becomes 0 so a bad controller cannot poison physics.
    pub fn saturate(self, p: &UgvParams) -> Self {
        let c = |v: f64, m: f64| if v.is_finite() { v.clamp(-m, m) } else { 0.0 };
        Self {
            u1_mps: c(self.u1_mps, p.max_speed_mps),
            u2_radps: c(self.u2_radps, p.max_turn_radps),
        }
    }
}

/// Wheel centre speeds (u_R, u_L) from (u1, u2): the inverse of (2.2).
pub fn wheel_speeds(p: &UgvParams, c: UgvCommand) -> (f64, f64) {
    (
        c.u1_mps + p.half_axle_m * c.u2_radps,
        c.u1_mps - p.half_axle_m * c.u2_radps,
    )
}

/// (u1, u2) from the wheel centre speeds, (2.2).
pub fn from_wheel_speeds(p: &UgvParams, u_r: f64, u_l: f64) -> UgvCommand {
    UgvCommand {
        u1_mps: 0.5 * (u_r + u_l),
        u2_radps: (u_r - u_l) / (2.0 * p.half_axle_m),
    }
}

/// Time derivative of (2.1).
pub fn derivative(s: &UgvState, c: UgvCommand) -> (f64, f64, f64) {
    (
        c.u1_mps * s.heading_rad.cos(),
        c.u1_mps * s.heading_rad.sin(),
        c.u2_radps,
    )
}

/// Integrates (2.1) over `dt_s` with the command held: the exact solution (a circular arc,
/// or a straight line when u2 = 0), so no integration error accumulates.
pub fn step_exact(s: &UgvState, c: UgvCommand, dt_s: f64) -> UgvState {
    let a0 = s.heading_rad;
    let a1 = a0 + c.u2_radps * dt_s;
    let (dx, dy) = if (c.u2_radps * dt_s).abs() < 1e-9 {
        let am = 0.5 * (a0 + a1);
        (c.u1_mps * dt_s * am.cos(), c.u1_mps * dt_s * am.sin())
    } else {
        let r = c.u1_mps / c.u2_radps;
        (r * (a1.sin() - a0.sin()), -r * (a1.cos() - a0.cos()))
    };
    UgvState {
        x_m: s.x_m + dx,
        y_m: s.y_m + dy,
        heading_rad: crate::wrap_pi(a1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_inputs_close_the_circle() {
        // u1 = 0.5 m/s, u2 = 0.25 rad/s: radius 2 m, period 2π/0.25 s.
        let c = UgvCommand {
            u1_mps: 0.5,
            u2_radps: 0.25,
        };
        let period = std::f64::consts::TAU / 0.25;
        let steps = 10_000;
        let dt = period / steps as f64;
        let mut s = UgvState::default();
        let mut max_r_err: f64 = 0.0;
        for _ in 0..steps {
            s = step_exact(&s, c, dt);
            // centre of the circle is (0, 2)
            let r = (s.x_m.powi(2) + (s.y_m - 2.0).powi(2)).sqrt();
            max_r_err = max_r_err.max((r - 2.0).abs());
        }
        assert!(max_r_err < 1e-9, "radius error {max_r_err}");
        assert!(s.x_m.abs() < 1e-6 && s.y_m.abs() < 1e-6, "did not close: {s:?}");
        assert!(crate::wrap_pi(s.heading_rad).abs() < 1e-6);
    }

    #[test]
    fn exact_step_matches_fine_euler() {
        let c = UgvCommand {
            u1_mps: 0.8,
            u2_radps: -0.9,
        };
        let s0 = UgvState {
            x_m: 1.0,
            y_m: -2.0,
            heading_rad: 0.3,
        };
        let exact = step_exact(&s0, c, 0.5);
        let mut e = s0;
        let n = 100_000;
        for _ in 0..n {
            let (dx, dy, da) = derivative(&e, c);
            let h = 0.5 / n as f64;
            e.x_m += dx * h;
            e.y_m += dy * h;
            e.heading_rad += da * h;
        }
        assert!((exact.x_m - e.x_m).abs() < 1e-5 && (exact.y_m - e.y_m).abs() < 1e-5);
    }

    #[test]
    fn wheel_speed_round_trip_and_limits() {
        let p = UgvParams::default();
        let c = UgvCommand {
            u1_mps: 0.4,
            u2_radps: 0.7,
        };
        let (r, l) = wheel_speeds(&p, c);
        let back = from_wheel_speeds(&p, r, l);
        assert!((back.u1_mps - c.u1_mps).abs() < 1e-12 && (back.u2_radps - c.u2_radps).abs() < 1e-12);
        let s = UgvCommand {
            u1_mps: 3.0,
            u2_radps: f64::NAN,
        }
        .saturate(&p);
        assert_eq!(s.u1_mps, 1.0);
        assert_eq!(s.u2_radps, 0.0);
    }
}
