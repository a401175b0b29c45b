//! Where the evenly spaced slots on the formation circle go when obstacles are near it.
//!
//! The n slots are `T + d_T·(cos φ_k, sin φ_k)` with `φ_k = φ + k·2π/n`. The UGVs choose φ
//! as the least rotation from their current angular order (see [`crate::agent`]); here φ
//! is moved, as little as possible, so that every slot keeps `need_m` (a UGV's radius plus
//! the avoidance stop gap) of clearance from every obstacle's surface. A slot closer than
//! that cannot be reached: the governor stops the UGV short of it.
//!
//! Rotating by a whole slot spacing only renumbers the slots, so each obstacle forbids one
//! interval of φ modulo the spacing: `|φ − β| mod step < h`, β the obstacle's bearing from
//! T and h the half-width of the arc of the circle that lies too close to it. The feasible
//! φ nearest the natural one is an interval edge or the natural φ itself, so the search
//! costs O(m²) for m obstacles, whatever n is. The scenario's validation calls
//! [`best_clearance`] with the same geometry, so a layout accepted there always has a
//! rotation that the UGVs find.

use crate::planning::CircleObstacle;
use crate::Vector2;

/// An obstacle as the slot geometry sees it: bearing and distance from T.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Polar {
    bearing_rad: f64,
    dist_m: f64,
    radius_m: f64,
}

fn polar(t: Vector2<f64>, o: &CircleObstacle) -> Polar {
    let r = Vector2::new(o.x_m, o.y_m) - t;
    Polar {
        bearing_rad: r.y.atan2(r.x),
        dist_m: r.norm(),
        radius_m: o.radius_m,
    }
}

/// `a` wrapped into [−step/2, step/2).
fn wrap_step(a: f64, step: f64) -> f64 {
    a - step * (a / step + 0.5).floor()
}

/// Distance from the obstacle's surface to the point of the circle `delta_rad` away from
/// its bearing.
fn clearance_at(d_t_m: f64, o: &Polar, delta_rad: f64) -> f64 {
    let d2 = d_t_m * d_t_m + o.dist_m * o.dist_m - 2.0 * d_t_m * o.dist_m * delta_rad.cos();
    d2.max(0.0).sqrt() - o.radius_m
}

/// Half-width of the arc of bearings (seen from T) whose circle points are closer than
/// `need_m` to the obstacle: `None` when no point is, `Some(π)` when every point is.
fn half_width(d_t_m: f64, o: &Polar, need_m: f64) -> Option<f64> {
    let reach = o.radius_m + need_m;
    if o.dist_m < 1e-12 {
        return (reach > d_t_m).then_some(std::f64::consts::PI);
    }
    let c = (d_t_m * d_t_m + o.dist_m * o.dist_m - reach * reach) / (2.0 * d_t_m * o.dist_m);
    if c >= 1.0 {
        None
    } else if c <= -1.0 {
        Some(std::f64::consts::PI)
    } else {
        Some(c.acos())
    }
}

/// The smallest clearance of any of the `n` slots at rotation `phi_rad` from any obstacle,
/// and which obstacle it is (`None` without obstacles).
pub fn min_clearance(
    t: Vector2<f64>,
    d_t_m: f64,
    n: usize,
    phi_rad: f64,
    obstacles: &[CircleObstacle],
) -> (f64, Option<usize>) {
    let step = std::f64::consts::TAU / n.max(1) as f64;
    let mut best = (f64::INFINITY, None);
    for (i, o) in obstacles.iter().enumerate() {
        let p = polar(t, o);
        let c = clearance_at(d_t_m, &p, wrap_step(phi_rad - p.bearing_rad, step));
        if c < best.0 {
            best = (c, Some(i));
        }
    }
    best
}

/// The rotation nearest `phi0_rad` (within half a slot spacing, so that no UGV changes
/// slot number) at which every slot has `need_m` of clearance; if there is none, the
/// rotation with the most clearance (what validation reports as the best available).
pub fn rotation(
    t: Vector2<f64>,
    d_t_m: f64,
    n: usize,
    phi0_rad: f64,
    need_m: f64,
    obstacles: &[CircleObstacle],
) -> f64 {
    if obstacles.is_empty() || n == 0 {
        return phi0_rad;
    }
    let step = std::f64::consts::TAU / n as f64;
    let polars: Vec<Polar> = obstacles.iter().map(|o| polar(t, o)).collect();
    let widths: Vec<Option<f64>> = polars.iter().map(|p| half_width(d_t_m, p, need_m)).collect();
    let feasible = |phi: f64| {
        polars
            .iter()
            .zip(&widths)
            .all(|(p, h)| h.is_none_or(|h| wrap_step(phi - p.bearing_rad, step).abs() >= h))
    };
    if feasible(phi0_rad) {
        return phi0_rad;
    }
    // the feasible rotation nearest phi0 lies just outside one of the forbidden intervals
    let mut best: Option<f64> = None;
    for (p, h) in polars.iter().zip(&widths) {
        let Some(h) = *h else { continue };
        if 2.0 * h >= step {
            continue;
        }
        for edge in [p.bearing_rad - h - 1e-9, p.bearing_rad + h + 1e-9] {
            let delta = wrap_step(edge - phi0_rad, step);
            if feasible(phi0_rad + delta) && best.is_none_or(|b| delta.abs() < b.abs()) {
                best = Some(delta);
            }
        }
    }
    match best {
        Some(delta) => phi0_rad + delta,
        None => best_clearance(t, d_t_m, n, obstacles).phi_rad,
    }
}

