//! Generated scenarios for stress sweeps: n UGVs from seeded starts in one of three
//! layouts, and seeded obstacles between the group and T or beside the formation circle.
//!
//! * `random`: anywhere 2–10 m outside the formation circle, all round T, 1 m apart at
//!   least, random headings;
//! * `clustered`: the group of [`crate::random_starts`] (8–14 m from T within ±0.6 rad of
//!   one bearing, 1 m apart at least, random headings);
//! * `line`: a line across the bearing to T, 10 m out, 0.9 m between centres (0.5 m of
//!   surface gap), random headings;
//! * `ring`: evenly spaced on a ring inside the formation circle (half its radius) with
//!   a random offset and ±0.2 rad of jitter, random headings: every UGV must move out.
//!
//! Obstacles (radius 0.3–0.8 m) go on the way from the group to T (3–7 m from T) or
//! beside the circle (0.1–1 m clear of it), each drawn until it keeps 0.5 m from every
//! start and other obstacle and the scenario still validates (the slots must be able to
//! rotate off it). The same seed gives the same scenario.

use crate::{random_starts, Scenario, UgvStart};
use rand::{Rng, SeedableRng};
use swarm_model::agent::ModelKind;
use swarm_model::planning::CircleObstacle;

/// How the UGVs stand at the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartLayout {
    Random,
    Clustered,
    Line,
    Ring,
}

impl StartLayout {
    pub const ALL: [StartLayout; 4] = [
        StartLayout::Random,
        StartLayout::Clustered,
        StartLayout::Line,
        StartLayout::Ring,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StartLayout::Random => "random",
            StartLayout::Clustered => "clustered",
            StartLayout::Line => "line",
            StartLayout::Ring => "ring",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.name() == s)
    }
}

/// The most obstacles [`generated`] places.
pub const MAX_OBSTACLES: usize = 8;

/// A scenario of `n` UGVs in `layout` with `n_obstacles` obstacles, from `seed` (see the
/// module doc). Errors only when the obstacles cannot be placed.
pub fn generated(
    model: ModelKind,
    n: usize,
    layout: StartLayout,
    n_obstacles: usize,
    seed: u64,
) -> Result<Scenario, String> {
    if n_obstacles > MAX_OBSTACLES {
        return Err(format!("at most {MAX_OBSTACLES} obstacles, got {n_obstacles}"));
    }
    let mut s = random_starts(model, n, seed);
    s.name = format!("{}-{}-{n}-o{n_obstacles}-s{seed}", model.name(), layout.name());
    s.description = format!("generated: {} starts, {n_obstacles} obstacles", layout.name());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ n as u64);
    let d_t = s.target.d_t_m;
    let bearing: f64 = match s.ugvs.first() {
        Some(u) => u.y_m.atan2(u.x_m),
        None => 0.0,
    };
    match layout {
        StartLayout::Clustered => {}
        StartLayout::Line => {
            let (c, sn) = (bearing.cos(), bearing.sin());
            let spacing = 0.9;
            s.ugvs = (0..n)
                .map(|k| {
                    let off = (k as f64 - (n as f64 - 1.0) / 2.0) * spacing;
                    UgvStart {
                        x_m: 10.0 * c - off * sn,
                        y_m: 10.0 * sn + off * c,
                        heading_deg: rng.gen_range(-180.0..180.0),
                    }
                })
                .collect();
        }
        StartLayout::Random => s.ugvs = random_layout(n, d_t, &mut rng)?,
        StartLayout::Ring => {
            let r = 0.5 * d_t;
            let step = std::f64::consts::TAU / n.max(1) as f64;
            let jitter = 0.2f64.min(0.3 * step);
            let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            s.ugvs = (0..n)
                .map(|k| {
                    let a = phase + step * k as f64 + rng.gen_range(-jitter..jitter);
                    UgvStart {
                        x_m: r * a.cos(),
                        y_m: r * a.sin(),
                        heading_deg: rng.gen_range(-180.0..180.0),
                    }
                })
                .collect();
        }
    }
    if layout != StartLayout::Clustered {
        let cx = s.ugvs.iter().map(|u| u.x_m).sum::<f64>() / n.max(1) as f64;
        let cy = s.ugvs.iter().map(|u| u.y_m).sum::<f64>() / n.max(1) as f64;
        // the UAV starts near the group (round T: beside the circle)
        s.uav.start_m = if matches!(layout, StartLayout::Ring | StartLayout::Random) {
            let a = bearing;
            [(d_t + 5.0) * a.cos(), (d_t + 5.0) * a.sin(), 3.0]
        } else {
            [cx * 0.85, cy * 0.85, 3.0]
        };
    }
    place_obstacles(&mut s, n_obstacles, bearing, &mut rng)?;
    Ok(s)
}

