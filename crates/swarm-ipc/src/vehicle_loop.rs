//! The vehicle process's loop: opens its input, the radio frame and its output shard
//! (`swarm/out/<i mod 16>`) with the reply event (the world created them), then answers
//! each input with its command and radio messages — in lockstep as each input arrives,
//! in realtime on its own control-rate timer using the latest state it has. Blocks on its
//! input event (in lockstep, with a core of its own, after polling briefly:
//! [`VehicleOptions::spin`]) — or, in lockstep, on the run's wake-up barrier
//! ([`crate::barrier`]) when it can open it: it says so in its hello, waits for the
//! world's one broadcast per tick instead of an event and counts its reply on the
//! barrier instead of notifying (the data still comes and goes on the services).
//! `SWARM_BARRIER=0` in its environment keeps it on the events.

use crate::barrier::{Barrier, Wake};
use crate::{clock, iox, radio_capacity, service_name, IpcError};
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarm_controller::{BoxedController, BuildContext, ControllerFactory, Mode, VehicleInput};
use swarm_model::radio::{Payload, Phase};
use swarm_model::VehicleId;
use swarm_profile::{Probe, H};
use swarm_scenario::Scenario;
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef, EVENT_STOP};

pub struct VehicleOptions {
    pub mode: Mode,
    /// How long to retry opening the services before concluding there is no world.
    pub connect_timeout: Duration,
    /// The world's pid: the vehicle exits when it is gone.
    pub world_pid: Option<i32>,
    /// A restarted vehicle: clean up its dead predecessor, then say hello.
    pub rejoin: bool,
    /// Lockstep: how long to poll for the next input after answering before blocking on
    /// the input event (see [`crate::auto_spin_us`]; zero: block at once).
    pub spin: Duration,
    /// The identity token the supervisor gave this process ([`swarm_wire::TOKEN_ENV`]),
    /// carried by its hello; zero where it was started by hand against a world that
    /// checks none.
    pub token: swarm_wire::Token,
}

