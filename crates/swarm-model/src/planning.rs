//! UAV reference-path planning (Ulun 2013, sections 3.5 and 4.5).
//!
//! * [`QuinticSegment`] / [`Trajectory::quintic`]: a rest-to-rest quintic
//!   polynomial from the start to the point above the target (section 3.5),
//!   `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`, so velocity and acceleration vanish at both
//!   ends.
//! * [`prm_plan`]: a seeded Probabilistic Roadmap over circular obstacles that
//!   returns 2-D via points (start and goal included), shortened by greedy
//!   shortcutting.
//! * [`Trajectory::through_via_points`]: chains rest-to-rest quintic segments
//!   between consecutive via points (section 4.5), each timed so that its peak
//!   speed equals the UAV speed limit (1.2× the UGV speed in the thesis'
//!   via-point scenarios).
//!
//! Everything is deterministic: the only randomness is a [`ChaCha8Rng`] seeded
//! from [`PrmConfig::seed`], and graph search breaks ties by node index.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Ratio between the peak and the mean speed of the rest-to-rest quintic:
/// `max ds/dτ = 15/8` at `τ = 1/2`.
const QUINTIC_PEAK_FACTOR: f64 = 15.0 / 8.0;

/// Segments shorter than this (in metres) are treated as zero length.
const ZERO_LENGTH_M: f64 = 1e-12;

/// Position, velocity and acceleration of the reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrajPoint {
    /// Position (m).
    pub pos: Vector3<f64>,
    /// Velocity (m/s).
    pub vel: Vector3<f64>,
    /// Acceleration (m/s²).
    pub acc: Vector3<f64>,
}

impl TrajPoint {
    /// A point at rest at `pos`.
    pub fn at_rest(pos: Vector3<f64>) -> Self {
        Self {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
        }
    }
}

/// Rest-to-rest quintic (zero velocity and acceleration at both ends):
/// s(τ)=10τ³−15τ⁴+6τ⁵.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuinticSegment {
    /// Position at `t0_s`.
    pub start: Vector3<f64>,
    /// Position at `t0_s + duration_s`.
    pub end: Vector3<f64>,
    /// Start time (s).
    pub t0_s: f64,
    /// Duration (s); a non-positive duration is a jump at `t0_s`.
    pub duration_s: f64,
}

impl QuinticSegment {
    /// Evaluates the segment at `t_s`, clamping outside `[t0, t0 + T]`
    /// (at rest at `start` before, at rest at `end` after).
    pub fn eval(&self, t_s: f64) -> TrajPoint {
        let t = self.duration_s;
        let valid = t.is_finite() && t > 0.0;
        if !valid {
            // Degenerate: an instantaneous jump at t0.
            return TrajPoint::at_rest(if t_s < self.t0_s { self.start } else { self.end });
        }
        let tau = ((t_s - self.t0_s) / t).clamp(0.0, 1.0);
        let tau2 = tau * tau;
        let tau3 = tau2 * tau;
        let s = tau3 * (10.0 + tau * (-15.0 + 6.0 * tau));
        let ds = 30.0 * tau2 * (1.0 + tau * (-2.0 + tau));
        let dds = 60.0 * tau * (1.0 + tau * (-3.0 + 2.0 * tau));
        let d = self.end - self.start;
        TrajPoint {
            pos: self.start + d * s,
            vel: d * (ds / t),
            acc: d * (dds / (t * t)),
        }
    }

    /// Straight-line length (m).
    pub fn length_m(&self) -> f64 {
        (self.end - self.start).norm()
    }

    /// End time (s).
    pub fn end_time_s(&self) -> f64 {
        self.t0_s + self.duration_s.max(0.0)
    }

