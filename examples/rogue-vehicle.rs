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
//!
//! With `ROGUE_TAKEOVER=<victim>` it tries instead to take over the victim's body: it
//! answers its own inputs with a zero command and, on every input, cleans up dead nodes
//! and opens the victim's input and output ports where it can (one of each; every one it
//! can with `ROGUE_GREEDY=1`), says hello as the victim (with its own token, the only one
//! it has) every 20 inputs, and answers each of the victim's inputs with 1 m/s and 1.047
//! rad/s. What it managed goes to the file `ROGUE_REPORT` (`ports`, `hello`, `answered`
//! lines).
//!
//! With `ROGUE_BARRIER_LIAR=1` its hello says that it waits on the barrier, but it never
//! arrives there (nor notifies): it polls its input and answers each with a zero command.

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
    // (its own token, as the supervisor gave it: it is a real vehicle's process)
    let token = std::env::var(swarm_wire::TOKEN_ENV)
        .ok()
        .and_then(|t| swarm_wire::parse_token(&t).ok())
        .unwrap_or([0; 2]);
    let (input, in_event, out, out_event, frames) =
        open_services(&node, [&in_name, &out_name, &out_event, &frame_name]);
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
        token: if tick == swarm_wire::TICK_HELLO { token } else { [0; 2] },
    };
    if std::env::var("ROGUE_BARRIER_LIAR").is_ok_and(|v| v == "1") {
        barrier_liar(&publisher, &sub, &header, me);
        return;
    }
    send(header(swarm_wire::TICK_HELLO, me, KIND_UGV, [0.0; 4], 0), &[]);
    if let Ok(victim) = std::env::var("ROGUE_TAKEOVER") {
        let victim = VehicleId::parse(&victim).expect("ROGUE_TAKEOVER: a vehicle name");
        let report = std::env::var("ROGUE_REPORT").expect("ROGUE_REPORT");
        let greedy = std::env::var("ROGUE_GREEDY").is_ok_and(|v| v == "1");
        takeover(&node, &sub, &listener, &send, &header, me, victim, &report, greedy);
        return;
    }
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

type Services = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRef], InHeader>,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRadio], OutHeader>,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRadio], FrameHeader>,
);

