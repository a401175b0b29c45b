//! The two coordination models of the thesis, as pure functions of what one UGV knows:
//! its own (reference) position, the virtual leader V_L and its neighbours' last reported
//! positions and velocities.
//!
//! * Kinematic model (chapter 4): desired velocities due to V_L (4.1) and the two closest
//!   neighbours (4.2), their convex combination (4.3) with sigmoid schedules (4.4–4.7),
//!   reference heading and speed (4.8–4.10), integrated by a virtual reference robot (4.11).
//! * Dynamic model (chapter 3): a virtual point mass pulled by springs and dampers to the
//!   two closest neighbours (3.1) and to V_L (3.2), dynamics (3.3), heading from velocity
//!   (3.4), adaptive k_neigh (3.6).
//!
//! Interpretations (SPEC "where the thesis is silent or contradicts itself"):
//! * Every schedule is a function of d_i2VL, the distance to V_L, as the text says; (3.6)
//!   and (4.6) print d_i2T.
//! * Table 5.2 gives k_near = 0.8, k_far = 0.1. Read literally with (4.6, 4.7) the
//!   neighbours would have weight 0.1 far away, the opposite of what the text says
//!   (neighbours dominate far away, V_L dominates near T). We read the two table values as
//!   the near and far values of **k_VL**, so k_VL = 0.1 far (k_neigh = 0.9) and k_VL = 0.8
//!   near (k_neigh = 0.2), and (4.7) gives k_neigh = 1 − k_VL.
//! * d_near = 2·d_T·sin(π/n) (3.5, 4.5) with n the number of UGVs *alive* (known to the
//!   UGV from whom it still hears), so a failed UGV's gap is closed.
//! * The dynamic model's m_V, k_VL, c_VL and c_neigh are not given. We choose m_V = 1 kg,
//!   k_VL = 10 (between Table 5.1's k_near = 2 and k_far = 52, so that k_neigh dominates
//!   far away and k_VL near, as the text says), c_VL = 4, and c_neigh scheduled from 3
//!   (far) to 0.5 (near) by the same sigmoid, plus a ground friction c_0 = 1.5 on the
//!   absolute velocity: with c_neigh = 0 near T, as printed, nothing damps the motion
//!   along the circle and the masses oscillate around T forever.

use crate::Vector2;
use serde::{Deserialize, Serialize};

/// `near + (far − near) / (1 + exp(η (d_relax − d + ζ)))`: the schedule of (3.6), (4.4),
/// (4.6). Far from V_L (d ≫ d_relax) it is `far`; near it is `near`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sigmoid {
    pub near: f64,
    pub far: f64,
    pub d_relax_m: f64,
    pub eta: f64,
    pub zeta: f64,
}

impl Sigmoid {
    pub fn value(&self, d_m: f64) -> f64 {
        let e = (self.eta * (self.d_relax_m - d_m + self.zeta)).clamp(-700.0, 700.0);
        self.near + (self.far - self.near) / (1.0 + e.exp())
    }
}

/// d_near of (3.5)/(4.5): the chord between neighbours evenly spaced on the circle of
/// radius d_T. For n < 2 there is no neighbour and the value is d_T.
pub fn d_near(d_t_m: f64, n_alive: usize) -> f64 {
    if n_alive < 2 {
        d_t_m
    } else {
        2.0 * d_t_m * (std::f64::consts::PI / n_alive as f64).sin()
    }
}

/// What one UGV believes about a neighbour: its last reported position and velocity,
/// extrapolated to now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub id: u16,
    pub pos: Vector2<f64>,
    pub vel: Vector2<f64>,
}

