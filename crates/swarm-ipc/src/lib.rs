//! iceoryx2 plumbing of swarm: the per-run isolated configuration, the services' names
//! and limits, the vehicle process's loop, the timeouts, and the clean-up of a run's
//! shared memory. It knows nothing of the world's physics, radio medium or results (the
//! world's side of the services is `swarm-ipc-world`), so a vehicle links none of them.
//!
//! The world creates every service (it owns them) and the vehicles open them. Wake-ups
//! go through iceoryx2 events, and an idle swarm blocks in the kernel. The one exception:
//! in lockstep, when every process of a run has a core of its own, the world and the
//! vehicles poll up to [`SPIN_US`] for their next sample before they block (a round trip
//! of ~8 µs instead of ~75 µs on a KVM guest, where waking a process on an idle core is
//! dear); see [`auto_spin_us`]. In lockstep, a vehicle that joins the run's [`barrier`]
//! (the built-in vehicle loop does) is woken by one futex broadcast per tick and wakes
//! the world only with the last reply, instead of an event each way.

pub mod barrier;
pub mod cleanup;
pub mod clock;
pub mod timeouts;
pub mod vehicle_loop;

use iceoryx2::prelude::*;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};

/// The open files a run's world process needs for `n_vehicles` vehicles (its iceoryx2
/// services and their segments: measured about 90 for 6 vehicles, 290 for 21, 730 for 61,
/// 11 more per vehicle), with room to spare; a vehicle process needs fewer (measured:
/// 36). Below it, iceoryx2's creation of a service fails with no more than
/// `InternalFailure`, or a segment is not mapped and a tick's radio is lost.
pub fn world_open_files(n_vehicles: usize) -> u64 {
    64 + 16 * n_vehicles as u64
}

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// An iceoryx2 operation failed: which one, and iceoryx2's own typed error (a
    /// `PublisherCreateError`, `LoanError`, … : downcast the source to tell them apart).
    #[error("iceoryx2: {op}: {source}")]
    Iox {
        op: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    #[error("writing the iceoryx2 command line's config: {0}")]
    CliConfig(#[source] toml::ser::Error),
    #[error("no world is running for this run (iceoryx2 prefix `{prefix}`): service `{service}` does not exist after {waited_s:.1} s")]
    NoWorld {
        prefix: String,
        service: String,
        waited_s: f64,
    },
    #[error("the world process (pid {pid}) is gone")]
    WorldGone { pid: i32 },
    #[error("start-up: {0} did not connect within {1:.1} s")]
    StartupTimeout(String, f64),
    #[error("lockstep: {vehicles} did not answer tick {tick} within {timeout_s:.1} s")]
    NoReply {
        vehicles: String,
        tick: u64,
        timeout_s: f64,
    },
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("interrupted")]
    Interrupted,
    #[error("{vehicle}: {message}")]
    Vehicle { vehicle: String, message: String },
    #[error("{SHM_TEXT} has {free_kib} KiB free of {total_kib} KiB; a run of this size needs about {need_kib} KiB (mount it larger, e.g. a container's --shm-size, or run fewer vehicles)")]
    NoRoom {
        need_kib: u64,
        free_kib: u64,
        total_kib: u64,
    },
    #[error(transparent)]
    Barrier(#[from] barrier::BarrierError),
    #[error("the run's directory {}: {why}", .path.display())]
    UnsafeRoot { path: std::path::PathBuf, why: String },
    /// Every place for a port of this kind on the vehicle's service is taken, by the
    /// processes named: another process holds the vehicle's ports.
    #[error("{vehicle}: no room for its {port} on `{service}`: every place is held, by {holders} (not the process swarm started for {vehicle}?)")]
    PortsTaken {
        vehicle: String,
        port: &'static str,
        service: String,
        holders: String,
    },
    /// A setting from the environment that is no valid figure.
    #[error("{0}")]
    Invalid(String),
}

const SHM_TEXT: &str = "/dev/shm";

/// Maps an iceoryx2 error of operation `op` (create a service, loan a sample, …),
/// keeping it as the error's source.
pub fn iox<E: std::error::Error + Send + Sync + 'static>(op: &'static str) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError::Iox {
        op,
        source: Box::new(e),
    }
}

