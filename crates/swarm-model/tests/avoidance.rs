//! Adversarial pairs and trios for collision avoidance: UGV agents (the real onboard
//! controllers) on a perfect radio, placed so that the old governor froze them. Each case
//! must end with every UGV parked on its slot, and no two bodies (or a body and an
//! obstacle) ever overlap.

use rand::{Rng, SeedableRng};
use swarm_model::agent::{ModelKind, UgvAgent, UgvAgentParams};
use swarm_model::planning::CircleObstacle;
use swarm_model::radio::{Delivery, Payload, Phase};
use swarm_model::unicycle::{step_exact, UgvParams, UgvState};
use swarm_model::Vector2;

const DT: f64 = 0.02;

#[derive(Debug)]
struct Outcome {
    /// When every UGV was parked (None: not within the limit).
    parked_s: Option<f64>,
    /// Least surface gap between two UGVs, or a UGV and an obstacle, over the run.
    min_gap_m: f64,
    phases: Vec<Phase>,
    /// Where every UGV ended (the dead where they died).
    states: Vec<UgvState>,
}

/// Runs UGVs from `starts` (x, y, heading in degrees) towards the circle of `d_t` around
/// the origin, with the UAV on target from the start and the slot phase forced at once
/// (park_wait_s = 0), statuses delivered one step late and never lost.
fn run(model: ModelKind, d_t: f64, starts: &[(f64, f64, f64)], obstacles: &[CircleObstacle], limit_s: f64) -> Outcome {
    run_with_deaths(model, d_t, starts, obstacles, &[], limit_s)
}

/// [`run`], with UGV `k` of `deaths` (k, t) dead from `t` on: it neither steps nor
/// speaks any more, and its body stays where it died (the others must neither hit it
/// nor wait for it).
fn run_with_deaths(
    model: ModelKind,
    d_t: f64,
    starts: &[(f64, f64, f64)],
    obstacles: &[CircleObstacle],
    deaths: &[(usize, f64)],
    limit_s: f64,
) -> Outcome {
    let dead = |k: usize, t: f64| deaths.iter().any(|&(j, at)| j == k && t >= at);
    let body = UgvParams::default();
    let params = UgvAgentParams {
        park_wait_s: 0.0,
        ..UgvAgentParams::default()
    };
    let mut agents: Vec<UgvAgent> = (0..starts.len())
        .map(|k| UgvAgent::new(k as u16 + 1, model, d_t, params, body, obstacles.to_vec()))
        .collect();
    let mut states: Vec<UgvState> = starts
        .iter()
        .map(|&(x, y, h)| UgvState {
            x_m: x,
            y_m: y,
            heading_rad: h.to_radians(),
        })
        .collect();
    let mut air: Vec<Delivery> = Vec::new();
    let mut min_gap = f64::INFINITY;
    let mut out = Vec::new();
    let steps = (limit_s / DT) as usize;
    for step in 0..steps {
        let t = step as f64 * DT;
        let mut inbox = vec![Delivery {
            sender: 0,
            sent_s: t,
            delivered_s: t,
            payload: Payload::UavBeacon {
                vl: Vector2::zeros(),
                on_target: true,
            },
        }];
        inbox.append(&mut air);
        let mut all_parked = true;
        for (k, a) in agents.iter_mut().enumerate() {
            if dead(k, t) {
                continue;
            }
            out.clear();
            let d = a.step(t, DT, &states[k], &inbox, &mut out);
            all_parked &= d.phase == Phase::Parked;
            states[k] = step_exact(&states[k], d.cmd, DT);
            for p in &out {
                air.push(Delivery {
                    sender: k as u16 + 1,
                    sent_s: t,
                    delivered_s: t + DT,
                    payload: *p,
                });
            }
        }
        for i in 0..states.len() {
            let pi = Vector2::new(states[i].x_m, states[i].y_m);
            for sj in &states[i + 1..] {
                let pj = Vector2::new(sj.x_m, sj.y_m);
                min_gap = min_gap.min((pi - pj).norm() - 2.0 * body.radius_m);
            }
            for o in obstacles {
                min_gap = min_gap.min((pi - Vector2::new(o.x_m, o.y_m)).norm() - o.radius_m - body.radius_m);
            }
        }
        if all_parked {
            return Outcome {
                parked_s: Some(t),
                min_gap_m: min_gap,
                phases: agents.iter().map(|a| a.phase()).collect(),
                states,
            };
        }
    }
    Outcome {
        parked_s: None,
        min_gap_m: min_gap,
        phases: agents.iter().map(|a| a.phase()).collect(),
        states,
    }
}

