//! Latency of swarm's world → vehicle → world path, against a real `swarm vehicle`
//! process (trivial controller: `SWARM_TRIVIAL_CONTROLLER=1`, so its answer costs no
//! agent time) running the real vehicle loop. The world side here creates the very
//! services `swarm_ipc_world::WorldPorts` creates (same names, wire types and
//! limits) and publishes the same way (loan a slice, write the `InHeader` with
//! `sent_mono_ns`, the inbox, send, notify), but also reads the reply's
//! `OutHeader::sent_mono_ns`, which `WorldPorts` keeps to itself. Each tick carries a
//! 4-message inbox (what a UGV of kinematic-5 receives on a status tick): a radio frame
//! of 4 messages (24 + 256 bytes) and the input with 4 references into it (128 + 64).

use crate::common::{ix, sibling_exe, since, spawn_on, Hist, Pcts, Procs};
use anyhow::{anyhow, Result};
use iceoryx2::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};
use swarm_controller::OwnState;
use swarm_ipc::clock::mono_ns;
use swarm_model::quadrotor::QuadState;
use swarm_model::radio::{Delivery, Payload, Phase};
use swarm_model::Vector2;
use swarm_wire::{FrameHeader, InHeader, WireRadio, WireRef, EVENT_DATA, EVENT_STOP};

#[derive(Debug, Clone, Serialize)]
pub struct SwarmLatency {
    pub mode: String,
    pub samples: u64,
    /// World's send stamp → world has the reply (world → vehicle → world).
    pub round_trip: Pcts,
    /// World's send stamp → the vehicle's reply stamp (includes, in realtime, the wait
    /// for the vehicle's own control timer).
    pub to_vehicle: Pcts,
    /// The vehicle's reply stamp → world has it.
    pub to_world: Pcts,
    pub input_bytes: usize,
    /// Realtime: how late the world published each tick against its wall-clock due time
    /// (the world waits with the listener's timed wait, a socket timeout in jiffies).
    pub publish_late: Option<Pcts>,
    /// The histograms behind `round_trip`, `to_vehicle`, `to_world` (for [`merge`]).
    #[serde(skip)]
    pub raw: Vec<Hist>,
}

/// Several runs of the same mode as one (histograms added).
pub fn merge(runs: Vec<SwarmLatency>) -> SwarmLatency {
    let mut it = runs.into_iter();
    let Some(mut m) = it.next() else {
        return SwarmLatency {
            mode: String::new(),
            samples: 0,
            round_trip: Pcts::default(),
            to_vehicle: Pcts::default(),
            to_world: Pcts::default(),
            input_bytes: 0,
            publish_late: None,
            raw: Vec::new(),
        };
    };
    for r in it {
        m.samples += r.samples;
        for (a, b) in m.raw.iter_mut().zip(&r.raw) {
            a.add(b);
        }
    }
    if let [r, v, w] = &m.raw[..] {
        (m.round_trip, m.to_vehicle, m.to_world) = (r.pcts(), v.pcts(), w.pcts());
    }
    m
}

const INBOX: usize = 4;

