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
//!    `stop_gap_m`; closer than `stop_gap_m`, the speed at which the gap closes is held to
//!    1/s × (gap − stop_gap/2), so that a motion straight at the body stops and one along
//!    its surface goes on, and no gap ever closes below half the stop gap. Turning on the spot is always allowed: a disc that turns cannot hit
//!    anything. `stop_gap_m` covers the error of the neighbour estimate (radio delay × speed).
//!
//! Two more rules keep the governor from ever freezing a group (regression: two UGVs at
//! the same bearing from T, 0.2 m apart, each wanting to move with a component towards
//! the other, stood still from 78 s to the time limit):
//!
//! 3. **Slide**: after steering, the component of the desired velocity towards any body
//!    closer than halfway between the stop and slow gaps is removed, fully at the stop
//!    gap, and a little outward push added, so that the desired motion is always one the
//!    governor lets through: along the other body's surface or away from it.
//! 4. **Yield** ([`Yielding`]): a UGV whose forward motion the governor has held back for
//!    `yield_after_s` because of a moving neighbour with a lower index (the priority: the
//!    lower index has right of way, a total order every UGV knows) backs off: for
//!    `back_off_s` it moves away from that neighbour, 30° to the right. Held back by
//!    anything else (a neighbour of higher index, a parked or silent one, an obstacle) it
//!    backs off after `stubborn_after_s`, so that a group blocked in any way always moves
//!    within bounded time; the governor still applies to the back-off, so nothing is hit.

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
    /// Held back this long by a moving neighbour of lower index: back off.
    pub yield_after_s: f64,
    /// Held back this long by anything: back off.
    pub stubborn_after_s: f64,
    /// How long a back-off lasts.
    pub back_off_s: f64,
}

impl Default for AvoidanceParams {
    fn default() -> Self {
        Self {
            sector_half_angle_rad: 60f64.to_radians(),
            stop_gap_m: 0.2,
            slow_gap_m: 0.7,
            steer_range_m: 1.2,
            yield_after_s: 1.0,
            stubborn_after_s: 4.0,
            back_off_s: 1.5,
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
    /// The neighbour's dense vehicle index (its priority: lower goes first); `None` for
    /// an obstacle.
    pub id: Option<u16>,
}

/// Whether a body at offset `r` is surely farther than `reach_m` (centre to centre): a
/// cheap test on the squared distance, with a margin far above any rounding, so that it
/// only skips bodies that the exact test on `r.norm()` after it would skip too (the
/// results stay bit for bit the same; a NaN offset is never skipped here). Each UGV looks
/// at every body it knows on every step: at 255 UGVs most are far away.
pub(crate) fn surely_beyond(r: Vector2<f64>, reach_m: f64) -> bool {
    let reach = reach_m + 1e-6 * (1.0 + reach_m.abs());
    reach >= 0.0 && r.norm_squared() > reach * reach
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
        if surely_beyond(r, a.steer_range_m + radius_m + b.radius_m) {
            continue;
        }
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
    let v = match best {
        Some((_, rot)) => rotate(v_des, rot),
        None => v_des,
    };
    slide(p, radius_m, v, bodies, a)
}

/// Outward push added at the stop gap, as a fraction of the speed (≈ 8°): a heading that
/// converges on the slide direction then never points towards the body.
const SLIDE_OUTWARD: f64 = 0.15;

/// Rule 3: removes the desired velocity's component towards close bodies (see the
/// module doc). The speed is kept where the direction allows.
fn slide(p: Vector2<f64>, radius_m: f64, v: Vector2<f64>, bodies: &[Body], a: &AvoidanceParams) -> Vector2<f64> {
    let speed = v.norm();
    if speed < 1e-9 {
        return v;
    }
    let slide_gap = 0.5 * (a.stop_gap_m + a.slow_gap_m);
    let mut out = v;
    for b in bodies {
        let r = b.pos - p;
        if surely_beyond(r, slide_gap + radius_m + b.radius_m) {
            continue;
        }
        let dist = r.norm();
        if dist < 1e-9 {
            continue;
        }
        let gap = dist - radius_m - b.radius_m;
        if gap >= slide_gap {
            continue;
        }
        let n = r / dist;
        let towards = out.dot(&n);
        if towards <= 0.0 {
            continue;
        }
        let w = ((slide_gap - gap) / (slide_gap - a.stop_gap_m)).clamp(0.0, 1.0);
        out -= n * (w * towards + w * SLIDE_OUTWARD * speed);
    }
    let left = out.norm();
    if left > 1e-9 {
        out * (speed / left).min(4.0)
    } else {
        out
    }
}

/// How fast the governor lets the gap to a body inside the stop gap close, per metre of
/// gap above half the stop gap.
const BARRIER_RATE_HZ: f64 = 1.0;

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
    govern_speed_by(p, heading_rad, speed, radius_m, bodies, a).0
}

/// [`govern_speed`], and the index in `bodies` of the body that holds it back most.
pub fn govern_speed_by(
    p: Vector2<f64>,
    heading_rad: f64,
    speed: f64,
    radius_m: f64,
    bodies: &[Body],
    a: &AvoidanceParams,
) -> (f64, Option<usize>) {
    if speed == 0.0 {
        return (0.0, None);
    }
    let dir = Vector2::new(heading_rad.cos(), heading_rad.sin()) * speed.signum();
    let mut factor: f64 = 1.0;
    let mut by = None;
    // a body farther than both gaps holds nothing back
    let reach = a.stop_gap_m.max(a.slow_gap_m);
    for (i, b) in bodies.iter().enumerate() {
        let r = b.pos - p;
        if surely_beyond(r, reach + radius_m + b.radius_m) {
            continue;
        }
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
            // inside the stop gap the approach speed (speed × cos) is held to
            // BARRIER_RATE × (gap − stop_gap / 2): head-on that is a stop short of half the
            // stop gap, but a motion nearly along the other's surface goes on, so that a UGV
            // squeezed between two bodies can still slide out (regression: one held
            // 0.2 m from two obstacles at once, turning on the spot until the run stalled)
            let allowed = (BARRIER_RATE_HZ * (gap - 0.5 * a.stop_gap_m)).max(0.0);
            let f = (allowed / (speed.abs() * cos)).min(1.0);
            if f < factor {
                factor = f;
                by = Some(i);
            }
            continue;
        }
        if cos >= a.sector_half_angle_rad.cos() && gap < a.slow_gap_m {
            let f = (gap - a.stop_gap_m) / (a.slow_gap_m - a.stop_gap_m);
            if f < factor {
                factor = f;
                by = Some(i);
            }
        }
    }
    (speed * factor.clamp(0.0, 1.0), by)
}

