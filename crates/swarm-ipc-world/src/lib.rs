//! The world process's side of a run's iceoryx2 services, and the transport
//! ([`IoxTransport`]) over which the one stepper (`swarm_world::stepper::run`) drives the
//! vehicle processes. The world owns every service of a run: it creates them
//! with limits sized from the scenario's vehicle count, waits until every vehicle has
//! connected (naming the ones that did not), then steps [`swarm_world::World`]:
//!
//! * **lockstep**: each tick it writes the tick's radio frame (every message due to some
//!   vehicle, once) into one sample that every vehicle reads (`swarm/radio`), then every
//!   live vehicle's state and inbox (references into the frame) in place into a loaned
//!   sample of its own and sends it, then wakes every vehicle that joined the run's futex
//!   barrier ([`swarm_ipc::barrier`]) with one broadcast (the others with an input event
//!   each) and blocks until every live vehicle answered that tick — on the barrier's reply
//!   counter, which the last reply wakes, or on the reply event while a vehicle without
//!   the barrier is missing; which replies arrived is always read from the samples.
//!   Answers are applied in vehicle-index order, which makes the run bit-for-bit the
//!   in-process run.
//! * **realtime**: it advances on the wall clock, applying whatever command each vehicle
//!   sent last (a late command leaves the last one in force), and publishes each tick.

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarm_controller::{Mode, VehicleOutput};
use swarm_ipc::barrier::{Barrier, Wake};
use swarm_ipc::{clock, iox, radio_capacity, service_name, IpcError, FRAME_BUFFER};
use swarm_model::VehicleId;
use swarm_profile::{Probe, H};
use swarm_scenario::Scenario;
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef, EVENT_DATA, EVENT_STOP};
use swarm_world::faults::Action;
use swarm_world::metrics::WakeStats;
use swarm_world::stepper::{self, Flow, Observer, StepError, Transport};
use swarm_world::{Metrics, Tick, World};

/// Options of the world loop.
#[derive(Debug, Clone)]
pub struct WorldOptions {
    pub mode: Mode,
    /// How long vehicles may take to connect.
    pub startup_timeout: Duration,
    /// Lockstep: how long the world waits for a vehicle's answer before it records a
    /// missed deadline and goes on without it (the last command stays in force until the
    /// motor watchdog stops it; the world stops waiting for it until it answers again).
    pub reply_timeout: Duration,
    /// How long a restarted vehicle gets to connect again.
    pub rejoin_timeout: Duration,
    /// Lockstep: how long to poll for the replies before blocking on the reply event
    /// (see [`swarm_ipc::auto_spin_us`]; zero: block at once).
    pub spin: Duration,
    /// Where the supervisor's reports of vehicle processes that died with no fault
    /// scheduled arrive (vehicle, exit status): the world applies the restart policy.
    pub deaths: Option<DeathReports>,
}

/// The receiving end of the supervisor's death reports (read once per tick).
pub type DeathReports = std::sync::Arc<std::sync::Mutex<std::sync::mpsc::Receiver<(VehicleId, String)>>>;

impl Default for WorldOptions {
    fn default() -> Self {
        Self {
            mode: Mode::Lockstep,
            startup_timeout: swarm_ipc::timeouts::VEHICLES_CONNECT,
            reply_timeout: swarm_ipc::timeouts::REPLY_DEADLINE,
            rejoin_timeout: swarm_ipc::timeouts::REJOIN,
            spin: Duration::ZERO,
            deaths: None,
        }
    }
}

/// The world's publisher of one vehicle's inputs.
pub type InPub = Publisher<ipc::Service, [WireRef], InHeader>;
/// The world's publisher of the radio frames.
pub type FramePub = Publisher<ipc::Service, [WireRadio], FrameHeader>;
/// The world's subscriber of one output shard's replies.
pub type OutSub = Subscriber<ipc::Service, [WireRadio], OutHeader>;
pub type InFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRef], InHeader>;
pub type FrameFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRadio], FrameHeader>;
pub type OutFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [WireRadio], OutHeader>;

struct Port {
    id: VehicleId,
    publisher: InPub,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    service: InFactory,
}