/// The run's barrier, when this vehicle waits on it: lockstep, not turned off by
/// `SWARM_BARRIER=0`, and the file is the run's (a world without one: the events).
fn join_barrier(prefix: &str, id: VehicleId, mode: Mode) -> Option<Barrier> {
    if mode != Mode::Lockstep || std::env::var("SWARM_BARRIER").is_ok_and(|v| v == "0") {
        return None;
    }
    match Barrier::open(prefix) {
        Ok(b) => Some(b),
        Err(e) if e.is_not_found() => None,
        Err(e) => {
            eprintln!("{}: {e}; waiting on the events instead", id.name());
            None
        }
    }
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// Runs one vehicle until the world stops it. `factory` builds its onboard controller:
/// at once, or (a rejoining vehicle) from its body's state on the first input.
pub fn run(
    s: &Scenario,
    prefix: &str,
    id: VehicleId,
    factory: &mut dyn ControllerFactory,
    opts: &VehicleOptions,
    shutdown: &AtomicBool,
) -> Result<u64, IpcError> {
    run_profiled(s, prefix, id, factory, opts, shutdown, &mut Probe::off())
}

/// [`run`], measured by `probe`: per control step its period, lag, compute (agent step +
/// reply) and the wait before it; per input sample its IPC latency; per radio message its
/// age at use split into injected delay, transport and wait for the step. The probe only
/// reads the clock and the inputs: the vehicle computes the same with or without it.
///
/// Schedule: in realtime the vehicle's own timer (step k due at next_step); period and
/// lag are corrected for coordinated omission against the control period. In lockstep the
/// schedule is the world's issue of each tick (the input's `sent_mono_ns`): lag = step
/// start − issue, recorded uncorrected (a late vehicle delays the world, nothing is
/// omitted), so the lag and compute counts equal the control steps.
pub fn run_profiled(
    s: &Scenario,
    prefix: &str,
    id: VehicleId,
    factory: &mut dyn ControllerFactory,
    opts: &VehicleOptions,
    shutdown: &AtomicBool,
    probe: &mut Probe,
) -> Result<u64, IpcError> {
    // built now, so that a controller that cannot be built fails before the world waits
    // for it; a rejoining one waits for its body's state
    let vehicle = if opts.rejoin {
        None
    } else {
        Some(build(factory, s, id, 0.0, None)?)
    };
    let mut ports = Ports::connect(s, prefix, id, opts, shutdown)?;
    ports.hello(id, opts.token)?;
    let mut stepper = Stepper {
        vehicle,
        factory,
        s,
        id,
        steps: 0,
        prev_step_ns: 0,
        step_cpu_us: swarm_scenario::compute::compute_for(&s.compute, id).map_or(0.0, |c| c.step_cpu_us),
    };
    let mut turn = Turn {
        ports: &mut ports,
        opts,
        shutdown,
    };
    match opts.mode {
        Mode::Lockstep => Lockstep.run(&mut turn, &mut stepper, probe),
        Mode::Realtime => Realtime::new(s, id, probe).run(&mut turn, &mut stepper, probe),
    }
}

type InputSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, [WireRef], InHeader>;
type FrameSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, [WireRadio], FrameHeader>;
type OutputPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [WireRadio], OutHeader>;

/// The iceoryx2 nodes of the ports that `list` (`list_subscribers`, …) of a service's
/// dynamic config `dc` finds.
macro_rules! holders {
    ($dc:expr, $list:ident) => {{
        let mut v = Vec::new();
        $dc.$list(|d| {
            v.push(d.node_id);
            CallbackProgression::Continue
        });
        v
    }};
}

/// A vehicle's ports on the world's services.
struct Ports {
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    inputs: Inputs,
    publisher: OutputPublisher,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    barrier: Option<Barrier>,
    /// This vehicle's release group on the barrier (read once: the world's figure when
    /// the file was made).
    group: usize,
    _node: Node<ipc::Service>,
}

impl Ports {
    /// Opens the vehicle's input (and its event), the radio frame and its output shard
    /// with the reply event, retrying while the world may still be creating them, and
    /// joins the barrier where it applies.
    fn connect(
        s: &Scenario,
        prefix: &str,
        id: VehicleId,
        opts: &VehicleOptions,
        shutdown: &AtomicBool,
    ) -> Result<Ports, IpcError> {
        let cfg = crate::vehicle_config(prefix)?;
        let node = crate::node(&cfg, &id.name())?;
        if opts.rejoin {
            // the crashed predecessor's ports still hold its places in the services
            node.try_cleanup_dead_nodes();
        }
        let in_name_s = swarm_wire::input_service(id.index());
        let in_name = service_name(&in_name_s)?;
        let out_name = service_name(&swarm_wire::output_service(id.index()))?;
        let out_event_name = service_name(swarm_wire::OUTPUT_SERVICE)?;
        let frame_name = service_name(swarm_wire::FRAME_SERVICE)?;
        let start = Instant::now();
        let (in_service, in_event, out_service, out_event, frame_service) = loop {
            let attempt = (|| {
                let a = open_slices::<WireRef, InHeader>(&node, &in_name)?;
                let b = node.service_builder(&in_name).event().open().ok()?;
                let c = open_slices::<WireRadio, OutHeader>(&node, &out_name)?;
                let d = node.service_builder(&out_event_name).event().open().ok()?;
                let e = open_slices::<WireRadio, FrameHeader>(&node, &frame_name)?;
                Some((a, b, c, d, e))
            })();
            if let Some(x) = attempt {
                break x;
            }
            if start.elapsed() >= opts.connect_timeout || shutdown.load(Ordering::Relaxed) {
                // nothing of a run that never was stays behind (its node's global_mgmt)
                drop(node);
                crate::cleanup::remove_if_abandoned(prefix);
                return Err(IpcError::NoWorld {
                    prefix: prefix.to_string(),
                    service: in_name_s,
                    waited_s: start.elapsed().as_secs_f64(),
                });
            }
            std::thread::sleep(crate::timeouts::RETRY);
        };
        // (a port that finds every place held names the processes that hold them)
        let held =
            |e: IpcError, full: bool, port: &'static str, service: &str, nodes: &dyn Fn() -> Vec<UniqueNodeId>| {
                if !full {
                    return e;
                }
                IpcError::PortsTaken {
                    vehicle: id.name(),
                    port,
                    service: service.to_string(),
                    holders: crate::processes_of_nodes(&cfg, &nodes()),
                }
            };
        let subscriber = in_service.subscriber_builder().create().map_err(|e| {
            let full = matches!(e, SubscriberCreateError::ExceedsMaxSupportedSubscribers);
            let nodes = || holders!(in_service.dynamic_config(), list_subscribers);
            held(iox("input subscriber")(e), full, "input subscriber", &in_name_s, &nodes)
        })?;
        let listener = in_event.listener_builder().create().map_err(|e| {
            let full = matches!(e, ListenerCreateError::ExceedsMaxSupportedListeners);
            let nodes = || holders!(in_event.dynamic_config(), list_listeners);
            held(iox("input listener")(e), full, "input listener", &in_name_s, &nodes)
        })?;
        let frames = frame_service
            .subscriber_builder()
            .buffer_size(crate::FRAME_BUFFER)
            .create()
            .map_err(iox("frame subscriber"))?;
        let publisher = out_service
            .publisher_builder()
            .initial_max_slice_len(radio_capacity(s.ugvs.len() + 1))
            .create()
            .map_err(|e| {
                let full = matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers);
                let nodes = || holders!(out_service.dynamic_config(), list_publishers);
                held(
                    iox("output publisher")(e),
                    full,
                    "output publisher",
                    out_name.as_str(),
                    &nodes,
                )
            })?;
        let notifier = out_event.notifier_builder().create().map_err(|e| {
            let full = matches!(e, NotifierCreateError::ExceedsMaxSupportedNotifiers);
            let nodes = || holders!(out_event.dynamic_config(), list_notifiers);
            held(
                iox("output notifier")(e),
                full,
                "reply notifier",
                swarm_wire::OUTPUT_SERVICE,
                &nodes,
            )
        })?;
        let barrier = join_barrier(prefix, id, opts.mode);
        let group = barrier.as_ref().map_or(0, |b| b.group_of(id.index()));
        Ok(Ports {
            listener,
            inputs: Inputs {
                frame: None,
                id,
                subscriber,
                frames,
                inbox_lost: 0,
                bad_inputs: 0,
                spare: Vec::new(),
                received: false,
            },
            publisher,
            notifier,
            barrier,
            group,
            _node: node,
        })
    }

    /// Hello: registers this process's output port as this vehicle's (the world takes the
    /// sender of every later sample from the port, never from its header), and says
    /// whether it waits on the barrier.
    fn hello(&self, id: VehicleId, token: swarm_wire::Token) -> Result<(), IpcError> {
        let mut sample = self.publisher.loan_slice_uninit(0).map_err(iox("loan hello"))?;
        *sample.user_header_mut() = OutHeader {
            tick: swarm_wire::TICK_HELLO,
            vehicle: id.index() as u32,
            sent_mono_ns: clock::mono_ns(),
            flags: if self.barrier.is_some() {
                swarm_wire::HELLO_BARRIER
            } else {
                0
            },
            token,
            ..OutHeader::default()
        };
        sample.write_from_slice(&[]).send().map_err(iox("send hello"))?;
        self.notifier.notify().map_err(iox("notify hello"))?;
        Ok(())
    }

    /// Waits up to `d` for the input event; whether the stop event came is or-ed into
    /// `stop`. True when nothing came (an idle wait).
    fn listen(&self, d: Duration, stop: &mut bool) -> Result<bool, IpcError> {
        Ok(crate::wait_at_most(&self.listener, d, |a| *stop |= a.id.as_value() == EVENT_STOP)? == 0)
    }
}

