//! A misbehaving vehicle process, for the tests of a world that must not believe it
//! (`tests/hostile.rs`). Started in a vehicle's place through `SWARM_VEHICLE_WRAPPER`
//! (`ugv-1:target/release/examples/rogue-vehicle`), so its command line is the real
//! vehicle's: `rogue-vehicle <swarm> vehicle ugv-1 --prefix P …`.
//!
//! It connects as that vehicle and registers its own port with a hello, as a real vehicle
//! does. Then, for every input, it answers for the UAV (a spoofed sender, rotors at 10⁴
//! rad/s), and for itself in turn: a NaN command; a stop with a flood of 10 000 radio
//! messages; a stop with a status whose position is NaN. Nothing of this may reach another
//! vehicle's body or inbox.

use iceoryx2::prelude::*;
use std::time::{Duration, Instant};
use swarm_model::radio::{Payload, Phase};
use swarm_model::{Vector2, VehicleId};
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef, EVENT_STOP, KIND_UAV, KIND_UGV};

const FLOOD: usize = 10_000;

fn arg(args: &[String], flag: &str) -> Option<String> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args
        .iter()
        .skip_while(|a| *a != "vehicle")
        .nth(1)
        .cloned()
        .expect("a vehicle name");
    let prefix = arg(&args, "--prefix")
        .or_else(|| std::env::var("SWARM_PREFIX").ok())
        .expect("--prefix or SWARM_PREFIX");
    let id = VehicleId::parse(&name).expect("a vehicle name");
    let cfg = swarm_ipc::config(&prefix).expect("config");
    let node = swarm_ipc::node(&cfg, &name).expect("node");
    let svc = |s: &str| ServiceName::new(s).expect("service name");
    let in_name = svc(&swarm_wire::input_service(id.index()));
    let out_name = svc(&swarm_wire::output_service(id.index()));
    let out_event = svc(swarm_wire::OUTPUT_SERVICE);
    let frame_name = svc(swarm_wire::FRAME_SERVICE);
    let t0 = Instant::now();
    let (input, in_event, out, out_event, frames) = loop {
        let attempt = (|| {
            let a = node
                .service_builder(&in_name)
                .publish_subscribe::<[WireRef]>()
                .user_header::<InHeader>()
                .open()
                .ok()?;
            let b = node.service_builder(&in_name).event().open().ok()?;
            let c = node
                .service_builder(&out_name)
                .publish_subscribe::<[WireRadio]>()
                .user_header::<OutHeader>()
                .open()
                .ok()?;
            let d = node.service_builder(&out_event).event().open().ok()?;
            let e = node
                .service_builder(&frame_name)
                .publish_subscribe::<[WireRadio]>()
                .user_header::<FrameHeader>()
                .open()
                .ok()?;
            Some((a, b, c, d, e))
        })();
        if let Some(x) = attempt {
            break x;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no world");
        std::thread::sleep(Duration::from_millis(20));
    };
    let sub = input.subscriber_builder().create().expect("subscriber");
    let listener = in_event.listener_builder().create().expect("listener");
    let _frames = frames.subscriber_builder().create().expect("frame subscriber");
    let publisher = out
        .publisher_builder()
        .initial_max_slice_len(FLOOD)
        .create()
        .expect("publisher");
    let notifier = out_event.notifier_builder().create().expect("notifier");
    let send = |h: OutHeader, msgs: &[WireRadio]| {
        let mut s = publisher.loan_slice_uninit(msgs.len()).expect("loan");
        *s.user_header_mut() = h;
        s.write_from_slice(msgs).send().expect("send");
        notifier.notify().expect("notify");
    };
    let me = id.index() as u32;
    let header = |tick: u64, vehicle: u32, kind: u32, command: [f64; 4], n: usize| OutHeader {
        tick,
        sent_mono_ns: 0,
        vehicle,
        kind,
        n_outbox: n as u32,
        flags: 0,
        command,
    };
    send(header(swarm_wire::TICK_HELLO, me, KIND_UGV, [0.0; 4], 0), &[]);
    let status = |x: f64| {
        swarm_wire::encode_payload(
            id.index(),
            0.0,
            0.0,
            &Payload::UgvStatus {
                pos: Vector2::new(x, 0.0),
                vel: Vector2::zeros(),
                phase: Phase::Approach,
            },
        )
    };
    let flood = vec![status(0.0); FLOOD];
    let mut last_input = Instant::now();
    loop {
        let mut stop = false;
        swarm_ipc::wait_at_most(&listener, Duration::from_millis(100), |a| {
            stop |= a.id.as_value() == EVENT_STOP
        })
        .expect("wait");
        while let Some(sample) = sub.receive().expect("receive") {
            last_input = Instant::now();
            let tick = sample.user_header().tick;
            // the UAV's place: rotors far beyond their limit
            send(header(tick, 0, KIND_UAV, [1.0e4; 4], 0), &[]);
            match tick % 3 {
                0 => send(header(tick, me, KIND_UGV, [f64::NAN, 0.0, 0.0, 0.0], 0), &[]),
                1 => send(header(tick, me, KIND_UGV, [0.0; 4], FLOOD), &flood),
                _ => send(header(tick, me, KIND_UGV, [0.0; 4], 1), &[status(f64::NAN)]),
            }
        }
        if stop || last_input.elapsed() > Duration::from_secs(10) {
            return;
        }
    }
}