/// The UGVs `live` ended as the success criteria ask: on the circle of `d_t` round the
/// origin (5 %), evenly spaced (5°).
fn assert_even(name: &str, o: &Outcome, d_t: f64, live: &[usize]) {
    let th = swarm_model::metrics::Thresholds::default();
    let mut angles: Vec<f64> = live.iter().map(|&k| o.states[k].y_m.atan2(o.states[k].x_m)).collect();
    let spacing = swarm_model::metrics::spacing_error_deg(&mut angles);
    assert!(
        spacing <= th.spacing_deg,
        "{name}: spaced {spacing:.1}° off even: {:?}",
        o.states
    );
    for &k in live {
        let r = Vector2::new(o.states[k].x_m, o.states[k].y_m).norm();
        assert!(
            (r - d_t).abs() <= th.radius_frac * d_t,
            "{name}: ugv {k} {r} m from the centre"
        );
    }
}

/// UGVs already parked-ish on the other slots of an n-circle, leaving room around
/// bearing 0 for the adversarial ones.
fn fillers(d_t: f64, n_total: usize, skip: usize) -> Vec<(f64, f64, f64)> {
    let step = 360.0 / n_total as f64;
    (skip..n_total)
        .map(|k| {
            let a = (step * (k as f64 - (skip as f64 - 1.0) / 2.0)).to_radians();
            (d_t * a.cos(), d_t * a.sin(), a.to_degrees() + 180.0)
        })
        .collect()
}

fn assert_formed(name: &str, o: &Outcome) {
    assert!(o.parked_s.is_some(), "{name}: not all parked: {:?}", o.phases);
    assert!(
        o.min_gap_m > 0.0,
        "{name}: bodies overlapped (least gap {} m)",
        o.min_gap_m
    );
}

#[test]
fn same_bearing_inside_the_stop_gap_every_pair_of_headings() {
    // regression: two UGVs at the same bearing from T, 0.198 m apart (inside the 0.2 m
    // stop gap), stood still in toslot from 78 s to the limit
    let d_t = 3.0;
    for ha in (0..360).step_by(45) {
        for hb in (0..360).step_by(45) {
            let mut starts = vec![(d_t - 0.299, 0.0, ha as f64), (d_t + 0.299, 0.0, hb as f64)];
            starts.extend(fillers(d_t, 8, 1));
            let o = run(ModelKind::Kinematic, d_t, &starts, &[], 150.0);
            assert_formed(&format!("headings {ha}° / {hb}°"), &o);
        }
    }
}

#[test]
fn a_trio_stacked_at_one_bearing_inside_the_stop_gap() {
    let d_t = 3.0;
    for (h, model) in [
        (0.0, ModelKind::Kinematic),
        (90.0, ModelKind::Kinematic),
        (0.0, ModelKind::Dynamic),
    ] {
        let mut starts = vec![(d_t - 0.59, 0.0, h), (d_t, 0.0, h + 180.0), (d_t + 0.59, 0.0, h)];
        starts.extend(fillers(d_t, 8, 1));
        let o = run(model, d_t, &starts, &[], 200.0);
        assert_formed(&format!("trio, heading {h}°, {model:?}"), &o);
    }
}

#[test]
fn head_on_towards_the_same_part_of_the_circle() {
    // two UGVs at one bearing, one outside and one inside the circle, facing each other
    let d_t = 2.0;
    for model in [ModelKind::Kinematic, ModelKind::Dynamic] {
        let starts = [(-3.2, 0.0, 0.0), (-0.8, 0.0, 180.0), (2.0, 0.0, 180.0)];
        let o = run(model, d_t, &starts, &[], 150.0);
        assert_formed(&format!("head-on {model:?}"), &o);
    }
}

#[test]
fn crossing_paths_to_neighbouring_slots() {
    // the inner UGV is a little ahead in angle, the outer one a little behind, each
    // heading across the other's way to its slot
    let d_t = 3.0;
    for model in [ModelKind::Kinematic, ModelKind::Dynamic] {
        let inner = 0.08f64;
        let outer = -0.08f64;
        let mut starts = vec![
            ((d_t - 0.9) * inner.cos(), (d_t - 0.9) * inner.sin(), -60.0),
            ((d_t + 0.9) * outer.cos(), (d_t + 0.9) * outer.sin(), 120.0),
        ];
        starts.extend(fillers(d_t, 6, 2));
        let o = run(model, d_t, &starts, &[], 150.0);
        assert_formed(&format!("crossing {model:?}"), &o);
    }
}

#[test]
fn one_parked_in_the_others_way() {
    // ugv-0 sits on its slot; ugv-1's straight path to the next slot passes within the
    // stop gap of it
    let d_t = 2.0;
    let starts = [(2.0, 0.0, 180.0), (3.4, 0.05, 180.0), (-1.0, -1.732, 60.0)];
    let o = run(ModelKind::Kinematic, d_t, &starts, &[], 150.0);
    assert_formed("parked in the way", &o);
}