/// The closest and second closest neighbours of `p` (ties broken by id, deterministically).
pub fn two_closest(p: Vector2<f64>, neighbours: &[Neighbour]) -> (Option<Neighbour>, Option<Neighbour>) {
    let mut best: [Option<(f64, Neighbour)>; 2] = [None, None];
    for n in neighbours {
        let d = (n.pos - p).norm();
        let better = |b: &Option<(f64, Neighbour)>| match b {
            None => true,
            Some((bd, bn)) => d < *bd || (d == *bd && n.id < bn.id),
        };
        if better(&best[0]) {
            best[1] = best[0];
            best[0] = Some((d, *n));
        } else if better(&best[1]) {
            best[1] = Some((d, *n));
        }
    }
    (best[0].map(|b| b.1), best[1].map(|b| b.1))
}

/// Parameters of the kinematic model (chapter 4, Table 5.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicParams {
    /// k_lin of (4.1, 4.2).
    pub k_lin: f64,
    /// k_VL near V_L (Table 5.2 "k_near" in our reading, see the module doc).
    pub k_vl_near: f64,
    /// k_VL far from V_L (Table 5.2 "k_far" in our reading).
    pub k_vl_far: f64,
    pub d_relax_m: f64,
    pub d_far_m: f64,
    pub alpha_lim_rad: f64,
    pub eta: f64,
    pub zeta: f64,
    /// k_rot of (4.9).
    pub k_rot: f64,
}

impl Default for KinematicParams {
    fn default() -> Self {
        Self {
            k_lin: 0.8,
            k_vl_near: 0.8,
            k_vl_far: 0.1,
            d_relax_m: 5.0,
            d_far_m: 2.35,
            alpha_lim_rad: 1.0,
            eta: 10.0,
            zeta: 0.5,
            k_rot: 2.0,
        }
    }
}

impl KinematicParams {
    /// k_VL as a function of d_i2VL (our reading of 4.6, 4.7).
    pub fn k_vl(&self, d_i2vl: f64) -> f64 {
        Sigmoid {
            near: self.k_vl_near,
            far: self.k_vl_far,
            d_relax_m: self.d_relax_m,
            eta: self.eta,
            zeta: self.zeta,
        }
        .value(d_i2vl)
    }
    /// d_neigh of (4.4).
    pub fn d_neigh(&self, d_i2vl: f64, d_near_m: f64) -> f64 {
        Sigmoid {
            near: d_near_m,
            far: self.d_far_m,
            d_relax_m: self.d_relax_m,
            eta: self.eta,
            zeta: self.zeta,
        }
        .value(d_i2vl)
    }
}

/// The desired velocity v_des (4.1–4.3) of a UGV at `p`.
pub fn kinematic_v_des(
    k: &KinematicParams,
    p: Vector2<f64>,
    vl: Vector2<f64>,
    d_t_m: f64,
    d_near_m: f64,
    neighbours: &[Neighbour],
) -> Vector2<f64> {
    let to_vl = vl - p;
    let d_i2vl = to_vl.norm();
    let n_i2vl = if d_i2vl > 1e-9 {
        to_vl / d_i2vl
    } else {
        Vector2::zeros()
    };
    // (4.1)
    let v_i2vl = k.k_lin * (d_i2vl - d_t_m) * n_i2vl;
    // (4.2)
    let d_neigh = k.d_neigh(d_i2vl, d_near_m);
    let (c, sc) = two_closest(p, neighbours);
    let spring = |n: &Neighbour| {
        let r = n.pos - p;
        let d = r.norm();
        if d < 1e-9 {
            Vector2::zeros()
        } else {
            k.k_lin * (d - d_neigh) * (r / d)
        }
    };
    let mut v_neigh = c.as_ref().map(spring).unwrap_or_else(Vector2::zeros);
    if d_i2vl >= k.d_relax_m {
        if let Some(sc) = sc.as_ref() {
            v_neigh += spring(sc);
        }
    }
    // (4.3) with (4.6, 4.7) in our reading.
    let k_vl = k.k_vl(d_i2vl);
    k_vl * v_i2vl + (1.0 - k_vl) * v_neigh
}