/// A run's iceoryx2 configuration: the default configuration (never a config file found
/// on disk, so a stray file cannot change behaviour) with the run's own prefix.
pub fn config(prefix: &str) -> Result<Config, IpcError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(iox("prefix"))?;
    // A run's prefix is fresh, so there is nothing dead to clean when a node is created
    // or a service opened; these scans made start-up O(N²) (5 s at N = 256). A restarted
    // vehicle cleans up its dead predecessor explicitly, and the supervisor removes
    // everything of the prefix at the end.
    cfg.global.node.cleanup_dead_nodes_on_creation = false;
    cfg.global.service.cleanup_dead_nodes_on_open = false;
    // The same scan when a node is dropped: at the end of a run every process listed and
    // probed every node of the run (257 × 257 at N = 256, 3–7 s of a 256-vehicle run's
    // shutdown on 2 cores, `perf`); the supervisor's `cleanup::remove_prefix` removes
    // whatever a dead node left.
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    // iceoryx2's own files (node and service descriptions) go to tmpfs next to the
    // shared memory rather than to /tmp, which may be a disk: starting 256 vehicles took
    // 4.7 s with the default root on this machine's ext4 /tmp and 3.5 s on tmpfs.
    let root = cleanup::hold_root()?;
    let mut root = root.into_os_string().into_encoded_bytes();
    root.push(b'/');
    cfg.global
        .set_root_path(&Path::new(&root).map_err(iox("iceoryx2 root"))?);
    Ok(cfg)
}

/// How many of a subscriber's gone publishers it keeps until their samples are taken
/// (iceoryx2's "expired connection buffer"), in a vehicle: each of its subscribers (its
/// input, the radio frame) has one publisher, the world, whose end ends the vehicle, and
/// holds at most two samples (iceoryx2 never keeps fewer than a subscriber may borrow).
pub const VEHICLE_EXPIRED_CONNECTIONS: usize = 2;

/// A vehicle's iceoryx2 configuration: the run's [`config`], but each subscriber keeps
/// room for [`VEHICLE_EXPIRED_CONNECTIONS`] gone publishers instead of iceoryx2's 128.
/// That room is a slot map of connections that iceoryx2 allocates and fills when the
/// subscriber is created: 2 × 129 slots per vehicle were 0.2 ms of page faults and
/// writes each, and 256 vehicles starting at once share two cores (docs/BENCHMARKS.md).
/// Only the subscriber's own memory differs: every setting that processes of a run
/// must agree on is [`config`]'s.
pub fn vehicle_config(prefix: &str) -> Result<Config, IpcError> {
    let mut cfg = config(prefix)?;
    cfg.defaults.publish_subscribe.subscriber_expired_connection_buffer = VEHICLE_EXPIRED_CONNECTIONS;
    Ok(cfg)
}

/// Writes `dir/config/iceoryx2.toml`, the run's iceoryx2 configuration, so that
/// iceoryx2's own command line (`iox2`, crate `iceoryx2-cli`, which reads
/// `./config/iceoryx2.toml`) lists the run's services and nodes when started in `dir`.
pub fn write_cli_config(prefix: &str, dir: &std::path::Path) -> Result<(), IpcError> {
    let cfg = config(prefix)?;
    let text = toml::to_string_pretty(&cfg).map_err(IpcError::CliConfig)?;
    std::fs::create_dir_all(dir.join("config"))?;
    // (readable by this user alone: it names the run's prefix)
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(dir.join("config/iceoryx2.toml"))?;
    f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    std::io::Write::write_all(&mut f, text.as_bytes())?;
    Ok(())
}

/// A fresh prefix for a run started by process `pid`: `swarm_<pid>_<nonce>_`, the nonce
/// holding 64 random bits (so that nobody can create a run's files before it does) mixed
/// with `nonce` (unique within this process).
pub fn new_prefix(pid: u32, nonce: u64) -> String {
    let mut r = [0u8; 8];
    // SAFETY: getrandom writes at most 8 bytes into the buffer we own.
    let got = unsafe { libc::getrandom(r.as_mut_ptr().cast(), r.len(), 0) };
    let random = if got == 8 { u64::from_le_bytes(r) } else { 0 };
    format!("swarm_{pid}_{:x}_", nonce ^ random.rotate_left(17))
}