#[test]
fn a_slot_beside_an_obstacle_rotates_off_it_and_is_reached() {
    // regression: an obstacle 0.05 m clear of the circle; the UGV given the slot beside
    // it stopped 0.2 m from it and never parked
    let d_t = 2.0;
    let obstacle = CircleObstacle {
        x_m: -(d_t + 0.2 + 0.5 + 0.05),
        y_m: 0.0,
        radius_m: 0.5,
    };
    // five UGVs just inside the circle at the natural slots' bearings, one of them right
    // in front of the obstacle
    let starts: Vec<(f64, f64, f64)> = (0..5)
        .map(|k| {
            let a = (180.0 + 72.0 * k as f64).to_radians();
            (1.5 * a.cos(), 1.5 * a.sin(), a.to_degrees())
        })
        .collect();
    let o = run(ModelKind::Kinematic, d_t, &starts, &[obstacle], 150.0);
    assert_formed("obstacle beside the circle", &o);
    // with the slots left where they were, the UGV held back by the obstacle drags the
    // formation round by backing off, and all park only after about 59 s (sim time)
    let parked = o.parked_s.unwrap_or(f64::INFINITY);
    assert!(
        parked < 35.0,
        "parked only at {parked} s: the slots did not rotate off the obstacle"
    );
}

#[test]
fn a_slot_on_a_dead_body_rotates_off_it_and_is_reached() {
    // five UGVs at their natural slots' bearings just inside the circle; ugv-1 dies at
    // once where the others' slots of four would be (bearing 180°, on the circle): the
    // slots must turn off its body, as they do off a mapped obstacle
    let d_t = 2.0;
    let mut starts: Vec<(f64, f64, f64)> = (0..4)
        .map(|k| {
            let a = (90.0 * k as f64).to_radians();
            (1.5 * a.cos(), 1.5 * a.sin(), a.to_degrees())
        })
        .collect();
    starts.insert(0, (-d_t, 0.0, 0.0));
    starts[3] = (-1.2, 0.4, 180.0); // (the one that would take the slot on the body)
    let o = run_with_deaths(ModelKind::Kinematic, d_t, &starts, &[], &[(0, 0.1)], 150.0);
    assert_formed("a slot on a dead body", &o);
    assert_even("a slot on a dead body", &o, d_t, &[1, 2, 3, 4]);
    // with the slots left on the body, the UGV held back by it drags the formation round
    // by backing off, and all park only after about 60 s (sim time)
    let parked = o.parked_s.unwrap_or(f64::INFINITY);
    assert!(
        parked < 35.0,
        "parked only at {parked} s: the slots did not turn off the body"
    );
}

#[test]
fn a_dead_body_on_the_way_to_a_slot_is_gone_round() {
    // ugv-2 dies between ugv-1 and ugv-1's slot; the others already sit on theirs
    let d_t = 3.0;
    let mut starts = fillers(d_t, 5, 1);
    starts.insert(0, (0.5, 0.0, 0.0));
    starts.insert(1, (1.7, 0.0, 0.0));
    let o = run_with_deaths(ModelKind::Kinematic, d_t, &starts, &[], &[(1, 0.1)], 150.0);
    assert_formed("a dead body on the way", &o);
    assert_even("a dead body on the way", &o, d_t, &[0, 2, 3, 4, 5]);
}

#[test]
fn a_dead_body_beside_an_obstacle_on_the_way_is_gone_round_the_open_side() {
    // the straight way to ugv-1's slot (bearing 0) crosses an obstacle, and ugv-2 dies
    // against one side of it: that side is a notch, the way is round the other
    let d_t = 3.0;
    let obstacle = CircleObstacle {
        x_m: 1.6,
        y_m: 0.0,
        radius_m: 0.5,
    };
    for side in [1.0, -1.0] {
        let mut starts = fillers(d_t, 5, 1);
        starts.insert(0, (0.3, 0.0, 0.0));
        starts.insert(1, (1.6, side * 0.95, 0.0));
        let o = run_with_deaths(ModelKind::Kinematic, d_t, &starts, &[obstacle], &[(1, 0.1)], 150.0);
        assert_formed("a dead body beside an obstacle", &o);
        assert_even("a dead body beside an obstacle", &o, d_t, &[0, 2, 3, 4, 5]);
    }
}

#[test]
fn seeded_tight_clusters_near_the_circle_always_form() {
    // pairs and trios dropped at random within a metre of each other, random headings,
    // among fillers: a broad net for the cases above
    let d_t = 3.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let mut failures = Vec::new();
    for case in 0..60 {
        let k = 2 + case % 2;
        let mut starts: Vec<(f64, f64, f64)> = Vec::new();
        while starts.len() < k {
            let r = d_t + rng.gen_range(-0.8..0.8);
            let a: f64 = rng.gen_range(-0.25..0.25);
            let p = (r * a.cos(), r * a.sin(), rng.gen_range(0.0..360.0));
            if starts
                .iter()
                .all(|q| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt() > 0.42)
            {
                starts.push(p);
            }
        }
        starts.extend(fillers(d_t, 8, k - 1));
        let model = if case % 3 == 0 {
            ModelKind::Dynamic
        } else {
            ModelKind::Kinematic
        };
        let o = run(model, d_t, &starts, &[], 200.0);
        if o.parked_s.is_none() || o.min_gap_m <= 0.0 {
            failures.push((case, starts, o));
        }
    }
    assert!(failures.is_empty(), "{} of 60 failed: {failures:#?}", failures.len());
}