/// The world's side of a run's services.
pub struct WorldPorts {
    _node: Node<ipc::Service>,
    ports: Vec<Port>,
    out: Output,
    frame_service: FrameFactory,
    frame_pub: FramePub,
    capacity: usize,
    /// Vehicles that sent their hello since the last look (start-up, restarts).
    hello: Vec<bool>,
    /// The publisher (port) each vehicle registered with its hello: a sample that claims
    /// to come from vehicle v through any other port is rejected.
    owner: Vec<Option<UniquePublisherId>>,
    /// The same, the other way round: the vehicle of each registered port (looked up for
    /// every sample, so not a scan of `owner`).
    by_origin: std::collections::HashMap<UniquePublisherId, usize>,
    /// Vehicles whose answer to the tick being drained for came but was rejected: they
    /// answered (nobody waits for them), with nothing to apply.
    rejected_answer: Vec<bool>,
    /// Each vehicle's identity token ([`WorldPorts::check_identity`]): a hello without
    /// its vehicle's token is refused. None: every hello is believed (a world started by
    /// hand, the tests).
    tokens: Option<Vec<swarm_wire::Token>>,
    /// Rejected samples not yet recorded: (the vehicle to blame, kind, detail).
    rejections: Vec<(VehicleId, &'static str, String)>,
    /// Vehicles that answered (any tick) since the last look.
    heard: Vec<bool>,
    /// The run's lockstep wake-up barrier (the world created it; removed when dropped).
    barrier: Barrier,
    /// Its release groups (the world's own figure, never read back from the file).
    groups: usize,
    /// Vehicles whose hello said they wait on the barrier (no input events for them, no
    /// reply event from them).
    on_barrier: Vec<bool>,
    /// How ticks were started and replies waited for.
    wakeups: WakeStats,
}

/// Places for ports beyond a run's own on every service a vehicle opens: a process that
/// took a dead vehicle's place in a service (a same-user process can) does not shut
/// its restart out. One that holds more is named by the restart's error
/// (`IpcError::PortsTaken`), and its hello is refused without the vehicle's token.
pub const SPARE_PORTS: usize = 1;

/// The input service of vehicle `index` (`swarm/in/<index>`, pub/sub + event), as the
/// world creates it: one publisher, one subscriber (and [`SPARE_PORTS`]), inbox slices
/// of up to `capacity`.
pub fn create_input(
    node: &Node<ipc::Service>,
    index: u16,
    capacity: usize,
) -> Result<(InFactory, InPub, iceoryx2::port::notifier::Notifier<ipc::Service>), IpcError> {
    let name = service_name(&swarm_wire::input_service(index))?;
    let service = node
        .service_builder(&name)
        .publish_subscribe::<[WireRef]>()
        .user_header::<InHeader>()
        .max_publishers(1)
        .max_subscribers(1 + SPARE_PORTS)
        .max_nodes(3 + SPARE_PORTS)
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(iox("create input service"))?;
    let event = node
        .service_builder(&name)
        .event()
        .max_notifiers(1)
        .max_listeners(1 + SPARE_PORTS)
        .max_nodes(3 + SPARE_PORTS)
        .create()
        .map_err(iox("create input event"))?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(capacity)
        .max_loaned_samples(2)
        .create()
        .map_err(iox("input publisher"))?;
    let notifier = event.notifier_builder().create().map_err(iox("input notifier"))?;
    Ok((service, publisher, notifier))
}

/// The vehicles' replies as the world receives them: one publish-subscribe service per
/// output shard (`swarm/out/<k>`, [`swarm_wire::output_service`]) with the world's
/// subscriber, and the reply-ready event `swarm/out` with its listener.
pub struct Output {
    /// Each shard's number k, its service and the world's subscriber of it.
    pub shards: Vec<(u16, OutFactory, OutSub)>,
    pub listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

impl Output {
    /// Publishers on every shard (each vehicle has one, on its own shard).
    pub fn number_of_publishers(&self) -> usize {
        self.shards
            .iter()
            .map(|(_, f, _)| f.dynamic_config().number_of_publishers())
            .sum()
    }

