//! The vehicles' end of the bridge, in `swarm agent`: stands in for the world on this
//! host's iceoryx2 services (see [`crate::net`]).

use super::{z, NetError, Session};
use crate::codec::{self, Down};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_ipc::{clock, iox};
use swarm_wire::{EVENT_DATA, EVENT_STOP, TICK_HELLO};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// What a relay serves on this host.
#[derive(Debug, Clone)]
pub struct RelaySpec {
    pub run: String,
    pub host: String,
    /// This host's iceoryx2 prefix for the run (its own, not the world's).
    pub prefix: String,
    pub vehicles: Vec<u16>,
    pub n_vehicles: usize,
}

/// What a relay measured.
#[derive(Debug, Default)]
pub struct RelayStats {
    /// Each input's age when it arrived here (µs): this host's monotonic clock minus the
    /// world's stamp. Meaningful only where both read one clock (network namespaces of one
    /// machine, as in the tests and benchmarks); ages out of [0, 60 s] are not counted.
    pub input_age_us: Mutex<Option<hdrhistogram::Histogram<u64>>>,
}

impl RelayStats {
    /// The one-way input ages, if any were counted.
    pub fn input_age(&self) -> Option<crate::Percentiles> {
        let h = self.input_age_us.lock().ok()?;
        h.as_ref().filter(|h| !h.is_empty()).map(super::percentiles)
    }
}

/// A running relay (two threads); stopped when dropped.
pub struct Relay {
    _threads: super::Threads,
    /// Set when the agent (re)starts a vehicle's process: its next hello registers the
    /// new process's port.
    expect_hello: Arc<Mutex<Vec<bool>>>,
    vehicles: Vec<u16>,
    pub stats: Arc<RelayStats>,
}

const POLL: Duration = Duration::from_millis(50);

impl Relay {
    /// Creates the run's services on this host and starts relaying; returns once they
    /// exist (the vehicles can be started).
    pub fn start(session: &Session, spec: RelaySpec) -> Result<Self, NetError> {
        let stats = Arc::new(RelayStats::default());
        if let Ok(mut h) = stats.input_age_us.lock() {
            *h = super::micros().ok();
        }
        let expect_hello = Arc::new(Mutex::new(vec![true; spec.vehicles.len()]));
        let mut loops: Vec<(String, super::Loop)> = Vec::new();
        for up in [false, true] {
            let (s, sp, stats, eh) = (session.clone(), spec.clone(), stats.clone(), expect_hello.clone());
            loops.push((
                format!("relay-{}", if up { "up" } else { "down" }),
                Box::new(move |stop: &AtomicBool, ready: &super::Ready| {
                    if up {
                        up_loop(&s, &sp, stop, &eh, ready)
                    } else {
                        down_loop(&s, &sp, stop, &stats, ready)
                    }
                }),
            ));
        }
        let threads = super::Threads::start(&format!("swarm agent: relay of run {}", spec.run), loops)?;
        Ok(Relay {
            _threads: threads,
            expect_hello,
            vehicles: spec.vehicles.clone(),
            stats,
        })
    }

    /// The agent (re)started vehicle `v`'s process: its hello is expected.
    pub fn expect_hello(&self, v: u16) {
        if let Some(k) = self.vehicles.iter().position(|&x| x == v) {
            if let Ok(mut e) = self.expect_hello.lock() {
                e[k] = true;
            }
        }
    }
}

/// Says the first refused sample (a vehicle not placed here, a second process claiming a
/// vehicle, a message that would not fit, undecodable bytes); drops every one.
fn refuse(said: &mut bool, what: std::fmt::Arguments<'_>) {
    if !std::mem::replace(said, true) {
        eprintln!("swarm agent: {what} (refused; further refusals are not said)");
    }
}