/// Rule 4: when a UGV held back by the governor backs off (see the module doc). Pure
/// state, advanced once per control step with what the governor did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Yielding {
    /// Since when the motion has been held back, and by which body (its id, or its
    /// position for an obstacle: a different blocker restarts the count).
    held: Option<(f64, Option<u16>)>,
    /// Backing off until then, in this direction.
    back_off: Option<(f64, Vector2<f64>)>,
}

/// A speed held back to below this fraction of the one asked for counts as held back.
const HELD_FRACTION: f64 = 0.25;
/// Speeds below this are not a wish to move.
const MIN_SPEED_MPS: f64 = 0.02;

impl Yielding {
    /// The direction to move in while backing off at `t_s`.
    pub fn backing_off(&self, t_s: f64) -> Option<Vector2<f64>> {
        self.back_off.and_then(|(until, dir)| (t_s < until).then_some(dir))
    }

    /// Records one step: the speed asked for, the one the governor allowed and the body
    /// that held it back; starts a back-off when the rule says so.
    #[allow(clippy::too_many_arguments)]
    pub fn observe(
        &mut self,
        t_s: f64,
        my_id: u16,
        me: Vector2<f64>,
        asked: f64,
        allowed: f64,
        blocker: Option<&Body>,
        around: Around<'_>,
        a: &AvoidanceParams,
    ) {
        if self.backing_off(t_s).is_some() {
            return;
        }
        self.back_off = None;
        let held = asked.abs() >= MIN_SPEED_MPS && allowed.abs() < HELD_FRACTION * asked.abs();
        let Some(b) = blocker.filter(|_| held) else {
            self.held = None;
            return;
        };
        let since = match self.held {
            Some((since, id)) if id == b.id => since,
            _ => {
                self.held = Some((t_s, b.id));
                t_s
            }
        };
        let right_of_way = b.moving && b.id.is_some_and(|j| j < my_id);
        let patience = if right_of_way {
            a.yield_after_s
        } else {
            a.stubborn_after_s
        };
        if t_s - since >= patience {
            let away = away_from_all(me, b, around, a);
            self.back_off = Some((t_s + a.back_off_s, rotate(away, -std::f64::consts::FRAC_PI_6)));
            self.held = None;
        }
    }
}