/// The rotation with the most clearance from the obstacles, as validation reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BestClearance {
    pub phi_rad: f64,
    /// The least clearance of any slot from any obstacle surface at `phi_rad`.
    pub clearance_m: f64,
    /// The obstacle that limits it.
    pub obstacle: Option<usize>,
}

/// Searches every rotation (a fine grid refined around its best point) for the most
/// clearance. Deterministic; used once per scenario by validation and by the UGVs only
/// when no rotation is clear.
pub fn best_clearance(t: Vector2<f64>, d_t_m: f64, n: usize, obstacles: &[CircleObstacle]) -> BestClearance {
    let step = std::f64::consts::TAU / n.max(1) as f64;
    let eval = |phi: f64| {
        let (c, o) = min_clearance(t, d_t_m, n, phi, obstacles);
        BestClearance {
            phi_rad: phi,
            clearance_m: c,
            obstacle: o,
        }
    };
    const GRID: usize = 4096;
    let mut best = eval(0.0);
    for k in 1..GRID {
        let b = eval(step * k as f64 / GRID as f64);
        if b.clearance_m > best.clearance_m {
            best = b;
        }
    }
    // refine: the clearance is continuous in φ, so a local search around the grid's best
    let mut h = step / GRID as f64;
    for _ in 0..40 {
        for phi in [best.phi_rad - h, best.phi_rad + h] {
            let b = eval(phi);
            if b.clearance_m > best.clearance_m {
                best = b;
            }
        }
        h *= 0.5;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obstacle(t: Vector2<f64>, bearing: f64, dist: f64, r: f64) -> CircleObstacle {
        CircleObstacle {
            x_m: t.x + dist * bearing.cos(),
            y_m: t.y + dist * bearing.sin(),
            radius_m: r,
        }
    }

    #[test]
    fn slots_rotate_off_an_obstacle_on_the_circle_by_the_least_angle() {
        let t = Vector2::new(1.0, -2.0);
        let (d, n, need) = (3.0, 5, 0.4);
        // an obstacle right on the circle, 0.1 rad from the natural first slot
        let obs = [obstacle(t, 0.1, d, 0.3)];
        assert!(min_clearance(t, d, n, 0.0, &obs).0 < need);
        let phi = rotation(t, d, n, 0.0, need, &obs);
        let (c, which) = min_clearance(t, d, n, phi, &obs);
        assert!(c >= need - 1e-6, "clearance {c}");
        assert_eq!(which, Some(0));
        // it moved away from the obstacle (negative direction), by no more than needed
        assert!(phi < 0.0 && phi > -std::f64::consts::TAU / n as f64 / 2.0, "{phi}");
        assert!((c - need).abs() < 1e-6, "exactly at the edge: {c}");
        // a clear rotation is left alone
        let far = [obstacle(t, 0.0, 10.0, 0.5)];
        assert_eq!(rotation(t, d, n, 0.2, need, &far), 0.2);
    }

    #[test]
    fn with_several_obstacles_the_result_clears_them_all() {
        let t = Vector2::zeros();
        let (d, n, need) = (4.0, 8, 0.4);
        let obs = [
            obstacle(t, 0.05, 4.2, 0.3),
            obstacle(t, 0.8, 3.9, 0.2),
            obstacle(t, 2.0, 4.0, 0.25),
        ];
        for k in 0..50 {
            let phi0 = -3.0 + 0.12 * k as f64;
            let phi = rotation(t, d, n, phi0, need, &obs);
            let (c, _) = min_clearance(t, d, n, phi, &obs);
            assert!(c >= need - 1e-6, "phi0 {phi0}: {c}");
            assert!(wrap_step(phi - phi0, std::f64::consts::TAU / n as f64).abs() <= std::f64::consts::PI / n as f64);
        }
    }

    #[test]
    fn an_impossible_layout_reports_the_best_available_and_the_obstacle() {
        let t = Vector2::zeros();
        // 12 slots 1.57 m apart on a circle of 3 m, an obstacle of 0.6 m on it: no rotation
        // keeps 0.4 m from it
        let obs = [obstacle(t, 7.0, 10.0, 0.2), obstacle(t, 1.0, 3.0, 0.6)];
        let b = best_clearance(t, 3.0, 12, &obs);
        assert_eq!(b.obstacle, Some(1));
        assert!(b.clearance_m < 0.4 && b.clearance_m > 0.0, "{b:?}");
        // the best is the midpoint between two slots: half the chord less the radius
        let half_step = std::f64::consts::PI / 12.0;
        let expect = 2.0 * 3.0 * (half_step / 2.0).sin() - 0.6;
        assert!((b.clearance_m - expect).abs() < 1e-6, "{} vs {expect}", b.clearance_m);
        let phi = rotation(t, 3.0, 12, 0.0, 0.4, &obs);
        assert!((min_clearance(t, 3.0, 12, phi, &obs).0 - expect).abs() < 1e-6);
    }
}
