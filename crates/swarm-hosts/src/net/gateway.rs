//! The world's end of the bridge: stands in for a remote host's vehicles on the world's
//! iceoryx2 services (see [`crate::net`]).

use super::{z, NetError, Session};
use crate::codec;
use iceoryx2::prelude::*;
use std::collections::btree_map::Entry;
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_ipc::{clock, iox, service_name, IpcError};
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef, EVENT_STOP, HELLO_BARRIER};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// What a gateway serves: host `host`'s vehicles (dense indices) of run `run`, whose
/// services are under the iceoryx2 prefix `prefix`.
#[derive(Debug, Clone)]
pub struct GatewaySpec {
    pub run: String,
    pub host: String,
    pub prefix: String,
    pub vehicles: Vec<u16>,
    /// Their identity tokens (the same order), which their hellos carry to the world.
    pub tokens: Vec<swarm_wire::Token>,
    pub n_vehicles: usize,
}

/// What crossed a gateway.
#[derive(Debug, Default)]
pub struct GatewayStats {
    /// Zenoh messages sent down.
    pub batches_down: AtomicU64,
    /// Replies published on the world's services.
    pub replies: AtomicU64,
    /// Replies refused: for a vehicle of another host, or undecodable bytes.
    pub refused: AtomicU64,
}

/// A running gateway (two threads); stopped when dropped.
pub struct Gateway {
    host: String,
    _threads: super::Threads,
    pub stats: Arc<GatewayStats>,
    timing: Arc<Timing>,
}

/// When each of the last inputs of each vehicle was sent (the world's stamp), and the
/// input → reply ages measured.
struct Timing {
    sent: Mutex<Vec<VecDeque<(u64, u64)>>>,
    ages_us: Mutex<hdrhistogram::Histogram<u64>>,
}

/// Inputs remembered per vehicle (a reply answers one of the last few).
const REMEMBERED: usize = 64;

const POLL: Duration = Duration::from_millis(50);

impl Gateway {
    /// Opens the world's services for `spec`'s vehicles and starts relaying; returns once
    /// every port is in place (the world counts them when it waits for its vehicles).
    pub fn start(session: &Session, spec: GatewaySpec) -> Result<Self, NetError> {
        let stats = Arc::new(GatewayStats::default());
        let timing = Arc::new(Timing {
            sent: Mutex::new(vec![VecDeque::with_capacity(REMEMBERED); spec.vehicles.len()]),
            ages_us: Mutex::new(super::micros()?),
        });
        let mut loops: Vec<(String, super::Loop)> = Vec::new();
        for up in [false, true] {
            let (s, spec, stats, timing) = (session.clone(), spec.clone(), stats.clone(), timing.clone());
            let name = format!("gw-{}-{}", spec.host, if up { "up" } else { "down" });
            loops.push((
                name,
                Box::new(move |stop: &AtomicBool, ready: &super::Ready| {
                    if up {
                        up_loop(&s, &spec, stop, &stats, &timing, ready)
                    } else {
                        down_loop(&s, &spec, stop, &stats, &timing, ready)
                    }
                }),
            ));
        }
        let threads = super::Threads::start(&format!("swarm: gateway to host {}", spec.host), loops)?;
        Ok(Gateway {
            host: spec.host.clone(),
            _threads: threads,
            stats,
            timing,
        })
    }
}

impl Gateway {
    /// What crossed the link so far.
    pub fn figures(&self) -> crate::HostFigures {
        let p = self
            .timing
            .ages_us
            .lock()
            .map(|h| super::percentiles(&h))
            .unwrap_or_default();
        crate::HostFigures {
            host: self.host.clone(),
            batches_down: self.stats.batches_down.load(Ordering::Relaxed),
            replies: self.stats.replies.load(Ordering::Relaxed),
            refused: self.stats.refused.load(Ordering::Relaxed),
            input_to_reply_us: p,
            one_way_same_clock_us: None,
        }
    }
}

type Sub<T, H> = iceoryx2::port::subscriber::Subscriber<ipc::Service, [T], H>;

fn open<T, H>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [T], H>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .open()
        .map_err(iox("open a service of the world"))
}