    /// Whether a reply waits on some shard.
    pub fn has_samples(&self) -> bool {
        self.shards.iter().any(|(_, _, sub)| sub.has_samples().unwrap_or(true))
    }
}

/// The output services of a run of `n_vehicles` ([`create_output_for`] vehicles 0 to
/// `n_vehicles` − 1).
pub fn create_output(node: &Node<ipc::Service>, n_vehicles: usize) -> Result<Output, IpcError> {
    let all: Vec<u16> = (0..n_vehicles as u16).collect();
    create_output_for(node, &all)
}

/// The output services that vehicles `vehicles` publish on: `swarm/out/<k>` (pub/sub) for
/// each shard k that one of them is on ([`swarm_wire::output_shard`]), limited to the
/// vehicles on it, and the reply-ready event `swarm/out` — with the subscribers and the
/// listener.
pub fn create_output_for(node: &Node<ipc::Service>, vehicles: &[u16]) -> Result<Output, IpcError> {
    let mut on_shard = std::collections::BTreeMap::<u16, usize>::new();
    for &v in vehicles {
        *on_shard.entry(swarm_wire::output_shard(v)).or_default() += 1;
    }
    let mut shards = Vec::with_capacity(on_shard.len());
    for (&k, &publishers) in &on_shard {
        let name = service_name(&swarm_wire::output_service(k))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<[WireRadio]>()
            .user_header::<OutHeader>()
            .max_publishers(publishers + SPARE_PORTS)
            .max_subscribers(1)
            .max_nodes(publishers + 2 + SPARE_PORTS)
            .subscriber_max_buffer_size(4 * publishers + 4)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox("create output service"))?;
        let sub = service
            .subscriber_builder()
            .buffer_size(4 * publishers + 4)
            .create()
            .map_err(iox("output subscriber"))?;
        shards.push((k, service, sub));
    }
    let n = vehicles.len();
    let out_event = node
        .service_builder(&service_name(swarm_wire::OUTPUT_SERVICE)?)
        .event()
        .max_notifiers(n + SPARE_PORTS)
        .max_listeners(1)
        .max_nodes(n + 2 + SPARE_PORTS)
        .create()
        .map_err(iox("create output event"))?;
    let listener = out_event.listener_builder().create().map_err(iox("output listener"))?;
    Ok(Output { shards, listener })
}

/// The radio frame service (`swarm/radio`, pub/sub) for `n_vehicles` subscribers, with
/// the world's publisher. Its slices start at two messages per vehicle (one tick's
/// broadcasts) and grow by powers of two when a tick has more due.
pub fn create_frame(node: &Node<ipc::Service>, n_vehicles: usize) -> Result<(FrameFactory, FramePub), IpcError> {
    let name = service_name(swarm_wire::FRAME_SERVICE)?;
    let service = node
        .service_builder(&name)
        .publish_subscribe::<[WireRadio]>()
        .user_header::<FrameHeader>()
        .max_publishers(1)
        .max_subscribers(n_vehicles + SPARE_PORTS)
        .max_nodes(n_vehicles + 2 + SPARE_PORTS)
        .subscriber_max_buffer_size(FRAME_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(iox("create frame service"))?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(2 * n_vehicles)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .max_loaned_samples(1)
        .create()
        .map_err(iox("frame publisher"))?;
    Ok((service, publisher))
}

impl WorldPorts {
    /// Creates every service of the run (the world is their only creator).
    pub fn create(prefix: &str, n_vehicles: usize) -> Result<Self, IpcError> {
        Self::create_then(prefix, n_vehicles, || {})
    }

    /// [`WorldPorts::create`], calling `shared` as soon as the services that every
    /// vehicle shares exist (the barrier, the radio frame, the output), before the
    /// vehicles' inputs are created (in vehicle order: vehicle 0's first).
    pub fn create_then(prefix: &str, n_vehicles: usize, shared: impl FnOnce()) -> Result<Self, IpcError> {
        let cfg = swarm_ipc::config(prefix)?;
        // first: a vehicle that finds the services finds the barrier
        let groups = swarm_ipc::barrier::groups_for_run(n_vehicles).map_err(IpcError::Invalid)?;
        let barrier = Barrier::create(prefix, groups)?;
        let node = swarm_ipc::node(&cfg, "world")?;
        // (the node made the prefix's global_mgmt counter 0666: replaced by a private copy)
        swarm_ipc::cleanup::restrict_modes(prefix);
        let capacity = radio_capacity(n_vehicles);
        let (frame_service, frame_pub) = create_frame(&node, n_vehicles)?;
        let out = create_output(&node, n_vehicles)?;
        shared();
        let mut ports = Vec::with_capacity(n_vehicles);
        for i in 0..n_vehicles as u16 {
            let (service, publisher, notifier) = create_input(&node, i, capacity)?;
            ports.push(Port {
                id: VehicleId::from_index(i),
                publisher,
                notifier,
                service,
            });
        }
        Ok(Self {
            _node: node,
            ports,
            out,
            frame_service,
            frame_pub,
            capacity,
            hello: vec![false; n_vehicles],
            owner: vec![None; n_vehicles],
            by_origin: std::collections::HashMap::with_capacity(n_vehicles),
            rejections: Vec::new(),
            tokens: None,
            rejected_answer: vec![false; n_vehicles],
            heard: vec![false; n_vehicles],
            barrier,
            groups,
            on_barrier: vec![false; n_vehicles],
            wakeups: WakeStats::default(),
        })
    }

    /// How ticks were started and replies waited for so far.
    pub fn wakeups(&self) -> WakeStats {
        self.wakeups
    }

    /// From now on a hello must carry its vehicle's token (`tokens`, in vehicle order:
    /// what the supervisor gave each vehicle's process, [`swarm_wire::TOKENS_ENV`]), else
    /// it is refused as an `impostor`: its first start and every restart.
    pub fn check_identity(&mut self, tokens: Vec<swarm_wire::Token>) -> Result<(), IpcError> {
        if tokens.len() != self.ports.len() {
            return Err(IpcError::Invalid(format!(
                "{} identity tokens for {} vehicles",
                tokens.len(),
                self.ports.len()
            )));
        }
        self.tokens = Some(tokens);
        Ok(())
    }

    /// The process behind the publisher `origin` on output shard `shard`, as iceoryx2
    /// knows it ("pid 4242, rogue-vehicle"), for the event that refuses it.
    fn process_of(&self, shard: u16, origin: UniquePublisherId) -> String {
        let Some((_, service, _)) = self.out.shards.iter().find(|(k, _, _)| *k == shard) else {
            return "an unknown process".into();
        };
        let mut node = None;
        service.dynamic_config().list_publishers(|p| {
            if p.publisher_id == origin {
                node = Some(p.node_id);
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        });
        match node {
            Some(node) => swarm_ipc::processes_of_nodes(self._node.config(), &[node]),
            None => "a process that is gone".into(),
        }
    }

    /// Whether vehicle `i` said in its hello that it waits on the barrier.
    pub fn on_barrier(&self, i: usize) -> bool {
        self.on_barrier.get(i).copied().unwrap_or(false)
    }

    /// Waits until every vehicle has connected (subscribed to its input, publishing on
    /// the output, registered its port with its hello), or names the ones missing. Two
    /// processes that claim the same vehicle fail the start.
    pub fn wait_for_vehicles(&mut self, timeout: Duration, shutdown: &AtomicBool) -> Result<(), IpcError> {
        let start = Instant::now();
        let mut scratch: Vec<Option<VehicleOutput>> = vec![None; self.ports.len()];
        loop {
            self.drain_raw(Some(u64::MAX - 1), &mut scratch, &mut Probe::off())?;
            if let Some((who, _, detail)) = self.rejections.first() {
                return Err(IpcError::Vehicle {
                    vehicle: who.name(),
                    message: format!("start-up: {detail}"),
                });
            }
            let missing: Vec<String> = self
                .ports
                .iter()
                .enumerate()
                .filter(|(i, p)| p.service.dynamic_config().number_of_subscribers() < 1 || !self.hello[*i])
                .map(|(_, p)| p.id.name())
                .collect();
            let publishers = self.out.number_of_publishers();
            let frames = self.frame_service.dynamic_config().number_of_subscribers();
            if missing.is_empty() && publishers >= self.ports.len() && frames >= self.ports.len() {
                return Ok(());
            }
            if shutdown.load(Ordering::Relaxed) || start.elapsed() >= timeout {
                let who = if missing.is_empty() {
                    format!(
                        "{} of {} vehicles' outputs",
                        self.ports.len() - publishers,
                        self.ports.len()
                    )
                } else {
                    missing.join(", ")
                };
                if shutdown.load(Ordering::Relaxed) {
                    return Err(IpcError::Interrupted);
                }
                return Err(IpcError::StartupTimeout(who, timeout.as_secs_f64()));
            }
            std::thread::sleep(swarm_ipc::timeouts::RETRY_FAST);
        }
    }

    /// Gathers the tick's inputs and publishes its radio frame (when a message is due).
    fn publish_frame(&mut self, world: &Tick<'_>) -> Result<(), IpcError> {
        let frame = world.frame();
        if frame.is_empty() {
            return Ok(());
        }
        let mut sample = self
            .frame_pub
            .loan_slice_uninit(frame.len())
            .map_err(iox("loan frame"))?;
        *sample.user_header_mut() = FrameHeader {
            tick: world.tick(),
            sent_mono_ns: clock::mono_ns(),
            n_messages: frame.len() as u32,
            _pad: 0,
        };
        // written in place, each message once for every recipient
        let sample = sample.write_from_fn(|k| swarm_wire::encode_message(&frame[k]));
        sample.send().map_err(iox("send frame"))?;
        Ok(())
    }

    fn publish(&mut self, world: &Tick<'_>, i: usize) -> Result<(), IpcError> {
        let port = &self.ports[i];
        let (tick, t_s) = (world.tick(), world.local_t_s(port.id));
        let Some((own, inbox)) = world.input_refs(port.id) else {
            return Ok(());
        };
        let inbox = &inbox[..inbox.len().min(self.capacity)];
        let mut header = swarm_wire::encode_input_header(tick, t_s, &own, inbox.len(), 0);
        let mut sample = port
            .publisher
            .loan_slice_uninit(inbox.len())
            .map_err(iox("loan input"))?;
        header.sent_mono_ns = clock::mono_ns();
        *sample.user_header_mut() = header;
        let sample = sample.write_from_fn(|k| swarm_wire::encode_ref(&inbox[k]));
        sample.send().map_err(iox("send input"))?;
        if !self.on_barrier[i] {
            // (a vehicle on the barrier is woken with all the others once every input is out)
            port.notifier
                .notify_with_custom_event_id(EventId::new(EVENT_DATA))
                .map_err(iox("notify input"))?;
            self.wakeups.input_events += 1;
        }
        Ok(())
    }

    /// Tells every vehicle to stop (the event, then a wake-up of those on the barrier,
    /// which then look at their event).
    pub fn stop_all(&self) {
        for p in &self.ports {
            let _ = p.notifier.notify_with_custom_event_id(EventId::new(EVENT_STOP));
        }
        self.barrier.stop();
    }

    /// Drains the reply subscriber into `replies` (the latest reply per vehicle for `tick`,
    /// or the latest of any tick when `tick` is None).
    fn drain(
        &mut self,
        world: &mut Tick<'_>,
        tick: Option<u64>,
        replies: &mut [Option<VehicleOutput>],
        probe: &mut Probe,
    ) -> Result<(), IpcError> {
        let r = self.drain_raw(tick, replies, probe);
        for (id, kind, detail) in self.rejections.drain(..) {
            world.record_rejected(id, kind, &detail);
        }
        r
    }

    /// The vehicle whose registered port is `origin`, if any.
    fn owner_of(&self, origin: UniquePublisherId) -> Option<usize> {
        self.by_origin.get(&origin).copied()
    }

    /// Vehicle `v`'s process is gone (a restart): the next hello registers its successor.
    fn forget_owner(&mut self, v: usize) {
        if let Some(o) = self.owner[v].take() {
            self.by_origin.remove(&o);
        }
        self.on_barrier[v] = false;
    }

    /// [`WorldPorts::drain`] without a tick: rejected samples wait in `self.rejections`.
    /// The sender of a sample is the port it came through (`Sample::origin`, which the
    /// receiving side knows), never what its header claims.
    fn drain_raw(
        &mut self,
        tick: Option<u64>,
        replies: &mut [Option<VehicleOutput>],
        probe: &mut Probe,
    ) -> Result<(), IpcError> {
        for k in 0..self.out.shards.len() {
            let shard = self.out.shards[k].0;
            while let Some(sample) = self.out.shards[k].2.receive().map_err(iox("receive reply"))? {
                self.take_reply(shard, &sample, tick, replies, probe);
            }
        }
        Ok(())
    }

    /// One sample from output shard `shard`: a hello, or vehicle `h.vehicle`'s reply,
    /// kept in `replies` when it is what the vehicle's own port sent for `tick` (else
    /// rejected, with the reason in `self.rejections`).
    fn take_reply(
        &mut self,
        shard: u16,
        sample: &iceoryx2::sample::Sample<ipc::Service, [WireRadio], OutHeader>,
        tick: Option<u64>,
        replies: &mut [Option<VehicleOutput>],
        probe: &mut Probe,
    ) {
        let n = self.ports.len();
        let h = *sample.user_header();
        let origin = sample.origin();
        let v = h.vehicle as usize;
        let by = self.owner_of(origin);
        if v >= n {
            let blame = VehicleId::from_index(by.unwrap_or(0) as u16);
            let detail = format!("a sample for vehicle index {v}, of {n}");
            self.rejections.push((blame, "unknown_vehicle", detail));
            return;
        }
        let id = VehicleId::from_index(v as u16);
        if h.tick == swarm_wire::TICK_HELLO {
            if self.tokens.as_ref().is_some_and(|t| t[v] != h.token) {
                // (blamed on the vehicle whose port it came through, if it has one)
                let blame = by.map_or(id, |w| VehicleId::from_index(w as u16));
                let detail = format!(
                    "a hello as {id} without {id}'s token, from {}: not the process swarm started for {id}",
                    self.process_of(shard, origin)
                );
                self.rejections.push((blame, "impostor", detail));
                return;
            }
            let on_barrier = h.flags & swarm_wire::HELLO_BARRIER != 0;
            let own = swarm_wire::output_shard(v as u16);
            match (self.owner[v], by) {
                // (a registered port is on its vehicle's shard: its replies need no check)
                (None, None) if shard != own => {
                    let detail = format!("a hello as {id} on output shard {shard}, not on its own {own}");
                    self.rejections.push((id, "wrong_output", detail));
                }
                (None, None) => {
                    self.owner[v] = Some(origin);
                    self.by_origin.insert(origin, v);
                    self.hello[v] = true;
                    self.on_barrier[v] = on_barrier;
                }
                (Some(o), _) if o == origin => {
                    self.hello[v] = true;
                    self.on_barrier[v] = on_barrier;
                }
                (_, Some(w)) => {
                    let detail = format!("claimed to be {id} as well");
                    self.rejections
                        .push((VehicleId::from_index(w as u16), "spoofed_sender", detail));
                }
                (Some(_), None) => {
                    let detail = format!("a second process claims to be {id}");
                    self.rejections.push((id, "spoofed_sender", detail));
                }
            }
            return;
        }
        if by != Some(v) {
            let (blame, detail) = match by {
                Some(w) => (VehicleId::from_index(w as u16), format!("sent a sample as {id}")),
                None => (id, format!("a sample as {id} from a port that is not its own")),
            };
            self.rejections.push((blame, "spoofed_sender", detail));
            return;
        }
        if probe.on() {
            probe.record(H::IpcReply, probe.now().saturating_sub(h.sent_mono_ns));
        }
        self.heard[v] = true;
        if tick.is_some_and(|t| h.tick != t) {
            return;
        }
        if sample.payload().len() > self.capacity {
            // not even decoded: more than any vehicle's outbox may hold
            let detail = format!(
                "{} radio messages in one sample, more than the {} an outbox holds; the answer is dropped",
                sample.payload().len(),
                self.capacity
            );
            self.rejections.push((id, "outbox_cap", detail));
            self.rejected_answer[v] = true;
            return;
        }
        match swarm_wire::decode_output(&h, sample.payload()) {
            Ok(out) => replies[v] = Some(out),
            // rejected, counted and recorded: never read as some default
            Err(e) => {
                self.rejections.push((id, e.kind(), e.to_string()));
                self.rejected_answer[v] = true;
            }
        }
    }
}

fn wait_hello(
    ports: &mut WorldPorts,
    world: &mut Tick<'_>,
    i: usize,
    timeout: Duration,
    shutdown: &AtomicBool,
) -> Result<(), IpcError> {
    let deadline = Instant::now() + timeout;
    let mut scratch: Vec<Option<VehicleOutput>> = vec![None; ports.ports.len()];
    while !ports.hello[i] {
        ports.drain(world, Some(u64::MAX - 1), &mut scratch, &mut Probe::off())?;
        if ports.hello[i] || shutdown.load(Ordering::Relaxed) {
            break;
        }
        let now = Instant::now();
        if now >= deadline {
            return Err(IpcError::StartupTimeout(
                format!("{} (restarted)", VehicleId::from_index(i as u16)),
                timeout.as_secs_f64(),
            ));
        }
        swarm_ipc::wait_at_most(
            &ports.out.listener,
            (deadline - now).min(swarm_ipc::timeouts::SHUTDOWN_POLL),
            |_| {},
        )?;
    }
    Ok(())
}

/// The world process's transport: the stepper's exchange over the run's iceoryx2
/// services, measured by a probe (per tick: period, lag, compute = the tick minus the
/// wait for vehicles, physics, radio, wait; per reply: IPC latency). The probe only reads
/// the clock: the run is the same with or without it.
///
/// Schedule: in realtime tick k is due at start + k·dt; its lag is how late it began and
/// period and lag are corrected for coordinated omission against dt. In lockstep the world
/// is the schedule (tick k+1 is issued as soon as tick k is complete), so nothing is
/// omitted: the period is recorded as is and there is no lag.
/// How many ticks a vehicle whose hello said it waits on the barrier may answer without
/// arriving on it before the world stops counting it there and polls for its replies.
pub const NO_ARRIVAL_LIMIT: u32 = 3;
/// How often the world looks for the replies of such a vehicle.
pub const POLL_SLICE: Duration = Duration::from_millis(1);

pub struct IoxTransport<'a> {
    ports: &'a mut WorldPorts,
    opts: &'a WorldOptions,
    shutdown: &'a AtomicBool,
    probe: &'a mut Probe,
    dt: Duration,
    start: Instant,
    /// Vehicles that missed a deadline (lockstep) or fell silent (realtime), until they
    /// answer again.
    silent: Vec<bool>,
    /// Restarted vehicles that have not said hello yet.
    rejoining: Vec<bool>,
    /// Lockstep: ticks on which a vehicle whose hello said it waits on the barrier
    /// answered without arriving on it (found after a barrier wait timed out).
    no_arrival: Vec<u32>,
    /// Lockstep: those found [`NO_ARRIVAL_LIMIT`] times: not counted on the barrier, their
    /// replies polled for every [`POLL_SLICE`] (said once, as an event).
    polled: Vec<bool>,
    /// Realtime: the tick of each vehicle's last answer.
    last_heard: Vec<u64>,
    /// Realtime: how far the schedule slipped (whole periods the world missed while it
    /// was stopped or starved: skipped, never run in a burst).
    slip: Duration,
    /// Probe stamps of this tick: start, inputs published, replies in, applied, advanced.
    t: [u64; 5],
    start_ns: u64,
    prev_tick_ns: u64,
}

impl<'a> IoxTransport<'a> {
    pub fn new(
        ports: &'a mut WorldPorts,
        opts: &'a WorldOptions,
        shutdown: &'a AtomicBool,
        probe: &'a mut Probe,
        dt_s: f64,
    ) -> Self {
        let n = ports.ports.len();
        let start_ns = probe.now();
        Self {
            ports,
            opts,
            shutdown,
            probe,
            dt: Duration::from_secs_f64(dt_s),
            start: Instant::now(),
            silent: vec![false; n],
            rejoining: vec![false; n],
            no_arrival: vec![0; n],
            polled: vec![false; n],
            last_heard: vec![0; n],
            slip: Duration::ZERO,
            t: [0; 5],
            start_ns,
            prev_tick_ns: 0,
        }
    }

    fn publish_all(&mut self, tick: &Tick<'_>) -> Result<(), IpcError> {
        self.ports.publish_frame(tick)?;
        for i in 0..self.ports.ports.len() {
            if tick.expects_answer(VehicleId::from_index(i as u16)) {
                self.ports.publish(tick, i)?;
            }
        }
        Ok(())
    }

    /// The barrier's count of this tick: the vehicles on it that the world waits for (one
    /// that missed a deadline still gets its input, but is not waited for; one that
    /// answers without arriving is polled for); and whether any vehicle that answers is
    /// on the barrier, and any on the events.
    fn barrier_target(&self, tick: &Tick<'_>) -> (u32, bool, bool) {
        let mut target = 0u32;
        let mut any_on_barrier = false;
        let mut any_on_events = false;
        for i in 0..self.silent.len() {
            if tick.expects_answer(VehicleId::from_index(i as u16)) {
                if self.ports.on_barrier[i] {
                    any_on_barrier = true;
                    target += u32::from(!self.silent[i] && !self.polled[i]);
                } else {
                    any_on_events = true;
                }
            }
        }
        (target, any_on_barrier, any_on_events)
    }

    /// The barrier vehicles waited for when a barrier wait timed out (`unarrived`, taken):
    /// each whose answer is there now, its arrival unmarked, answered without arriving;
    /// the [`NO_ARRIVAL_LIMIT`]th time it is polled for from then on, and said so.
    fn note_unarrived(&mut self, unarrived: &mut Vec<usize>, replies: &[Option<VehicleOutput>], tick: &mut Tick<'_>) {
        for i in unarrived.drain(..) {
            if replies[i].is_some() && !self.ports.barrier.arrived(i as u16) {
                self.no_arrival[i] += 1;
                if self.no_arrival[i] == NO_ARRIVAL_LIMIT {
                    self.polled[i] = true;
                    let text = format!(
                        "said in its hello that it waits on the barrier, but answered {NO_ARRIVAL_LIMIT} times without arriving on it: its replies are looked for every {} ms",
                        POLL_SLICE.as_millis()
                    );
                    tick.record_event(VehicleId::from_index(i as u16), &text);
                }
            }
        }
    }

    fn lockstep(&mut self, tick: &mut Tick<'_>, replies: &mut [Option<VehicleOutput>]) -> Result<Flow, IpcError> {
        let n = replies.len();
        // A restarted vehicle must be connected again before it gets its input.
        for i in 0..n {
            if self.rejoining[i] && tick.expects_answer(VehicleId::from_index(i as u16)) {
                wait_hello(self.ports, tick, i, self.opts.rejoin_timeout, self.shutdown)?;
                self.rejoining[i] = false;
            }
        }
        let (target, any_on_barrier, any_on_events) = self.barrier_target(tick);
        // reset before any input is out: an arrival for this tick is never lost
        self.ports.barrier.begin(target);
        // The frame, then each release group's inputs and its wake-up in turn: the groups
        // released first run on the other cores while the world publishes the rest.
        self.ports.publish_frame(tick)?;
        let groups = self.ports.groups;
        for g in 0..groups {
            let mut wake = false;
            for i in (g..n).step_by(groups) {
                if tick.expects_answer(VehicleId::from_index(i as u16)) {
                    self.ports.publish(tick, i)?;
                    wake |= self.ports.on_barrier[i];
                }
            }
            if wake {
                self.ports.barrier.release_group(g);
                self.ports.wakeups.barrier_releases += 1;
            }
        }
        if any_on_barrier {
            self.ports.wakeups.barrier_ticks += 1;
        }
        self.t[1] = self.probe.now();
        let deadline = Instant::now() + self.opts.reply_timeout;
        let spin_until = Instant::now() + self.opts.spin;
        self.ports.rejected_answer.iter_mut().for_each(|r| *r = false);
        // the barrier vehicles waited for when a barrier wait timed out: those whose
        // answer is there after it, with no arrival marked, came without arriving
        let mut unarrived: Vec<usize> = Vec::new();
        loop {
            // read before draining: an arrival after this makes the wait below return
            let seen = self.ports.barrier.done();
            self.ports.drain(tick, Some(tick.tick()), replies, self.probe)?;
            self.note_unarrived(&mut unarrived, replies, tick);
            for (i, (quiet, heard)) in self.silent.iter_mut().zip(self.ports.heard.iter_mut()).enumerate() {
                if *quiet && *heard {
                    *quiet = false;
                    tick.record_event(VehicleId::from_index(i as u16), "recovered");
                }
                *heard = false;
            }
            let silent = &self.silent;
            let rejected = &self.ports.rejected_answer;
            let waits_for = |i: usize| {
                replies[i].is_none()
                    && !rejected[i]
                    && !silent[i]
                    && tick.expects_answer(VehicleId::from_index(i as u16))
            };
            if !(0..n).any(waits_for) || self.shutdown.load(Ordering::Relaxed) {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                // Missed deadline: record it and go on without them.
                let waiting: Vec<usize> = (0..n).filter(|&i| waits_for(i)).collect();
                for i in waiting {
                    self.silent[i] = true;
                    tick.record_event(VehicleId::from_index(i as u16), "missed_deadline");
                }
                break;
            }
            if now < spin_until {
                // Poll for the replies a little first (each process has a core).
                let out = &self.ports.out;
                if swarm_ipc::spin_until(spin_until - now, || out.has_samples()) {
                    continue;
                }
            }
            // Wake on a reply, or every so often to look at the shutdown flag: on the reply
            // event while a vehicle without the barrier is missing, else on the barrier's
            // count (its last arrival wakes the world).
            let on_events = (0..n).any(|i| waits_for(i) && !self.ports.on_barrier[i]);
            let polled = (0..n).any(|i| waits_for(i) && self.polled[i]);
            let mut wait = (deadline - now).min(swarm_ipc::timeouts::SHUTDOWN_POLL);
            if polled {
                wait = wait.min(POLL_SLICE);
            }
            if on_events {
                swarm_ipc::wait_at_most(&self.ports.out.listener, wait, |_| {})?;
                self.ports.wakeups.event_waits += 1;
            } else {
                // (woken, timed out or interrupted: the loop looks at the samples again)
                if self.ports.barrier.wait_done(seen, wait) == Wake::TimedOut && !polled {
                    unarrived = (0..n).filter(|&i| waits_for(i) && self.ports.on_barrier[i]).collect();
                }
                self.ports.wakeups.barrier_waits += 1;
            }
        }
        if any_on_events && any_on_barrier {
            // take the reply events not waited for (their samples are drained), so that
            // they do not pile up in the listener
            swarm_ipc::wait_at_most(&self.ports.out.listener, Duration::ZERO, |_| {})?;
        }
        if self.shutdown.load(Ordering::Relaxed) {
            return Ok(Flow::Interrupted);
        }
        self.t[2] = self.probe.now();
        Ok(Flow::Go)
    }

    /// Realtime: a tick a period or more late (the world was stopped or starved) slips
    /// the schedule by the whole periods missed — skipped, not run in a burst, the
    /// simulation going on from where it was — and is recorded once as a world stall.
    fn slip_if_late(&mut self, tick: &mut Tick<'_>) {
        let due = self.start + self.slip + self.dt * tick.tick() as u32;
        let now = Instant::now();
        let late = now.saturating_duration_since(due);
        if late < self.dt {
            return;
        }
        let missed = (late.as_nanos() / self.dt.as_nanos().max(1)) as u32;
        self.slip += self.dt * missed;
        let since = |t: Instant| t.saturating_duration_since(self.start).as_secs_f64();
        tick.record_world_stall(since(due), since(now), u64::from(missed));
    }

    fn realtime(&mut self, tick: &mut Tick<'_>, replies: &mut [Option<VehicleOutput>]) -> Result<Flow, IpcError> {
        // Publish the state of this tick, then collect replies until the next tick is
        // due on the wall clock.
        self.publish_all(tick)?;
        self.t[1] = self.probe.now();
        let due = self.start + self.slip + self.dt * (tick.tick() as u32 + 1);
        loop {
            self.ports.drain(tick, None, replies, self.probe)?;
            let now = Instant::now();
            if now >= due || self.shutdown.load(Ordering::Relaxed) {
                break;
            }
            // the listener's timeout counts in kernel ticks (4 ms here): the last few ms
            // before the tick are slept with a high-resolution sleep instead (the replies
            // that come meanwhile are drained then, before the tick ends)
            let left = due - now;
            let margin = swarm_ipc::timeouts::SLEEP_MARGIN;
            if left <= margin {
                std::thread::sleep(left);
            } else {
                swarm_ipc::wait_until(&self.ports.out.listener, left - margin)?;
            }
        }
        self.t[2] = self.probe.now();
        let k = tick.tick();
        for (i, r) in replies.iter().enumerate() {
            let id = VehicleId::from_index(i as u16);
            if r.is_some() {
                self.last_heard[i] = k;
                if self.silent[i] {
                    self.silent[i] = false;
                    tick.record_event(id, "recovered");
                }
            } else if tick.expects_answer(id) && !self.silent[i] && k >= self.last_heard[i] + 2 {
                // silent for 2 control periods
                self.silent[i] = true;
                tick.record_event(id, "silent");
            }
        }
        Ok(Flow::Go)
    }
}

impl Transport for IoxTransport<'_> {
    type Error = IpcError;

    fn mode(&self) -> &'static str {
        self.opts.mode.name()
    }

