//! Scheduled faults in the in-process runner (the same world code as the processes):
//! re-formation after a kill, freeze, crash with restart, the restart limit, losing the
//! UAV, sensor and actuator faults.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use swarm_model::radio::Phase;
use swarm_world::stepper::Collect;
use swarm_world::{run_in_process, EndReason, Metrics};

fn run(name: &str) -> (Metrics, Collect) {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/faults")
        .join(format!("{name}.toml"));
    let s = swarm_scenario::load(&p).expect("scenario loads");
    let mut c = Collect::default();
    let m = run_in_process(&s, &AtomicBool::new(false), &mut c).expect("run");
    println!("{name}: {}", serde_json::to_string(&m).expect("json"));
    (m, c)
}

#[test]
fn a_ugv_killed_at_30_s_leaves_four_evenly_spaced_around_its_body() {
    let (m, c) = run("kinematic-5-kill-ugv2");
    assert!(m.success, "{m:?}");
    assert_eq!(m.n_ugvs_alive, 4);
    // SPEC figures with n = 4 (the metrics use 360°/n of the live UGVs)
    assert!(m.spacing_error_max_deg <= 5.0 && m.radius_error_max_m <= 0.05 * 1.7 && m.heading_error_max_deg <= 5.0);
    // never overlapping anything, the dead body included
    assert_eq!(m.overlaps, 0);
    assert!(m.min_separation_m > 0.0);
    assert!(m
        .events
        .iter()
        .any(|e| e.vehicle == "ugv-2" && e.event == "kill" && (e.t_s - 30.0).abs() < 1e-9));
    // the dead body did not move after 30 s
    let after: Vec<_> = c.0.iter().filter(|r| r.id.name() == "ugv-2" && r.t_s >= 30.1).collect();
    assert!(after.len() > 10 && after.iter().all(|r| !r.alive));
    assert!(after.windows(2).all(|w| w[0].pos == w[1].pos), "the dead body moved");
}

#[test]
fn a_ugv_frozen_for_5_s_rejoins_and_the_formation_succeeds() {
    let (m, c) = run("kinematic-5-freeze-ugv1");
    assert!(m.success, "{m:?}");
    assert_eq!(m.n_ugvs_alive, 5);
    let ev: Vec<_> = m
        .events
        .iter()
        .map(|e| (e.t_s, e.vehicle.as_str(), e.event.as_str()))
        .collect();
    assert_eq!(ev, [(20.0, "ugv-1", "freeze"), (25.0, "ugv-1", "resume")]);
    // frozen: the motor watchdog stopped its wheels within command_timeout_s
    let frozen: Vec<_> =
        c.0.iter()
            .filter(|r| r.id.name() == "ugv-1" && r.t_s > 20.3 && r.t_s < 25.0)
            .collect();
    assert!(!frozen.is_empty() && frozen.iter().all(|r| r.speed_mps == 0.0));
}

#[test]
fn a_crashed_ugv_restarts_and_rejoins() {
    let (m, _) = run("kinematic-5-crash-restart");
    assert!(m.success, "{m:?}");
    assert!(m.events.iter().any(|e| e.event == "restart" && e.vehicle == "ugv-0"));
}

#[test]
fn the_restart_limit_is_honoured_then_the_run_fails_clearly() {
    let (m, _) = run("kinematic-5-crash-limit");
    assert!(!m.success);
    assert_eq!(m.end_reason, EndReason::Failed);
    let why = m.failure.as_deref().unwrap_or("");
    assert!(why.contains("ugv-0") && why.contains("restart limit is 3"), "{why}");
    assert_eq!(m.events.iter().filter(|e| e.event == "restart").count(), 3);
    assert_eq!(m.events.iter().filter(|e| e.event == "crash").count(), 4);
}

