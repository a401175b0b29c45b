//! Onboard clocks in the in-process runner (the same world code as the processes): a
//! vehicle's inputs carry its own clock's time, its inbox the arrival times by its clock,
//! its neighbours see its messages stamped by its clock; a clock step jumps all three;
//! the UAV's clock changes the run, and a run with clocks is reproducible bit for bit.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use swarm_controller::VehicleOutput;
use swarm_model::VehicleId;
use swarm_scenario::compute::ComputeConfig;
use swarm_scenario::faults::Fault;
use swarm_scenario::Scenario;
use swarm_world::clocks::Clocks;
use swarm_world::stepper::Observer;
use swarm_world::{run_in_process, Metrics, Tick, TrajectoryRow};

const OFF: VehicleId = VehicleId::Ugv(1);
const LISTENER: VehicleId = VehicleId::Ugv(0);

/// Per tick: (world time, the time in OFF's input, OFF's inbox arrival times), and the
/// send stamps the listener saw on OFF's messages, and the world times OFF sent at.
#[derive(Default)]
struct Watch {
    inputs: Vec<(f64, f64, Vec<f64>)>,
    listener_inbox: Vec<(f64, Vec<f64>)>,
    stamps_heard: Vec<f64>,
    sent_at: Vec<f64>,
}

impl Observer for Watch {
    fn rows(&mut self, _rows: &[TrajectoryRow]) -> std::io::Result<()> {
        Ok(())
    }
    fn records(&self) -> bool {
        true
    }
    fn exchanged(&mut self, tick: &Tick<'_>, answers: &[Option<VehicleOutput>]) {
        let t = tick.t_s();
        if let Some(input) = tick.input(OFF) {
            self.inputs
                .push((t, input.t_s, input.inbox.iter().map(|d| d.delivered_s).collect()));
        }
        if let Some(input) = tick.input(LISTENER) {
            self.listener_inbox
                .push((t, input.inbox.iter().map(|d| d.delivered_s).collect()));
            self.stamps_heard
                .extend(input.inbox.iter().filter(|d| d.sender == OFF.index()).map(|d| d.sent_s));
        }
        if let Some(Some(a)) = answers.get(OFF.index() as usize) {
            if !a.outbox.is_empty() {
                self.sent_at.push(t);
            }
        }
    }
}

fn kinematic5() -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/thesis/kinematic-5.toml");
    let mut s = swarm_scenario::load(&p).expect("kinematic-5 loads");
    s.time.time_limit_s = 30.0;
    s
}

fn run(s: &Scenario) -> (Metrics, Watch) {
    s.validate("test").expect("valid");
    let mut w = Watch::default();
    let m = run_in_process(s, &AtomicBool::new(false), &mut w).expect("run");
    (m, w)
}

fn with_clock(s: &mut Scenario, key: &str, c: ComputeConfig) {
    s.compute.insert(key.into(), c);
}

#[test]
fn a_vehicle_sees_and_stamps_the_time_of_its_own_clock() {
    let mut s = kinematic5();
    with_clock(
        &mut s,
        "ugv-1",
        ComputeConfig {
            clock_offset_s: 0.2,
            clock_drift_ppm: 500.0,
            ..ComputeConfig::default()
        },
    );
    s.faults.push(Fault::ClockStep {
        vehicle: "ugv-1".into(),
        at_s: 10.0,
        step_s: -1.0,
    });
    let clocks = Clocks::new(&s);
    let clock = clocks.of(OFF).expect("ugv-1's clock").clone();
    let (m, w) = run(&s);
    assert!(w.inputs.len() > 1000);
    for (t, local, _) in &w.inputs {
        assert_eq!(
            local.to_bits(),
            clock.local(*t).to_bits(),
            "the time of its input at {t}"
        );
        let want = t + 0.2 + 500e-6 * t - if *t >= 10.0 - 1e-9 { 1.0 } else { 0.0 };
        assert!((local - want).abs() < 1e-9, "at {t}: {local} (want {want})");
    }
    // the step: its time goes back by 1 s between two ticks
    let at = w
        .inputs
        .iter()
        .position(|(t, _, _)| *t >= 10.0 - 1e-9)
        .expect("a tick at 10 s");
    assert!(
        w.inputs[at].1 < w.inputs[at - 1].1 - 0.9,
        "{:?} {:?}",
        w.inputs[at - 1],
        w.inputs[at]
    );
    // its inbox's arrival times are by its clock: never the world's, while the listener's
    // (an ideal clock) are
    let arrivals: Vec<f64> = w.inputs.iter().flat_map(|(_, _, a)| a.iter().copied()).collect();
    assert!(arrivals.len() > 1000);
    for (t, local, inbox) in &w.inputs {
        for a in inbox {
            assert!(
                *a <= local + 1e-9,
                "arrived by its clock before its time now ({a} at {t})"
            );
        }
    }
    // the listener's clock is ideal: its arrival times are the world's, on the ticks' grid
    // of the radio's 0.1 s delay
    let dt = s.time.dt_s();
    for (t, inbox) in &w.listener_inbox {
        for a in inbox {
            assert!(
                a <= &(t + 1e-9) && ((a / dt) - (a / dt).round()).abs() < 1e-6,
                "{a} at {t}"
            );
        }
    }
    let world_times: BTreeSet<u64> = w.sent_at.iter().map(|t| t.to_bits()).collect();
    // its messages are stamped by its clock when it sent them
    let stamps: BTreeSet<u64> = w.sent_at.iter().map(|t| clock.local(*t).to_bits()).collect();
    assert!(w.stamps_heard.len() > 200, "{}", w.stamps_heard.len());
    for s in &w.stamps_heard {
        assert!(
            stamps.contains(&s.to_bits()),
            "stamp {s} is no reading of ugv-1's clock at a send"
        );
    }
    let worlds = w
        .stamps_heard
        .iter()
        .filter(|s| world_times.contains(&s.to_bits()))
        .count();
    assert!(worlds <= 1, "{worlds} stamps are the world's send times");
    assert!(
        m.events
            .iter()
            .any(|e| e.vehicle == "ugv-1" && e.event == "clock_step (-1 s)" && e.t_s == 10.0),
        "{:?}",
        m.events
    );
}

#[test]
fn the_uavs_clock_changes_the_run_reproducibly_and_an_ideal_clock_changes_nothing() {
    let base = kinematic5();
    let (m0, _) = run(&base);
    let mut ideal = base.clone();
    with_clock(&mut ideal, "uav", ComputeConfig::default());
    assert_eq!(
        run(&ideal).0.digest(),
        m0.digest(),
        "an ideal clock is the world's, bit for bit"
    );
    let mut ahead = base.clone();
    with_clock(
        &mut ahead,
        "uav",
        ComputeConfig {
            clock_offset_s: 0.5,
            ..ComputeConfig::default()
        },
    );
    let (m1, _) = run(&ahead);
    assert_ne!(m1.state_digest, m0.state_digest, "the UAV flies by its clock");
    assert_eq!(run(&ahead).0.digest(), m1.digest(), "bit for bit");
}
