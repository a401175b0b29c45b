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

    let args = vec![
        "vehicle".to_string(),
        "uav-0".into(),
        "--prefix".into(),
        procs.prefix.clone(),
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
    ];
    procs.kids.push(spawn_on(
        &sibling_exe("swarm")?,
        &args,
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

    let mut rt = Hist::new()?;
    let mut to_v = Hist::new()?;
    let mut to_w = Hist::new()?;
    let total = warmup + samples;
    let mut late = None;
    if !realtime {
        for tick in 0..total {
            let sent = publish(tick)?;
            let deadline = Instant::now() + Duration::from_secs(10);
            'wait: loop {
                while let Some(r) = sub.receive().map_err(ix("receive reply"))? {
                    let now = mono_ns();
                    let h = *r.user_header();
                    if h.tick == tick {
                        if tick >= warmup {
                            rt.record_ns(since(now, sent));
                            to_v.record_ns(since(h.sent_mono_ns, sent));
                            to_w.record_ns(since(now, h.sent_mono_ns));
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
                    && swarm_ipc::spin_until(Duration::from_micros(spin_us), || sub.has_samples().unwrap_or(true))
                {
                    // take the notification without blocking
                    swarm_ipc::wait_at_most(listener, Duration::ZERO, |_| {})?;
                    continue;
                }
                swarm_ipc::wait_at_most(listener, (deadline - now).min(Duration::from_millis(100)), |_| {})?;
            }
        }
    } else {
        let period = Duration::from_secs_f64(s.time.dt_s());
        let mut sent_at: Vec<u64> = Vec::new();
        let mut late_h = Hist::new()?;
        let start = Instant::now();
        let mut tick = 0u64;
        let deadline = start + period * (2 * total as u32 + 100) + Duration::from_secs(5);
        while rt.len() < samples {
            if Instant::now() >= deadline {
                return Err(anyhow!("realtime: only {} replies", rt.len()));
            }
            if tick >= warmup {
                late_h.record(Instant::now().saturating_duration_since(start + period * tick as u32));
            }
            sent_at.push(publish(tick)?);
            let due = start + period * (tick as u32 + 1);
            tick += 1;
            loop {
                while let Some(r) = sub.receive().map_err(ix("receive reply"))? {
                    let now = mono_ns();
                    let h = *r.user_header();
                    if h.tick < warmup {
                        continue;
                    }
                    if let Some(&sent) = sent_at.get(h.tick as usize) {
                        rt.record_ns(since(now, sent));
                        to_v.record_ns(since(h.sent_mono_ns, sent));
                        to_w.record_ns(since(now, h.sent_mono_ns));
                    }
                }
                let now = Instant::now();
                if now >= due {
                    break;
                }
                swarm_ipc::wait_at_most(listener, (due - now).min(Duration::from_millis(100)), |_| {})?;
            }
        }
        late = Some(late_h.pcts());
    }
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
