//! The bridge between hosts over Zenoh (the `zenoh` crate, peer mode, TCP, no multicast
//! scouting: every link is an endpoint the hosts file or `swarm agent --listen` names).
//!
//! * [`gateway::Gateway`] runs in the supervisor, beside the world. For each remote
//!   vehicle it holds what the vehicle's process would hold on the world's services: the
//!   frame and input subscribers, the input listener, a publisher on its output shard
//!   `swarm/out/<i mod 16>` and a notifier on `swarm/out` — so the world sees a vehicle
//!   like any other, and the sender of a reply is still the port (one per vehicle) it
//!   came through. It sends each host one Zenoh message
//!   per wake-up (the new frames, then the inputs, then the stops) and publishes each
//!   reply that comes back on the port of the vehicle it names, if that vehicle is the
//!   sending host's.
//! * [`relay::Relay`] runs in each `swarm agent`. It creates the run's services on its host
//!   (as the world does on its own) for the vehicles placed there, publishes what comes
//!   down, and sends up each reply of a vehicle through the port that vehicle registered
//!   with its hello (a second process claiming it is refused).
//!
//! Why not iceoryx2's Zenoh tunnel (`iox2 link tunnel zenoh`, 0.10): it is a prototype
//! that assumes a carrier that neither loses nor reorders, mirrors every service of a
//! prefix (the vehicles' ports included, so a reply would reach the world through the
//! tunnel's one port and the sender could no longer be told by its port), is a separate
//! executable with its own iceoryx2 tool stack, and would still need Zenoh beside it for
//! the supervisor's control queries. Here one Zenoh session per process carries both.

pub mod agent;
pub mod gateway;
pub mod relay;
pub mod remote;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::Wait;

pub use zenoh::Session;

/// Why the network side failed.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("{0}")]
    Ipc(#[from] swarm_ipc::IpcError),
    #[error("{0}")]
    Other(String),
}

fn z(e: impl std::fmt::Display) -> NetError {
    NetError::Zenoh(e.to_string())
}

/// Opens a Zenoh session in peer mode: listening on `listen` (an agent), connecting to
/// `connect` (the supervisor: every agent), with no multicast scouting, and a link lease
/// of `lease`: a peer silent that long is gone (its liveliness tokens vanish). `config`,
/// a Zenoh JSON5 file, comes first (TLS, authentication); the rest is set over it.
pub fn open_session(
    listen: Option<&str>,
    connect: &[String],
    lease: Duration,
    config: Option<&Path>,
) -> Result<Session, NetError> {
    let mut c = match config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| NetError::Zenoh(format!("{}: {e}", p.display())))?,
        None => zenoh::Config::default(),
    };
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", "\"peer\"").map_err(z)?;
    c.insert_json5("scouting/multicast/enabled", "false").map_err(z)?;
    if let Some(l) = listen {
        c.insert_json5("listen/endpoints", &json(&[l.to_string()])).map_err(z)?;
    }
    c.insert_json5("connect/endpoints", &json(connect)).map_err(z)?;
    let ms = lease.as_millis().clamp(100, 600_000);
    c.insert_json5("transport/link/tx/lease", &ms.to_string()).map_err(z)?;
    c.insert_json5("transport/link/tx/keep_alive", "4").map_err(z)?;
    zenoh::open(c).wait().map_err(z)
}

/// Sends `request` to host `host`'s agent and waits up to `timeout` for its reply.
pub fn ask(
    session: &Session,
    host: &str,
    request: &crate::proto::Request,
    timeout: Duration,
) -> Result<crate::proto::Reply, NetError> {
    let body = serde_json::to_vec(request).map_err(|e| NetError::Other(e.to_string()))?;
    let replies = session
        .get(crate::proto::ctl_key(host))
        .payload(body)
        .timeout(timeout)
        .wait()
        .map_err(z)?;
    match replies.recv() {
        Ok(reply) => match reply.result() {
            Ok(sample) => crate::proto::parse(&sample.payload().to_bytes())
                .map_err(|e| NetError::Other(format!("host {host}'s agent answered nonsense: {e}"))),
            Err(e) => Err(NetError::Other(format!(
                "host {host}'s agent failed: {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            ))),
        },
        Err(_) => Err(NetError::Other(format!(
            "host {host}'s agent did not answer within {:.1} s",
            timeout.as_secs_f64()
        ))),
    }
}

/// Whether a liveliness token `key` is seen within `timeout`.
pub fn alive(session: &Session, key: &str, timeout: Duration) -> Result<bool, NetError> {
    let replies = session.liveliness().get(key).timeout(timeout).wait().map_err(z)?;
    Ok(matches!(replies.recv(), Ok(r) if r.result().is_ok()))
}

/// How a bridge thread says that its ports are in place (or that it failed).
pub(crate) type Ready = std::sync::mpsc::Sender<Result<(), NetError>>;

/// One loop of a bridge end, run on a thread of its own until the flag is set.
pub(crate) type Loop = Box<dyn FnOnce(&AtomicBool, &Ready) -> Result<(), NetError> + Send>;

/// A bridge end's threads (its down and up loops): started together, ready when each has
/// said so, stopped and joined when dropped.
pub(crate) struct Threads {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Threads {
    /// Starts `loops` (thread name, loop) and waits until each is ready; `what` names the
    /// bridge end in errors (`swarm: gateway to host b`).
    pub(crate) fn start(what: &str, loops: Vec<(String, Loop)>) -> Result<Self, NetError> {
        let (tx, rx) = std::sync::mpsc::channel();
        let n = loops.len();
        let mut me = Threads {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::new(),
        };
        for (name, f) in loops {
            let (stop, tx, what) = (me.stop.clone(), tx.clone(), what.to_string());
            let t = std::thread::Builder::new()
                .name(name)
                .spawn(move || {
                    if let Err(e) = f(&stop, &tx) {
                        // (after start-up: said, and the world sees the vehicles fall silent)
                        eprintln!("{what}: {e}");
                        let _ = tx.send(Err(e));
                    }
                })
                .map_err(|e| NetError::Other(e.to_string()))?;
            me.threads.push(t);
        }
        for _ in 0..n {
            match rx.recv_timeout(Duration::from_secs(10)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(e),
                Err(_) => return Err(NetError::Other(format!("{what}: did not start within 10 s"))),
            }
        }
        Ok(me)
    }
}

impl Drop for Threads {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A histogram's summary.
pub(crate) fn percentiles(h: &hdrhistogram::Histogram<u64>) -> crate::Percentiles {
    if h.is_empty() {
        return crate::Percentiles::default();
    }
    crate::Percentiles {
        count: h.len(),
        mean: h.mean(),
        p50: h.value_at_quantile(0.5) as f64,
        p90: h.value_at_quantile(0.9) as f64,
        p99: h.value_at_quantile(0.99) as f64,
        max: h.max() as f64,
    }
}

/// A histogram of µs from 1 µs to 60 s.
pub(crate) fn micros() -> Result<hdrhistogram::Histogram<u64>, NetError> {
    hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3).map_err(|e| NetError::Other(e.to_string()))
}
