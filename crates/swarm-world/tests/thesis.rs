//! The six thesis scenarios of SPEC, each its own test, in the in-process runner; plus
//! reproducibility and the beyond-the-thesis random starts.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use swarm_model::agent::ModelKind;
use swarm_world::stepper::{Collect, NullObserver};
use swarm_world::{run_in_process, Metrics};

fn run_file(name: &str) -> (Metrics, f64) {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/thesis")
        .join(format!("{name}.toml"));
    let s = swarm_scenario::load(&p).expect("scenario loads");
    let m = run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    println!("{}", serde_json::to_string_pretty(&m).expect("json"));
    (m, s.target.d_t_m)
}

fn assert_spec_success((m, d_t): &(Metrics, f64), n: usize) {
    let d_t = *d_t;
    assert!(m.success, "{} did not succeed: {m:?}", m.scenario);
    assert_eq!(m.n_ugvs_alive, n);
    assert!(m.uav_hover_error_m <= 0.1 && m.uav_speed_mps <= 0.05, "{m:?}");
    assert!(m.radius_error_max_m <= 0.05 * d_t, "{m:?}");
    assert!(m.spacing_error_max_deg <= 5.0, "{m:?}");
    assert!(m.heading_error_max_deg <= 5.0, "{m:?}");
    assert!(m.all_parked, "{m:?}");
    assert_eq!(m.overlaps, 0);
    assert!(m.min_separation_m > 0.0);
    assert!(m.time_to_formation_s.is_some());
    let uav = &m.links["uav_to_ugv"];
    assert!(uav.sent > 0 && uav.delivered == uav.sent, "{uav:?}");
}

#[test]
fn dynamic_3_succeeds() {
    assert_spec_success(&run_file("dynamic-3"), 3);
}
#[test]
fn dynamic_4_succeeds() {
    assert_spec_success(&run_file("dynamic-4"), 4);
}
#[test]
fn kinematic_3_succeeds() {
    assert_spec_success(&run_file("kinematic-3"), 3);
}
#[test]
fn kinematic_5_succeeds() {
    assert_spec_success(&run_file("kinematic-5"), 5);
}
#[test]
fn kinematic_3_obstacles_succeeds() {
    assert_spec_success(&run_file("kinematic-3-obstacles"), 3);
}
#[test]
fn kinematic_5_obstacles_succeeds() {
    assert_spec_success(&run_file("kinematic-5-obstacles"), 5);
}

#[test]
fn same_config_and_seed_give_a_bit_identical_trajectory() {
    let s = swarm_scenario::default_scenario();
    let run = || {
        let mut c = Collect::default();
        let m = run_in_process(&s, &AtomicBool::new(false), &mut c).expect("run");
        (m, c.0)
    };
    let (m1, a) = run();
    let (m2, b) = run();
    assert_eq!(m1, m2);
    assert!(a.len() > 100);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.pos.x.to_bits(), y.pos.x.to_bits());
        assert_eq!(x.pos.y.to_bits(), y.pos.y.to_bits());
        assert_eq!(x.heading_rad.to_bits(), y.heading_rad.to_bits());
    }
}

#[test]
fn a_different_seed_changes_a_lossy_run() {
    let mut s = swarm_scenario::default_scenario();
    s.radio.ugv_to_ugv.loss = 0.2;
    s.time.time_limit_s = 20.0;
    let a = run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    s.seed += 1;
    let b = run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
    assert_ne!(a.links["ugv_to_ugv"].dropped, b.links["ugv_to_ugv"].dropped);
}

/// Beyond the thesis: n = 2..=12 UGVs from seeded random starts, both models, 20 seeds
/// each. Prints the success-rate table of docs/RESULTS.md; no overlap is ever allowed.
#[test]
fn random_starts_success_table() {
    let seeds = 20u64;
    let mut table = String::from("| n | kinematic | dynamic |\n|---|---|---|\n");
    let mut failures = Vec::new();
    for n in 2..=12usize {
        let mut row = format!("| {n} |");
        for model in [ModelKind::Kinematic, ModelKind::Dynamic] {
            let mut ok = 0;
            for seed in 0..seeds {
                let s = swarm_scenario::random_starts(model, n, seed);
                let m = run_in_process(&s, &AtomicBool::new(false), &mut NullObserver).expect("run");
                assert_eq!(m.overlaps, 0, "overlap in {}: {m:?}", s.name);
                if m.success {
                    ok += 1;
                } else {
                    failures.push(format!(
                        "{}: radius {:.3} spacing {:.2} heading {:.2} parked {} t {:.0}",
                        s.name,
                        m.radius_error_max_m,
                        m.spacing_error_max_deg,
                        m.heading_error_max_deg,
                        m.all_parked,
                        m.sim_time_s
                    ));
                }
            }
            row += &format!(" {ok}/{seeds} |");
        }
        table += &row;
        table += "\n";
    }
    println!("{table}");
    for f in &failures {
        println!("failed: {f}");
    }
    // docs/RESULTS.md reports this table: every run succeeds.
    assert!(
        failures.is_empty(),
        "{} of {} runs failed",
        failures.len(),
        11 * 2 * seeds
    );
}