    /// Peak speed `15/8 · L / T` (m/s), reached at mid-segment.
    /// Zero for a zero-length segment; infinite for a jump of non-zero length.
    pub fn peak_speed(&self) -> f64 {
        let l = self.length_m();
        if l <= ZERO_LENGTH_M {
            0.0
        } else if self.duration_s > 0.0 {
            QUINTIC_PEAK_FACTOR * l / self.duration_s
        } else {
            f64::INFINITY
        }
    }
}

/// A chain of rest-to-rest quintic segments, contiguous in time.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Segments in time order; each starts when the previous one ends.
    pub segments: Vec<QuinticSegment>,
}

impl Trajectory {
    /// Single segment (section 3.5): start → end over duration.
    pub fn quintic(start: Vector3<f64>, end: Vector3<f64>, t0_s: f64, duration_s: f64) -> Self {
        Self {
            segments: vec![QuinticSegment {
                start,
                end,
                t0_s,
                duration_s,
            }],
        }
    }

    /// Chain via points (section 4.5): each segment's duration chosen so its
    /// peak speed is exactly `max_speed_mps` (segment durations never below
    /// `min_segment_s`). Points must have len >= 1.
    ///
    /// Consecutive duplicate points (zero-length legs) are skipped; a single
    /// point (or all points equal) gives one zero-length segment of
    /// `min_segment_s`. An empty slice gives an empty trajectory, which
    /// evaluates to [`TrajPoint::default`]. A non-positive or non-finite
    /// `max_speed_mps` is replaced by a tiny positive speed (very slow, never
    /// faster than asked); a negative or NaN `min_segment_s` counts as zero.
    pub fn through_via_points(points: &[Vector3<f64>], t0_s: f64, max_speed_mps: f64, min_segment_s: f64) -> Self {
        debug_assert!(!points.is_empty(), "through_via_points needs a point");
        debug_assert!(max_speed_mps > 0.0, "max_speed_mps must be positive");
        let v_max = if max_speed_mps.is_finite() && max_speed_mps > 0.0 {
            max_speed_mps
        } else {
            1e-9
        };
        let min_t = min_segment_s.max(0.0);
        let mut segments = Vec::with_capacity(points.len().saturating_sub(1));
        let mut t = t0_s;
        for pair in points.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let l = (b - a).norm();
            if l <= ZERO_LENGTH_M {
                continue;
            }
            let duration_s = (QUINTIC_PEAK_FACTOR * l / v_max).max(min_t);
            segments.push(QuinticSegment {
                start: a,
                end: b,
                t0_s: t,
                duration_s,
            });
            t += duration_s;
        }
        if segments.is_empty() {
            if let Some(&p) = points.first() {
                segments.push(QuinticSegment {
                    start: p,
                    end: p,
                    t0_s,
                    duration_s: min_t,
                });
            }
        }
        Self { segments }
    }

    /// Evaluates the trajectory: before the start, the first point at rest;
    /// after the end, the last point at rest.
    pub fn eval(&self, t_s: f64) -> TrajPoint {
        let (Some(first), Some(last)) = (self.segments.first(), self.segments.last()) else {
            return TrajPoint::default();
        };
        if t_s < first.t0_s {
            return TrajPoint::at_rest(first.start);
        }
        if t_s >= last.end_time_s() {
            return TrajPoint::at_rest(last.end);
        }
        // Last segment whose start is at or before t_s.
        let idx = self.segments.partition_point(|s| s.t0_s <= t_s).saturating_sub(1);
        self.segments[idx].eval(t_s)
    }

    /// Start time (s); 0 for an empty trajectory.
    pub fn start_time_s(&self) -> f64 {
        self.segments.first().map_or(0.0, |s| s.t0_s)
    }

    /// End time (s); 0 for an empty trajectory.
    pub fn end_time_s(&self) -> f64 {
        self.segments.last().map_or(0.0, QuinticSegment::end_time_s)
    }

    /// Highest speed anywhere on the trajectory (analytic, per segment).
    pub fn max_speed_mps(&self) -> f64 {
        self.segments.iter().map(QuinticSegment::peak_speed).fold(0.0, f64::max)
    }
}