fn down_loop(
    session: &Session,
    spec: &GatewaySpec,
    stop: &AtomicBool,
    stats: &GatewayStats,
    timing: &Timing,
    ready: &super::Ready,
) -> Result<(), NetError> {
    let cfg = swarm_ipc::config(&spec.prefix)?;
    let node = swarm_ipc::node(&cfg, &format!("gateway-{}", spec.host))?;
    let frames = open::<WireRadio, FrameHeader>(&node, swarm_wire::FRAME_SERVICE)?;
    // one frame subscriber per vehicle, as each vehicle holds one (the world counts them);
    // the first one's frames are sent, the others' dropped
    let mut frame_subs: Vec<Sub<WireRadio, FrameHeader>> = Vec::new();
    let mut in_subs: Vec<Sub<WireRef, InHeader>> = Vec::new();
    let mut listeners = Vec::new();
    for &v in &spec.vehicles {
        frame_subs.push(frames.subscriber_builder().create().map_err(iox("frame subscriber"))?);
        let name = swarm_wire::input_service(v);
        let svc = open::<WireRef, InHeader>(&node, &name)?;
        in_subs.push(svc.subscriber_builder().create().map_err(iox("input subscriber"))?);
        let ev = node
            .service_builder(&service_name(&name)?)
            .event()
            .open()
            .map_err(iox("open an input event"))?;
        listeners.push(ev.listener_builder().create().map_err(iox("input listener"))?);
    }
    let publisher = session
        .declare_publisher(crate::proto::down_key(&spec.run, &spec.host))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(z)?;
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("waitset"))?;
    let _guards = listeners
        .iter()
        .map(|l| ws.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(iox("attach a listener"))?;
    let _ = ready.send(Ok(()));
    let mut batch = Vec::with_capacity(64 * 1024);
    while !stop.load(Ordering::Relaxed) {
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, POLL)
            .map_err(iox("wait for the world"))?;
        batch.clear();
        // the frames first: an input refers to the frame of its tick
        while let Some(s) = frame_subs[0].receive().map_err(iox("receive a frame"))? {
            codec::encode_frame(&mut batch, s.user_header(), s.payload());
        }
        for sub in &frame_subs[1..] {
            while sub.receive().map_err(iox("receive a frame"))?.is_some() {}
        }
        for (k, &v) in spec.vehicles.iter().enumerate() {
            let mut stop_v = false;
            swarm_ipc::wait_at_most(&listeners[k], Duration::ZERO, |a| {
                stop_v |= a.id.as_value() == EVENT_STOP
            })?;
            while let Some(s) = in_subs[k].receive().map_err(iox("receive an input"))? {
                let h = s.user_header();
                codec::encode_input(&mut batch, v, h, s.payload());
                if let Ok(mut sent) = timing.sent.lock() {
                    let q = &mut sent[k];
                    if q.len() == REMEMBERED {
                        q.pop_front();
                    }
                    q.push_back((h.tick, h.sent_mono_ns));
                }
            }
            if stop_v {
                codec::encode_down(&mut batch, &codec::Down::Stop(v));
            }
        }
        if !batch.is_empty() {
            publisher.put(batch.clone()).wait().map_err(z)?;
            stats.batches_down.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(())
}

fn up_loop(
    session: &Session,
    spec: &GatewaySpec,
    stop: &AtomicBool,
    stats: &GatewayStats,
    timing: &Timing,
    ready: &super::Ready,
) -> Result<(), NetError> {
    let cfg = swarm_ipc::config(&spec.prefix)?;
    let node = swarm_ipc::node(&cfg, &format!("gateway-{}-up", spec.host))?;
    let ev = node
        .service_builder(&service_name(swarm_wire::OUTPUT_SERVICE)?)
        .event()
        .open()
        .map_err(iox("open the output event"))?;
    let capacity = swarm_ipc::radio_capacity(spec.n_vehicles);
    let mut ports = Vec::new();
    let mut shards = BTreeMap::new();
    for &v in &spec.vehicles {
        // each vehicle's port on its own output shard, as its process would hold it
        let shard = match shards.entry(swarm_wire::output_shard(v)) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(open::<WireRadio, OutHeader>(&node, &swarm_wire::output_service(v))?),
        };
        let p = shard
            .publisher_builder()
            .initial_max_slice_len(capacity)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .create()
            .map_err(iox("output publisher"))?;
        let n = ev.notifier_builder().create().map_err(iox("output notifier"))?;
        ports.push((p, n));
    }
    let sub = session
        .declare_subscriber(crate::proto::up_key(&spec.run, &spec.host))
        .wait()
        .map_err(z)?;
    let _ = ready.send(Ok(()));
    let mut said = false;
    while !stop.load(Ordering::Relaxed) {
        let Some(sample) = sub.recv_timeout(POLL).map_err(z)? else {
            continue;
        };
        let replies = match codec::decode_up(&sample.payload().to_bytes()) {
            Ok(r) => r,
            Err(e) => {
                stats.refused.fetch_add(1, Ordering::Relaxed);
                if !std::mem::replace(&mut said, true) {
                    eprintln!(
                        "swarm: host {} sent bytes that are no replies ({e}): dropped",
                        spec.host
                    );
                }
                continue;
            }
        };
        for codec::Up(mut h, outbox) in replies {
            // a host speaks for its own vehicles only
            let Some(k) = spec.vehicles.iter().position(|&v| u32::from(v) == h.vehicle) else {
                stats.refused.fetch_add(1, Ordering::Relaxed);
                if !std::mem::replace(&mut said, true) {
                    eprintln!(
                        "swarm: host {} sent a reply as vehicle index {}, which it does not run: dropped",
                        spec.host, h.vehicle
                    );
                }
                continue;
            };
            // (a remote vehicle cannot wait on this host's futex barrier; its clock is not ours)
            h.flags &= !HELLO_BARRIER;
            h.sent_mono_ns = clock::mono_ns();
            // (the host's link is its vehicles' identity: the gateway vouches for them)
            h.token = if h.tick == swarm_wire::TICK_HELLO {
                spec.tokens[k]
            } else {
                [0; 2]
            };
            if h.tick != swarm_wire::TICK_HELLO {
                let sent = timing
                    .sent
                    .lock()
                    .ok()
                    .and_then(|q| q[k].iter().rev().find(|(t, _)| *t == h.tick).map(|&(_, ns)| ns));
                if let (Some(ns), Ok(mut ages)) = (sent, timing.ages_us.lock()) {
                    let _ = ages.record((h.sent_mono_ns.saturating_sub(ns) / 1000).max(1));
                }
            }
            let (p, n) = &ports[k];
            let sample = match p.loan_slice_uninit(outbox.len()) {
                Ok(s) => s,
                Err(e) => {
                    stats.refused.fetch_add(1, Ordering::Relaxed);
                    eprintln!("swarm: host {}: a reply of {} messages: {e:?}", spec.host, outbox.len());
                    continue;
                }
            };
            let mut sample = sample;
            *sample.user_header_mut() = h;
            let sample = sample.write_from_fn(|i| outbox[i]);
            sample.send().map_err(iox("send a reply"))?;
            n.notify().map_err(iox("notify a reply"))?;
            stats.replies.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(())
}