#[test]
fn losing_the_uav_before_t_halts_the_ugvs_safely() {
    let (m, c) = run("kinematic-5-uav-dies");
    assert!(!m.success);
    assert_eq!(m.overlaps, 0);
    let last_t = c.0.last().map(|r| r.t_s).unwrap_or(0.0);
    let last: Vec<_> =
        c.0.iter()
            .filter(|r| r.t_s == last_t && r.id.name().starts_with("ugv"))
            .collect();
    assert_eq!(last.len(), 5);
    for r in last {
        assert_eq!(r.phase, Some(Phase::Halted), "{r:?}");
        assert_eq!(r.speed_mps, 0.0);
    }
}

#[test]
fn sensor_and_actuator_faults_apply_and_the_swarm_copes() {
    let (m, c) = run("kinematic-5-sensor-actuator");
    assert!(m.success, "{m:?}");
    let names: Vec<_> = m.events.iter().map(|e| e.event.as_str()).collect();
    assert_eq!(names, ["motor", "sensor_noise", "stuck_wheel"]);
    // the stuck left wheel at 0 m/s: u1 = u_R/2 and u2 = u_R/(2 L_G) while it lasts, so
    // the body can only pivot about that wheel: u1 = L_G·u2 (L_G = 0.1 m)
    let stuck: Vec<_> =
        c.0.iter()
            .filter(|r| r.id.name() == "ugv-1" && r.t_s > 10.05 && r.t_s < 12.95)
            .collect();
    assert!(stuck.len() > 10);
    assert!(stuck.iter().any(|r| r.speed_mps.abs() > 0.01), "it tried to move");
    for r in &stuck {
        assert!((r.speed_mps - 0.1 * r.turn_radps).abs() < 1e-9, "{r:?}");
    }
    let free: Vec<_> =
        c.0.iter()
            .filter(|r| r.id.name() == "ugv-1" && r.t_s > 5.0 && r.t_s < 9.9)
            .collect();
    assert!(
        free.iter().any(|r| (r.speed_mps - 0.1 * r.turn_radps).abs() > 1e-3),
        "not stuck before"
    );
}

/// Regression: with one UGV and no obstacle there is no pair, min_separation_m is
/// infinite, JSON writes null, and reading metrics.json back failed.
#[test]
fn regression_one_ugv_metrics_round_trip_through_json() {
    let mut s = swarm_scenario::random_starts(swarm_model::agent::ModelKind::Kinematic, 1, 1);
    s.time.time_limit_s = 5.0;
    let m = run_in_process(&s, &AtomicBool::new(false), &mut swarm_world::stepper::NullObserver).expect("run");
    let json = serde_json::to_string(&m).expect("json");
    let back: Metrics = serde_json::from_str(&json).expect("metrics.json reads back");
    assert!(back.min_separation_m.is_infinite());
    assert_eq!(back.ticks, m.ticks);
}

/// Regression: a UGV that halted because the UAV's beacons were lost for
/// `uav_timeout_s` stayed halted for good even when the beacons came back.
#[test]
fn regression_a_halted_ugv_resumes_when_the_uav_is_heard_again() {
    use swarm_model::agent::UgvAgent;
    use swarm_model::radio::{Delivery, Payload};
    use swarm_model::unicycle::{UgvParams, UgvState};
    use swarm_model::Vector2;
    let s = swarm_scenario::default_scenario();
    let mut a = UgvAgent::new(1, s.model, 1.7, s.ugv.agent, UgvParams::default(), vec![]);
    let own = UgvState {
        x_m: -10.0,
        y_m: 0.0,
        heading_rad: 0.0,
    };
    let beacon = |t: f64| Delivery {
        sender: 0,
        sent_s: t,
        delivered_s: t + 0.5,
        payload: Payload::UavBeacon {
            vl: Vector2::new(0.0, 0.0),
            on_target: false,
        },
    };
    let mut out = Vec::new();
    let d = a.step(0.5, 0.02, &own, &[beacon(0.0)], &mut out);
    assert_eq!(d.phase, Phase::Approach);
    let d = a.step(6.0, 0.02, &own, &[], &mut out);
    assert_eq!(d.phase, Phase::Halted);
    assert_eq!(d.cmd.u1_mps, 0.0);
    let d = a.step(6.5, 0.02, &own, &[beacon(6.0)], &mut out);
    assert_eq!(d.phase, Phase::Approach, "heard the UAV again");
}

