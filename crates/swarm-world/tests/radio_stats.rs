//! Statistical tests of the radio impairments on many messages, with tolerances derived
//! next to each check. All runs are seeded, so each test is deterministic; the tolerances
//! say how far from the analytic figure a correct implementation may land for a typical
//! seed (k = 5 sigma: a correct implementation fails for fewer than 1 seed in 10⁶).
//!
//! Conventions: vehicle 1 (ugv-0) sends to vehicle 2 (ugv-1) over `ugv_to_ugv`, one
//! message per tick (dt = 0.02 s), message k at tick k with its number k in the payload.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use swarm_model::radio::{Delivery, LinkClass, Payload, Phase};
use swarm_model::Vector2;
use swarm_scenario::{DelayDistribution, LinkConfig, PairConfig, Partition, RadioConfig};
use swarm_world::radio::{range_loss, LinkStats, Radio};
use swarm_world::stepper::NullObserver;

const DT: f64 = 0.02;
const K: f64 = 5.0;

fn msg(id: u64) -> Payload {
    Payload::UgvStatus {
        pos: Vector2::new(id as f64, 0.0),
        vel: Vector2::zeros(),
        phase: Phase::Approach,
    }
}

fn id_of(d: &Delivery) -> u64 {
    match d.payload {
        Payload::UgvStatus { pos, .. } => pos.x as u64,
        Payload::UavBeacon { .. } | Payload::User { .. } => u64::MAX,
    }
}

fn radio_with(link: LinkConfig) -> RadioConfig {
    RadioConfig {
        ugv_to_ugv: link,
        ..RadioConfig::default()
    }
}

fn zero_delay() -> LinkConfig {
    LinkConfig {
        delay_s: 0.0,
        ..LinkConfig::default()
    }
}

/// Sends `n` messages 1 → 2 at `distance_m`, one per tick; takes the deliveries tick by
/// tick, checking the delivery rule on the way. Returns the stats and the deliveries in
/// delivery order.
fn run(cfg: &RadioConfig, seed: u64, n: u64, distance_m: f64) -> (LinkStats, Vec<Delivery>) {
    let mut r = Radio::new(cfg, seed, 3, DT);
    let mut got = Vec::new();
    let mut buf = Vec::new();
    let horizon = n + 10_000;
    for tick in 0..horizon {
        buf.clear();
        r.take_due(2, tick, &mut buf);
        for d in &buf {
            let t = tick as f64 * DT;
            // First control tick at or after arrival, never the tick it was sent.
            assert!(d.delivered_s <= t + 1e-9, "delivered before arrival: {d:?} at {t}");
            assert!(
                d.delivered_s > t - DT - 1e-9 || (d.sent_s - (t - DT)).abs() < 1e-9,
                "{d:?} late at {t}"
            );
            assert!(d.sent_s < t - 1e-9, "delivered in the tick it was sent: {d:?}");
            assert!(d.delivered_s >= d.sent_s, "negative delay: {d:?}");
        }
        // Arrival order within a tick.
        assert!(buf.windows(2).all(|w| w[0].delivered_s <= w[1].delivered_s));
        got.extend_from_slice(&buf);
        if tick < n {
            r.send(LinkClass::UgvToUgv, 1, 2, tick, msg(tick), distance_m);
        }
    }
    (r.stats()["ugv_to_ugv"], got)
}