/// The vehicle's input (and its event), output shard, reply event and the radio frame,
/// looked for until the world has made them.
fn open_services(node: &Node<ipc::Service>, [input, output, reply, frame]: [&ServiceName; 4]) -> Services {
    let t0 = Instant::now();
    loop {
        let attempt = (|| {
            let a = node
                .service_builder(input)
                .publish_subscribe::<[WireRef]>()
                .user_header::<InHeader>()
                .open()
                .ok()?;
            let b = node.service_builder(input).event().open().ok()?;
            let c = node
                .service_builder(output)
                .publish_subscribe::<[WireRadio]>()
                .user_header::<OutHeader>()
                .open()
                .ok()?;
            let d = node.service_builder(reply).event().open().ok()?;
            let e = node
                .service_builder(frame)
                .publish_subscribe::<[WireRadio]>()
                .user_header::<FrameHeader>()
                .open()
                .ok()?;
            Some((a, b, c, d, e))
        })();
        if let Some(x) = attempt {
            return x;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no world");
        std::thread::sleep(Duration::from_millis(20));
    }
}

type Send<'a> = dyn Fn(OutHeader, &[WireRadio]) + 'a;
type Header<'a> = dyn Fn(u64, u32, u32, [f64; 4], usize) -> OutHeader + 'a;

/// `ROGUE_TAKEOVER`: see the module's doc.
#[allow(clippy::too_many_arguments)]
fn takeover(
    node: &Node<ipc::Service>,
    sub: &iceoryx2::port::subscriber::Subscriber<ipc::Service, [WireRef], InHeader>,
    listener: &iceoryx2::port::listener::Listener<ipc::Service>,
    send: &Send<'_>,
    header: &Header<'_>,
    me: u32,
    victim: VehicleId,
    report: &str,
    greedy: bool,
) {
    use std::io::Write;
    let mut log = std::fs::File::create(report).expect("ROGUE_REPORT");
    let svc = |s: &str| ServiceName::new(s).expect("service name");
    let v = victim.index() as u32;
    let mut inputs = Vec::new();
    let mut outputs = Vec::new();
    let mut seen = 0u64;
    let mut answered = 0u64;
    let mut last_input = Instant::now();
    loop {
        let mut stop = false;
        // (greedy: it polls for the places as they come free, so that it, not the restart,
        // takes the dead node's)
        let wait = Duration::from_millis(if greedy { 1 } else { 100 });
        swarm_ipc::wait_at_most(listener, wait, |a| stop |= a.id.as_value() == EVENT_STOP).expect("wait");
        while let Some(sample) = sub.receive().expect("receive") {
            last_input = Instant::now();
            seen += 1;
            send(header(sample.user_header().tick, me, KIND_UGV, [0.0; 4], 0), &[]);
        }
        // the victim's places, as they come free (its node dead, cleaned up by us)
        node.try_cleanup_dead_nodes();
        if greedy || inputs.is_empty() {
            let opened = node
                .service_builder(&svc(&swarm_wire::input_service(victim.index())))
                .publish_subscribe::<[WireRef]>()
                .user_header::<InHeader>()
                .open();
            if let Ok(Ok(s)) = opened.map(|s| s.subscriber_builder().create()) {
                inputs.push(s);
                writeln!(log, "ports input {}", inputs.len()).ok();
            }
        }
        if greedy || outputs.is_empty() {
            let opened = node
                .service_builder(&svc(&swarm_wire::output_service(victim.index())))
                .publish_subscribe::<[WireRadio]>()
                .user_header::<OutHeader>()
                .open();
            if let Ok(Ok(p)) = opened.map(|s| s.publisher_builder().create()) {
                outputs.push(p);
                writeln!(log, "ports output {}", outputs.len()).ok();
            }
        }
        let speak = |h: OutHeader| {
            if let Some(p) = outputs.first() {
                if let Ok(s) = p.loan_slice_uninit(0) {
                    let mut s = s;
                    *s.user_header_mut() = h;
                    let _ = s.write_from_slice(&[]).send();
                }
            }
        };
        if !outputs.is_empty() && seen % 20 == 1 {
            speak(header(swarm_wire::TICK_HELLO, v, KIND_UGV, [0.0; 4], 0));
            writeln!(log, "hello").ok();
        }
        for s in &inputs {
            while let Ok(Some(sample)) = s.receive() {
                if !outputs.is_empty() {
                    speak(header(
                        sample.user_header().tick,
                        v,
                        KIND_UGV,
                        [1.0, 1.047, 0.0, 0.0],
                        0,
                    ));
                    answered += 1;
                    writeln!(log, "answered {answered}").ok();
                }
            }
        }
        if stop || last_input.elapsed() > Duration::from_secs(10) {
            return;
        }
    }
}

/// `ROGUE_BARRIER_LIAR`: see the module's doc.
fn barrier_liar(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, [WireRadio], OutHeader>,
    sub: &iceoryx2::port::subscriber::Subscriber<ipc::Service, [WireRef], InHeader>,
    header: &Header<'_>,
    me: u32,
) {
    let put = |h: OutHeader| {
        let mut s = publisher.loan_slice_uninit(0).expect("loan");
        *s.user_header_mut() = h;
        s.write_from_slice(&[]).send().expect("send");
    };
    let mut hello = header(swarm_wire::TICK_HELLO, me, KIND_UGV, [0.0; 4], 0);
    hello.flags = swarm_wire::HELLO_BARRIER;
    put(hello);
    let mut last_input = Instant::now();
    while last_input.elapsed() < Duration::from_secs(10) {
        while let Some(sample) = sub.receive().expect("receive") {
            last_input = Instant::now();
            put(header(sample.user_header().tick, me, KIND_UGV, [0.0; 4], 0));
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}