/// The vehicle's inputs: the samples of its input service, decoded against the radio
/// frame of their tick.
struct Inputs {
    /// The frame of the latest tick read (inputs refer to the frame of their own tick).
    frame: Option<FrameSample>,
    id: VehicleId,
    subscriber: InputSubscriber,
    frames: FrameSubscriber,
    /// Inbox entries lost and inputs that did not decode (each said the first time).
    inbox_lost: u64,
    bad_inputs: u64,
    /// The inbox of the input answered last, decoded into again (lockstep).
    spare: Vec<swarm_model::radio::Delivery>,
    /// Whether a sample was taken since this was last cleared.
    received: bool,
}

impl Inputs {
    /// The next input that decodes, with the world's monotonic time of its issue. An
    /// input this vehicle cannot read is no step (the world records the missed answer).
    fn next(&mut self, probe: &mut Probe) -> Result<Option<(VehicleInput, u64)>, IpcError> {
        while let Some(sample) = self.subscriber.receive().map_err(iox("receive input"))? {
            self.received = true;
            let h = sample.user_header();
            let refs = sample.payload();
            let messages: Option<&[WireRadio]> = if h.n_inbox == 0 {
                Some(&[])
            } else if frame_for(&self.frames, &mut self.frame, h.tick)? {
                self.frame.as_ref().map(|f| f.payload())
            } else {
                None
            };
            let decoded = match swarm_wire::decode_input_into(h, refs, messages, std::mem::take(&mut self.spare)) {
                Ok(d) => d,
                Err(e) => {
                    self.bad_inputs += 1;
                    if self.bad_inputs == 1 {
                        eprintln!("{}: the input of tick {} does not decode: {e}", self.id.name(), h.tick);
                    }
                    continue;
                }
            };
            if decoded.lost > 0 {
                self.inbox_lost += decoded.lost as u64;
                if self.inbox_lost == decoded.lost as u64 {
                    eprintln!(
                        "{}: {} messages of the inbox of tick {} are lost ({})",
                        self.id.name(),
                        decoded.lost,
                        h.tick,
                        decoded.first_error.map(|e| e.to_string()).unwrap_or_default()
                    );
                }
            }
            let issued_ns = h.sent_mono_ns;
            if probe.on() {
                on_receive(probe, issued_ns, &decoded.input);
            }
            return Ok(Some((decoded.input, issued_ns)));
        }
        Ok(None)
    }
}