/// `n` starts at random 2–10 m outside the circle of `d_t`, at least 1 m apart.
fn random_layout(n: usize, d_t: f64, rng: &mut rand_chacha::ChaCha8Rng) -> Result<Vec<UgvStart>, String> {
    let mut starts: Vec<UgvStart> = Vec::with_capacity(n);
    let mut tries = 0;
    while starts.len() < n {
        tries += 1;
        if tries > 200_000 {
            return Err(format!("could place only {} of {n} random starts", starts.len()));
        }
        let r = d_t + rng.gen_range(2.0..10.0);
        let a: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        let (x, y) = (r * a.cos(), r * a.sin());
        if starts
            .iter()
            .all(|o| ((o.x_m - x).powi(2) + (o.y_m - y).powi(2)).sqrt() >= 1.0)
        {
            starts.push(UgvStart {
                x_m: x,
                y_m: y,
                heading_deg: rng.gen_range(-180.0..180.0),
            });
        }
    }
    Ok(starts)
}

/// Places `n_obstacles` obstacles of `s` (its old ones removed): each either on the way
/// in (3–7 m beyond the circle, near `bearing`) or beside the circle, clear of every UGV
/// and obstacle, and kept only where the scenario still validates.
fn place_obstacles(
    s: &mut Scenario,
    n_obstacles: usize,
    bearing: f64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<(), String> {
    s.obstacles.clear();
    let (n, d_t) = (s.ugvs.len(), s.target.d_t_m);
    let body = s.ugv.body.radius_m;
    let mut tries = 0;
    while s.obstacles.len() < n_obstacles {
        tries += 1;
        if tries > 10_000 {
            return Err(format!(
                "could place only {} of {n_obstacles} obstacles around {n} UGVs",
                s.obstacles.len()
            ));
        }
        let radius_m = rng.gen_range(0.3..0.8);
        let (dist, a) = if rng.gen_bool(0.5) {
            (rng.gen_range(3.0..7.0) + d_t, bearing + rng.gen_range(-0.4..0.4))
        } else {
            (
                d_t + body + radius_m + rng.gen_range(0.1..1.0),
                rng.gen_range(0.0..std::f64::consts::TAU),
            )
        };
        let o = CircleObstacle {
            x_m: dist * a.cos(),
            y_m: dist * a.sin(),
            radius_m,
        };
        let clear_of =
            |x: f64, y: f64, r: f64| ((o.x_m - x).powi(2) + (o.y_m - y).powi(2)).sqrt() >= o.radius_m + r + 0.5;
        if !s.ugvs.iter().all(|u| clear_of(u.x_m, u.y_m, body))
            || !s.obstacles.iter().all(|p| clear_of(p.x_m, p.y_m, p.radius_m))
        {
            continue;
        }
        s.obstacles.push(o);
        if s.validate("generated").is_err() {
            s.obstacles.pop();
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_validates_and_is_reproducible() {
        for layout in StartLayout::ALL {
            for n in [2, 7, 32] {
                for k in 0..=3 {
                    let a = generated(ModelKind::Kinematic, n, layout, k, 5).expect("placed");
                    a.validate("generated").expect("valid");
                    assert_eq!(a.ugvs.len(), n);
                    assert_eq!(a.obstacles.len(), k);
                    let b = generated(ModelKind::Kinematic, n, layout, k, 5).expect("placed");
                    assert_eq!(a.to_toml(), b.to_toml());
                    let c = generated(ModelKind::Kinematic, n, layout, k, 6).expect("placed");
                    assert_ne!(a.to_toml(), c.to_toml());
                }
            }
        }
        assert!(generated(ModelKind::Kinematic, 4, StartLayout::Line, 9, 1).is_err());
        assert_eq!(StartLayout::parse("ring"), Some(StartLayout::Ring));
        assert_eq!(StartLayout::parse("random"), Some(StartLayout::Random));
        assert_eq!(StartLayout::parse("grid"), None);
    }
}