    fn deaths(&mut self) -> Vec<(VehicleId, String)> {
        let Some(rx) = &self.opts.deaths else {
            return Vec::new();
        };
        match rx.lock() {
            Ok(rx) => rx.try_iter().collect(),
            Err(_) => Vec::new(),
        }
    }

    fn exchange(&mut self, tick: &mut Tick<'_>, replies: &mut [Option<VehicleOutput>]) -> Result<Flow, IpcError> {
        let realtime = self.opts.mode == Mode::Realtime;
        let t0 = self.probe.now();
        self.t[0] = t0;
        if self.probe.on() {
            let dt_ns = self.dt.as_nanos() as u64;
            if tick.tick() > 0 {
                let expected = if realtime { dt_ns } else { 0 };
                self.probe
                    .record_correct(H::Period, t0.saturating_sub(self.prev_tick_ns), expected);
            }
            if realtime {
                let due = self.start_ns + self.slip.as_nanos() as u64 + dt_ns * tick.tick();
                self.probe.record_lag(t0.saturating_sub(due), dt_ns);
            }
            self.prev_tick_ns = t0;
        }
        if realtime {
            self.slip_if_late(tick);
            self.realtime(tick, replies)
        } else {
            self.lockstep(tick, replies)
        }
    }

    fn applied(&mut self) {
        self.t[3] = self.probe.now();
    }