fn load(name: &str) -> swarm_scenario::Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/faults")
        .join(format!("{name}.toml"));
    swarm_scenario::load(&p).expect("scenario loads")
}

/// Regression: runs that could no longer change ended `time_limit` with `all_parked`
/// true while UGVs were halted or stuck, and nothing said which or since when.
#[test]
fn a_run_that_can_no_longer_progress_ends_stalled_naming_the_stuck_vehicles() {
    let mut s = load("kinematic-5-uav-dies");
    s.time.time_limit_s = 180.0;
    s.time.stall_timeout_s = 10.0;
    let m = run_in_process(&s, &AtomicBool::new(false), &mut Collect::default()).unwrap();
    assert_eq!(m.end_reason, EndReason::Stalled, "{m:?}");
    assert!(!m.success && !m.all_parked, "halted UGVs are not parked: {m:?}");
    assert_eq!(m.stalled.len(), 5, "{:?}", m.stalled);
    for st in &m.stalled {
        assert!(st.vehicle.starts_with("ugv-"));
        assert_eq!(st.phase.as_deref(), Some("halted"));
        // the UAV died at 5 s; the UGVs halt after uav_timeout_s and come no closer to
        // anything (their last progress: the last time they closed in on V_L)
        assert!(
            st.since_s < m.sim_time_s - 9.9 && st.since_s < 5.0 + s.ugv.agent.uav_timeout_s,
            "{st:?} at {}",
            m.sim_time_s
        );
    }
    assert!(
        m.sim_time_s < 60.0,
        "ended {} s after the stall began, not at the limit",
        m.sim_time_s
    );
    // a run that progresses is never stalled, however short the timeout
    let mut s = load("kinematic-5-kill-ugv2");
    s.time.stall_timeout_s = 5.0;
    let m = run_in_process(&s, &AtomicBool::new(false), &mut Collect::default()).unwrap();
    assert!(m.success && m.stalled.is_empty(), "{m:?}");
}

/// Regression: UGVs that wait for a UAV still on its way were declared stalled while it
/// flew (a stall needs every vehicle that is not done to stand still).
#[test]
fn regression_ugvs_waiting_for_a_flying_uav_are_not_a_stall() {
    use swarm_controller::{BoxedController, BuildContext, Builtin, ControllerFactory, Vehicle};
    let mut s = swarm_scenario::default_scenario();
    s.uav.agent.flight_time_s = 40.0;
    s.time.stall_timeout_s = 10.0;
    s.time.time_limit_s = 120.0;
    // UGVs that never move, a UAV that flies for 40 s and then hovers on T
    let factory = |ctx: &BuildContext<'_>| -> Result<BoxedController, swarm_controller::BuildError> {
        match ctx.id {
            swarm_model::VehicleId::Uav => Builtin.build(ctx),
            _ => Ok(Box::new(Vehicle::Trivial)),
        }
    };
    let m = swarm_world::run_in_process_with(&s, Box::new(factory), &AtomicBool::new(false), &mut Collect::default())
        .unwrap();
    assert_eq!(m.end_reason, EndReason::Stalled, "{m:?}");
    assert_eq!(m.stalled.len(), 5, "{:?}", m.stalled);
    // stalled only 10 s after the UAV's last 5 cm of progress (the quintic crawls into T
    // over its last seconds of 40), not 10 s after the start
    assert!(m.sim_time_s > 45.0 && m.sim_time_s < 55.0, "ended at {}", m.sim_time_s);
    for st in &m.stalled {
        assert_eq!(st.since_s, 0.0, "{st:?}");
    }
}