/// What surrounds a UGV held back: its own radius and the bodies it senses.
#[derive(Debug, Clone, Copy)]
pub struct Around<'a> {
    pub radius_m: f64,
    pub bodies: &'a [Body],
}

/// The way out for a UGV at `me` held back by `blocker`: away from every body whose surface
/// is within the slow gap at once (the sum of their pushes, each the unit vector away from
/// it weighted by the inverse of the gap, so the nearest pushes hardest), never from the
/// blocker alone — backing off from one body into another is how a UGV gets trapped in a
/// notch between a dead body and an obstacle. Away from the blocker where the pushes cancel.
pub fn away_from_all(me: Vector2<f64>, blocker: &Body, around: Around<'_>, a: &AvoidanceParams) -> Vector2<f64> {
    let unit = |v: Vector2<f64>| (v.norm() > 1e-9).then(|| v / v.norm());
    let push = |b: &Body| -> Option<Vector2<f64>> {
        let r = me - b.pos;
        let gap = r.norm() - b.radius_m - around.radius_m;
        unit(r).map(|u| u / gap.max(0.05))
    };
    let mut sum = push(blocker).unwrap_or_else(Vector2::zeros);
    for b in around.bodies {
        if b == blocker || surely_beyond(me - b.pos, b.radius_m + around.radius_m + a.slow_gap_m) {
            continue;
        }
        if (me - b.pos).norm() - b.radius_m - around.radius_m <= a.slow_gap_m {
            sum += push(b).unwrap_or_else(Vector2::zeros);
        }
    }
    unit(sum)
        .or_else(|| unit(me - blocker.pos))
        .unwrap_or(Vector2::new(1.0, 0.0))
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
    use rand::{Rng, SeedableRng};

    /// Holds a UGV at the origin (radius 0.3) back by `blocker` past its patience, with
    /// `others` around it; the direction it then backs off in.
    fn backs_off_in(blocker: Body, others: &[Body]) -> Vector2<f64> {
        let a = AvoidanceParams::default();
        let mut bodies = vec![blocker];
        bodies.extend_from_slice(others);
        let around = Around {
            radius_m: 0.3,
            bodies: &bodies,
        };
        let mut y = Yielding::default();
        let me = Vector2::zeros();
        y.observe(0.0, 3, me, 0.5, 0.0, Some(&blocker), around, &a);
        y.observe(a.stubborn_after_s + 0.1, 3, me, 0.5, 0.0, Some(&blocker), around, &a);
        y.backing_off(a.stubborn_after_s + 0.2).expect("backing off")
    }

    fn still(x: f64, y: f64, radius_m: f64, id: Option<u16>) -> Body {
        Body {
            pos: Vector2::new(x, y),
            radius_m,
            moving: false,
            id,
        }
    }

    /// Away from every body of a notch at once: the direction has no component towards
    /// any of them (backing off from the blocker alone, turned right, runs into the other).
    fn assert_leaves_the_notch(blocker: Body, other: Body) {
        let dir = backs_off_in(blocker, &[other]);
        for b in [blocker, other] {
            assert!(dir.dot(&b.pos) < 0.0, "backs off towards {b:?}: {dir:?}");
        }
        // (the layout is a notch: the blocker-only rule would have gone into `other`)
        let alone = rotate(-blocker.pos / blocker.pos.norm(), -std::f64::consts::FRAC_PI_6);
        assert!(alone.dot(&other.pos) > 0.0, "not a notch: {alone:?}");
    }

    #[test]
    fn a_ugv_in_a_notch_between_a_dead_body_and_an_obstacle_backs_out_of_it() {
        assert_leaves_the_notch(still(0.8, 0.0, 0.3, Some(7)), still(0.0, 1.2, 0.8, None));
    }

    #[test]
    fn a_ugv_in_a_notch_between_two_obstacles_backs_out_of_it() {
        assert_leaves_the_notch(still(1.5, 0.3, 1.1, None), still(-0.2, 1.9, 1.5, None));
    }

    #[test]
    fn a_ugv_in_a_notch_between_two_dead_bodies_backs_out_of_it() {
        assert_leaves_the_notch(still(0.75, -0.1, 0.3, Some(4)), still(0.1, 0.72, 0.3, Some(9)));
    }

    #[test]
    fn a_body_far_away_does_not_push() {
        let blocker = still(0.8, 0.0, 0.3, Some(7));
        let alone = backs_off_in(blocker, &[]);
        let with_far = backs_off_in(blocker, &[still(0.0, 5.0, 0.3, Some(2))]);
        assert_eq!(alone, with_far);
        let expect = rotate(Vector2::new(-1.0, 0.0), -std::f64::consts::FRAC_PI_6);
        assert!((alone - expect).norm() < 1e-12, "{alone:?}");
    }

    /// The prefilter only skips what the exact tests after it skip: wherever it says a
    /// body is beyond `gap + radii`, the callers' own gap (`r.norm() − r_a − r_b`, in the
    /// same floating-point steps) is beyond `gap` too — checked on bodies placed within a
    /// few parts in 10⁶ of the boundary, at scales from centimetres to kilometres.
    #[test]
    fn the_distance_prefilter_skips_only_bodies_the_exact_test_skips() {
        let a = AvoidanceParams::default();
        let gaps = [
            a.steer_range_m,
            0.5 * (a.stop_gap_m + a.slow_gap_m),
            a.stop_gap_m.max(a.slow_gap_m),
            0.0,
            1e-3,
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut skipped, mut kept) = (0u32, 0u32);
        for _ in 0..400_000 {
            let g = gaps[rng.gen_range(0..gaps.len())];
            let ra = [0.2, 0.05, 1.0][rng.gen_range(0..3)];
            let rb = [0.2, 0.5, 3.0, 0.0][rng.gen_range(0..4)];
            let reach = g + ra + rb;
            let d = reach * (1.0 + rng.gen_range(-4e-6..4e-6));
            let angle: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let p = Vector2::new(rng.gen_range(-1e3..1e3), rng.gen_range(-1e3..1e3));
            let b = p + Vector2::new(d * angle.cos(), d * angle.sin());
            let r = b - p;
            let gap = r.norm() - ra - rb;
            if surely_beyond(r, reach) {
                skipped += 1;
                assert!(gap > g, "skipped a body at gap {gap} ≤ {g} (reach {reach}, r {r:?})");
            } else {
                kept += 1;
            }
        }
        // both sides of the boundary were tried
        assert!(skipped > 10_000 && kept > 10_000, "{skipped} skipped, {kept} kept");
        // far bodies are skipped, near ones and NaN never
        assert!(surely_beyond(Vector2::new(50.0, 0.0), 1.6));
        assert!(!surely_beyond(Vector2::new(1.6, 0.0), 1.6));
        assert!(!surely_beyond(Vector2::new(f64::NAN, 0.0), 1.6));
        assert!(!surely_beyond(Vector2::new(50.0, 0.0), f64::NAN));
    }

    /// With the prefilter, the three rules give bit for bit what they give one body at a
    /// time on the bodies that matter: a crowd of far bodies changes nothing.
    #[test]
    fn far_bodies_change_no_rule_bit_for_bit() {
        let a = AvoidanceParams::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..2_000 {
            let p = Vector2::new(rng.gen_range(-5.0..5.0), rng.gen_range(-5.0..5.0));
            let body = |rng: &mut rand_chacha::ChaCha8Rng, spread: f64| Body {
                pos: p + Vector2::new(rng.gen_range(-spread..spread), rng.gen_range(-spread..spread)),
                radius_m: 0.2,
                moving: rng.gen_bool(0.5),
                id: Some(rng.gen_range(0..300)),
            };
            let near: Vec<Body> = (0..3).map(|_| body(&mut rng, 1.5)).collect();
            // far ones beyond every rule's reach, interleaved with the near ones
            let mut crowd = Vec::new();
            for b in &near {
                for _ in 0..5 {
                    let mut f = body(&mut rng, 40.0);
                    while (f.pos - p).norm() < 3.0 {
                        f = body(&mut rng, 40.0);
                    }
                    crowd.push(f);
                }
                crowd.push(*b);
            }
            let v = Vector2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
            assert_eq!(steer(p, 0.2, v, &near, &a), steer(p, 0.2, v, &crowd, &a));
            let h = rng.gen_range(-3.0..3.0);
            let (s0, by0) = govern_speed_by(p, h, 0.5, 0.2, &near, &a);
            let (s1, by1) = govern_speed_by(p, h, 0.5, 0.2, &crowd, &a);
            assert_eq!(s0.to_bits(), s1.to_bits());
            assert_eq!(by0.map(|i| near[i]), by1.map(|i| crowd[i]));
        }
    }

    #[test]
    fn governor_stops_before_contact_and_allows_backing_off() {
        let a = AvoidanceParams::default();
        let b = [Body {
            pos: Vector2::new(1.0, 0.0),
            radius_m: 0.2,
            moving: false,
            id: None,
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
            id: Some(3),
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
