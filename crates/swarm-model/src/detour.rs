//! A UGV's way round the mapped obstacles to its slot: the shortest path on a visibility
//! graph of points around the inflated obstacles.
//!
//! Reactive avoidance (steer, govern, slide, yield in [`crate::avoidance`]) passes a single
//! convex obstacle, but two obstacles closer than a UGV can pass between make a pocket
//! where it stops: in the stress sweep a UGV sat in such a notch, 0.21 m from both, until
//! the run ended `stalled`. The obstacle map is known (the UAV mapped it, thesis 4.5), so
//! a UGV whose straight way to its slot is blocked heads instead for the first point of
//! the shortest path: around each obstacle [`RING`] points on a polygon that circumscribes
//! it inflated by `clearance_m` (points inside another inflated obstacle dropped), plus
//! the start and the goal, joined where the segment between them is free. The start and
//! the goal may lie inside an inflation (a UGV held at the stop gap; a slot at exactly the
//! needed clearance): for segments that touch them, each obstacle's inflation is reduced
//! to their own clearance from it.

use crate::planning::{point_segment_distance as seg_dist, CircleObstacle};
use crate::Vector2;

/// Points around each obstacle.
pub const RING: usize = 12;

/// The inflation of obstacle `o` that a segment from or to `end` is held to: `clearance_m`,
/// or less when `end` itself is closer (so that a UGV can always leave where it is).
fn inflation(o: &CircleObstacle, end: Option<Vector2<f64>>, clearance_m: f64) -> f64 {
    match end {
        Some(e) => clearance_m.min((e - o.centre()).norm() - o.radius_m - 1e-6).max(0.0),
        None => clearance_m,
    }
}

fn free(
    a: Vector2<f64>,
    b: Vector2<f64>,
    ends: [Option<Vector2<f64>>; 2],
    obstacles: &[CircleObstacle],
    clearance_m: f64,
) -> bool {
    obstacles.iter().all(|o| {
        let c = ends
            .iter()
            .map(|e| inflation(o, *e, clearance_m))
            .fold(clearance_m, f64::min);
        seg_dist(o.centre(), a, b) >= o.radius_m + c
    })
}

/// Where to head for on the way from `from` to `to`: `None` when the straight segment is
/// free (or no way round exists: then the reactive rules do what they can), else the first
/// point of the shortest way round.
pub fn first_waypoint(
    from: Vector2<f64>,
    to: Vector2<f64>,
    obstacles: &[CircleObstacle],
    clearance_m: f64,
) -> Option<Vector2<f64>> {
    if obstacles.is_empty() || free(from, to, [Some(from), Some(to)], obstacles, clearance_m) {
        return None;
    }
    // nodes: 0 = from, 1 = to, then the rings
    let mut nodes = vec![from, to];
    let grow = 1.0 / (std::f64::consts::PI / RING as f64).cos();
    for o in obstacles {
        let r = (o.radius_m + clearance_m + 0.02) * grow;
        for k in 0..RING {
            let a = std::f64::consts::TAU * k as f64 / RING as f64;
            let p = o.centre() + Vector2::new(a.cos(), a.sin()) * r;
            if obstacles
                .iter()
                .all(|q| (p - q.centre()).norm() >= q.radius_m + clearance_m)
            {
                nodes.push(p);
            }
        }
    }
    let n = nodes.len();
    let end_of = |i: usize| (i < 2).then(|| nodes[i]);
    // Dijkstra, O(n²) with lazy edges (n ≤ 2 + RING·m)
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[0] = 0.0;
    loop {
        let mut u = usize::MAX;
        for i in 0..n {
            if !done[i] && dist[i].is_finite() && (u == usize::MAX || dist[i] < dist[u]) {
                u = i;
            }
        }
        if u == usize::MAX || u == 1 {
            break;
        }
        done[u] = true;
        for v in 0..n {
            if done[v] || v == u {
                continue;
            }
            let d = dist[u] + (nodes[v] - nodes[u]).norm();
            if d < dist[v] && free(nodes[u], nodes[v], [end_of(u), end_of(v)], obstacles, clearance_m) {
                dist[v] = d;
                prev[v] = u;
            }
        }
    }
    if !dist[1].is_finite() {
        return None;
    }
    let mut v = 1;
    while prev[v] != 0 {
        v = prev[v];
    }
    Some(nodes[v])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(x: f64, y: f64, r: f64) -> CircleObstacle {
        CircleObstacle {
            x_m: x,
            y_m: y,
            radius_m: r,
        }
    }

    #[test]
    fn a_free_line_needs_no_detour_and_a_blocked_one_goes_round() {
        let obs = [o(0.0, 0.0, 1.0)];
        assert_eq!(
            first_waypoint(Vector2::new(-3.0, 2.0), Vector2::new(3.0, 2.0), &obs, 0.4),
            None
        );
        let w = first_waypoint(Vector2::new(-3.0, 0.0), Vector2::new(3.0, 0.0), &obs, 0.4).expect("detour");
        assert!((w - Vector2::zeros()).norm() >= 1.4, "{w:?}");
        assert!(w.x.abs() < 1.6, "a point beside the obstacle, not beyond: {w:?}");
    }

    #[test]
    fn out_of_a_pocket_between_two_obstacles() {
        // two obstacles 0.6 m apart (a UGV needs 0.8 m): a UGV in the notch on the near
        // side, its goal behind them, must first leave the notch sideways or backwards
        let obs = [o(0.0, 1.0, 0.7), o(0.0, -1.0, 0.7)];
        let from = Vector2::new(-0.75, 0.0);
        let to = Vector2::new(3.0, 0.0);
        let w = first_waypoint(from, to, &obs, 0.4).expect("detour");
        assert!(w.x < from.x, "back out of the notch first: {w:?}");
        // following the waypoints from there reaches the goal without crossing either
        let mut p = from;
        for _ in 0..20 {
            match first_waypoint(p, to, &obs, 0.4) {
                Some(w) => {
                    for q in &obs {
                        assert!(seg_dist(q.centre(), p, w) >= q.radius_m + 0.2, "{p:?} → {w:?}");
                    }
                    p = w;
                }
                None => break,
            }
        }
        assert!(
            first_waypoint(p, to, &obs, 0.4).is_none(),
            "reached a free line from {p:?}"
        );
    }
}