/// The controller and what it has done: builds it where needed, steps it, sends its
/// answer.
struct Stepper<'a> {
    vehicle: Option<BoxedController>,
    factory: &'a mut dyn ControllerFactory,
    s: &'a Scenario,
    id: VehicleId,
    steps: u64,
    /// When the previous step began (probe clock; 0: none yet).
    prev_step_ns: u64,
    /// The extra CPU work of each step (µs; `[compute.*] step_cpu_us`).
    step_cpu_us: f64,
}

impl Stepper<'_> {
    /// One control step on `input`, answered through `publisher` and `wake`; when the
    /// step began (probe clock) and what was sent.
    fn step(
        &mut self,
        input: &VehicleInput,
        publisher: &OutputPublisher,
        wake: Reply<'_>,
        probe: &Probe,
    ) -> Result<(u64, swarm_controller::VehicleOutput), IpcError> {
        let r = answer(
            &mut self.vehicle,
            self.factory,
            self.s,
            self.id,
            input,
            self.step_cpu_us,
            publisher,
            wake,
            probe,
        )?;
        self.steps += 1;
        Ok(r)
    }
}

/// What every turn of a mode's loop shares: the ports, the options, the shutdown flag.
struct Turn<'a> {
    ports: &'a mut Ports,
    opts: &'a VehicleOptions,
    shutdown: &'a AtomicBool,
}

