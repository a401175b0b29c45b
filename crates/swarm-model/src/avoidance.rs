//! Collision avoidance: our design of the "virtual collision prediction region" that the
//! thesis takes from [53] without giving it (SPEC asks for one).
//!
//! Each UGV knows the other bodies only from what it heard (neighbours' reported
//! positions, extrapolated with their reported velocity; the last position of a neighbour
//! that fell silent, which may be a dead body) and from the scenario's obstacle map (which
//! the UAV mapped, 4.5). Two rules act on that picture:
//!
//! 1. **Steer** (on the desired velocity, before the reference robot): a body inside the
//!    prediction sector ahead of the desired motion (half-angle `sector_half_angle_rad`,
//!    reaching `steer_range_m` beyond contact) rotates the desired velocity away from it,
//!    by up to 90° as the gap closes. Static obstacles are passed on the side the desired
//!    velocity already leans to; moving neighbours by the keep-right rule (both turn right,
//!    as ships do head-on), which breaks the symmetric deadlock of two robots meeting.
//! 2. **Govern** (on every speed command, of the reference robot and of the wheels): forward
//!    speed towards a body in the sector is scaled down linearly from `slow_gap_m` to
//!    `stop_gap_m`, and any motion with a component towards a body closer than `stop_gap_m`
//!    is stopped. Turning on the spot is always allowed: a disc that turns cannot hit
//!    anything. `stop_gap_m` covers the error of the neighbour estimate (radio delay × speed).

use crate::unicycle::{UgvCommand, UgvState};
use crate::Vector2;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AvoidanceParams {
    pub sector_half_angle_rad: f64,
    pub stop_gap_m: f64,
    pub slow_gap_m: f64,
    pub steer_range_m: f64,
}

impl Default for AvoidanceParams {
    fn default() -> Self {
        Self {
            sector_half_angle_rad: 60f64.to_radians(),
            stop_gap_m: 0.2,
            slow_gap_m: 0.7,
            steer_range_m: 1.2,
        }
    }
}

/// Another body as one UGV believes it to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub pos: Vector2<f64>,
    pub radius_m: f64,
    /// Static bodies (obstacles, silent neighbours) are passed on the nearer side;
    /// moving ones by the keep-right rule.
    pub moving: bool,
}

fn rotate(v: Vector2<f64>, a: f64) -> Vector2<f64> {
    let (s, c) = a.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Rule 1: rotates the desired velocity away from the most pressing body ahead.
pub fn steer(
    p: Vector2<f64>,
    radius_m: f64,
    v_des: Vector2<f64>,
    bodies: &[Body],
    a: &AvoidanceParams,
) -> Vector2<f64> {
    let speed = v_des.norm();
    if speed < 1e-9 {
        return v_des;
    }
    let dir = v_des / speed;
    let mut best: Option<(f64, f64)> = None; // (weight, signed rotation)
    for b in bodies {
        let r = b.pos - p;
        let dist = r.norm();
        if dist < 1e-9 {
            continue;
        }
        let gap = dist - radius_m - b.radius_m;
        let cos = r.dot(&dir) / dist;
        if gap > a.steer_range_m || cos < a.sector_half_angle_rad.cos() {
            continue;
        }
        let w = (1.0 - (gap - a.stop_gap_m) / (a.steer_range_m - a.stop_gap_m)).clamp(0.0, 1.0);
        let cross = dir.x * r.y - dir.y * r.x; // > 0: body on the left
                                               // keep right for neighbours (and dead ahead); pass a static body on its far side
        let side = if !b.moving && cross < -1e-6 { 1.0 } else { -1.0 };
        if best.is_none_or(|(bw, _)| w > bw) {
            best = Some((w, side * w * std::f64::consts::FRAC_PI_2));
        }
    }
    match best {
        Some((_, rot)) => rotate(v_des, rot),
        None => v_des,
    }
}

/// Rule 2 for a motion of `speed` (signed) along heading `heading_rad` from `p`: the
/// governed speed.
pub fn govern_speed(
    p: Vector2<f64>,
    heading_rad: f64,
    speed: f64,
    radius_m: f64,
    bodies: &[Body],
    a: &AvoidanceParams,
) -> f64 {
    if speed == 0.0 {
        return 0.0;
    }
    let dir = Vector2::new(heading_rad.cos(), heading_rad.sin()) * speed.signum();
    let mut factor: f64 = 1.0;
    for b in bodies {
        let r = b.pos - p;
        let dist = r.norm();
        if dist < 1e-9 {
            continue;
        }
        let gap = dist - radius_m - b.radius_m;
        let cos = r.dot(&dir) / dist;
        if cos <= 0.0 {
            continue;
        }
        if gap <= a.stop_gap_m {
            return 0.0;
        }
        if cos >= a.sector_half_angle_rad.cos() && gap < a.slow_gap_m {
            factor = factor.min((gap - a.stop_gap_m) / (a.slow_gap_m - a.stop_gap_m));
        }
    }
    speed * factor.clamp(0.0, 1.0)
}

/// Rule 2 applied to a wheel command.
pub fn govern(s: &UgvState, c: UgvCommand, radius_m: f64, bodies: &[Body], a: &AvoidanceParams) -> UgvCommand {
    UgvCommand {
        u1_mps: govern_speed(Vector2::new(s.x_m, s.y_m), s.heading_rad, c.u1_mps, radius_m, bodies, a),
        u2_radps: c.u2_radps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unicycle::{step_exact, UgvParams};

    #[test]
    fn governor_stops_before_contact_and_allows_backing_off() {
        let a = AvoidanceParams::default();
        let b = [Body {
            pos: Vector2::new(1.0, 0.0),
            radius_m: 0.2,
            moving: false,
        }];
        let p = UgvParams::default();
        let mut s = UgvState::default();
        for _ in 0..500 {
            let c = govern(
                &s,
                UgvCommand {
                    u1_mps: 1.0,
                    u2_radps: 0.0,
                },
                0.2,
                &b,
                &a,
            )
            .saturate(&p);
            s = step_exact(&s, c, 0.02);
        }
        let gap = (1.0 - s.x_m) - 0.4;
        assert!(gap > 0.0 && gap <= a.stop_gap_m + 0.05, "gap {gap}");
        let back = govern(
            &s,
            UgvCommand {
                u1_mps: -0.5,
                u2_radps: 0.0,
            },
            0.2,
            &b,
            &a,
        );
        assert_eq!(back.u1_mps, -0.5);
    }

    #[test]
    fn steer_keeps_right_for_neighbours_and_passes_obstacles_on_the_near_side() {
        let a = AvoidanceParams::default();
        let v = Vector2::new(1.0, 0.0);
        let ahead = |y: f64, moving| Body {
            pos: Vector2::new(0.9, y),
            radius_m: 0.2,
            moving,
        };
        let r = steer(Vector2::zeros(), 0.2, v, &[ahead(0.0, true)], &a);
        assert!(r.y < 0.0, "keep right: {r:?}");
        // obstacle slightly to the right: pass it on the left
        let r = steer(Vector2::zeros(), 0.2, v, &[ahead(-0.1, false)], &a);
        assert!(r.y > 0.0, "{r:?}");
        // nothing ahead: unchanged
        let r = steer(Vector2::zeros(), 0.2, v, &[ahead(-3.0, false)], &a);
        assert_eq!(r, v);
    }
}
