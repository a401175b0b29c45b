//! The baseline: bare iceoryx2 between a "world" (this process) and N child processes,
//! with nothing of swarm on either side. The world publishes a fixed 384-byte sample
//! (the size of swarm's `InHeader` + a 4-message inbox) and notifies each child; each child
//! answers with a 64-byte sample (an `OutHeader`'s size) and a notify on the shared reply
//! service; the world blocks on the reply event until all N answered. The services have
//! exactly the limits swarm's world gives its own. N = 1 is the ping-pong.
//!
//! [`BareWake::Barrier`]: the same samples on the same services, but woken as swarm's
//! lockstep is — the world wakes each release group with one broadcast on swarm's futex
//! barrier (`swarm_ipc::barrier`, [`groups_for`](swarm_ipc::barrier::groups_for) groups),
//! each child counts its reply on it and the last one wakes the world; the children run
//! under `SCHED_BATCH` and reply on swarm's 16 output shards, as swarm's vehicles do.
//! Nothing else of swarm: no physics, no controller, no decoding, no radio frame. It is
//! the floor of swarm's lockstep design on this machine: what a swarm tick with trivial
//! controllers does at the least.

use crate::common::{ix, since, spawn_on, Hist, Pcts, Procs};
use anyhow::{anyhow, Result};
use iceoryx2::prelude::*;
use serde::Serialize;
use std::time::{Duration, Instant};
use swarm_ipc::barrier::{self, Barrier};
use swarm_ipc::clock::mono_ns;

/// How the bare loop wakes its children and is woken by their replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BareWake {
    /// An event (a unix datagram) per child per tick, each way: bare iceoryx2.
    Events,
    /// swarm's futex barrier: one broadcast per release group, one wake-up back.
    Barrier,
}

impl BareWake {
    fn arg(self) -> &'static str {
        match self {
            BareWake::Events => "events",
            BareWake::Barrier => "barrier",
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "events" => Ok(BareWake::Events),
            "barrier" => Ok(BareWake::Barrier),
            _ => Err(anyhow!("bare child: wake-up `{s}`: expected events or barrier")),
        }
    }
}

/// World → child: 384 bytes, like swarm's `InHeader` (128 B) + 4 `WireRadio` (64 B each).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("swbench.Ping.v1")]
pub struct Ping {
    pub tick: u64,
    pub sent_ns: u64,
    pub body: [u64; 46],
}

/// Child → world: 64 bytes, like swarm's `OutHeader` with an empty outbox.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("swbench.Pong.v2")]
pub struct Pong {
    pub tick: u64,
    pub sent_ns: u64,
    pub index: u32,
    /// How many of the child's waits since its first sample ended by their timeout
    /// instead of a wake-up (none, when every tick's wake-up reaches it).
    pub timeouts: u32,
    pub body: [u64; 5],
}

/// How long a child waits for a wake-up before it looks whether the bench is still there.
pub const CHILD_WAIT: Duration = Duration::from_millis(500);

const EVENT_DATA: usize = 0;
const EVENT_STOP: usize = 1;

fn in_name(i: usize) -> String {
    format!("bare/in/{i}")
}
const OUT_NAME: &str = "bare/out";

/// The reply service child `index` publishes on: on events the one `bare/out` (bare
/// iceoryx2); on the barrier, as swarm's vehicles, shard `index mod 16`
/// (`swarm_wire::output_shard`), so that no subscriber of the world looks at more than
/// N / 16 publishers on each receive.
fn out_name(index: usize, wake: BareWake) -> String {
    match wake {
        BareWake::Events => OUT_NAME.to_string(),
        BareWake::Barrier => format!("{OUT_NAME}/{}", swarm_wire::output_shard(index as u16)),
    }
}

fn sn(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(ix("service name"))
}

#[derive(Debug, Clone, Serialize)]
pub struct BareResult {
    pub n: usize,
    pub wake: BareWake,
    pub ticks: u64,
    pub ticks_per_s: f64,
    /// World: first publish → last reply received.
    pub tick: Pcts,
    /// One-way world → child (child's reply stamp − world's send stamp).
    pub to_child: Pcts,
    /// One-way child → world.
    pub to_world: Pcts,
    pub startup_s: f64,
    /// The children's waits that ended by their timeout ([`CHILD_WAIT`]) instead of a
    /// wake-up, after their first sample: none when every tick's wake-up reaches them.
    pub child_timeouts: u64,
    /// The histograms behind `tick`, `to_child`, `to_world` (for [`merge`]).
    #[serde(skip)]
    pub raw: Vec<Hist>,
}