/// Creates a node of this process.
pub fn node(cfg: &Config, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    set_log_level(LogLevel::Error);
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(iox("node name"))?)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("node"))
}

/// The processes behind iceoryx2 nodes `nodes`, as iceoryx2 knows them ("pid 4242,
/// rogue-vehicle; pid 4250, swarm"), for a message that names who holds a port.
pub fn processes_of_nodes(cfg: &Config, nodes: &[iceoryx2::identifiers::UniqueNodeId]) -> String {
    use iceoryx2::node::NodeView;
    let mut unique = Vec::with_capacity(nodes.len());
    for n in nodes {
        if !unique.contains(n) {
            unique.push(*n);
        }
    }
    let mut found: Vec<String> = unique.iter().map(|_| "a process iceoryx2 cannot name".into()).collect();
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        let (id, details, gone) = match &state {
            NodeState::Alive(v) => (v.id(), v.details(), ""),
            NodeState::Dead(v) => (v.id(), v.details(), " (dead)"),
            _ => return CallbackProgression::Continue,
        };
        if let (Some(k), Some(d)) = (unique.iter().position(|n| n == id), details) {
            found[k] = format!("pid {}{gone}, {}", d.process_id().value(), d.executable());
        }
        CallbackProgression::Continue
    });
    if found.is_empty() {
        "no process".into()
    } else {
        found.join("; ")
    }
}

pub fn service_name(s: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(s).map_err(iox("service name"))
}

/// Capacity of one inbox / outbox sample for a run with `n_vehicles`.
pub fn radio_capacity(n_vehicles: usize) -> usize {
    swarm_controller::inbox_capacity(n_vehicles)
}

/// How many radio frames a vehicle's subscriber holds: a vehicle that lags finds the
/// frame of every input it still holds.
pub const FRAME_BUFFER: usize = 4;

/// Process set-up for a child of the supervisor: its name as `ps` shows it (`uav-0`,
/// `ugv-3`, `world`) and the signal it gets when the supervisor dies.
pub fn set_process_name(name: &str) {
    let mut buf = [0u8; 16];
    let b = name.as_bytes();
    let n = b.len().min(15);
    buf[..n].copy_from_slice(&b[..n]);
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes.
    unsafe {
        libc::prctl(libc::PR_SET_NAME, buf.as_ptr() as libc::c_ulong, 0, 0, 0);
    }
}

/// How long a lockstep process polls for its next sample before it blocks on its event
/// (µs), when every process of the run has a core of its own.
pub const SPIN_US: u64 = 50;

/// The lockstep spin of a run of `n_processes` (world + vehicles) of which `parallel_runs`
/// run side by side on this machine: [`SPIN_US`] when each process has a core of its
/// own (waking a blocked process on an idle core costs 12–30 µs on a KVM guest, a
/// round trip by polling ~1 µs), else 0 (a spinning process would take the core another
/// needs: two spinners on one core take milliseconds).
pub fn auto_spin_us(n_processes: usize, parallel_runs: usize) -> u64 {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if n_processes.saturating_mul(parallel_runs.max(1)) <= cores {
        SPIN_US
    } else {
        0
    }
}

/// Polls `ready` until it holds or `budget` is spent; whether it holds.
pub fn spin_until(budget: std::time::Duration, mut ready: impl FnMut() -> bool) -> bool {
    if budget.is_zero() {
        return ready();
    }
    let until = std::time::Instant::now() + budget;
    loop {
        if ready() {
            return true;
        }
        if std::time::Instant::now() >= until {
            return false;
        }
        std::hint::spin_loop();
    }
}