/// Lifts 2-D via points (e.g. from [`prm_plan`]) to a constant altitude.
pub fn lift_to_altitude(points: &[Vector2<f64>], altitude_m: f64) -> Vec<Vector3<f64>> {
    points.iter().map(|p| Vector3::new(p.x, p.y, altitude_m)).collect()
}

/// A vertical circular (cylindrical) obstacle in the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleObstacle {
    /// Centre x (m).
    pub x_m: f64,
    /// Centre y (m).
    pub y_m: f64,
    /// Radius (m).
    pub radius_m: f64,
}

impl CircleObstacle {
    pub fn centre(&self) -> Vector2<f64> {
        Vector2::new(self.x_m, self.y_m)
    }
}

/// Roadmap parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrmConfig {
    /// Number of collision-free samples to place.
    pub samples: usize,
    /// Nodes closer than this (m) are candidates for an edge.
    pub connect_radius_m: f64,
    /// Extra margin (m) added to every obstacle radius.
    pub clearance_m: f64,
    /// Lower corner of the sampling box.
    pub bounds_min: Vector2<f64>,
    /// Upper corner of the sampling box.
    pub bounds_max: Vector2<f64>,
    /// Seed of the [`ChaCha8Rng`] that places the samples.
    pub seed: u64,
}

/// Why [`prm_plan`] found no path.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// The start lies inside an inflated obstacle.
    #[error("start ({x:.2}, {y:.2}) is inside an obstacle or its clearance")]
    StartBlocked {
        /// Start x (m).
        x: f64,
        /// Start y (m).
        y: f64,
    },
    /// The goal lies inside an inflated obstacle.
    #[error("goal ({x:.2}, {y:.2}) is inside an obstacle or its clearance")]
    GoalBlocked {
        /// Goal x (m).
        x: f64,
        /// Goal y (m).
        y: f64,
    },
    /// The roadmap does not connect start and goal.
    #[error("no collision-free path from start to goal with {samples} roadmap samples (connect radius {radius} m); the goal may be enclosed")]
    NoPath {
        /// Requested sample count.
        samples: usize,
        /// Connect radius (m).
        radius: f64,
    },
}

/// Distance from `p` to the segment `a`–`b`.
/// Distance from `p` to the segment `a`–`b`.
pub fn point_segment_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let u = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * u)).norm()
}

/// True when `p` is finite and outside every obstacle inflated by
/// `clearance_m` (touching the inflated boundary counts as free).
pub fn point_is_free(p: Vector2<f64>, obstacles: &[CircleObstacle], clearance_m: f64) -> bool {
    p.x.is_finite()
        && p.y.is_finite()
        && obstacles
            .iter()
            .all(|o| (p - o.centre()).norm() >= o.radius_m + clearance_m)
}

/// True when the whole segment `a`–`b` stays outside every obstacle inflated
/// by `clearance_m` (touching counts as free; NaN input is never free).
pub fn segment_is_free(a: Vector2<f64>, b: Vector2<f64>, obstacles: &[CircleObstacle], clearance_m: f64) -> bool {
    a.iter().chain(b.iter()).all(|c| c.is_finite())
        && obstacles
            .iter()
            .all(|o| point_segment_distance(o.centre(), a, b) >= o.radius_m + clearance_m)
}

/// Min-heap entry for Dijkstra: smaller cost first, then smaller node index.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeapEntry {
    cost: f64,
    node: usize,
}

impl Eq for HeapEntry {}