    fn advanced(&mut self) {
        self.t[4] = self.probe.now();
    }

    fn faults(&mut self, world: &World, actions: &[(VehicleId, Action)]) -> Result<(), IpcError> {
        for (id, a) in actions {
            if *a == Action::Restart {
                let i = id.index() as usize;
                self.rejoining[i] = true;
                self.no_arrival[i] = 0;
                self.polled[i] = false;
                self.ports.hello[i] = false;
                // the restarted process registers its own port with its hello
                self.ports.forget_owner(i);
                self.last_heard[i] = world.tick();
            }
        }
        Ok(())
    }

    fn tick_done(&mut self, world: &World) {
        if self.probe.on() {
            let [t0, t1, t2, t3, t4] = self.t;
            let t5 = self.probe.now();
            let p = &mut *self.probe;
            p.record(H::Radio, (t1 - t0) + (t3 - t2));
            p.record(H::WaitVehicles, t2 - t1);
            p.record(H::Physics, t4 - t3);
            p.record(H::Compute, (t5 - t0) - (t2 - t1));
            p.span("tick", t0, t5);
            p.span("radio", t0, t1);
            p.span("wait", t1, t2);
            p.span("radio", t2, t3);
            p.span("physics", t3, t4);
            p.step_done(t0, t5, world.t_s());
        }
    }
}