impl Turn<'_> {
    fn shutting_down(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
    }

    /// After a turn that waited in vain or brought nothing: the world's process must
    /// still be there (a process of the user bumping the barrier's words cannot keep a
    /// vehicle of a dead world alive).
    fn world_still_there(&self, idle: bool) -> Result<(), IpcError> {
        if let Some(pid) = self.opts.world_pid.filter(|_| idle || !self.ports.inputs.received) {
            if !alive(pid) {
                return Err(IpcError::WorldGone { pid });
            }
        }
        Ok(())
    }
}

/// Runs a turn's `wait`, recording how long it took (the profile's wait, a span).
fn timed_wait(probe: &mut Probe, wait: impl FnOnce() -> Result<bool, IpcError>) -> Result<bool, IpcError> {
    let w0 = probe.now();
    let idle = wait()?;
    if probe.on() {
        let w1 = probe.now();
        probe.record(H::Wait, w1 - w0);
        probe.span("wait", w0, w1);
    }
    Ok(idle)
}

/// Lockstep: each input is answered as it arrives; the vehicle waits on the barrier (one
/// broadcast per tick) or on its input event.
struct Lockstep;

impl Lockstep {
    fn run(&mut self, t: &mut Turn<'_>, st: &mut Stepper<'_>, probe: &mut Probe) -> Result<u64, IpcError> {
        loop {
            if t.shutting_down() {
                return Ok(st.steps);
            }
            let mut stop = false;
            let idle = timed_wait(probe, || Self::wait(t.ports, t.opts, &mut stop))?;
            t.ports.inputs.received = false;
            let ports = &mut *t.ports;
            while let Some((input, issued_ns)) = ports.inputs.next(probe)? {
                let wake = match &ports.barrier {
                    Some(b) => Reply::Barrier(b),
                    None => Reply::Event(&ports.notifier),
                };
                let (s0, out) = st.step(&input, &ports.publisher, wake, probe)?;
                if probe.on() {
                    probe.record_lag(s0.saturating_sub(issued_ns), 0);
                    if st.prev_step_ns != 0 {
                        probe.record(H::Period, s0 - st.prev_step_ns);
                    }
                    st.prev_step_ns = s0;
                    on_step(probe, s0, &input, &out);
                }
                ports.inputs.spare = input.inbox;
                if ports.barrier.is_some() {
                    // On the barrier, one input per turn: the next turn reads the generation
                    // and then looks for a queued input before it waits, so none is missed,
                    // and the common case saves a receive that finds nothing.
                    break;
                }
            }
            if stop {
                return Ok(st.steps);
            }
            t.world_still_there(idle)?;
        }
    }

    /// Waits for the next input: with a core of its own, polls for it a little first;
    /// then on the barrier's next generation, or on the input event. True when the wait
    /// was in vain.
    fn wait(ports: &Ports, opts: &VehicleOptions, stop: &mut bool) -> Result<bool, IpcError> {
        let sub = &ports.inputs.subscriber;
        let wait = if !opts.spin.is_zero() && crate::spin_until(opts.spin, || sub.has_samples().unwrap_or(true)) {
            Duration::ZERO
        } else {
            crate::timeouts::VEHICLE_WAIT
        };
        let Some(b) = &ports.barrier else {
            return ports.listen(wait, stop);
        };
        // read before looking for the input: a release after this ends the wait
        let g = b.generation(ports.group);
        if b.stopping() {
            // (a hint anyone may set: only the stop event stops)
            ports.listen(Duration::ZERO, stop)?;
        }
        // (a zero wait: the spin above saw the input)
        let ready = wait.is_zero() || sub.has_samples().unwrap_or(true);
        let mut idle = false;
        if !ready && !*stop {
            if b.wait_generation(ports.group, g, wait) == Wake::TimedOut {
                idle = true;
                ports.listen(Duration::ZERO, stop)?;
            } else if b.stopping() {
                ports.listen(Duration::ZERO, stop)?;
            }
        }
        Ok(idle)
    }
}