/// Reference speed and turn rate of the virtual reference robot (4.8–4.10).
pub fn kinematic_reference_inputs(k: &KinematicParams, heading_ref: f64, v_des: Vector2<f64>) -> (f64, f64) {
    let speed = v_des.norm();
    if speed < 1e-9 {
        return (0.0, 0.0);
    }
    let a_des = v_des.y.atan2(v_des.x); // (4.8)
    let e_a = crate::wrap_pi(heading_ref - a_des); // (4.9)
    let u2 = -k.k_rot * e_a;
    let u1 = if e_a.abs() >= k.alpha_lim_rad {
        speed / e_a.abs() // (4.10)
    } else {
        speed / k.alpha_lim_rad
    };
    (u1, u2)
}

/// Parameters of the dynamic model (chapter 3, Table 5.1 and our choices, see module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicParams {
    pub mass_kg: f64,
    pub k_near: f64,
    pub k_far: f64,
    pub k_vl: f64,
    pub c_vl: f64,
    pub c_neigh_far: f64,
    pub c_neigh_near: f64,
    pub c_ground: f64,
    pub d_relax_m: f64,
    pub d_far_m: f64,
    pub eta: f64,
    pub zeta: f64,
}

impl Default for DynamicParams {
    fn default() -> Self {
        Self {
            mass_kg: 1.0,
            k_near: 2.0,
            k_far: 52.0,
            k_vl: 10.0,
            c_vl: 4.0,
            c_neigh_far: 3.0,
            c_neigh_near: 0.5,
            c_ground: 1.5,
            d_relax_m: 3.0,
            d_far_m: 2.45,
            eta: 10.0,
            zeta: 0.5,
        }
    }
}

impl DynamicParams {
    fn sig(&self, near: f64, far: f64, d: f64) -> f64 {
        Sigmoid {
            near,
            far,
            d_relax_m: self.d_relax_m,
            eta: self.eta,
            zeta: self.zeta,
        }
        .value(d)
    }
    /// k_neigh of (3.6), as a function of d_i2VL.
    pub fn k_neigh(&self, d_i2vl: f64) -> f64 {
        self.sig(self.k_near, self.k_far, d_i2vl)
    }
}

