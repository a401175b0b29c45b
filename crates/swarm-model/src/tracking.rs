//! UGV controllers of chapter 2: Samson's trajectory tracking law (2.11) on the
//! transformed errors (2.9), and the time-varying parking law (2.14).
//!
//! Interpretation of (2.11): as printed it drops the `e2` factor of the source it cites
//! (Morin & Samson 2004). Without it the lateral error is never corrected, so this
//! module implements the cited form
//! `u2 = u2_ref − k2·u1_ref·(sin e3 / e3)·e2 − k3·e3`, with angle errors wrapped to (−π, π].

use crate::unicycle::{UgvCommand, UgvState};
use crate::{sinc, wrap_pi};
use serde::{Deserialize, Serialize};

/// A reference pose with its feed-forward velocities, from a virtual reference robot (2.6).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub u1_mps: f64,
    pub u2_radps: f64,
}

/// Gains of the tracking law (2.11): k1 (= k_t1), k2 (lateral, from the cited form), k3 (= k_t2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingGains {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
}

impl Default for TrackingGains {
    fn default() -> Self {
        Self {
            k1: 1.5,
            k2: 4.0,
            k3: 2.5,
        }
    }
}

/// Transformed errors (2.8, 2.9): the robot's pose minus the reference, in the robot frame.
pub fn transformed_errors(s: &UgvState, x_ref: f64, y_ref: f64, a_ref: f64) -> (f64, f64, f64) {
    let ex = s.x_m - x_ref;
    let ey = s.y_m - y_ref;
    let ea = wrap_pi(s.heading_rad - a_ref);
    let (sa, ca) = s.heading_rad.sin_cos();
    (ca * ex + sa * ey, -sa * ex + ca * ey, ea)
}

/// Samson's tracking law (2.11, cited form).
pub fn track(s: &UgvState, r: &Reference, g: &TrackingGains) -> UgvCommand {
    let (e1, e2, e3) = transformed_errors(s, r.x_m, r.y_m, r.heading_rad);
    UgvCommand {
        u1_mps: -g.k1 * e1 + r.u1_mps * e3.cos(),
        u2_radps: r.u2_radps - g.k2 * r.u1_mps * sinc(e3) * e2 - g.k3 * e3,
    }
}

/// Gains of the parking law (2.14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParkingGains {
    pub kp1: f64,
    pub kp2: f64,
}

impl Default for ParkingGains {
    fn default() -> Self {
        Self { kp1: 1.0, kp2: 2.0 }
    }
}