/// `realtime`: the vehicle runs its own control timer at the scenario's rate and the
/// world publishes on the wall clock at the same rate; `samples` replies are recorded.
/// `child_cpu`: where the vehicle process runs (the caller pins itself).
/// `spin_us` > 0 (lockstep only): both sides poll that long for the next sample before
/// blocking on the event, as swarm's processes do when each has a core of its own.
pub fn run(
    scenario_file: &Path,
    realtime: bool,
    spin_us: u64,
    samples: u64,
    warmup: u64,
    child_cpu: Option<usize>,
) -> Result<SwarmLatency> {
    let s = swarm_scenario::load(scenario_file)?;
    let n_vehicles = s.ugvs.len() + 1;
    let mut procs = Procs::new();
    let cfg = swarm_ipc::config(&procs.prefix)?;
    let node = swarm_ipc::node(&cfg, "world")?;
    let capacity = swarm_ipc::radio_capacity(n_vehicles);
    // The very services the world creates (same names, wire types and limits).
    let (service, publisher, notifier) = swarm_ipc_world::create_input(&node, 0, capacity)?;
    let output = swarm_ipc_world::create_output(&node, n_vehicles)?;
    // (the UAV, vehicle 0, publishes on shard 0)
    let (_, out_service, sub) = &output.shards[0];
    let listener = &output.listener;
    let (frame_service, frame_pub) = swarm_ipc_world::create_frame(&node, n_vehicles)?;

    let args = vehicle_args(&procs.prefix, scenario_file, realtime, spin_us);
    start_vehicle(&mut procs, &args, child_cpu, &service, out_service, &frame_service)?;

    // A UAV state and a 4-message inbox, encoded the way the world encodes them.
    let messages: Vec<WireRadio> = (0..INBOX as u16)
        .map(|k| {
            swarm_wire::encode_delivery(&Delivery {
                sender: k + 1,
                sent_s: 0.1,
                delivered_s: 0.2,
                payload: Payload::UgvStatus {
                    pos: Vector2::new(1.0, 2.0),
                    vel: Vector2::new(0.1, 0.2),
                    phase: Phase::Waiting,
                },
            })
        })
        .collect();
    let inbox: Vec<WireRef> = (0..INBOX as u32)
        .map(|k| WireRef {
            frame_index: k,
            _pad: 0,
            delivered_s: 0.2,
        })
        .collect();
    let publish = |tick: u64| -> Result<u64> {
        let mut frame = frame_pub.loan_slice_uninit(messages.len()).map_err(ix("loan frame"))?;
        let sent = mono_ns();
        *frame.user_header_mut() = FrameHeader {
            tick,
            sent_mono_ns: sent,
            n_messages: messages.len() as u32,
            _pad: 0,
        };
        frame.write_from_slice(&messages).send().map_err(ix("send frame"))?;
        let own = OwnState::Uav(QuadState::default());
        let mut header = swarm_wire::encode_input_header(tick, tick as f64 * s.time.dt_s(), &own, inbox.len(), 0);
        let mut sample = publisher.loan_slice_uninit(inbox.len()).map_err(ix("loan input"))?;
        header.sent_mono_ns = sent;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(&inbox);
        sample.send().map_err(ix("send input"))?;
        notifier
            .notify_with_custom_event_id(EventId::new(EVENT_DATA))
            .map_err(ix("notify input"))?;
        Ok(sent)
    };

    let mut h = Hists {
        rt: Hist::new()?,
        to_v: Hist::new()?,
        to_w: Hist::new()?,
    };
    let replies = Replies { sub, listener };
    let late = if realtime {
        Some(realtime_loop(
            &publish,
            &replies,
            s.time.dt_s(),
            warmup,
            samples,
            &mut h,
        )?)
    } else {
        lockstep_loop(&publish, &replies, &mut procs, warmup, samples, spin_us, &mut h)?;
        None
    };
    let Hists { rt, to_v, to_w } = h;
    let _ = notifier.notify_with_custom_event_id(EventId::new(EVENT_STOP));
    procs.finish(Duration::from_secs(5));
    Ok(SwarmLatency {
        mode: match (realtime, spin_us) {
            (true, _) => "realtime".into(),
            (false, 0) => "lockstep".into(),
            (false, us) => format!("lockstep, polling {us} µs first"),
        },
        samples: rt.len(),
        round_trip: rt.pcts(),
        to_vehicle: to_v.pcts(),
        to_world: to_w.pcts(),
        input_bytes: std::mem::size_of::<FrameHeader>()
            + INBOX * std::mem::size_of::<WireRadio>()
            + std::mem::size_of::<InHeader>()
            + INBOX * std::mem::size_of::<WireRef>(),
        publish_late: late,
        raw: vec![rt, to_v, to_w],
    })
}

/// The three figures of every reply recorded.
struct Hists {
    rt: Hist,
    to_v: Hist,
    to_w: Hist,
}

/// Where the vehicle's replies come in.
struct Replies<'a> {
    sub: &'a swarm_ipc_world::OutSub,
    listener: &'a iceoryx2::port::listener::Listener<ipc::Service>,
}