/// Waits on `listener` for at most `d`. Never hands the kernel a zero timeout: iceoryx2's
/// socket-based listener turns a timeout that rounds to zero into SO_RCVTIMEO = 0, which
/// blocks forever (found in a realtime run that deadlocked; regression test
/// `realtime_run_completes_near_wall_time`). Very short waits poll once instead.
pub fn wait_at_most<F: FnMut(EventActivation)>(
    listener: &iceoryx2::port::listener::Listener<ipc::Service>,
    d: std::time::Duration,
    cb: F,
) -> Result<u64, IpcError> {
    let r = if d < std::time::Duration::from_micros(200) {
        listener.try_wait(cb)
    } else {
        listener.timed_wait(cb, d)
    };
    match r {
        Ok(n) => Ok(n),
        // A signal interrupted the wait: the caller looks at its shutdown flag.
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
        Err(e) => Err(iox("wait for an event")(e)),
    }
}

/// Waits on `listener` for events, but returns at `left` from now with the precision of a
/// high-resolution sleep rather than of the listener's socket timeout (counted in kernel
/// ticks, 4 ms here: a realtime tick woke 3–7 ms late). The last stretch is slept; events
/// that arrive meanwhile are picked up by the caller's next receive.
pub fn wait_until(
    listener: &iceoryx2::port::listener::Listener<ipc::Service>,
    left: std::time::Duration,
) -> Result<(), IpcError> {
    let margin = timeouts::SLEEP_MARGIN;
    if left > margin {
        wait_at_most(listener, (left - margin).min(crate::timeouts::SHUTDOWN_POLL), |_| {})?;
    } else {
        std::thread::sleep(left);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;
    use std::time::{Duration, Instant};

    #[test]
    fn an_iceoryx2_error_is_kept_as_the_source_naming_the_operation() {
        let inner = ServiceName::new("").unwrap_err();
        let said = inner.to_string();
        let e = iox("service name")(inner);
        assert_eq!(e.to_string(), format!("iceoryx2: service name: {said}"));
        let source = e.source().expect("the iceoryx2 error is the source");
        assert_eq!(source.to_string(), said);
        assert!(matches!(e, IpcError::Iox { op: "service name", .. }));
    }

    #[test]
    fn a_vehicles_config_is_the_runs_but_for_its_subscribers_expired_connections() {
        let prefix = new_prefix(std::process::id(), 7);
        let run = config(&prefix).unwrap();
        let mut vehicle = vehicle_config(&prefix).unwrap();
        let ps = &vehicle.defaults.publish_subscribe;
        assert_eq!(ps.subscriber_expired_connection_buffer, VEHICLE_EXPIRED_CONNECTIONS);
        assert!(VEHICLE_EXPIRED_CONNECTIONS < run.defaults.publish_subscribe.subscriber_expired_connection_buffer);
        // not below what a subscriber of the run's services may borrow (the input's
        // default, the frame's 1)
        assert!(VEHICLE_EXPIRED_CONNECTIONS >= run.defaults.publish_subscribe.subscriber_max_borrowed_samples);
        // everything else, which the run's processes must agree on, is the run's
        vehicle.defaults.publish_subscribe.subscriber_expired_connection_buffer =
            run.defaults.publish_subscribe.subscriber_expired_connection_buffer;
        assert_eq!(toml::to_string(&vehicle).unwrap(), toml::to_string(&run).unwrap());
    }

    #[test]
    fn spinning_only_when_every_process_has_a_core() {
        assert_eq!(auto_spin_us(1, 1), SPIN_US, "one process always has a core");
        assert_eq!(auto_spin_us(100_000, 1), 0);
        assert_eq!(auto_spin_us(1, 100_000), 0, "side-by-side runs share the cores");
        assert_eq!(auto_spin_us(usize::MAX, 2), 0);
    }

    #[test]
    fn spin_until_polls_up_to_its_budget() {
        assert!(spin_until(Duration::from_millis(50), || true));
        let t = Instant::now();
        assert!(!spin_until(Duration::from_millis(2), || false));
        assert!(t.elapsed() >= Duration::from_millis(2));
        let mut n = 0;
        assert!(spin_until(Duration::from_secs(5), || {
            n += 1;
            n == 10
        }));
        // a zero budget looks once
        let mut looks = 0;
        assert!(!spin_until(Duration::ZERO, || {
            looks += 1;
            false
        }));
        assert_eq!(looks, 1);
    }
}