/// The parking law (2.14) towards the fixed pose (x_p, y_p, α_p), with its time-varying
/// term `e2p²·sin(t)` (t is simulation time).
pub fn park(s: &UgvState, x_p: f64, y_p: f64, a_p: f64, t_s: f64, g: &ParkingGains) -> UgvCommand {
    let (e1, e2, e3) = transformed_errors(s, x_p, y_p, a_p);
    UgvCommand {
        u1_mps: -g.kp1 * e1,
        u2_radps: -g.kp2 * e3 + e2 * e2 * t_s.sin(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unicycle::{step_exact, UgvParams};

    #[test]
    fn samson_converges_on_a_circle_from_an_offset_start() {
        // Reference: radius 3 m circle at 0.5 m/s.
        let (rad, v) = (3.0, 0.5);
        let w = v / rad;
        let reference = |t: f64| Reference {
            x_m: rad * (w * t).cos(),
            y_m: rad * (w * t).sin(),
            heading_rad: wrap_pi(w * t + std::f64::consts::FRAC_PI_2),
            u1_mps: v,
            u2_radps: w,
        };
        let p = UgvParams::default();
        let g = TrackingGains::default();
        let mut s = UgvState {
            x_m: 4.0,
            y_m: -1.0,
            heading_rad: 0.0,
        };
        let dt = 0.02;
        let mut err_at_end = f64::MAX;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let c = track(&s, &reference(t), &g).saturate(&p);
            s = step_exact(&s, c, dt);
            let r = reference(t + dt);
            err_at_end = ((s.x_m - r.x_m).powi(2) + (s.y_m - r.y_m).powi(2)).sqrt();
        }
        let r = reference(3000.0 * dt);
        let ea = wrap_pi(s.heading_rad - r.heading_rad).abs();
        assert!(err_at_end < 0.01, "position error {err_at_end}");
        assert!(ea < 0.01, "heading error {ea}");
    }

    #[test]
    fn printed_form_without_e2_does_not_correct_lateral_error() {
        // Documents why the cited form is used: a pure lateral offset on a straight line.
        let reference = |t: f64| Reference {
            x_m: 0.5 * t,
            y_m: 0.0,
            heading_rad: 0.0,
            u1_mps: 0.5,
            u2_radps: 0.0,
        };
        let g = TrackingGains::default();
        let mut s = UgvState {
            x_m: 0.0,
            y_m: 0.5,
            heading_rad: 0.0,
        };
        let printed = |s: &UgvState, r: &Reference| {
            let (e1, _e2, e3) = transformed_errors(s, r.x_m, r.y_m, r.heading_rad);
            UgvCommand {
                u1_mps: -g.k1 * e1 + r.u1_mps * e3.cos(),
                u2_radps: -r.u1_mps * sinc(e3) - g.k3 * e3 + r.u2_radps,
            }
        };
        let mut s2 = s;
        for k in 0..1000 {
            let t = k as f64 * 0.02;
            s = step_exact(&s, track(&s, &reference(t), &g), 0.02);
            s2 = step_exact(&s2, printed(&s2, &reference(t)), 0.02);
        }
        assert!(s.y_m.abs() < 0.01, "cited form lateral error {}", s.y_m);
        assert!(s2.y_m.abs() > 0.1, "printed form unexpectedly corrected: {}", s2.y_m);
    }

    #[test]
    fn parking_reduces_a_lateral_offset_slowly() {
        // (2.14)'s only lateral correction is the e2²·sin(t) term: it works, but slowly,
        // which is why the agent drives to its slot with the tracking law first.
        let g = ParkingGains::default();
        let mut s = UgvState {
            x_m: 0.0,
            y_m: 0.2,
            heading_rad: 0.0,
        };
        for k in 0..(300.0 / 0.02) as usize {
            s = step_exact(&s, park(&s, 0.0, 0.0, 0.0, k as f64 * 0.02, &g), 0.02);
        }
        let err = (s.x_m.powi(2) + s.y_m.powi(2)).sqrt();
        println!("lateral 0.2 m → {err:.4} m after 300 s");
        // without the time-varying term the offset would stay at exactly 0.2 m
        assert!(err < 0.199, "no progress: {err}");
    }

    #[test]
    fn parking_converges_from_several_starts() {
        let p = UgvParams::default();
        let g = ParkingGains::default();
        let goal = (1.0, 2.0, 0.7);
        // Pure heading errors of any size, longitudinal offsets, and lateral offsets of
        // a few centimetres (how the agent uses it: it switches to parking within
        // `slot_capture_m` of its slot).
        let starts = [
            (1.0, 2.0, -2.0),
            (1.0, 2.0, 3.0),
            (1.0 + 0.3 * 0.7f64.cos(), 2.0 + 0.3 * 0.7f64.sin(), 0.7),
            (1.02, 2.02, 1.5),
            (0.97, 1.98, -0.5),
        ];
        for (x, y, a) in starts {
            let mut s = UgvState {
                x_m: x,
                y_m: y,
                heading_rad: a,
            };
            let dt = 0.02;
            for k in 0..(60.0 / dt) as usize {
                let c = park(&s, goal.0, goal.1, goal.2, k as f64 * dt, &g).saturate(&p);
                s = step_exact(&s, c, dt);
            }
            let pos_err = ((s.x_m - goal.0).powi(2) + (s.y_m - goal.1).powi(2)).sqrt();
            let a_err = wrap_pi(s.heading_rad - goal.2).abs();
            println!("park from ({x},{y},{a}): pos err {pos_err:.4} m, heading err {a_err:.4} rad");
            assert!(pos_err < 0.03, "from ({x},{y},{a}) pos err {pos_err}");
            assert!(a_err < 5f64.to_radians(), "from ({x},{y},{a}) heading err {a_err}");
        }
    }
}