/// The ids delivered at least once.
fn delivered_ids(got: &[Delivery]) -> Vec<u64> {
    let mut v: Vec<u64> = got.iter().map(id_of).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Binomial tolerance: K standard deviations of a binomial(n, p) count.
fn binom_tol(n: u64, p: f64) -> f64 {
    K * (n as f64 * p * (1.0 - p)).sqrt()
}

fn check_sums(s: &LinkStats) {
    assert_eq!(
        s.dropped,
        s.dropped_loss + s.dropped_burst + s.dropped_range + s.dropped_partition + s.rate_limited,
        "{s:?}"
    );
    assert_eq!(s.delivered + s.dropped, s.sent + s.duplicated, "{s:?}");
}

#[test]
fn bernoulli_loss_rate() {
    let n = 100_000;
    let p = 0.1;
    let (s, got) = run(
        &radio_with(LinkConfig {
            loss: p,
            ..zero_delay()
        }),
        11,
        n,
        0.0,
    );
    check_sums(&s);
    // Each message is lost independently with p: the count is binomial(n, p),
    // sd = √(n·p·(1−p)) = 94.9; K = 5 → ±474 messages (±0.47 % of n).
    let tol = binom_tol(n, p);
    println!(
        "bernoulli: dropped {} of {n}, expected {} ± {tol:.0}",
        s.dropped_loss,
        p * n as f64
    );
    assert!((s.dropped_loss as f64 - p * n as f64).abs() < tol, "{s:?}");
    assert_eq!(s.dropped, s.dropped_loss);
    assert_eq!(got.len() as u64, s.delivered);
}

#[test]
fn gilbert_elliott_bursts_and_stationary_loss() {
    let n: u64 = 200_000;
    let (p, r) = (0.02, 0.25);
    let (s, got) = run(
        &radio_with(LinkConfig {
            burst_p: p,
            burst_r: r,
            burst_loss_bad: 1.0,
            burst_loss_good: 0.0,
            ..zero_delay()
        }),
        12,
        n,
        0.0,
    );
    check_sums(&s);
    assert_eq!(s.dropped, s.dropped_burst);
    let ids = delivered_ids(&got);
    let mut lost = vec![true; n as usize];
    for &i in &ids {
        lost[i as usize] = false;
    }
    // Runs of consecutive losses: with 1-h = 1, 1-k = 0 a message is lost exactly in the
    // bad state, so a run is a stay in the bad state: geometric, P(L = k) = (1−r)^(k−1)·r,
    // mean 1/r = 4, variance (1−r)/r² = 12. The runs are independent, so the mean of B runs
    // has sd √(12/B); B ≈ n·π_good·p ≈ 3700 → sd 0.057, K = 5 → ±0.28.
    let mut runs = Vec::new();
    let mut cur = 0u64;
    for &l in &lost {
        if l {
            cur += 1;
        } else if cur > 0 {
            runs.push(cur);
            cur = 0;
        }
    }
    let b = runs.len() as f64;
    let mean_run = runs.iter().sum::<u64>() as f64 / b;
    let tol_run = K * ((1.0 - r) / (r * r) / b).sqrt();
    // Stationary loss π_bad = p/(p+r) = 0.0741. The bad indicator is a two-state Markov
    // chain with second eigenvalue λ = 1 − p − r = 0.73, so the variance of its sample mean
    // is π_bad·π_good·(1+λ)/(1−λ)/n = 0.0686·6.41/n → sd 0.00148 for n = 200k; K = 5 →
    // ±0.0074.
    let pi_b = p / (p + r);
    let lam = 1.0 - p - r;
    let rate = s.dropped as f64 / n as f64;
    let tol_rate = K * (pi_b * (1.0 - pi_b) * (1.0 + lam) / (1.0 - lam) / n as f64).sqrt();
    println!(
        "gilbert-elliott: {} runs, mean run {mean_run:.3} (1/r = {:.3} ± {tol_run:.3}), loss rate {rate:.4} (p/(p+r) = {pi_b:.4} ± {tol_rate:.4})",
        runs.len(),
        1.0 / r
    );
    assert!((mean_run - 1.0 / r).abs() < tol_run);
    assert!((rate - pi_b).abs() < tol_rate);
}

/// Standard normal quantile at 0.1 / 0.9 and density there.
const Z90: f64 = 1.281_551_565_545;
fn phi(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// The empirical quantile of `q` in sorted `v`.
fn quantile(v: &[f64], q: f64) -> f64 {
    v[((v.len() as f64 * q).floor() as usize).min(v.len() - 1)]
}

/// Checks p10, p50, p90 of the delays against `expect(q) = (x_q, density at x_q)`.
/// The empirical q-quantile of n samples is asymptotically normal with sd
/// √(q(1−q)/n) / f(x_q); K = 5 of those is the tolerance.
fn check_quantiles(name: &str, link: LinkConfig, expect: impl Fn(f64) -> (f64, f64)) {
    let n = 100_000;
    let (s, got) = run(&radio_with(link), 13, n, 0.0);
    check_sums(&s);
    assert_eq!(got.len() as u64, n);
    let mut delays: Vec<f64> = got.iter().map(|d| d.delivered_s - d.sent_s).collect();
    delays.sort_by(f64::total_cmp);
    for q in [0.1, 0.5, 0.9] {
        let (x, f) = expect(q);
        let tol = K * (q * (1.0 - q) / n as f64).sqrt() / f;
        let got_q = quantile(&delays, q);
        println!("{name}: p{:.0} = {got_q:.5} s, analytic {x:.5} ± {tol:.5}", q * 100.0);
        assert!((got_q - x).abs() < tol, "{name} p{q}: {got_q} vs {x} ± {tol}");
    }
    // Jitter larger than the gap between messages reorders; `reordered` counts the copies
    // delivered before one sent earlier (an exact check against the delivery order).
    let ids: Vec<u64> = got.iter().map(id_of).collect();
    let mut suffix_min = u64::MAX;
    let mut overtakers = 0;
    for &i in ids.iter().rev() {
        if i > suffix_min {
            overtakers += 1;
        }
        suffix_min = suffix_min.min(i);
    }
    println!("{name}: reordered {} (delivery order says {overtakers})", s.reordered);
    assert_eq!(s.reordered, overtakers);
    assert!(s.reordered > 0);
}

#[test]
fn uniform_delay_quantiles() {
    // delay 0.5 ± 0.2 uniform: x_q = 0.3 + 0.4·q, density 1/0.4.
    check_quantiles(
        "uniform",
        LinkConfig {
            delay_s: 0.5,
            jitter_s: 0.2,
            distribution: DelayDistribution::Uniform,
            ..LinkConfig::default()
        },
        |q| (0.3 + 0.4 * q, 2.5),
    );
}

#[test]
fn normal_delay_quantiles() {
    // N(1.0, 0.1²) (mean ≫ sigma: clipping at 0 never happens): x_q = 1 + 0.1·z_q,
    // density φ(z_q)/0.1.
    check_quantiles(
        "normal",
        LinkConfig {
            delay_s: 1.0,
            jitter_s: 0.1,
            distribution: DelayDistribution::Normal,
            ..LinkConfig::default()
        },
        |q| {
            let z = match q {
                x if x < 0.3 => -Z90,
                x if x > 0.7 => Z90,
                _ => 0.0,
            };
            (1.0 + 0.1 * z, phi(z) / 0.1)
        },
    );
}

#[test]
fn pareto_delay_quantiles() {
    // 1.0 + 0.2·(Y − μ)/σ with Y ~ Pareto(1, α = 3): μ = 3/2, σ = √3/2, Y_q = (1−q)^(−1/3),
    // density of the delay f(x_q) = α·Y_q^(−α−1) / c with c = 0.2/σ.
    let a = swarm_scenario::PARETO_SHAPE;
    let (mu, sigma) = (a / (a - 1.0), (a / ((a - 1.0).powi(2) * (a - 2.0))).sqrt());
    let c = 0.2 / sigma;
    check_quantiles(
        "pareto",
        LinkConfig {
            delay_s: 1.0,
            jitter_s: 0.2,
            distribution: DelayDistribution::Pareto,
            ..LinkConfig::default()
        },
        |q| {
            let y = (1.0 - q).powf(-1.0 / a);
            (1.0 + c * (y - mu), a * y.powf(-a - 1.0) / c)
        },
    );
}

#[test]
fn delay_is_never_negative() {
    // N(0.05, 0.1²) clipped at 0: P(clip) = Φ(−0.5) = 0.3085; binomial tolerance.
    let n = 100_000;
    let (_, got) = run(
        &radio_with(LinkConfig {
            delay_s: 0.05,
            jitter_s: 0.1,
            distribution: DelayDistribution::Normal,
            ..LinkConfig::default()
        }),
        14,
        n,
        0.0,
    );
    let zero = got.iter().filter(|d| d.delivered_s == d.sent_s).count() as f64;
    let p = 0.308_537_538_725_987;
    println!(
        "clipped at 0: {zero} of {n}, expected {:.0} ± {:.0}",
        p * n as f64,
        binom_tol(n, p)
    );
    assert!((zero - p * n as f64).abs() < binom_tol(n, p));
}

#[test]
fn explicit_reorder_skips_the_delay() {
    let n = 100_000;
    let p = 0.1;
    let (s, got) = run(
        &radio_with(LinkConfig {
            delay_s: 0.5,
            reorder: p,
            ..LinkConfig::default()
        }),
        15,
        n,
        0.0,
    );
    check_sums(&s);
    assert_eq!(got.len() as u64, n);
    // A reordered message arrives at its send time (delivered next tick); the others after
    // exactly 0.5 s. Binomial(n, p): sd 94.9, K = 5 → ±474.
    let skipped = got.iter().filter(|d| d.delivered_s == d.sent_s).count() as u64;
    assert!(got
        .iter()
        .all(|d| d.delivered_s == d.sent_s || (d.delivered_s - d.sent_s - 0.5).abs() < 1e-9));
    println!(
        "reorder: {skipped} skipped the delay, {} counted reordered, expected {} ± {:.0}",
        s.reordered,
        p * n as f64,
        binom_tol(n, p)
    );
    assert!((skipped as f64 - p * n as f64).abs() < binom_tol(n, p));
    // Every one of them overtakes the 25 messages in flight, except one sent first.
    assert!(s.reordered <= skipped && s.reordered + 1 >= skipped, "{s:?}");
}

#[test]
fn duplication_rate_and_own_delays() {
    let n = 100_000;
    let p = 0.05;
    let (s, got) = run(
        &radio_with(LinkConfig {
            delay_s: 0.3,
            jitter_s: 0.1,
            duplicate: p,
            ..LinkConfig::default()
        }),
        16,
        n,
        0.0,
    );
    check_sums(&s);
    // Binomial(n, 0.05): sd 68.9, K = 5 → ±345.
    println!(
        "duplicate: {} of {n}, expected {} ± {:.0}",
        s.duplicated,
        p * n as f64,
        binom_tol(n, p)
    );
    assert!((s.duplicated as f64 - p * n as f64).abs() < binom_tol(n, p));
    assert_eq!(got.len() as u64, n + s.duplicated);
    let mut by_id: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for d in &got {
        by_id.entry(id_of(d)).or_default().push(d.delivered_s);
    }
    let dups: Vec<&Vec<f64>> = by_id.values().filter(|v| v.len() == 2).collect();
    assert_eq!(dups.len() as u64, s.duplicated);
    // The copy draws its own delay: two continuous draws coincide with probability 0.
    assert!(dups.iter().all(|v| v[0] != v[1]));
}

#[test]
fn range_cut_off_and_curve() {
    let hard = radio_with(LinkConfig {
        range_m: 30.0,
        ..zero_delay()
    });
    let n = 10_000;
    let (s, _) = run(&hard, 17, n, 29.9);
    assert_eq!((s.delivered, s.dropped), (n, 0));
    let (s, _) = run(&hard, 17, n, 30.1);
    assert_eq!((s.dropped_range, s.delivered), (n, 0));
    check_sums(&s);
    let curve = LinkConfig {
        range_m: 30.0,
        range_start_m: Some(10.0),
        ..zero_delay()
    };
    let n = 100_000;
    for d in [5.0, 15.0, 20.0, 25.0, 29.0] {
        // p(d) = 3x² − 2x³ with x = ln(d/10)/ln(3), computed here independently.
        let x: f64 = (d / 10.0_f64).ln().max(0.0) / 3.0_f64.ln();
        let p = x * x * (3.0 - 2.0 * x);
        assert!((range_loss(&curve, d) - p).abs() < 1e-12);
        let (s, _) = run(&radio_with(curve), 18, n, d);
        let tol = binom_tol(n, p).max(0.5);
        println!(
            "range curve at {d} m: lost {} of {n}, expected {:.0} ± {tol:.0}",
            s.dropped_range,
            p * n as f64
        );
        assert!((s.dropped_range as f64 - p * n as f64).abs() < tol);
    }
}

#[test]
fn rate_cap_is_a_token_bucket() {
    // 10 msgs/s, 3 deep, offered 50 msgs/s for 100 s: the bucket lets through its depth
    // plus one message per 1/rate of send time between the first and the last send,
    // 3 + 10·99.98 = 1002.8 (deterministic; ±1 for the partial token at the end).
    let n = 5_000;
    let cfg = radio_with(LinkConfig {
        rate_msgs_per_s: 10.0,
        rate_burst_msgs: 3.0,
        ..zero_delay()
    });
    let (s, got) = run(&cfg, 19, n, 0.0);
    check_sums(&s);
    let expected = 3.0 + 10.0 * (n - 1) as f64 * DT;
    println!(
        "rate cap: {} delivered, {} rate-limited, expected {expected:.0} ± 1",
        s.delivered, s.rate_limited
    );
    assert!((s.delivered as f64 - expected).abs() <= 1.0);
    assert_eq!(s.rate_limited, n - s.delivered);
    // No window of 1 s carries more than rate·1 s + depth.
    let times: Vec<f64> = got.iter().map(|d| d.sent_s).collect();
    for (i, t) in times.iter().enumerate() {
        let in_window = times[i..].iter().take_while(|u| **u < t + 1.0 - 1e-9).count();
        assert!(in_window <= 13, "{in_window} messages in 1 s from {t}");
    }
    // Steady state: one every 5 ticks.
    assert!(times.windows(2).skip(10).all(|w| ((w[1] - w[0]) - 0.1).abs() < 1e-9));
    // A cap above the offered rate limits nothing.
    let (s, _) = run(
        &radio_with(LinkConfig {
            rate_msgs_per_s: 60.0,
            ..zero_delay()
        }),
        19,
        n,
        0.0,
    );
    assert_eq!(s.rate_limited, 0);
}

#[test]
fn partition_drops_all_and_only_cross_group_messages_inside_its_window() {
    // uav-0 and ugv-0 against ugv-1 in [2 s, 5 s); ugv-2 in no group; a second window
    // [4 s, 6 s) separates ugv-0 from ugv-2.
    let cfg = RadioConfig {
        uav_to_ugv: zero_delay(),
        ugv_to_ugv: zero_delay(),
        partitions: vec![
            Partition {
                start_s: 2.0,
                end_s: 5.0,
                groups: vec![vec!["uav-0".into(), "ugv-0".into()], vec!["ugv-1".into()]],
            },
            Partition {
                start_s: 4.0,
                end_s: 6.0,
                groups: vec![vec!["ugv-0".into()], vec!["ugv-2".into()]],
            },
        ],
        ..RadioConfig::default()
    };
    let n_vehicles = 4u16;
    let mut r = Radio::new(&cfg, 20, n_vehicles as usize, DT);
    let group = |v: u16, t: f64| -> Option<usize> {
        let mut g = None;
        if (2.0..5.0).contains(&t) {
            g = match v {
                0 | 1 => Some(0),
                2 => Some(1),
                _ => None,
            };
        }
        g
    };
    let cut = |a: u16, b: u16, t: f64| {
        let w1 = matches!((group(a, t), group(b, t)), (Some(x), Some(y)) if x != y);
        let w2 = (4.0..6.0).contains(&t) && ((a == 1 && b == 3) || (a == 3 && b == 1));
        w1 || w2
    };
    let ticks = 500u64; // 10 s
    let mut expected_lost = std::collections::BTreeSet::new();
    let mut id = 0u64;
    let mut sent = 0;
    for tick in 0..ticks {
        let t = tick as f64 * DT;
        for a in 0..n_vehicles {
            for b in 1..n_vehicles {
                if a == b {
                    continue;
                }
                let class = if a == 0 {
                    LinkClass::UavToUgv
                } else {
                    LinkClass::UgvToUgv
                };
                // t on a tick: 2.0 s is tick 100 exactly.
                let tt = (t * 1e6).round() / 1e6;
                if cut(a, b, tt) {
                    expected_lost.insert(id);
                }
                r.send(class, a, b, tick, msg(id), 1.0);
                id += 1;
                sent += 1;
            }
        }
    }
    let mut got = Vec::new();
    for b in 1..n_vehicles {
        r.take_due(b, u64::MAX, &mut got);
    }
    let delivered: std::collections::BTreeSet<u64> = got.iter().map(id_of).collect();
    let lost: std::collections::BTreeSet<u64> = (0..id).filter(|i| !delivered.contains(i)).collect();
    let st = r.stats();
    let drops = st["uav_to_ugv"].dropped_partition + st["ugv_to_ugv"].dropped_partition;
    println!(
        "partition: {} of {sent} dropped, {} expected",
        lost.len(),
        expected_lost.len()
    );
    assert_eq!(lost, expected_lost);
    assert_eq!(drops as usize, expected_lost.len());
    // By hand: window 1 cuts uav-0 → ugv-1, ugv-0 → ugv-1 and ugv-1 → ugv-0 (nobody sends
    // to the UAV) for 150 ticks = 450; window 2 cuts ugv-0 ↔ ugv-2 for 100 ticks = 200.
    assert_eq!(expected_lost.len(), 650);
}

/// Every impairment on at once.
fn everything() -> LinkConfig {
    LinkConfig {
        delay_s: 0.2,
        jitter_s: 0.05,
        distribution: DelayDistribution::Normal,
        loss: 0.1,
        burst_p: 0.02,
        burst_r: 0.3,
        burst_loss_bad: 0.9,
        burst_loss_good: 0.01,
        duplicate: 0.05,
        reorder: 0.02,
        rate_msgs_per_s: 40.0,
        rate_burst_msgs: 5.0,
        range_m: 50.0,
        range_start_m: Some(10.0),
    }
}

/// id → sorted delays of its copies.
fn delays(got: &[Delivery]) -> BTreeMap<u64, Vec<u64>> {
    let mut m: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
    for d in got {
        m.entry(id_of(d))
            .or_default()
            .push((d.delivered_s - d.sent_s).to_bits());
    }
    m
}

#[test]
fn same_seed_same_drops_and_each_figure_its_own_stream() {
    let n = 50_000;
    let base = everything();
    let (s, a) = run(&radio_with(base), 21, n, 20.0);
    check_sums(&s);
    println!("everything: {s:?}");
    assert!(s.dropped_loss > 0 && s.dropped_burst > 0 && s.dropped_range > 0 && s.rate_limited > 0);
    assert!(s.duplicated > 0 && s.reordered > 0);
    let (s2, a2) = run(&radio_with(base), 21, n, 20.0);
    assert_eq!(s, s2);
    assert_eq!(delays(&a), delays(&a2), "same seed, same run");
    let (_, other) = run(&radio_with(base), 22, n, 20.0);
    assert_ne!(delivered_ids(&other), delivered_ids(&a), "another seed, other drops");

    // Duplication changed: the same messages get through, each first copy with the same delay.
    let (_, b) = run(&radio_with(LinkConfig { duplicate: 0.3, ..base }), 21, n, 20.0);
    assert_eq!(delivered_ids(&b), delivered_ids(&a));
    let (da, db) = (delays(&a), delays(&b));
    for (id, v) in &da {
        assert!(
            db[id].contains(&v[0]),
            "message {id}: delay changed with the duplication figure"
        );
    }
    // Without duplication: exactly the loss pattern and delays of the first copies.
    let (_, b0) = run(&radio_with(LinkConfig { duplicate: 0.0, ..base }), 21, n, 20.0);
    assert_eq!(delivered_ids(&b0), delivered_ids(&a));

    // Jitter and distribution changed: the loss pattern is unchanged.
    let (_, c) = run(
        &radio_with(LinkConfig {
            jitter_s: 0.2,
            distribution: DelayDistribution::Pareto,
            ..base
        }),
        21,
        n,
        20.0,
    );
    assert_eq!(delivered_ids(&c), delivered_ids(&a));

    // More Bernoulli loss: a subset gets through, with the same delays.
    let (sd, d) = run(&radio_with(LinkConfig { loss: 0.3, ..base }), 21, n, 20.0);
    assert!(sd.dropped_loss > s.dropped_loss);
    let dd = delays(&d);
    for (id, v) in &dd {
        assert_eq!(da.get(id), Some(v), "message {id}: delay changed with the loss figure");
    }

    // Burst chain or rate cap changed: the messages that get through in both runs have
    // the same copies with the same delays.
    for changed in [
        LinkConfig {
            burst_p: 0.1,
            burst_r: 0.1,
            ..base
        },
        LinkConfig {
            rate_msgs_per_s: 20.0,
            ..base
        },
    ] {
        let (_, g) = run(&radio_with(changed), 21, n, 20.0);
        let dg = delays(&g);
        let common = dg.keys().filter(|id| da.contains_key(id)).count();
        assert!(common > n as usize / 10, "{common}");
        for (id, v) in &dg {
            if let Some(w) = da.get(id) {
                assert_eq!(w, v, "message {id}: delays changed with another figure");
            }
        }
    }
}

#[test]
fn per_pair_overrides_apply_to_their_ordered_pair_only() {
    let cfg = RadioConfig {
        ugv_to_ugv: zero_delay(),
        pairs: vec![PairConfig {
            from: "ugv-0".into(),
            to: "ugv-1".into(),
            loss: Some(1.0),
            delay_s: Some(0.5),
            ..PairConfig::default()
        }],
        ..RadioConfig::default()
    };
    let mut r = Radio::new(&cfg, 23, 4, DT);
    assert_eq!(r.figures(LinkClass::UgvToUgv, 1, 2).loss, 1.0);
    assert_eq!(r.figures(LinkClass::UgvToUgv, 2, 1).loss, 0.0);
    for tick in 0..1000 {
        r.send(LinkClass::UgvToUgv, 1, 2, tick, msg(tick), 0.0); // overridden: all lost
        r.send(LinkClass::UgvToUgv, 2, 1, tick, msg(tick), 0.0); // reverse: class figures
        r.send(LinkClass::UgvToUgv, 1, 3, tick, msg(tick), 0.0); // another recipient
    }
    let s = r.stats()["ugv_to_ugv"];
    assert_eq!((s.sent, s.dropped_loss, s.delivered), (3000, 1000, 2000));
}

#[test]
fn a_run_in_the_world_uses_the_distances() {
    // The default scenario's UGVs start 1.5–5 m apart: a 3 m range cuts some pairs, a
    // partition of ugv-0 cuts it off the others for the first 5 s, and the defaults add
    // no breakdown counts.
    let mut s = swarm_scenario::default_scenario();
    s.time.time_limit_s = 10.0;
    let m = swarm_world::run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    let l = m.links["ugv_to_ugv"];
    assert_eq!(
        l,
        LinkStats {
            sent: l.sent,
            delivered: l.sent,
            ..LinkStats::default()
        }
    );
    s.radio.ugv_to_ugv.range_m = 3.0;
    s.radio.partitions.push(Partition {
        start_s: 0.0,
        end_s: 5.0,
        groups: vec![
            vec!["ugv-0".into()],
            vec!["ugv-1".into(), "ugv-2".into(), "ugv-3".into(), "ugv-4".into()],
        ],
    });
    s.validate("test").expect("valid");
    let m = swarm_world::run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    let l = m.links["ugv_to_ugv"];
    println!("world run with range 3 m and a partition: {l:?}");
    assert!(
        l.dropped_range > 0 && l.dropped_partition > 0 && l.delivered > 0,
        "{l:?}"
    );
    assert_eq!(l.dropped, l.dropped_range + l.dropped_partition);
    assert_eq!(m.links["uav_to_ugv"].dropped, 0);
}

#[test]
fn the_impaired_example_scenario_runs() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/faults/kinematic-5-impaired.toml");
    let s = swarm_scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
    let m = swarm_world::run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    println!("{}", serde_json::to_string_pretty(&m).expect("json"));
    for l in m.links.values() {
        check_sums(l);
        assert!(l.dropped > 0 && l.duplicated > 0, "{l:?}");
    }
    assert_eq!(m.overlaps, 0, "{m:?}");
    // With this seed the formation survives all of it (45.9 s to formation).
    assert!(m.success, "{m:?}");
}
