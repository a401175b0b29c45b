//! User radio messages (`Payload::User`, sized by `radio.user_payload_bytes`) from user
//! controllers in one process: carried with the link's delay, lost with its loss, counted
//! on its link, and refused when they break the scenario's size.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use swarm_controller::{
    BoxedController, BuildContext, Builtin, Command, Controller, ControllerFactory, VehicleInput, VehicleOutput,
};
use swarm_model::radio::{Delivery, Payload, USER_PAYLOAD_MAX};
use swarm_model::unicycle::UgvCommand;
use swarm_model::VehicleId;
use swarm_world::stepper::NullObserver;

/// Sends one user message per step (its tick in the first 8 bytes, `extra` at byte 20)
/// and logs what it receives.
struct Chatter {
    me: u16,
    extra: u8,
    log: Arc<Mutex<Vec<(u16, Delivery)>>>,
}

impl Controller for Chatter {
    fn step(&mut self, _dt_s: f64, input: &VehicleInput) -> VehicleOutput {
        let mut log = self.log.lock().unwrap();
        for d in &input.inbox {
            if matches!(d.payload, Payload::User { .. }) {
                log.push((self.me, *d));
            }
        }
        let mut bytes = [0u8; USER_PAYLOAD_MAX];
        bytes[..8].copy_from_slice(&input.tick.to_le_bytes());
        bytes[20] = self.extra;
        VehicleOutput {
            command: Command::Ugv(UgvCommand::STOP),
            outbox: vec![Payload::User { tag: 7, bytes }],
        }
    }
}

fn run(size: usize, loss: f64, extra: u8) -> (swarm_world::Metrics, Vec<(u16, Delivery)>) {
    let mut s = swarm_scenario::default_scenario();
    s.time.time_limit_s = 2.0;
    s.radio.user_payload_bytes = size;
    s.radio.ugv_to_ugv.delay_s = 0.1;
    s.radio.ugv_to_ugv.loss = loss;
    let log = Arc::new(Mutex::new(Vec::new()));
    let l = Arc::clone(&log);
    let factory = move |ctx: &BuildContext<'_>| -> Result<BoxedController, swarm_controller::BuildError> {
        match ctx.id {
            VehicleId::Uav => Builtin.build(ctx),
            id => Ok(Box::new(Chatter {
                me: id.index(),
                extra,
                log: Arc::clone(&l),
            })),
        }
    };
    let m = swarm_world::run_in_process_with(&s, Box::new(factory), &AtomicBool::new(false), &mut NullObserver)
        .expect("run");
    let got = log.lock().unwrap().clone();
    (m, got)
}

#[test]
fn user_messages_are_carried_with_the_links_delay_and_counted() {
    let (m, got) = run(32, 0.0, 9);
    let n_ugvs = 5;
    assert!(!got.is_empty());
    for (to, d) in &got {
        assert_ne!(*to, d.sender, "no vehicle hears itself");
        assert!((d.delivered_s - d.sent_s - 0.1).abs() < 1e-9, "{d:?}");
        let Payload::User { tag, bytes } = d.payload else {
            unreachable!()
        };
        assert_eq!(tag, 7);
        assert_eq!(bytes[20], 9);
        // the tick in the payload is the send time's
        let tick = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        assert!((tick as f64 * 0.02 - d.sent_s).abs() < 1e-9, "{d:?}");
    }
    // every UGV hears every other's message of every step but the last 0.1 s
    let per_pair = got.iter().filter(|(to, d)| *to == 1 && d.sender == 2).count();
    assert!((85..=96).contains(&per_pair), "{per_pair}");
    let link = &m.links["ugv_to_ugv"];
    assert!(link.sent >= 100 * n_ugvs as u64, "{link:?}");
    assert!(m.rejected.is_empty(), "{:?}", m.rejected);
}

#[test]
fn user_messages_are_lost_with_the_links_loss() {
    let (m, got) = run(32, 1.0, 0);
    assert!(got.is_empty());
    let link = &m.links["ugv_to_ugv"];
    assert!(link.sent > 0 && link.delivered == 0 && link.dropped > 0, "{link:?}");
}

#[test]
fn user_messages_beyond_the_scenarios_size_are_refused() {
    // byte 20 set, 16 bytes allowed: every message refused, counted and recorded
    let (m, got) = run(16, 0.0, 1);
    assert!(got.is_empty());
    assert!(m.rejected["user_message"] > 0, "{:?}", m.rejected);
    assert!(
        m.events
            .iter()
            .any(|e| e.event.contains("radio.user_payload_bytes (16)")),
        "{:?}",
        m.events
    );
    // none allowed at all
    let (m, got) = run(0, 0.0, 0);
    assert!(got.is_empty());
    assert!(
        m.events.iter().any(|e| e.event.contains("carries no user messages")),
        "{:?}",
        m.events
    );
    // byte 20 clear and 21 bytes allowed: carried
    let (_, got) = run(21, 0.0, 0);
    assert!(!got.is_empty());
}