/// Vehicle `id`'s control period in realtime, as its own clock counts it out: a clock that
/// gains (`clock_drift_ppm` > 0) ends each period sooner.
pub fn step_period(s: &Scenario, id: VehicleId) -> Duration {
    let drift = swarm_scenario::compute::compute_for(&s.compute, id).map_or(0.0, |c| c.clock_drift_ppm * 1e-6);
    Duration::from_secs_f64(s.time.dt_s() / (1.0 + drift))
}

/// Realtime: the vehicle steps on its own control-rate timer with the latest state it
/// has (every input since the last step merged: the latest state, every inbox message).
struct Realtime {
    period: Duration,
    period_ns: u64,
    /// When the next step is due, and the monotonic time at which it falls due.
    next_step: Instant,
    next_step_ns: u64,
    /// The inputs since the last step, merged.
    pending: Option<VehicleInput>,
}

impl Realtime {
    fn new(s: &Scenario, id: VehicleId, probe: &Probe) -> Self {
        let period = step_period(s, id);
        Realtime {
            period,
            period_ns: period.as_nanos() as u64,
            next_step: Instant::now(),
            next_step_ns: probe.now(),
            pending: None,
        }
    }

    fn run(&mut self, t: &mut Turn<'_>, st: &mut Stepper<'_>, probe: &mut Probe) -> Result<u64, IpcError> {
        loop {
            if t.shutting_down() {
                return Ok(st.steps);
            }
            let mut stop = false;
            let idle = timed_wait(probe, || self.wait(t.ports, &mut stop))?;
            t.ports.inputs.received = false;
            while let Some((input, _)) = t.ports.inputs.next(probe)? {
                self.pending = Some(match self.pending.take() {
                    Some(mut p) => {
                        p.inbox.extend(input.inbox);
                        VehicleInput {
                            inbox: p.inbox,
                            ..input
                        }
                    }
                    None => input,
                });
            }
            if Instant::now() >= self.next_step {
                self.step_if_fresh(t.ports, st, probe)?;
            }
            if stop {
                return Ok(st.steps);
            }
            t.world_still_there(idle)?;
        }
    }

    /// Waits until the next step is due or an input comes. The listener's timeout counts
    /// in kernel ticks (4 ms here); the last few ms before a step are slept instead, with
    /// a high-resolution sleep. True when the wait was in vain.
    fn wait(&self, ports: &Ports, stop: &mut bool) -> Result<bool, IpcError> {
        let margin = crate::timeouts::SLEEP_MARGIN;
        let until = self.next_step.saturating_duration_since(Instant::now());
        if until.is_zero() && self.pending.is_none() {
            // due, but this period's state has not arrived: block until it does
            ports.listen(crate::timeouts::SHUTDOWN_POLL, stop)
        } else if until <= margin {
            if !until.is_zero() {
                std::thread::sleep(until);
                ports.listen(Duration::ZERO, stop)?;
                return Ok(false);
            }
            ports.listen(Duration::ZERO, stop)
        } else {
            ports.listen((until - margin).min(crate::timeouts::SHUTDOWN_POLL), stop)
        }
    }