/// Several runs of the same kind as one: histograms added, rates averaged.
pub fn merge(runs: Vec<BareResult>) -> BareResult {
    let mut it = runs.into_iter();
    let Some(mut m) = it.next() else {
        return BareResult {
            n: 0,
            wake: BareWake::Events,
            ticks: 0,
            ticks_per_s: f64::NAN,
            tick: Pcts::default(),
            to_child: Pcts::default(),
            to_world: Pcts::default(),
            startup_s: f64::NAN,
            child_timeouts: 0,
            raw: Vec::new(),
        };
    };
    let mut k = 1.0;
    for r in it {
        m.ticks += r.ticks;
        m.ticks_per_s += r.ticks_per_s;
        m.startup_s += r.startup_s;
        m.child_timeouts += r.child_timeouts;
        for (a, b) in m.raw.iter_mut().zip(&r.raw) {
            a.add(b);
        }
        k += 1.0;
    }
    m.ticks_per_s /= k;
    m.startup_s /= k;
    if let [t, c, w] = &m.raw[..] {
        (m.tick, m.to_child, m.to_world) = (t.pcts(), c.pcts(), w.pcts());
    }
    m
}

type PingFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Ping, ()>;
type PongFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Pong, ()>;

/// A child's input: its service, the world's publisher and notifier.
type In = (
    PingFactory,
    iceoryx2::port::publisher::Publisher<ipc::Service, Ping, ()>,
    iceoryx2::port::notifier::Notifier<ipc::Service>,
);
/// A reply shard: its service, the world's subscriber, the children on it.
type Out = (
    PongFactory,
    iceoryx2::port::subscriber::Subscriber<ipc::Service, Pong, ()>,
    usize,
);