/// Net force (3.1)–(3.3) on the virtual mass at `p` moving with `v`.
pub fn dynamic_force(
    dp: &DynamicParams,
    p: Vector2<f64>,
    v: Vector2<f64>,
    vl: Vector2<f64>,
    d_t_m: f64,
    d_near_m: f64,
    neighbours: &[Neighbour],
) -> Vector2<f64> {
    let from_vl = p - vl;
    let d_i2vl = from_vl.norm();
    let n_vl = if d_i2vl > 1e-9 {
        from_vl / d_i2vl
    } else {
        Vector2::zeros()
    };
    // (3.2): unit vector from V_L to R_i, so the force pulls in when d > d_T.
    let f_vl = -(dp.k_vl * (d_i2vl - d_t_m) + dp.c_vl * v.dot(&n_vl)) * n_vl;
    let k_neigh = dp.k_neigh(d_i2vl);
    let c_neigh = dp.sig(dp.c_neigh_near, dp.c_neigh_far, d_i2vl);
    let d_neigh = dp.sig(d_near_m, dp.d_far_m, d_i2vl);
    let (c, sc) = two_closest(p, neighbours);
    let spring = |n: &Neighbour| {
        let r = p - n.pos;
        let d = r.norm();
        if d < 1e-9 {
            return Vector2::zeros();
        }
        let u = r / d;
        -(k_neigh * (d - d_neigh) + c_neigh * (v - n.vel).dot(&u)) * u
    };
    let f_neigh =
        c.as_ref().map(spring).unwrap_or_else(Vector2::zeros) + sc.as_ref().map(spring).unwrap_or_else(Vector2::zeros);
    f_vl + f_neigh - dp.c_ground * v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_sigmoid_takes_its_far_and_near_values() {
        let k = KinematicParams::default();
        assert!((k.k_vl(100.0) - k.k_vl_far).abs() < 1e-9);
        assert!((k.k_vl(0.0) - k.k_vl_near).abs() < 1e-9);
        // the text: neighbours dominate far away, V_L near
        assert!(1.0 - k.k_vl(100.0) > k.k_vl(100.0));
        assert!(k.k_vl(0.0) > 1.0 - k.k_vl(0.0));
        assert!((k.d_neigh(100.0, 2.0) - k.d_far_m).abs() < 1e-9);
        assert!((k.d_neigh(0.0, 2.0) - 2.0).abs() < 1e-9);
        let d = DynamicParams::default();
        assert!((d.k_neigh(100.0) - 52.0).abs() < 1e-9);
        assert!((d.k_neigh(0.0) - 2.0).abs() < 1e-9);
        assert!(d.k_neigh(100.0) > d.k_vl && d.k_vl > d.k_neigh(0.0));
        // monotone and halfway at d_relax + ζ
        let s = Sigmoid {
            near: 1.0,
            far: 3.0,
            d_relax_m: 5.0,
            eta: 10.0,
            zeta: 0.5,
        };
        assert!((s.value(5.5) - 2.0).abs() < 1e-12);
        assert!(s.value(4.0) < s.value(5.0) && s.value(5.0) < s.value(6.0));
    }

    #[test]
    fn d_near_matches_the_tables() {
        // Tables list d_near = 2 which fits n = 3 with d_T = 2/√3.
        assert!((d_near(2.0 / 3f64.sqrt(), 3) - 2.0).abs() < 1e-12);
        assert!((d_near(1.5, 2) - 3.0).abs() < 1e-12);
        assert!((d_near(2.0, 4) - 2.0 * 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn two_closest_orders_by_distance_then_id() {
        let n = |id, x: f64| Neighbour {
            id,
            pos: Vector2::new(x, 0.0),
            vel: Vector2::zeros(),
        };
        let (c, sc) = two_closest(Vector2::zeros(), &[n(3, 5.0), n(1, 2.0), n(2, -2.0), n(4, 1.0)]);
        assert_eq!(c.map(|c| c.id), Some(4));
        assert_eq!(sc.map(|c| c.id), Some(1));
    }

    #[test]
    fn kinematic_vdes_points_at_vl_far_away_and_holds_the_circle() {
        let k = KinematicParams::default();
        let v = kinematic_v_des(&k, Vector2::new(-20.0, 0.0), Vector2::zeros(), 1.5, 2.0, &[]);
        assert!(v.x > 0.0 && v.y.abs() < 1e-12);
        let v = kinematic_v_des(&k, Vector2::new(-1.5, 0.0), Vector2::zeros(), 1.5, 2.0, &[]);
        assert!(v.norm() < 1e-12);
    }

    #[test]
    fn kinematic_reference_inputs_saturate_with_heading_error() {
        let k = KinematicParams::default();
        let (u1, u2) = kinematic_reference_inputs(&k, 0.0, Vector2::new(0.5, 0.0));
        assert!((u1 - 0.5).abs() < 1e-12 && u2.abs() < 1e-12);
        let (u1b, u2b) = kinematic_reference_inputs(&k, 0.0, Vector2::new(-0.5, 0.0));
        assert!(u1b < u1 && u2b.abs() > 1.0);
    }

    #[test]
    fn dynamic_force_equilibrium_on_the_even_circle() {
        let dp = DynamicParams::default();
        let d_t = 1.5;
        let n = 4;
        let dn = d_near(d_t, n);
        let pts: Vec<Vector2<f64>> = (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                Vector2::new(d_t * a.cos(), d_t * a.sin())
            })
            .collect();
        for i in 0..n {
            let others: Vec<Neighbour> = (0..n)
                .filter(|j| *j != i)
                .map(|j| Neighbour {
                    id: j as u16,
                    pos: pts[j],
                    vel: Vector2::zeros(),
                })
                .collect();
            let f = dynamic_force(&dp, pts[i], Vector2::zeros(), Vector2::zeros(), d_t, dn, &others);
            assert!(f.norm() < 1e-6, "force {f:?}");
        }
    }
}