    /// The step that is due, on the merged inputs. Without a fresh state the step stays
    /// due: the vehicle steps as soon as the world's next sample arrives rather than
    /// skipping a period, and its timer locks onto the world's phase (the next step is a
    /// period after this one): a timer that stayed a fixed fraction of a period ahead of
    /// the world's samples would wait that long for every one of them.
    fn step_if_fresh(&mut self, ports: &Ports, st: &mut Stepper<'_>, probe: &mut Probe) -> Result<(), IpcError> {
        let Some(input) = self.pending.take() else {
            return Ok(());
        };
        let started = Instant::now();
        let late = started.saturating_duration_since(self.next_step) > crate::timeouts::PHASE_LOCK;
        let (s0, out) = st.step(&input, &ports.publisher, Reply::Event(&ports.notifier), probe)?;
        if probe.on() {
            probe.record_lag(s0.saturating_sub(self.next_step_ns), self.period_ns);
            if st.prev_step_ns != 0 {
                probe.record_correct(H::Period, s0 - st.prev_step_ns, self.period_ns);
            }
            st.prev_step_ns = s0;
            on_step(probe, s0, &input, &out);
        }
        self.next_step += self.period;
        self.next_step_ns += self.period_ns;
        if late {
            self.next_step = started + self.period;
            self.next_step_ns = s0 + self.period_ns;
        }
        if self.next_step < Instant::now() {
            self.next_step = Instant::now() + self.period;
            self.next_step_ns = probe.now() + self.period_ns;
        }
        Ok(())
    }
}

type FrameSample = iceoryx2::sample::Sample<ipc::Service, [WireRadio], FrameHeader>;

/// Opens the world's publish-subscribe service `name` of `[T]` slices with header `H`
/// (None while the world has not created it yet).
fn open_slices<T, H>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Option<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [T], H>>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    node.service_builder(name)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .open()
        .ok()
}

/// Makes `current` the radio frame of `tick`, reading frames up to it (older ones are
/// dropped, a newer one is kept for a later input). False when there is none for `tick`.
fn frame_for(frames: &FrameSubscriber, current: &mut Option<FrameSample>, tick: u64) -> Result<bool, IpcError> {
    loop {
        if let Some(f) = current {
            let t = f.user_header().tick;
            if t == tick {
                return Ok(true);
            }
            if t > tick {
                return Ok(false);
            }
        }
        // one frame borrowed at a time
        *current = None;
        match frames.receive().map_err(iox("receive frame"))? {
            Some(f) => *current = Some(f),
            None => return Ok(false),
        }
    }
}

/// Probe: an input sample arrived (IPC latency; transport and injected delay of each
/// radio message it carries).
fn on_receive(probe: &mut Probe, issued_ns: u64, input: &VehicleInput) {
    let transport = probe.now().saturating_sub(issued_ns);
    probe.record(H::IpcInput, transport);
    for m in &input.inbox {
        probe.record(H::RadioTransport, transport);
        probe.record_sim_s(H::RadioDelay, m.delivered_s - m.sent_s);
    }
}

/// Probe: a control step that began at `s0` is done (compute time, each radio message's
/// wait for this step, the mission phase for the live view).
fn on_step(probe: &mut Probe, s0: u64, input: &VehicleInput, out: &swarm_controller::VehicleOutput) {
    let s1 = probe.now();
    probe.record(H::Compute, s1 - s0);
    for d in &input.inbox {
        probe.record_sim_s(H::RadioWaitStep, input.t_s - d.delivered_s);
    }
    probe.span("step", s0, s1);
    let phase = out.outbox.iter().find_map(|p| match *p {
        Payload::UavBeacon { on_target: true, .. } => Some("on target"),
        Payload::UavBeacon { .. } => Some("flying"),
        Payload::UgvStatus { phase, .. } => Some(phase_name(phase)),
        Payload::User { .. } => None,
    });
    if let Some(phase) = phase {
        probe.set_phase(phase);
    }
    probe.step_done(s0, s1, input.t_s);
}

fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Waiting => "waiting",
        Phase::Approach => "approach",
        Phase::Surround => "surround",
        Phase::ToSlot => "to slot",
        Phase::Parked => "parked",
        Phase::Halted => "halted",
    }
}