impl Ord for HeapEntry {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed so that `BinaryHeap` (a max-heap) pops the smallest.
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for HeapEntry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Shortest path from node `from` to node `to`; `None` when unreachable.
fn dijkstra(adj: &[Vec<(usize, f64)>], from: usize, to: usize) -> Option<Vec<usize>> {
    let n = adj.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    dist[from] = 0.0;
    heap.push(HeapEntry { cost: 0.0, node: from });
    while let Some(HeapEntry { cost, node }) = heap.pop() {
        if node == to {
            break;
        }
        if cost > dist[node] {
            continue; // stale entry
        }
        for &(next, w) in &adj[node] {
            let c = cost + w;
            if c < dist[next] {
                dist[next] = c;
                prev[next] = node;
                heap.push(HeapEntry { cost: c, node: next });
            }
        }
    }
    if !dist[to].is_finite() {
        return None;
    }
    let mut path = vec![to];
    let mut cur = to;
    while cur != from {
        cur = prev[cur];
        if cur == usize::MAX {
            return None;
        }
        path.push(cur);
    }
    path.reverse();
    Some(path)
}

/// Greedy shortcutting: from each kept point jump to the farthest later point
/// reachable by a free straight segment.
fn shortcut(path: &[Vector2<f64>], obstacles: &[CircleObstacle], clearance_m: f64) -> Vec<Vector2<f64>> {
    let Some(&first) = path.first() else {
        return Vec::new();
    };
    let last = path.len() - 1;
    let mut out = vec![first];
    let mut i = 0;
    while i < last {
        let mut j = last;
        while j > i + 1 && !segment_is_free(path[i], path[j], obstacles, clearance_m) {
            j -= 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

/// PRM: sample `samples` collision-free points (uniform in bounds, obstacles
/// inflated by clearance), connect pairs within connect_radius whose segment
/// is collision-free, add start and goal, shortest path (Dijkstra with a
/// binary heap; deterministic tie-breaks), then greedy shortcutting (skip via
/// points while the straight segment stays free). Returns the via points in
/// 2-D, including start and goal.
///
/// If the straight line start → goal is free, returns just `[start, goal]`
/// without sampling. Rejection sampling gives up after `50 · samples`
/// draws, so a box that is mostly blocked yields fewer samples rather than
/// looping. The bounds corners may be given in either order. Building the
/// roadmap is `O(samples² · obstacles)`.
pub fn prm_plan(
    start: Vector2<f64>,
    goal: Vector2<f64>,
    obstacles: &[CircleObstacle],
    cfg: &PrmConfig,
) -> Result<Vec<Vector2<f64>>, PlanError> {
    let clr = cfg.clearance_m;
    if !point_is_free(start, obstacles, clr) {
        return Err(PlanError::StartBlocked { x: start.x, y: start.y });
    }
    if !point_is_free(goal, obstacles, clr) {
        return Err(PlanError::GoalBlocked { x: goal.x, y: goal.y });
    }
    if segment_is_free(start, goal, obstacles, clr) {
        return Ok(vec![start, goal]);
    }

    // Nodes: 0 = start, 1 = goal, then the samples in draw order.
    let lo = cfg.bounds_min.inf(&cfg.bounds_max);
    let hi = cfg.bounds_min.sup(&cfg.bounds_max);
    let span = hi - lo;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut nodes = Vec::with_capacity(cfg.samples + 2);
    nodes.push(start);
    nodes.push(goal);
    let max_draws = cfg.samples.saturating_mul(50);
    let mut draws = 0usize;
    while nodes.len() < cfg.samples + 2 && draws < max_draws {
        draws += 1;
        let p = Vector2::new(lo.x + span.x * rng.gen::<f64>(), lo.y + span.y * rng.gen::<f64>());
        if point_is_free(p, obstacles, clr) {
            nodes.push(p);
        }
    }

    // Edges between nodes within the connect radius, in index order.
    let radius = cfg.connect_radius_m;
    let mut adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nodes.len()];
    for i in 0..nodes.len() {
        for j in (i + 1)..nodes.len() {
            let d = (nodes[j] - nodes[i]).norm();
            if d <= radius && segment_is_free(nodes[i], nodes[j], obstacles, clr) {
                adj[i].push((j, d));
                adj[j].push((i, d));
            }
        }
    }

    let no_path = PlanError::NoPath {
        samples: cfg.samples,
        radius,
    };
    let ids = dijkstra(&adj, 0, 1).ok_or(no_path)?;
    let raw: Vec<Vector2<f64>> = ids.iter().map(|&k| nodes[k]).collect();
    Ok(shortcut(&raw, obstacles, clr))
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-9;

    fn cfg(seed: u64) -> PrmConfig {
        PrmConfig {
            samples: 300,
            connect_radius_m: 3.0,
            clearance_m: 0.3,
            bounds_min: Vector2::new(-2.0, -6.0),
            bounds_max: Vector2::new(12.0, 6.0),
            seed,
        }
    }

    fn one_obstacle() -> Vec<CircleObstacle> {
        vec![CircleObstacle {
            x_m: 5.0,
            y_m: 0.0,
            radius_m: 1.5,
        }]
    }

    #[test]
    fn quintic_boundary_conditions_and_peak_speed() {
        let start = Vector3::new(1.0, -2.0, 3.0);
        let end = Vector3::new(7.0, 6.0, 3.0);
        let (t0, dur) = (2.0, 5.0);
        let seg = QuinticSegment {
            start,
            end,
            t0_s: t0,
            duration_s: dur,
        };
        let a = seg.eval(t0);
        assert!((a.pos - start).norm() < EPS);
        assert!(a.vel.norm() < EPS && a.acc.norm() < EPS);
        let b = seg.eval(t0 + dur);
        assert!((b.pos - end).norm() < EPS);
        assert!(b.vel.norm() < EPS && b.acc.norm() < EPS);
        let m = seg.eval(t0 + dur / 2.0);
        assert!((m.pos - (start + end) / 2.0).norm() < EPS);
        // Clamping outside the interval.
        assert_eq!(seg.eval(t0 - 1.0), TrajPoint::at_rest(start));
        assert_eq!(seg.eval(t0 + dur + 1.0).pos, end);
        assert!(seg.eval(t0 + dur + 1.0).vel.norm() < EPS);

        let l = (end - start).norm();
        let expected = 15.0 / 8.0 * l / dur;
        assert!((seg.peak_speed() - expected).abs() < EPS);
        let n = 10_000;
        let sampled = (0..=n)
            .map(|k| seg.eval(t0 + dur * k as f64 / n as f64).vel.norm())
            .fold(0.0, f64::max);
        assert!((sampled - expected).abs() < 1e-6, "{sampled} vs {expected}");

        // Velocity is the derivative of position (central difference).
        let h = 1e-5;
        let t = t0 + 1.3;
        let fd = (seg.eval(t + h).pos - seg.eval(t - h).pos) / (2.0 * h);
        assert!((fd - seg.eval(t).vel).norm() < 1e-6);
        let fa = (seg.eval(t + h).vel - seg.eval(t - h).vel) / (2.0 * h);
        assert!((fa - seg.eval(t).acc).norm() < 1e-5);

        let traj = Trajectory::quintic(start, end, t0, dur);
        assert_eq!(traj.end_time_s(), t0 + dur);
        assert!((traj.max_speed_mps() - expected).abs() < EPS);
    }

    #[test]
    fn via_point_chaining() {
        let pts = [
            Vector3::new(0.0, 0.0, 5.0),
            Vector3::new(4.0, 3.0, 5.0),
            Vector3::new(4.1, 3.0, 5.0), // short leg: min duration applies
            Vector3::new(4.1, 3.0, 5.0), // duplicate: skipped
            Vector3::new(-2.0, 8.0, 6.0),
        ];
        let (t0, v_max, min_seg) = (1.5, 1.2, 0.5);
        let traj = Trajectory::through_via_points(&pts, t0, v_max, min_seg);
        assert_eq!(traj.segments.len(), 3);

        // Durations and end time.
        let mut t = t0;
        for s in &traj.segments {
            assert!((s.t0_s - t).abs() < EPS);
            assert!(s.duration_s >= min_seg);
            let l = s.length_m();
            let expected = (15.0 / 8.0 * l / v_max).max(min_seg);
            assert!((s.duration_s - expected).abs() < EPS);
            if 15.0 / 8.0 * l / v_max >= min_seg {
                assert!((s.peak_speed() - v_max).abs() < EPS);
            } else {
                assert!(s.peak_speed() < v_max);
            }
            t += s.duration_s;
        }
        assert!((traj.end_time_s() - t).abs() < EPS);
        assert!(traj.max_speed_mps() <= v_max + EPS);
        assert!((traj.max_speed_mps() - v_max).abs() < EPS);

        // Passes through every via point, at rest, at the joints.
        let mut distinct: Vec<Vector3<f64>> = vec![pts[0]];
        for p in &pts[1..] {
            if (p - distinct[distinct.len() - 1]).norm() > 0.0 {
                distinct.push(*p);
            }
        }
        for (k, s) in traj.segments.iter().enumerate() {
            let p = traj.eval(s.t0_s);
            assert!((p.pos - distinct[k]).norm() < EPS);
            assert!(p.vel.norm() < EPS);
        }
        let end = traj.eval(traj.end_time_s());
        assert!((end.pos - distinct[distinct.len() - 1]).norm() < EPS);

        // Position continuity across joints.
        for w in traj.segments.windows(2) {
            assert_eq!(w[0].end, w[1].start);
            let tj = w[1].t0_s;
            let before = traj.eval(tj - 1e-7).pos;
            let after = traj.eval(tj + 1e-7).pos;
            assert!((before - after).norm() < 1e-6);
        }

        // Every sampled speed within the limit.
        let n = 20_000;
        let span = traj.end_time_s() - t0;
        for k in 0..=n {
            let tk = t0 - 1.0 + (span + 2.0) * k as f64 / n as f64;
            assert!(traj.eval(tk).vel.norm() <= v_max + EPS);
        }

        // At rest before and after.
        assert_eq!(traj.eval(t0 - 10.0), TrajPoint::at_rest(pts[0]));
        assert_eq!(traj.eval(t + 10.0), TrajPoint::at_rest(pts[4]));

        // Single point: a zero-length hold.
        let one = Trajectory::through_via_points(&pts[..1], 0.0, v_max, min_seg);
        assert_eq!(one.segments.len(), 1);
        assert_eq!(one.eval(0.2), TrajPoint::at_rest(pts[0]));
        assert_eq!(one.max_speed_mps(), 0.0);
    }

    #[test]
    fn prm_goes_around_single_obstacle() {
        let obs = one_obstacle();
        let c = cfg(7);
        let (start, goal) = (Vector2::new(0.0, 0.0), Vector2::new(10.0, 0.0));
        assert!(!segment_is_free(start, goal, &obs, c.clearance_m));
        let path = prm_plan(start, goal, &obs, &c).unwrap();
        assert!(path.len() >= 3, "{path:?}");
        assert_eq!(path[0], start);
        assert_eq!(path[path.len() - 1], goal);
        for w in path.windows(2) {
            assert!(segment_is_free(w[0], w[1], &obs, c.clearance_m));
        }
        // Shortcutting leaves a short path (straight line is 10 m).
        let len: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!(len < 12.0, "path length {len}");

        // The lifted via points give a flyable trajectory.
        let traj = Trajectory::through_via_points(&lift_to_altitude(&path, 4.0), 0.0, 1.2, 0.5);
        assert!(traj.max_speed_mps() <= 1.2 + EPS);
        assert_eq!(traj.eval(traj.end_time_s()).pos, Vector3::new(10.0, 0.0, 4.0));
    }

    #[test]
    fn prm_straight_line_when_free() {
        let path = prm_plan(
            Vector2::new(0.0, 3.0),
            Vector2::new(10.0, 3.0),
            &one_obstacle(),
            &cfg(1),
        )
        .unwrap();
        assert_eq!(path, vec![Vector2::new(0.0, 3.0), Vector2::new(10.0, 3.0)]);
    }

    #[test]
    fn prm_errors() {
        // Ring of 16 overlapping discs (spacing ≈ 1.18 m < 2 m diameter).
        let ring: Vec<CircleObstacle> = (0..16)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 16.0;
                CircleObstacle {
                    x_m: 3.0 * a.cos(),
                    y_m: 3.0 * a.sin(),
                    radius_m: 1.0,
                }
            })
            .collect();
        let c = PrmConfig {
            samples: 400,
            connect_radius_m: 3.0,
            clearance_m: 0.2,
            bounds_min: Vector2::new(-10.0, -10.0),
            bounds_max: Vector2::new(10.0, 10.0),
            seed: 3,
        };
        let err = prm_plan(Vector2::new(8.0, 0.0), Vector2::zeros(), &ring, &c).unwrap_err();
        assert_eq!(
            err,
            PlanError::NoPath {
                samples: 400,
                radius: 3.0
            }
        );
        // And the other way round.
        let err = prm_plan(Vector2::zeros(), Vector2::new(8.0, 0.0), &ring, &c).unwrap_err();
        assert!(matches!(err, PlanError::NoPath { .. }));

        let obs = one_obstacle();
        let inside = Vector2::new(5.2, 0.1);
        let clearance_only = Vector2::new(5.0, 1.6); // 1.5 < 1.6 < 1.5 + 0.3
        let free = Vector2::new(0.0, 0.0);
        assert_eq!(
            prm_plan(inside, free, &obs, &cfg(1)),
            Err(PlanError::StartBlocked { x: 5.2, y: 0.1 })
        );
        assert_eq!(
            prm_plan(clearance_only, free, &obs, &cfg(1)),
            Err(PlanError::StartBlocked { x: 5.0, y: 1.6 })
        );
        assert_eq!(
            prm_plan(free, inside, &obs, &cfg(1)),
            Err(PlanError::GoalBlocked { x: 5.2, y: 0.1 })
        );
        let msg = PlanError::GoalBlocked { x: 5.2, y: 0.1 }.to_string();
        assert_eq!(msg, "goal (5.20, 0.10) is inside an obstacle or its clearance");
    }

    #[test]
    fn prm_is_deterministic_per_seed() {
        let obs = one_obstacle();
        let (start, goal) = (Vector2::new(0.0, 0.0), Vector2::new(10.0, 0.0));
        let a = prm_plan(start, goal, &obs, &cfg(42)).unwrap();
        let b = prm_plan(start, goal, &obs, &cfg(42)).unwrap();
        assert_eq!(a, b);
        let differs = (43..48).any(|s| prm_plan(start, goal, &obs, &cfg(s)).unwrap() != a);
        assert!(differs, "five other seeds all gave the same path");
    }

    #[test]
    fn segment_freedom() {
        let obs = one_obstacle();
        // Passes at distance 1.8 = radius + clearance exactly: free (touching).
        assert!(segment_is_free(
            Vector2::new(0.0, 1.8),
            Vector2::new(10.0, 1.8),
            &obs,
            0.3
        ));
        assert!(!segment_is_free(
            Vector2::new(0.0, 1.7),
            Vector2::new(10.0, 1.7),
            &obs,
            0.3
        ));
        // Endpoints beyond the obstacle's projection: distance to endpoint.
        assert!(segment_is_free(
            Vector2::new(8.0, 0.0),
            Vector2::new(12.0, 0.0),
            &obs,
            0.3
        ));
        assert!(!segment_is_free(
            Vector2::new(f64::NAN, 0.0),
            Vector2::new(12.0, 0.0),
            &obs,
            0.3
        ));
        assert!(segment_is_free(Vector2::zeros(), Vector2::zeros(), &[], 0.3));
    }
}