/// The bare world's services: per child its input (service, publisher, notifier), the
/// reply shards (service, subscriber, children on it), the reply event and its listener.
struct Services {
    ins: Vec<In>,
    outs: Vec<Out>,
    _out_ev: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

/// Creates the bare world's services for `n` children woken by `wake`.
fn services(node: &Node<ipc::Service>, n: usize, wake: BareWake) -> Result<Services> {
    let mut ins = Vec::with_capacity(n);
    for i in 0..n {
        let name = sn(&in_name(i))?;
        let ps = node
            .service_builder(&name)
            .publish_subscribe::<Ping>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(3)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(ix("create in service"))?;
        let ev = node
            .service_builder(&name)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(3)
            .create()
            .map_err(ix("create in event"))?;
        let publisher = ps.publisher_builder().create().map_err(ix("in publisher"))?;
        let notifier = ev.notifier_builder().create().map_err(ix("in notifier"))?;
        ins.push((ps, publisher, notifier));
    }
    let out = sn(OUT_NAME)?;
    // the reply services: one, or one per shard (the children of each counted)
    let mut on_shard: Vec<(String, usize)> = Vec::new();
    for i in 0..n {
        let name = out_name(i, wake);
        match on_shard.iter_mut().find(|(s, _)| *s == name) {
            Some((_, k)) => *k += 1,
            None => on_shard.push((name, 1)),
        }
    }
    let mut outs = Vec::with_capacity(on_shard.len());
    for (name, k) in &on_shard {
        let ps = node
            .service_builder(&sn(name)?)
            .publish_subscribe::<Pong>()
            .max_publishers(*k)
            .max_subscribers(1)
            .max_nodes(k + 2)
            .subscriber_max_buffer_size(4 * k + 4)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(ix("create out service"))?;
        let sub = ps
            .subscriber_builder()
            .buffer_size(4 * k + 4)
            .create()
            .map_err(ix("out subscriber"))?;
        outs.push((ps, sub, *k));
    }
    let out_ev = node
        .service_builder(&out)
        .event()
        .max_notifiers(n)
        .max_listeners(1)
        .max_nodes(n + 2)
        .create()
        .map_err(ix("create out event"))?;
    let listener = out_ev.listener_builder().create().map_err(ix("out listener"))?;
    Ok(Services {
        ins,
        outs,
        _out_ev: out_ev,
        listener,
    })
}

/// Starts the `n` children (pinned to `child_cpu` when given) and waits until each has
/// connected to its input and reply services; the seconds that took.
fn start_children(
    procs: &mut Procs,
    n: usize,
    wake: BareWake,
    child_cpu: Option<usize>,
    ins: &[In],
    outs: &[Out],
) -> Result<f64> {
    let exe = std::env::current_exe()?;
    let t0 = Instant::now();
    for i in 0..n {
        let args = vec![
            "bare-child".into(),
            procs.prefix.clone(),
            i.to_string(),
            wake.arg().into(),
        ];
        procs.kids.push(spawn_on(&exe, &args, &[], child_cpu)?);
    }
    loop {
        let subs = ins
            .iter()
            .filter(|(ps, _, _)| ps.dynamic_config().number_of_subscribers() >= 1)
            .count();
        let publishers_in = outs
            .iter()
            .all(|(ps, _, k)| ps.dynamic_config().number_of_publishers() >= *k);
        if subs == n && publishers_in {
            break;
        }
        procs.check_alive()?;
        if t0.elapsed() > Duration::from_secs(120) {
            return Err(anyhow!("bare lockstep: only {subs} of {n} children connected"));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(t0.elapsed().as_secs_f64())
}

/// Tells every child to stop (its stop event, and the barrier's stop where there is one).
fn stop_children(ins: &[In], bar: Option<&Barrier>) {
    for (_, _, notifier) in ins {
        let _ = notifier.notify_with_custom_event_id(EventId::new(EVENT_STOP));
    }
    if let Some(b) = bar {
        b.stop();
    }
}

/// Runs `ticks` lockstep ticks (after `warmup` unrecorded ones) with `n` children (all
/// pinned to `child_cpu` when given), woken by `wake`.
pub fn lockstep(n: usize, ticks: u64, warmup: u64, child_cpu: Option<usize>, wake: BareWake) -> Result<BareResult> {
    let mut procs = Procs::new();
    let cfg = swarm_ipc::config(&procs.prefix)?;
    let node = swarm_ipc::node(&cfg, "bare-world")?;
    // (before the services: a child that finds its input finds the barrier)
    let bar = match wake {
        BareWake::Barrier => Some(Barrier::create(&procs.prefix, barrier::groups_for(n))?),
        BareWake::Events => None,
    };
    let groups = bar.as_ref().map_or(1, |b| b.groups());
    let Services {
        ins,
        outs,
        _out_ev,
        listener,
    } = services(&node, n, wake)?;

    let startup_s = start_children(&mut procs, n, wake, child_cpu, &ins, &outs)?;

    let mut tick_h = Hist::new()?;
    let mut to_child = Hist::new()?;
    let mut to_world = Hist::new()?;
    let mut sent = vec![0u64; n];
    let mut seen = vec![false; n];
    // each child's count of timed-out waits, as its latest reply says
    let mut timeouts = vec![0u32; n];
    let mut start = Instant::now();
    for tick in 0..warmup + ticks {
        if tick == warmup {
            start = Instant::now();
        }
        let record = tick >= warmup;
        let ts = Instant::now();
        if let Some(b) = &bar {
            b.begin(n as u32);
        }
        // release group by release group (all of them in group 0 on events), as swarm's world
        for g in 0..groups {
            for (i, (_, publisher, notifier)) in ins.iter().enumerate().skip(g).step_by(groups) {
                seen[i] = false;
                let sample = publisher.loan_uninit().map_err(ix("loan"))?;
                sent[i] = mono_ns();
                let sample = sample.write_payload(Ping {
                    tick,
                    sent_ns: sent[i],
                    body: [tick; 46],
                });
                sample.send().map_err(ix("send"))?;
                if bar.is_none() {
                    notifier
                        .notify_with_custom_event_id(EventId::new(EVENT_DATA))
                        .map_err(ix("notify"))?;
                }
            }
            if let Some(b) = &bar {
                b.release_group(g);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut got = 0;
        loop {
            // (read before draining: an arrival after this ends the wait at once)
            let arrived = bar.as_ref().map_or(0, |b| b.done());
            for (_, sub, _) in &outs {
                while let Some(s) = sub.receive().map_err(ix("receive"))? {
                    let now = mono_ns();
                    let i = s.index as usize;
                    if s.tick != tick || i >= n || seen[i] {
                        continue;
                    }
                    seen[i] = true;
                    timeouts[i] = s.timeouts;
                    got += 1;
                    if record {
                        to_child.record_ns(since(s.sent_ns, sent[i]));
                        to_world.record_ns(since(now, s.sent_ns));
                    }
                }
            }
            if got == n {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(anyhow!("bare lockstep: tick {tick}: {got} of {n} replies"));
            }
            let wait = (deadline - now).min(Duration::from_millis(100));
            match &bar {
                Some(b) => {
                    let _ = b.wait_done(arrived, wait);
                }
                None => {
                    swarm_ipc::wait_at_most(&listener, wait, |_| {})?;
                }
            }
        }
        if record {
            tick_h.record(ts.elapsed());
        }
    }
    let wall = start.elapsed().as_secs_f64();
    stop_children(&ins, bar.as_ref());
    procs.finish(Duration::from_secs(5));
    Ok(BareResult {
        n,
        wake,
        ticks,
        ticks_per_s: ticks as f64 / wall,
        tick: tick_h.pcts(),
        to_child: to_child.pcts(),
        to_world: to_world.pcts(),
        startup_s,
        child_timeouts: timeouts.iter().map(|&t| u64::from(t)).sum(),
        raw: vec![tick_h, to_child, to_world],
    })
}

/// The child side: answer every sample at once, stop on the stop event or when the
/// bench is gone.
pub fn child(prefix: &str, index: usize, wake: BareWake) -> Result<()> {
    let mut cfg = swarm_ipc::config(prefix)?;
    // Diagnostic (`SWBENCH_NO_DEAD_NODE_CLEANUP=1 swarm-bench --only bare`): without
    // iceoryx2's dead-node scans at node creation and service open, which make N
    // processes connecting cost O(N²), start-up at N = 256 drops from ~5-7 s to ~1 s.
    if std::env::var("SWBENCH_NO_DEAD_NODE_CLEANUP").is_ok() {
        cfg.global.node.cleanup_dead_nodes_on_creation = false;
        cfg.global.service.cleanup_dead_nodes_on_open = false;
    }
    let node = swarm_ipc::node(&cfg, &format!("bare-{index}"))?;
    let name = sn(&in_name(index))?;
    let out = sn(OUT_NAME)?;
    let out_shard = sn(&out_name(index, wake))?;
    let in_ps = node
        .service_builder(&name)
        .publish_subscribe::<Ping>()
        .open()
        .map_err(ix("open in"))?;
    let in_ev = node
        .service_builder(&name)
        .event()
        .open()
        .map_err(ix("open in event"))?;
    let out_ps = node
        .service_builder(&out_shard)
        .publish_subscribe::<Pong>()
        .open()
        .map_err(ix("open out"))?;
    let out_ev = node
        .service_builder(&out)
        .event()
        .open()
        .map_err(ix("open out event"))?;
    let sub = in_ps.subscriber_builder().create().map_err(ix("subscriber"))?;
    let listener = in_ev.listener_builder().create().map_err(ix("listener"))?;
    let publisher = out_ps.publisher_builder().create().map_err(ix("publisher"))?;
    let notifier = out_ev.notifier_builder().create().map_err(ix("notifier"))?;
    let bar = match wake {
        BareWake::Barrier => {
            // as swarm's lockstep vehicles (a refusal only makes the floor higher)
            let _ = barrier::batch_scheduling();
            Some(Barrier::open(prefix)?)
        }
        BareWake::Events => None,
    };
    let group = bar.as_ref().map_or(0, |b| b.group_of(index as u16));
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    let mut answered = false;
    let mut timeouts = 0u32;
    loop {
        let mut stop = false;
        let timed_out = match &bar {
            // as swarm's vehicle: the generation first, then a look for a queued sample
            Some(b) => {
                let g = b.generation(group);
                let woke = sub.has_samples().map_err(ix("has samples"))?
                    || b.wait_generation(group, g, CHILD_WAIT) != barrier::Wake::TimedOut;
                stop = b.stopping();
                !woke
            }
            None => swarm_ipc::wait_at_most(&listener, CHILD_WAIT, |a| stop |= a.id.as_value() == EVENT_STOP)? == 0,
        };
        if timed_out && answered {
            timeouts = timeouts.saturating_add(1);
        }
        while let Some(s) = sub.receive().map_err(ix("receive"))? {
            answered = true;
            let tick = s.tick;
            let sample = publisher.loan_uninit().map_err(ix("loan"))?;
            let sample = sample.write_payload(Pong {
                tick,
                sent_ns: mono_ns(),
                index: index as u32,
                timeouts,
                body: [0; 5],
            });
            sample.send().map_err(ix("send"))?;
            match &bar {
                Some(b) => {
                    b.arrive(index as u16);
                }
                None => {
                    notifier.notify().map_err(ix("notify"))?;
                }
            }
        }
        // SAFETY: as above.
        if stop || unsafe { libc::getppid() } != parent {
            return Ok(());
        }
    }
}