/// Regression: a UGV that backed off from a body and came back to the same point, again
/// and again, never stood still for the stall timeout, so the run ran to its time limit
/// with `stalled` empty. Moving is not progress: coming closer to its goal is.
#[test]
fn regression_a_ugv_oscillating_in_front_of_a_body_is_reported_stalled() {
    use swarm_controller::{BoxedController, BuildContext, Builtin, Command, Controller, ControllerFactory};
    use swarm_controller::{VehicleInput, VehicleOutput};
    use swarm_model::radio::Payload;
    use swarm_model::unicycle::UgvCommand;
    /// Drives 2 s forwards and 2 s back, for ever, saying it goes to its slot.
    struct Oscillate;
    impl Controller for Oscillate {
        fn step(&mut self, _dt_s: f64, input: &VehicleInput) -> VehicleOutput {
            let swarm_controller::OwnState::Ugv(own) = input.own else {
                panic!("a UGV");
            };
            let forwards = (input.t_s / 2.0).floor() as i64 % 2 == 0;
            VehicleOutput {
                command: Command::Ugv(UgvCommand {
                    u1_mps: if forwards { 0.5 } else { -0.5 },
                    u2_radps: 0.0,
                }),
                outbox: vec![Payload::UgvStatus {
                    pos: swarm_model::Vector2::new(own.x_m, own.y_m),
                    vel: swarm_model::Vector2::zeros(),
                    phase: Phase::ToSlot,
                }],
            }
        }
    }
    let mut s = swarm_scenario::default_scenario();
    s.time.stall_timeout_s = 15.0;
    s.time.time_limit_s = 400.0;
    let factory = |ctx: &BuildContext<'_>| -> Result<BoxedController, swarm_controller::BuildError> {
        match ctx.id {
            swarm_model::VehicleId::Ugv(2) => Ok(Box::new(Oscillate)),
            _ => Builtin.build(ctx),
        }
    };
    let m = swarm_world::run_in_process_with(&s, Box::new(factory), &AtomicBool::new(false), &mut Collect::default())
        .unwrap();
    assert_eq!(m.end_reason, EndReason::Stalled, "{m:?}");
    assert!(m.sim_time_s < 200.0, "ended at {} s", m.sim_time_s);
    let st = m
        .stalled
        .iter()
        .find(|st| st.vehicle == "ugv-2")
        .unwrap_or_else(|| panic!("ugv-2 is not among the stalled: {:?}", m.stalled));
    assert_eq!(st.phase.as_deref(), Some("toslot"), "{st:?}");
    // stalled within the timeout of its last real progress, and said where it stood
    // (the run is stalled once every vehicle not done has stopped progressing: the last
    // of the others parked meanwhile)
    let idle = m.sim_time_s - st.since_s;
    assert!((15.0 - 1e-6..20.0).contains(&idle), "{st:?} at {}", m.sim_time_s);
    assert!(
        st.x_m.is_finite() && st.y_m.is_finite() && (st.x_m, st.y_m) != (0.0, 0.0),
        "{st:?}"
    );
}

/// Regression: a kill scheduled after the run had ended at formation was never applied
/// and nothing said so (success, every UGV alive, no event).
#[test]
fn a_fault_the_run_ended_before_is_said() {
    let mut s = load("kinematic-5-kill-ugv2");
    let swarm_scenario::faults::Fault::Kill { at_s, .. } = &mut s.faults[0] else {
        panic!("the first fault is a kill");
    };
    *at_s = 170.0; // the run forms at about 60 s and stops
    let m = run_in_process(&s, &AtomicBool::new(false), &mut Collect::default()).unwrap();
    assert!(m.success);
    assert_eq!(m.faults_not_applied, 1);
    let e = m
        .events
        .iter()
        .find(|e| e.event.contains("not applied"))
        .expect("an event says so");
    assert_eq!(e.vehicle, "ugv-2");
    assert_eq!(e.t_s, 170.0);
    assert!(e.event.starts_with("kill not applied: the run ended at"), "{e:?}");
    let json = serde_json::to_string(&m).unwrap();
    assert!(json.contains("\"faults_not_applied\":1"), "{json}");
}