/// Runs the world to its end over the run's services; returns its metrics (also on an
/// interruption). The caller stops the vehicles ([`WorldPorts::stop_all`]) once the
/// results are safe.
pub fn run(
    s: &Scenario,
    ports: &mut WorldPorts,
    opts: &WorldOptions,
    shutdown: &AtomicBool,
    obs: &mut dyn Observer,
    probe: &mut Probe,
) -> Result<Metrics, IpcError> {
    probe.set_phase("running");
    let mut t = IoxTransport::new(ports, opts, shutdown, probe, s.time.dt_s());
    let mut m = stepper::run(s, &mut t, shutdown, obs).map_err(|e| match e {
        StepError::Transport(e) => e,
        StepError::Io(e) => IpcError::Io(e),
    })?;
    m.wakeups = Some(ports.wakeups);
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world of `n` vehicles on a prefix of its own, and a second node of this process
    /// that subscribes to `vehicle`'s input and says hello as `vehicle` through the output
    /// shard of vehicle `through` with `token`; what the world's wait for its vehicles
    /// then says (a world that checks identity when `tokens` are given).
    fn hello_through(
        n: usize,
        vehicle: u16,
        through: u16,
        nonce: u64,
        tokens: Option<Vec<swarm_wire::Token>>,
        token: swarm_wire::Token,
    ) -> (String, Result<(), IpcError>) {
        let prefix = swarm_ipc::new_prefix(std::process::id(), nonce);
        let r = (|| {
            let mut world = WorldPorts::create(&prefix, n)?;
            if let Some(t) = tokens {
                world.check_identity(t)?;
            }
            let node = swarm_ipc::node(&swarm_ipc::config(&prefix)?, "intruder")?;
            let out = node
                .service_builder(&service_name(&swarm_wire::output_service(through))?)
                .publish_subscribe::<[WireRadio]>()
                .user_header::<OutHeader>()
                .open()
                .map_err(iox("open"))?;
            let publisher = out.publisher_builder().create().map_err(iox("publisher"))?;
            // (and listens to `vehicle`'s input, as a vehicle does)
            let input = node
                .service_builder(&service_name(&swarm_wire::input_service(vehicle))?)
                .publish_subscribe::<[WireRef]>()
                .user_header::<InHeader>()
                .open()
                .map_err(iox("open"))?;
            let _sub = input.subscriber_builder().create().map_err(iox("subscriber"))?;
            let mut hello = publisher.loan_slice_uninit(0).map_err(iox("loan"))?;
            *hello.user_header_mut() = OutHeader {
                tick: swarm_wire::TICK_HELLO,
                vehicle: u32::from(vehicle),
                token,
                ..OutHeader::default()
            };
            hello.write_from_slice(&[]).send().map_err(iox("send"))?;
            world.wait_for_vehicles(Duration::from_millis(300), &AtomicBool::new(false))
        })();
        swarm_ipc::cleanup::remove_prefix(&prefix);
        (prefix, r)
    }

    #[test]
    fn a_hello_on_another_vehicles_output_shard_is_refused_by_name() {
        // ugv-0 (vehicle 1, shard 1) through the UAV's shard 0
        let (prefix, r) = hello_through(2, 1, 0, 1, None, [0; 2]);
        match r {
            Err(IpcError::Vehicle { vehicle, message }) => {
                assert_eq!(vehicle, "ugv-0");
                assert!(message.contains("output shard 0, not on its own 1"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(swarm_ipc::cleanup::leftovers(&prefix).is_empty());
        // the same hello on its own shard registers it: only the UAV is missing then
        let (_, r) = hello_through(2, 1, 1, 2, None, [0; 2]);
        match r {
            Err(IpcError::StartupTimeout(missing, _)) => assert_eq!(missing, "uav-0"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_hello_without_its_vehicles_token_is_refused_as_an_impostor_naming_its_process() {
        let tokens = vec![[1, 1], [2, 3]];
        // ugv-0's place, on its own shard, with the UAV's token and with none
        for (nonce, token) in [(3, [1, 1]), (4, [0, 0]), (5, [2, 4])] {
            let (prefix, r) = hello_through(2, 1, 1, nonce, Some(tokens.clone()), token);
            match r {
                Err(IpcError::Vehicle { vehicle, message }) => {
                    assert_eq!(vehicle, "ugv-0");
                    assert!(message.contains("without ugv-0's token"), "{message}");
                    // (this test's own process: the node of the same pid)
                    let pid = format!("pid {}", std::process::id());
                    assert!(message.contains(&pid), "{message}");
                }
                other => panic!("token {token:?}: {other:?}"),
            }
            assert!(swarm_ipc::cleanup::leftovers(&prefix).is_empty());
        }
        // its own token registers it: only the UAV is missing then
        let (_, r) = hello_through(2, 1, 1, 6, Some(tokens), [2, 3]);
        match r {
            Err(IpcError::StartupTimeout(missing, _)) => assert_eq!(missing, "uav-0"),
            other => panic!("{other:?}"),
        }
    }
}