fn down_loop(
    session: &Session,
    spec: &RelaySpec,
    stop: &AtomicBool,
    stats: &RelayStats,
    ready: &super::Ready,
) -> Result<(), NetError> {
    let cfg = swarm_ipc::config(&spec.prefix)?;
    let node = swarm_ipc::node(&cfg, "relay")?;
    swarm_ipc::cleanup::restrict_modes(&spec.prefix);
    let n_here = spec.vehicles.len();
    let capacity = swarm_ipc::radio_capacity(spec.n_vehicles);
    let (_frames, frame_pub) = swarm_ipc_world::create_frame(&node, n_here)?;
    let mut inputs = Vec::new();
    for &v in &spec.vehicles {
        inputs.push(swarm_ipc_world::create_input(&node, v, capacity)?);
    }
    let sub = session
        .declare_subscriber(crate::proto::down_key(&spec.run, &spec.host))
        .wait()
        .map_err(z)?;
    let _ = ready.send(Ok(()));
    let mut said = false;
    while !stop.load(Ordering::Relaxed) {
        let Some(sample) = sub.recv_timeout(POLL).map_err(z)? else {
            continue;
        };
        let msgs = match codec::decode_down(&sample.payload().to_bytes()) {
            Ok(m) => m,
            Err(e) => {
                refuse(&mut said, format_args!("undecodable bytes from the world's host: {e}"));
                continue;
            }
        };
        for m in msgs {
            match m {
                Down::Frame(mut h, msgs) => {
                    h.sent_mono_ns = clock::mono_ns();
                    let Ok(mut s) = frame_pub.loan_slice_uninit(msgs.len()) else {
                        refuse(&mut said, format_args!("a frame of {} messages", msgs.len()));
                        continue;
                    };
                    *s.user_header_mut() = h;
                    s.write_from_fn(|i| msgs[i]).send().map_err(iox("send a frame"))?;
                }
                Down::Input(v, mut h, refs) => {
                    let Some(k) = spec.vehicles.iter().position(|&x| x == v) else {
                        refuse(
                            &mut said,
                            format_args!("an input for vehicle index {v}, not placed here"),
                        );
                        continue;
                    };
                    let (_, publisher, notifier) = &inputs[k];
                    let now = clock::mono_ns();
                    if let (Some(age), Ok(mut hist)) = (now.checked_sub(h.sent_mono_ns), stats.input_age_us.lock()) {
                        if age < 60_000_000_000 {
                            if let Some(hist) = hist.as_mut() {
                                let _ = hist.record((age / 1000).max(1));
                            }
                        }
                    }
                    h.sent_mono_ns = now;
                    let Ok(mut s) = publisher.loan_slice_uninit(refs.len()) else {
                        refuse(&mut said, format_args!("an input of {} messages", refs.len()));
                        continue;
                    };
                    *s.user_header_mut() = h;
                    s.write_from_fn(|i| refs[i]).send().map_err(iox("send an input"))?;
                    notifier
                        .notify_with_custom_event_id(EventId::new(EVENT_DATA))
                        .map_err(iox("notify an input"))?;
                }
                Down::Stop(v) => {
                    if let Some(k) = spec.vehicles.iter().position(|&x| x == v) {
                        let _ = inputs[k].2.notify_with_custom_event_id(EventId::new(EVENT_STOP));
                    }
                }
            }
        }
    }
    Ok(())
}

fn up_loop(
    session: &Session,
    spec: &RelaySpec,
    stop: &AtomicBool,
    expect_hello: &Mutex<Vec<bool>>,
    ready: &super::Ready,
) -> Result<(), NetError> {
    let cfg = swarm_ipc::config(&spec.prefix)?;
    let node = swarm_ipc::node(&cfg, "relay-up")?;
    let out = swarm_ipc_world::create_output_for(&node, &spec.vehicles)?;
    let publisher = session
        .declare_publisher(crate::proto::up_key(&spec.run, &spec.host))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(z)?;
    let _ = ready.send(Ok(()));
    let mut owner: Vec<Option<UniquePublisherId>> = vec![None; spec.vehicles.len()];
    let mut said = false;
    let mut batch = Vec::with_capacity(16 * 1024);
    while !stop.load(Ordering::Relaxed) {
        swarm_ipc::wait_at_most(&out.listener, POLL, |_| {})?;
        batch.clear();
        for (_, _, sub) in &out.shards {
            while let Some(s) = sub.receive().map_err(iox("receive a reply"))? {
                let h = *s.user_header();
                let Some(k) = spec.vehicles.iter().position(|&x| u32::from(x) == h.vehicle) else {
                    refuse(
                        &mut said,
                        format_args!("a reply as vehicle index {}, not placed here", h.vehicle),
                    );
                    continue;
                };
                let origin = s.origin();
                if h.tick == TICK_HELLO {
                    let expected = expect_hello
                        .lock()
                        .map(|mut e| std::mem::replace(&mut e[k], false))
                        .unwrap_or(false);
                    if expected || owner[k] == Some(origin) {
                        owner[k] = Some(origin);
                    } else {
                        refuse(
                            &mut said,
                            format_args!("a second process claims vehicle index {}", h.vehicle),
                        );
                        continue;
                    }
                } else if owner[k] != Some(origin) {
                    refuse(
                        &mut said,
                        format_args!("a reply as vehicle index {} from a port that is not its own", h.vehicle),
                    );
                    continue;
                }
                codec::encode_up(&mut batch, &h, s.payload());
            }
        }
        if !batch.is_empty() {
            publisher.put(batch.clone()).wait().map_err(z)?;
        }
    }
    Ok(())
}
