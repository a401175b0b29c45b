//! The success figures of SPEC "Success", computed from ground truth by the world (never
//! by the vehicles): UAV hover error, radius / spacing / heading errors of the live UGVs,
//! and contacts.

use crate::Vector2;
use serde::{Deserialize, Serialize};

/// SPEC thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Thresholds {
    pub hover_error_m: f64,
    pub hover_speed_mps: f64,
    /// Radius tolerance as a fraction of d_T.
    pub radius_frac: f64,
    pub spacing_deg: f64,
    pub heading_deg: f64,
    /// A UGV counts as parked when |u1| and |u2| stay below these.
    pub parked_speed_mps: f64,
    pub parked_turn_radps: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            hover_error_m: 0.1,
            hover_speed_mps: 0.05,
            radius_frac: 0.05,
            spacing_deg: 5.0,
            heading_deg: 5.0,
            parked_speed_mps: 0.02,
            parked_turn_radps: 0.05,
        }
    }
}

/// One live UGV as the metrics see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UgvTruth {
    pub pos: Vector2<f64>,
    pub heading_rad: f64,
    pub u1_mps: f64,
    pub u2_radps: f64,
}

/// Formation figures at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Formation {
    pub uav_hover_error_m: f64,
    pub uav_speed_mps: f64,
    pub radius_error_max_m: f64,
    pub spacing_error_max_deg: f64,
    pub heading_error_max_deg: f64,
    pub all_parked: bool,
    pub ok: bool,
}

/// Evaluates criteria 1–4 of SPEC "Success" (criterion 5, no overlap, is tracked over time
/// by the world).
pub fn formation(
    target: Vector2<f64>,
    d_t_m: f64,
    uav_ground: Vector2<f64>,
    uav_speed_mps: f64,
    ugvs: &[UgvTruth],
    th: &Thresholds,
) -> Formation {
    let uav_hover_error_m = (uav_ground - target).norm();
    let mut radius_error_max_m: f64 = 0.0;
    let mut heading_error_max_deg: f64 = 0.0;
    let mut all_parked = true;
    let mut angles = Vec::with_capacity(ugvs.len());
    for u in ugvs {
        let r = u.pos - target;
        radius_error_max_m = radius_error_max_m.max((r.norm() - d_t_m).abs());
        let facing = (-r.y).atan2(-r.x);
        heading_error_max_deg = heading_error_max_deg.max(crate::wrap_pi(u.heading_rad - facing).abs().to_degrees());
        all_parked &= u.u1_mps.abs() <= th.parked_speed_mps && u.u2_radps.abs() <= th.parked_turn_radps;
        angles.push(r.y.atan2(r.x));
    }
    let spacing_error_max_deg = spacing_error_deg(&mut angles);
    let ok = uav_hover_error_m <= th.hover_error_m
        && uav_speed_mps <= th.hover_speed_mps
        && radius_error_max_m <= th.radius_frac * d_t_m
        && spacing_error_max_deg <= th.spacing_deg
        && heading_error_max_deg <= th.heading_deg
        && all_parked;
    Formation {
        uav_hover_error_m,
        uav_speed_mps,
        radius_error_max_m,
        spacing_error_max_deg,
        heading_error_max_deg,
        all_parked,
        ok,
    }
}

/// How far each UGV (`ugvs`: their positions) is from its slot of the formation the
/// success criteria ask for: the n evenly spaced points of the circle of radius `d_t_m`
/// round `target`, turned to fit the UGVs' angles best (the circular mean of their
/// offsets), the k-th UGV by angle on the k-th point. A measure of a UGV's progress that
/// needs nothing of its controller: it falls as the UGV closes in on its place, and an
/// oscillation or a circle never takes it below the least it reached.
pub fn slot_distances(target: Vector2<f64>, d_t_m: f64, ugvs: &[Vector2<f64>]) -> Vec<f64> {
    let n = ugvs.len();
    let mut order: Vec<(f64, usize)> = ugvs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let r = p - target;
            (r.y.atan2(r.x), i)
        })
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let step = std::f64::consts::TAU / n.max(1) as f64;
    let (mut s, mut c) = (0.0, 0.0);
    for (k, (a, _)) in order.iter().enumerate() {
        let off = a - step * k as f64;
        s += off.sin();
        c += off.cos();
    }
    let phi0 = s.atan2(c);
    let mut out = vec![0.0; n];
    for (k, &(_, i)) in order.iter().enumerate() {
        let phi = phi0 + step * k as f64;
        out[i] = (ugvs[i] - (target + d_t_m * Vector2::new(phi.cos(), phi.sin()))).norm();
    }
    out
}