/// Lockstep: publishes tick after tick, each once the reply to the one before is in.
fn lockstep_loop(
    publish: &dyn Fn(u64) -> Result<u64>,
    r: &Replies,
    procs: &mut Procs,
    warmup: u64,
    samples: u64,
    spin_us: u64,
    h: &mut Hists,
) -> Result<()> {
    let total = warmup + samples;
    for tick in 0..total {
        let sent = publish(tick)?;
        let deadline = Instant::now() + Duration::from_secs(10);
        'wait: loop {
            while let Some(reply) = r.sub.receive().map_err(ix("receive reply"))? {
                let now = mono_ns();
                let hd = *reply.user_header();
                if hd.tick == tick {
                    if tick >= warmup {
                        h.rt.record_ns(since(now, sent));
                        h.to_v.record_ns(since(hd.sent_mono_ns, sent));
                        h.to_w.record_ns(since(now, hd.sent_mono_ns));
                    }
                    break 'wait;
                }
            }
            let now = Instant::now();
            if now >= deadline {
                procs.check_alive()?;
                return Err(anyhow!("no reply to tick {tick}"));
            }
            if spin_us > 0
                && swarm_ipc::spin_until(Duration::from_micros(spin_us), || r.sub.has_samples().unwrap_or(true))
            {
                // take the notification without blocking
                swarm_ipc::wait_at_most(r.listener, Duration::ZERO, |_| {})?;
                continue;
            }
            swarm_ipc::wait_at_most(r.listener, (deadline - now).min(Duration::from_millis(100)), |_| {})?;
        }
    }
    Ok(())
}

/// Realtime: publishes on the wall clock every `dt_s` and takes the replies as they come
/// until `samples` are in; how late each publication was.
fn realtime_loop(
    publish: &dyn Fn(u64) -> Result<u64>,
    r: &Replies,
    dt_s: f64,
    warmup: u64,
    samples: u64,
    h: &mut Hists,
) -> Result<Pcts> {
    let total = warmup + samples;
    let period = Duration::from_secs_f64(dt_s);
    let mut sent_at: Vec<u64> = Vec::new();
    let mut late_h = Hist::new()?;
    let start = Instant::now();
    let mut tick = 0u64;
    let deadline = start + period * (2 * total as u32 + 100) + Duration::from_secs(5);
    while h.rt.len() < samples {
        if Instant::now() >= deadline {
            return Err(anyhow!("realtime: only {} replies", h.rt.len()));
        }
        if tick >= warmup {
            late_h.record(Instant::now().saturating_duration_since(start + period * tick as u32));
        }
        sent_at.push(publish(tick)?);
        let due = start + period * (tick as u32 + 1);
        tick += 1;
        loop {
            while let Some(reply) = r.sub.receive().map_err(ix("receive reply"))? {
                let now = mono_ns();
                let hd = *reply.user_header();
                if hd.tick < warmup {
                    continue;
                }
                if let Some(&sent) = sent_at.get(hd.tick as usize) {
                    h.rt.record_ns(since(now, sent));
                    h.to_v.record_ns(since(hd.sent_mono_ns, sent));
                    h.to_w.record_ns(since(now, hd.sent_mono_ns));
                }
            }
            let now = Instant::now();
            if now >= due {
                break;
            }
            swarm_ipc::wait_at_most(r.listener, (due - now).min(Duration::from_millis(100)), |_| {})?;
        }
    }
    Ok(late_h.pcts())
}

/// The vehicle process's command line: uav-0 of `scenario_file` on this prefix.
fn vehicle_args(prefix: &str, scenario_file: &Path, realtime: bool, spin_us: u64) -> Vec<String> {
    vec![
        "vehicle".to_string(),
        "uav-0".into(),
        "--prefix".into(),
        prefix.to_string(),
        "--scenario".into(),
        scenario_file.display().to_string(),
        "--mode".into(),
        if realtime { "realtime" } else { "lockstep" }.into(),
        "--world-pid".into(),
        std::process::id().to_string(),
        "--connect-timeout-s".into(),
        "30".into(),
        "--spin-us".into(),
        spin_us.to_string(),
    ]
}

/// Starts the vehicle process (trivial controller) and waits until it has connected to
/// its input, its output shard and the frames.
fn start_vehicle(
    procs: &mut Procs,
    args: &[String],
    child_cpu: Option<usize>,
    service: &swarm_ipc_world::InFactory,
    out_service: &swarm_ipc_world::OutFactory,
    frame_service: &swarm_ipc_world::FrameFactory,
) -> Result<()> {
    procs.kids.push(spawn_on(
        &sibling_exe("swarm")?,
        args,
        &[("SWARM_TRIVIAL_CONTROLLER", "1")],
        child_cpu,
    )?);
    let t0 = Instant::now();
    while service.dynamic_config().number_of_subscribers() < 1
        || out_service.dynamic_config().number_of_publishers() < 1
        || frame_service.dynamic_config().number_of_subscribers() < 1
    {
        procs.check_alive()?;
        if t0.elapsed() > Duration::from_secs(30) {
            return Err(anyhow!("swarm vehicle did not connect"));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}