fn build(
    factory: &mut dyn ControllerFactory,
    s: &Scenario,
    id: VehicleId,
    t0_s: f64,
    own: Option<swarm_controller::OwnState>,
) -> Result<BoxedController, IpcError> {
    let ctx = BuildContext {
        scenario: s,
        id,
        t0_s,
        own,
    };
    factory.build(&ctx).map_err(|e| IpcError::Vehicle {
        vehicle: id.name(),
        message: e.chain(),
    })
}

/// The controller, built on the first input when the vehicle rejoins.
fn ensure_built<'a>(
    v: &'a mut Option<BoxedController>,
    factory: &mut dyn ControllerFactory,
    s: &Scenario,
    id: VehicleId,
    input: &VehicleInput,
) -> Result<&'a mut BoxedController, IpcError> {
    if v.is_none() {
        *v = Some(build(factory, s, id, input.t_s, Some(input.own))?);
    }
    v.as_mut().ok_or_else(|| IpcError::Vehicle {
        vehicle: id.name(),
        message: "no controller".into(),
    })
}

/// One control step on `input` and its answer to the world; returns when the step began
/// (probe clock) and what was sent.
#[allow(clippy::too_many_arguments)]
fn answer(
    vehicle: &mut Option<BoxedController>,
    factory: &mut dyn ControllerFactory,
    s: &Scenario,
    id: VehicleId,
    input: &VehicleInput,
    step_cpu_us: f64,
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, [WireRadio], OutHeader>,
    wake: Reply<'_>,
    probe: &Probe,
) -> Result<(u64, swarm_controller::VehicleOutput), IpcError> {
    let s0 = probe.now();
    let v = ensure_built(vehicle, factory, s, id, input)?;
    let out = v.step(s.time.dt_s(), input);
    if step_cpu_us > 0.0 {
        // the heavier algorithm that the scenario says this computer runs
        clock::burn_cpu(step_cpu_us);
    }
    send(publisher, wake, id, input.tick, &out)?;
    Ok((s0, out))
}

/// How the world learns that a reply was sent.
#[derive(Clone, Copy)]
enum Reply<'a> {
    /// A reply event.
    Event(&'a iceoryx2::port::notifier::Notifier<ipc::Service>),
    /// An arrival on the barrier (the last one of a tick wakes the world).
    Barrier(&'a Barrier),
}

fn send(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, [WireRadio], OutHeader>,
    wake: Reply<'_>,
    id: VehicleId,
    tick: u64,
    out: &swarm_controller::VehicleOutput,
) -> Result<(), IpcError> {
    let mut sample = publisher
        .loan_slice_uninit(out.outbox.len())
        .map_err(iox("loan reply"))?;
    *sample.user_header_mut() = swarm_wire::encode_output_header(id.index(), tick, out, clock::mono_ns());
    // written in place
    let sample = sample.write_from_fn(|k| swarm_wire::encode_payload(id.index(), 0.0, 0.0, &out.outbox[k]));
    sample.send().map_err(iox("send reply"))?;
    match wake {
        Reply::Event(notifier) => {
            notifier.notify().map_err(iox("notify reply"))?;
        }
        // after the send: the world that counts this arrival finds the sample
        Reply::Barrier(b) => {
            b.arrive(id.index());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drifting_clock_counts_its_realtime_period_out_by_its_drift() {
        let mut s = swarm_scenario::default_scenario();
        s.compute.insert(
            "ugv-1".into(),
            swarm_scenario::compute::ComputeConfig {
                clock_drift_ppm: 100_000.0,
                ..Default::default()
            },
        );
        let dt = s.time.dt_s();
        assert_eq!(step_period(&s, VehicleId::Ugv(0)), Duration::from_secs_f64(dt));
        let fast = step_period(&s, VehicleId::Ugv(1)).as_secs_f64();
        assert!((fast - dt / 1.1).abs() < 1e-9, "{fast} vs {dt}");
    }
}