/// Largest deviation of an angular gap between circle neighbours from 360°/n.
pub fn spacing_error_deg(angles: &mut [f64]) -> f64 {
    let n = angles.len();
    if n < 2 {
        return 0.0;
    }
    angles.sort_by(|a, b| a.total_cmp(b));
    let ideal = 360.0 / n as f64;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let next = if i + 1 < n {
            angles[i + 1]
        } else {
            angles[0] + std::f64::consts::TAU
        };
        worst = worst.max(((next - angles[i]).to_degrees() - ideal).abs());
    }
    worst
}

#[cfg(test)]
mod tests {
    #[test]
    fn slot_distances_are_zero_on_an_even_circle_and_grow_off_it() {
        use crate::Vector2;
        let t = Vector2::new(3.0, -1.0);
        let on: Vec<Vector2<f64>> = (0..5)
            .map(|k| {
                let a = 0.3 + std::f64::consts::TAU * k as f64 / 5.0;
                t + 4.0 * Vector2::new(a.cos(), a.sin())
            })
            .collect();
        for d in super::slot_distances(t, 4.0, &on) {
            assert!(d < 1e-9, "{d}");
        }
        // one UGV 1 m outside the circle: 1 m from its slot (the others' slots barely move)
        let mut off = on.clone();
        off[2] = t + 5.0 * (on[2] - t) / 4.0;
        let d = super::slot_distances(t, 4.0, &off);
        assert!((d[2] - 1.0).abs() < 1e-9, "{d:?}");
        assert!(d[0] < 1e-9 && d[4] < 1e-9);
        // one UGV alone: its distance to the circle
        let d = super::slot_distances(t, 4.0, &[t + Vector2::new(0.0, 6.5)]);
        assert!((d[0] - 2.5).abs() < 1e-12);
        assert!(super::slot_distances(t, 4.0, &[]).is_empty());
    }

    use super::*;

    fn ring(n: usize, d_t: f64, jitter_deg: f64) -> Vec<UgvTruth> {
        (0..n)
            .map(|i| {
                let a = (i as f64 * 360.0 / n as f64 + if i == 0 { jitter_deg } else { 0.0 }).to_radians();
                UgvTruth {
                    pos: Vector2::new(d_t * a.cos(), d_t * a.sin()),
                    heading_rad: crate::wrap_pi(a + std::f64::consts::PI),
                    u1_mps: 0.0,
                    u2_radps: 0.0,
                }
            })
            .collect()
    }

    #[test]
    fn perfect_ring_is_ok_and_uneven_ring_is_not() {
        let th = Thresholds::default();
        let f = formation(Vector2::zeros(), 2.0, Vector2::zeros(), 0.0, &ring(5, 2.0, 0.0), &th);
        assert!(f.ok, "{f:?}");
        assert!(f.spacing_error_max_deg < 1e-9 && f.heading_error_max_deg < 1e-9);
        let f = formation(Vector2::zeros(), 2.0, Vector2::zeros(), 0.0, &ring(5, 2.0, 6.0), &th);
        assert!(!f.ok);
        assert!((f.spacing_error_max_deg - 6.0).abs() < 1e-9);
        let f = formation(
            Vector2::new(0.2, 0.0),
            2.0,
            Vector2::zeros(),
            0.0,
            &ring(3, 2.0, 0.0),
            &th,
        );
        assert!(!f.ok, "hover error must fail");
    }
}
