//! The world: integrates every body, carries the radio, detects contacts and evaluates
//! the success figures. It is stepped in lockstep: for each tick, [`World::begin_tick`]
//! takes every live vehicle's due radio messages (each message once into the tick's
//! [`Tick::frame`], each inbox as references into it), every live vehicle gets its input
//! ([`Tick::input`] or, on the wire, [`Tick::input_refs`]), answers with [`Tick::apply`]
//! (in vehicle-index order), then [`Applied::advance`] integrates one control period.

use crate::faults::{Action, Faults, Status};
use crate::metrics::{EndReason, FrameStats, Metrics};
use crate::output::TrajectoryRow;
use crate::radio::{Due, Radio};
use std::collections::BTreeMap;
use swarm_controller::{inbox_capacity, Command, InboxRef, Message, OwnState, VehicleInput, VehicleOutput};
use swarm_model::metrics::{self, Formation, UgvTruth};
use swarm_model::quadrotor::{self, QuadState};
use swarm_model::radio::{LinkClass, Payload, Phase};
use swarm_model::unicycle::{self, UgvCommand, UgvState};
use swarm_model::{Vector2, Vector3, VehicleId};
use swarm_scenario::Scenario;

#[derive(Debug, Clone, Copy)]
struct UgvBody {
    state: UgvState,
    cmd: UgvCommand,
    /// What the wheels did last period (after the watchdog and actuator faults).
    applied: UgvCommand,
    alive: bool,
    phase: Phase,
}

/// From this many UGVs on, contacts are checked by sort-and-sweep instead of every pair.
const SWEEP_MIN_UGVS: usize = 16;

/// The start of a death report's reason that says the vehicle is cut off, not dead: its
/// host is unreachable (`died <vehicle> lost: <why>` from the supervisor).
pub const LOST_PREFIX: &str = "lost: ";

pub struct World {
    s: Scenario,
    dt_s: f64,
    substeps: u32,
    tick: u64,
    uav: QuadState,
    uav_rotors: [f64; 4],
    uav_alive: bool,
    ugvs: Vec<UgvBody>,
    radio: Radio,
    min_gap_m: f64,
    overlaps: u64,
    in_contact: Vec<bool>,
    /// How many UGV–UGV pairs of `in_contact` are set (the sweep needs none).
    ugv_pairs_in_contact: usize,
    /// The sweep's UGVs sorted by x at the last substep (x, index): the next sort starts
    /// from it (nearly sorted: an insertion sort of a few moves), and keeps its room.
    sweep_order: Vec<(f64, usize)>,
    formation: Formation,
    ok_since: Option<f64>,
    traj_every: u64,
    faults: Faults,
    /// Byzantine vehicles: what their messages say on the air.
    lies: crate::lies::Lies,
    /// Each vehicle's own clock (the time it is given, the stamps on what it sends).
    clocks: crate::clocks::Clocks,
    /// Tick of each vehicle's last command (the motor watchdog).
    last_cmd_tick: Vec<u64>,
    inbox_overflow: u64,
    /// The most radio messages a vehicle may send in one control step.
    outbox_cap: usize,
    /// Per vehicle (dense index): how close to its goal it has come, and when it last
    /// came closer ([`World::check_stall`]).
    progress: Vec<Progress>,
    /// When a vehicle that was not done last made progress.
    last_progress_s: f64,
    /// Whether the UAV has said it hovers on T (its beacons).
    uav_on_target: bool,
    /// The vehicles without progress for `time.stall_timeout_s` when the run ended
    /// (`stalled`, or `time_limit` while another still progressed).
    stalled: Vec<crate::metrics::Stuck>,
    /// Rejected samples by kind ([`Metrics::rejected`]), and the (vehicle, kind) pairs
    /// already recorded as an event.
    rejected: BTreeMap<String, u64>,
    rejected_seen: std::collections::BTreeSet<(VehicleId, &'static str)>,
    /// Realtime: the world's stalls ([`Metrics::world_stalls`]).
    world_stalls: Vec<crate::metrics::WorldStall>,
    /// Each vehicle's compute delay in ticks (`[compute]`) and the answers it holds back
    /// meanwhile, oldest first (None: no answer that tick).
    compute_delay: Vec<usize>,
    held: Vec<std::collections::VecDeque<Option<VehicleOutput>>>,
    /// The digest of every body's state after every tick ([`Metrics::state_digest`]).
    digest: xxhash_rust::xxh3::Xxh3,
    /// Scratch bytes of one tick's digest update.
    digest_buf: Vec<u8>,
    /// This tick's inputs, gathered once per tick ([`World::gather`]).
    inputs: Inputs,
}

/// The inputs of one tick: each due message once in `frame`, each vehicle's inbox as
/// references into it.
#[derive(Debug, Default)]
struct Inputs {
    frame: Vec<Message>,
    /// Per vehicle: gathered this tick, its sensed state and inbox.
    gathered: Vec<bool>,
    own: Vec<OwnState>,
    /// Per vehicle: the time its own clock reads this tick.
    t_s: Vec<f64>,
    inbox: Vec<Vec<InboxRef>>,
    due: Vec<Due>,
    stats: FrameStats,
}

/// How much closer to its goal than ever before a vehicle that is not done must come to
/// count as making progress (m).
pub const STALL_PROGRESS_M: f64 = 0.05;

/// One vehicle's progress towards its goal (the stall detector's).
#[derive(Debug, Clone, Copy)]
struct Progress {
    /// What its goal is now ([`World::goals`]); a new goal is progress, and its least
    /// distance starts again.
    goal: Goal,
    /// The least distance to that goal it has reached.
    best_m: f64,
    /// When it last came closer than ever (or got a new goal).
    since_s: f64,
}

/// A vehicle's goal, as the stall detector measures it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Goal {
    /// Done (hovering on T, parked, dead): nothing to measure.
    Done,
    /// Nothing it can progress to by itself (a UGV waiting for V_L, or halted).
    None,
    /// The UAV: T (its horizontal distance to it).
    Target,
    /// A UGV on its approach: V_L's neighbourhood (its distance to the circle of radius
    /// d_T round the UAV's ground point).
    Leader,
    /// A UGV surrounding T or going to its slot, among `alive` UGVs: its slot of the even
    /// formation ([`swarm_model::metrics::slot_distances`]).
    Slot { alive: usize },
}

/// Sorts `order` (x, index) by the current x of `ugvs`, starting from the order it holds
/// (the last substep's, in which the UGVs barely moved): an insertion sort, a few moves;
/// when it would take many (the first call, a shuffle), a full sort instead. Any order
/// sorted by x gives the sweep the same results.
fn sort_by_x(order: &mut Vec<(f64, usize)>, ugvs: &[UgvBody]) {
    if order.len() != ugvs.len() {
        order.clear();
        order.extend((0..ugvs.len()).map(|i| (0.0, i)));
    }
    for e in order.iter_mut() {
        e.0 = ugvs[e.1].state.x_m;
    }
    let budget = 4 * order.len();
    let mut moves = 0;
    for k in 1..order.len() {
        let mut j = k;
        while j > 0 && order[j - 1].0.total_cmp(&order[j].0).is_gt() {
            order.swap(j - 1, j);
            j -= 1;
            moves += 1;
        }
        if moves > budget {
            order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            return;
        }
    }
}

/// The most radio messages a vehicle may send in one control step: what the scenario's
/// broadcast rates give per step, plus a margin of 3.
pub fn outbox_cap(s: &Scenario) -> usize {
    let rate = s.uav.agent.beacon_rate_hz.max(s.ugv.agent.status_rate_hz);
    let per_step = (rate / s.time.control_rate_hz).ceil();
    if per_step.is_finite() && per_step >= 0.0 {
        (per_step as usize).max(1) + 3
    } else {
        4
    }
}

impl World {
    pub fn new(s: &Scenario) -> Self {
        let n = s.ugvs.len();
        let st = s.uav.start_m;
        let hover = s.uav.body.hover_rotor_speed();
        let ugvs = s
            .ugvs
            .iter()
            .map(|u| UgvBody {
                state: UgvState {
                    x_m: u.x_m,
                    y_m: u.y_m,
                    heading_rad: swarm_model::wrap_pi(u.heading_deg.to_radians()),
                },
                cmd: UgvCommand::STOP,
                applied: UgvCommand::STOP,
                alive: true,
                phase: Phase::Waiting,
            })
            .collect();
        let n_bodies = n + s.obstacles.len();
        let traj_every = (s.time.control_rate_hz / s.time.trajectory_rate_hz).round().max(1.0) as u64;
        let mut w = Self {
            dt_s: s.time.dt_s(),
            substeps: s.time.physics_substeps,
            tick: 0,
            uav: QuadState {
                pos: Vector3::new(st[0], st[1], st[2]),
                ..QuadState::default()
            },
            uav_rotors: [hover; 4],
            uav_alive: true,
            ugvs,
            radio: Radio::new(&s.radio, s.seed, n + 1, s.time.dt_s()),
            min_gap_m: f64::INFINITY,
            overlaps: 0,
            in_contact: vec![false; n_bodies * n_bodies],
            ugv_pairs_in_contact: 0,
            sweep_order: Vec::new(),
            formation: Formation::default(),
            ok_since: None,
            traj_every,
            faults: Faults::new(s),
            lies: crate::lies::Lies::new(s),
            clocks: crate::clocks::Clocks::new(s),
            last_cmd_tick: vec![0; n + 1],
            inbox_overflow: 0,
            outbox_cap: outbox_cap(s),
            progress: Vec::new(),
            last_progress_s: 0.0,
            uav_on_target: false,
            stalled: Vec::new(),
            rejected: BTreeMap::new(),
            rejected_seen: Default::default(),
            world_stalls: Vec::new(),
            compute_delay: (0..=n as u16)
                .map(|i| swarm_scenario::compute::delay_ticks(&s.compute, VehicleId::from_index(i), s.time.dt_s()))
                .collect(),
            held: vec![std::collections::VecDeque::new(); n + 1],
            digest: xxhash_rust::xxh3::Xxh3::new(),
            digest_buf: Vec::new(),
            inputs: Inputs {
                gathered: vec![false; n + 1],
                own: vec![OwnState::Ugv(UgvState::default()); n + 1],
                t_s: vec![0.0; n + 1],
                inbox: vec![Vec::new(); n + 1],
                ..Inputs::default()
            },
            s: s.clone(),
        };
        w.apply_schedule();
        w.check_contacts();
        w.evaluate();
        w.progress = w
            .goals()
            .into_iter()
            .map(|(goal, best_m)| Progress {
                goal,
                best_m,
                since_s: 0.0,
            })
            .collect();
        w
    }

    pub fn scenario(&self) -> &Scenario {
        &self.s
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn t_s(&self) -> f64 {
        self.tick as f64 * self.dt_s
    }
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    /// Dense indices of every vehicle: 0 = UAV, 1..=n = UGVs.
    pub fn n_vehicles(&self) -> usize {
        self.ugvs.len() + 1
    }
    pub fn is_alive(&self, id: VehicleId) -> bool {
        match id {
            VehicleId::Uav => self.uav_alive,
            VehicleId::Ugv(k) => self.ugvs.get(k as usize).is_some_and(|u| u.alive),
        }
    }
    /// Marks a vehicle dead: its body stays where it stopped, an obstacle for the others.
    pub fn kill(&mut self, id: VehicleId) {
        match id {
            VehicleId::Uav => {
                self.uav_alive = false;
            }
            VehicleId::Ugv(k) => {
                if let Some(u) = self.ugvs.get_mut(k as usize) {
                    u.alive = false;
                    u.cmd = UgvCommand::STOP;
                }
                // (it takes nothing more: what is in flight to it holds no memory)
                self.radio.forget(id.index());
            }
        }
    }

    /// Whether vehicle `id` is up this tick: the world sends it an input and waits for
    /// its answer (not when dead, frozen or down for a restart).
    pub fn expects_answer(&self, id: VehicleId) -> bool {
        self.is_alive(id) && self.faults.status(id) == Status::Up
    }

    /// The true state of vehicle `id` (for a restarted controller's rejoin).
    pub fn own_state(&self, id: VehicleId) -> OwnState {
        match id {
            VehicleId::Uav => OwnState::Uav(self.uav),
            VehicleId::Ugv(k) => OwnState::Ugv(self.ugvs.get(k as usize).map(|u| u.state).unwrap_or_default()),
        }
    }

    /// What the process layer must do now (signals, restarts), taken once.
    pub fn take_actions(&mut self) -> Vec<(VehicleId, Action)> {
        self.faults.take_actions()
    }

    /// Records something that happened to a vehicle (a missed deadline…).
    pub fn record_event(&mut self, id: VehicleId, event: &str) {
        let t = self.t_s();
        self.faults.record(t, id, event);
    }

    /// Realtime: the world missed `missed_ticks` whole periods, due from `from_s` and run
    /// at `to_s` (its wall clock): recorded, and an event of the world's.
    pub fn record_world_stall(&mut self, from_s: f64, to_s: f64, missed_ticks: u64) {
        let t_s = self.t_s();
        self.faults.record_named(
            t_s,
            "world",
            &format!(
                "world_stalled: {missed_ticks} ticks due from {from_s:.3} s to {to_s:.3} s on the world's clock were skipped, not run in a burst"
            ),
        );
        self.world_stalls.push(crate::metrics::WorldStall {
            t_s,
            from_s,
            to_s,
            missed_ticks,
        });
    }

    /// Counts a sample from vehicle `id` that was rejected (`kind`: a short stable name of
    /// why); the first of each kind per vehicle is recorded as an event with `detail`.
    pub fn record_rejected(&mut self, id: VehicleId, kind: &'static str, detail: &str) {
        *self.rejected.entry(kind.to_string()).or_default() += 1;
        if self.rejected_seen.insert((id, kind)) {
            self.record_event(id, &format!("rejected: {detail}"));
        }
    }

    /// The supervisor reports that `id`'s process died with no fault scheduled (`why`:
    /// its exit status): the restart policy applies as to a crash
    /// ([`Faults::died_unexpectedly`]); a failure ends the run at the next advance. A
    /// `why` that starts with [`LOST_PREFIX`] says instead that the vehicle is cut off (its
    /// host unreachable): out of the run, recorded, no failure ([`Faults::lost`]).
    pub fn vehicle_died(&mut self, id: VehicleId, why: &str) {
        let t = self.t_s();
        if let Some(why) = why.strip_prefix(LOST_PREFIX) {
            // (the supervisor: its host is unreachable)
            if self.faults.lost(t, id, why) {
                self.kill(id);
            }
            return;
        }
        if self.faults.died_unexpectedly(t, id, why) {
            self.kill(id);
        }
    }

    fn apply_schedule(&mut self) {
        let t = self.t_s();
        for id in self.faults.on_tick(t) {
            self.kill(id);
        }
    }

    /// Starts the current tick: senses the state of every vehicle that is up
    /// ([`World::expects_answer`]) and takes its due messages from the radio, writing each
    /// message due to anyone once into the tick's frame ([`Tick::frame`]) and each inbox as
    /// references into it. The returned [`Tick`] is the only way to read the inputs, apply
    /// the answers and advance: the order gather → answers → advance cannot be broken.
    pub fn begin_tick(&mut self) -> Tick<'_> {
        self.inputs.frame.clear();
        self.inputs.gathered.iter_mut().for_each(|g| *g = false);
        for i in 0..self.n_vehicles() as u16 {
            let id = VehicleId::from_index(i);
            if self.expects_answer(id) {
                self.gather_one(id);
            }
        }
        let st = &mut self.inputs.stats;
        let n = self.inputs.frame.len() as u64;
        if n > 0 {
            st.frames += 1;
            st.messages += n;
            st.max_messages = st.max_messages.max(n);
        }
        Tick { w: self }
    }

    fn gather_one(&mut self, id: VehicleId) {
        let i = id.index() as usize;
        let t = self.t_s();
        let own = self.faults.sense(id, t, self.own_state(id));
        let mut due = std::mem::take(&mut self.inputs.due);
        due.clear();
        self.radio.take_due_refs(id.index(), self.tick, &mut due);
        // A vehicle's receive queue holds `inbox_capacity` messages: beyond that the
        // oldest are lost (a vehicle frozen for long comes back to the newest ones).
        let cap = inbox_capacity(self.ugvs.len() + 1);
        let excess = due.len().saturating_sub(cap);
        self.inbox_overflow += excess as u64;
        let inbox = &mut self.inputs.inbox[i];
        inbox.clear();
        self.inputs.stats.copies += (due.len() - excess) as u64;
        let clocks = &self.clocks;
        for (k, d) in due.iter().enumerate() {
            if k >= excess {
                let frame = &mut self.inputs.frame;
                let new = frame.len();
                let frame_index = self.radio.frame_index(d.msg, self.tick, frame);
                if clocks.any() && frame.len() > new {
                    // stamped by the sender's clock when it sent it
                    if let Some(m) = frame.get_mut(new) {
                        m.sent_s = clocks.local(m.sender as usize, m.sent_s);
                    }
                }
                inbox.push(InboxRef {
                    frame_index,
                    // arrived by the recipient's clock
                    delivered_s: clocks.local(i, d.delivered_s),
                });
            }
            self.radio.release_due(*d);
        }
        self.inputs.due = due;
        self.inputs.t_s[i] = self.clocks.local(i, t);
        self.inputs.own[i] = own;
        self.inputs.gathered[i] = true;
    }

    /// Applies the answer of vehicle `id` for the current tick (in vehicle-index order:
    /// [`Tick::apply`]).
    fn apply_one(&mut self, id: VehicleId, out: &VehicleOutput) {
        if !self.is_alive(id) {
            return;
        }
        // Every number from a vehicle is checked before it reaches the physics or the
        // radio: a rogue vehicle can ruin only its own body.
        if let Err((kind, detail)) = self.check_command(id, &out.command) {
            // (no answer: the last command stays in force until the motor watchdog)
            self.record_rejected(id, kind, &detail);
            return;
        }
        if let Some(t) = self.last_cmd_tick.get_mut(id.index() as usize) {
            *t = self.tick;
        }
        match (id, out.command) {
            (VehicleId::Uav, Command::Uav(r)) => {
                let max = self.s.uav.body.max_rotor_speed_radps;
                self.uav_rotors = r.map(|w| w.clamp(0.0, max));
            }
            (VehicleId::Ugv(k), Command::Ugv(c)) => {
                if let Some(u) = self.ugvs.get_mut(k as usize) {
                    u.cmd = c.saturate(&self.s.ugv.body);
                }
            }
            _ => {}
        }
        let cap = self.outbox_cap;
        if out.outbox.len() > cap {
            let excess = out.outbox.len() - cap;
            let detail = format!(
                "{} radio messages in one step, more than the {cap} the scenario's rates allow; {excess} dropped",
                out.outbox.len()
            );
            *self.rejected.entry("outbox_cap".to_string()).or_default() += excess as u64 - 1;
            self.record_rejected(id, "outbox_cap", &detail);
        }
        for p in out.outbox.iter().take(cap) {
            match self.check_payload(id, p) {
                Ok(()) => self.broadcast(id, *p),
                Err((kind, detail)) => self.record_rejected(id, kind, &detail),
            }
        }
    }

    /// A command of the vehicle's own kind, every number finite.
    fn check_command(&self, id: VehicleId, c: &Command) -> Result<(), (&'static str, String)> {
        match (id, c) {
            (VehicleId::Uav, Command::Uav(r)) if r.iter().all(|w| w.is_finite()) => Ok(()),
            (VehicleId::Ugv(_), Command::Ugv(u)) if u.u1_mps.is_finite() && u.u2_radps.is_finite() => Ok(()),
            (VehicleId::Uav, Command::Uav(r)) => Err(("nonfinite_command", format!("rotor speeds {r:?}"))),
            (VehicleId::Ugv(_), Command::Ugv(u)) => Err((
                "nonfinite_command",
                format!("u1 = {} m/s, u2 = {} rad/s", u.u1_mps, u.u2_radps),
            )),
            _ => Err(("command_kind", format!("a command for another kind of body than {id}"))),
        }
    }

    /// A message of the sender's own kind (the UAV beacons, UGVs send statuses) whose
    /// figures are finite and within the arena (with a margin) and the UGV's top speed.
    fn check_payload(&self, id: VehicleId, p: &Payload) -> Result<(), (&'static str, String)> {
        let (lo, hi) = (self.s.arena.min_m, self.s.arena.max_m);
        let margin = 10.0 + 0.1 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let inside = |x: f64, y: f64| {
            x.is_finite()
                && y.is_finite()
                && (lo[0] - margin..=hi[0] + margin).contains(&x)
                && (lo[1] - margin..=hi[1] + margin).contains(&y)
        };
        match (id, p) {
            (VehicleId::Uav, Payload::UavBeacon { vl, .. }) if inside(vl.x, vl.y) => Ok(()),
            (VehicleId::Ugv(_), Payload::UgvStatus { pos, vel, .. })
                if inside(pos.x, pos.y)
                    && vel.x.is_finite()
                    && vel.y.is_finite()
                    && vel.norm() <= 2.0 * self.s.ugv.body.max_speed_mps =>
            {
                Ok(())
            }
            (VehicleId::Uav, Payload::UavBeacon { .. }) | (VehicleId::Ugv(_), Payload::UgvStatus { .. }) => Err((
                "implausible_message",
                format!("{p:?} is not finite or outside the arena"),
            )),
            (_, Payload::User { bytes, .. }) => {
                let size = self.s.radio.user_payload_bytes;
                if size == 0 {
                    Err((
                        "user_message",
                        "radio.user_payload_bytes is 0: this scenario carries no user messages".to_string(),
                    ))
                } else if bytes[size.min(bytes.len())..].iter().any(|&b| b != 0) {
                    Err((
                        "user_message",
                        format!("bytes beyond radio.user_payload_bytes ({size}) must be zero: {bytes:?}"),
                    ))
                } else {
                    Ok(())
                }
            }
            _ => Err(("message_kind", format!("{id} may not send {p:?}"))),
        }
    }

    fn broadcast(&mut self, from: VehicleId, p: Payload) {
        if let (VehicleId::Uav, Payload::UavBeacon { on_target, .. }) = (from, p) {
            self.uav_on_target = on_target;
        }
        if let (VehicleId::Ugv(k), Payload::UgvStatus { phase, .. }) = (from, p) {
            if let Some(u) = self.ugvs.get_mut(k as usize) {
                u.phase = phase;
            }
        }
        let class = match from {
            VehicleId::Uav => LinkClass::UavToUgv,
            VehicleId::Ugv(_) => LinkClass::UgvToUgv,
        };
        let (fx, fy) = match from {
            VehicleId::Uav => (self.uav.pos.x, self.uav.pos.y),
            VehicleId::Ugv(k) => self
                .ugvs
                .get(k as usize)
                .map_or((f64::NAN, f64::NAN), |u| (u.state.x_m, u.state.y_m)),
        };
        // a byzantine vehicle's message says what the lie says, to every recipient
        let told = if self.lies.any() {
            self.lies.tell(from, self.t_s(), p)
        } else {
            None
        };
        let sent_before = self.radio.sent(class);
        // Stored once; each recipient's copy is a reference to it.
        let msg = self.radio.post(from.index(), self.tick, told.unwrap_or(p));
        let ranged = self.radio.uses_distance(class);
        let recipients = self.ugvs.iter().enumerate().filter_map(|(k, u)| {
            let to = VehicleId::Ugv(k as u16);
            if to == from || !u.alive {
                return None;
            }
            let d = if ranged {
                [u.state.x_m - fx, u.state.y_m - fy]
            } else {
                // (no range anywhere: the distance decides nothing)
                [0.0; 2]
            };
            Some((to.index(), d))
        });
        self.radio.send_all(class, msg, recipients);
        self.radio.end_post(msg);
        if told.is_some() {
            let copies = self.radio.sent(class) - sent_before;
            self.radio.count_lies(class, copies);
        }
    }

    /// Integrates one control period, checks contacts and the formation. Returns the end
    /// reason when the run is over.
    fn advance(&mut self) -> Option<EndReason> {
        let h = self.dt_s / self.substeps as f64;
        let t = self.t_s();
        let timeout_ticks = (self.s.ugv.body.command_timeout_s / self.dt_s).round() as u64;
        let ugv_cmds: Vec<UgvCommand> = self
            .ugvs
            .iter()
            .enumerate()
            .map(|(k, u)| {
                let id = VehicleId::Ugv(k as u16);
                let fresh = self.tick - self.last_cmd_tick[id.index() as usize] <= timeout_ticks;
                let c = if u.alive && fresh { u.cmd } else { UgvCommand::STOP };
                self.faults.actuate_ugv(id, t, c, &self.s.ugv.body)
            })
            .collect();
        let rotors = self.faults.actuate_uav(t, self.uav_rotors);
        for _ in 0..self.substeps {
            if self.uav_alive {
                self.uav = quadrotor::step_rk4(&self.s.uav.body, &self.uav, rotors, h);
                if self.uav.pos.z < 0.0 {
                    self.uav.pos.z = 0.0;
                    self.uav.vel = Vector3::zeros();
                }
            }
            for (u, c) in self.ugvs.iter_mut().zip(&ugv_cmds) {
                u.state = unicycle::step_exact(&u.state, *c, h);
                u.applied = *c;
            }
            self.check_contacts();
        }
        self.tick += 1;
        self.update_digest();
        self.apply_schedule();
        if self.faults.failure().is_some() {
            return Some(EndReason::Failed);
        }
        self.evaluate();
        let t = self.t_s();
        if self.formation.ok && self.overlaps == 0 {
            let since = *self.ok_since.get_or_insert(t);
            if self.s.time.stop_on_formation && t - since >= self.s.time.hold_s - 1e-9 {
                return Some(EndReason::Formation);
            }
        } else {
            self.ok_since = None;
        }
        if t >= self.s.time.time_limit_s - 1e-9 {
            self.check_stall(t);
            self.note_stuck_at_the_end(t);
            return Some(EndReason::TimeLimit);
        }
        if self.check_stall(t) {
            return Some(EndReason::Stalled);
        }
        None
    }

    /// Where vehicle `i` (dense index) is.
    fn position(&self, i: usize) -> Vector3<f64> {
        match i {
            0 => self.uav.pos,
            k => self
                .ugvs
                .get(k - 1)
                .map_or(Vector3::zeros(), |u| Vector3::new(u.state.x_m, u.state.y_m, 0.0)),
        }
    }

    /// Whether vehicle `i` is done: the UAV once it said it hovers on T, a UGV once it
    /// parked; a dead vehicle is done too (it can make no progress).
    fn done(&self, i: usize) -> bool {
        match i {
            0 => !self.uav_alive || self.uav_on_target,
            k => self
                .ugvs
                .get(k - 1)
                .is_none_or(|u| !u.alive || u.phase == Phase::Parked),
        }
    }

    /// Each vehicle's goal now, and its distance to it.
    fn goals(&self) -> Vec<(Goal, f64)> {
        let t = Vector2::new(self.s.target.x_m, self.s.target.y_m);
        let uav = Vector2::new(self.uav.pos.x, self.uav.pos.y);
        let pos: Vec<Vector2<f64>> = self
            .ugvs
            .iter()
            .filter(|u| u.alive)
            .map(|u| Vector2::new(u.state.x_m, u.state.y_m))
            .collect();
        let slot = swarm_model::metrics::slot_distances(t, self.s.target.d_t_m, &pos);
        let mut out = Vec::with_capacity(self.n_vehicles());
        out.push(match self.done(0) {
            true => (Goal::Done, 0.0),
            false => (Goal::Target, (uav - t).norm()),
        });
        // (a live UGV's rank among the live ones is its index in `pos` and `slot`)
        let mut rank = 0;
        for (k, u) in self.ugvs.iter().enumerate() {
            let r = rank;
            rank += usize::from(u.alive);
            let here = Vector2::new(u.state.x_m, u.state.y_m);
            let g = if self.done(k + 1) {
                (Goal::Done, 0.0)
            } else {
                match u.phase {
                    Phase::Waiting | Phase::Halted => (Goal::None, 0.0),
                    Phase::Approach if !self.uav_on_target => {
                        (Goal::Leader, ((here - uav).norm() - self.s.target.d_t_m).max(0.0))
                    }
                    _ => (Goal::Slot { alive: pos.len() }, slot.get(r).copied().unwrap_or(0.0)),
                }
            };
            out.push(g);
        }
        out
    }

    /// Stall detection: a vehicle that is not done makes progress when it comes
    /// [`STALL_PROGRESS_M`] closer to its goal than it has ever been (the UAV to T, a UGV
    /// to V_L's neighbourhood on its approach, then to its slot), or gets a new goal (a
    /// phase, a death that moves the slots). Moving is not progress: a vehicle that
    /// oscillates or circles comes back no closer. When none of them has progressed for
    /// `time.stall_timeout_s` (and there is one), the run is stalled: nothing will change
    /// any more (a deadlock, a slot nobody reaches, every UGV halted, a vehicle that
    /// backs off and comes back for ever).
    fn check_stall(&mut self, t: f64) -> bool {
        // Stalled: no vehicle that is not done has made progress for the timeout. One
        // that progresses keeps the run going, whatever the others do (regression: UGVs
        // waiting for a UAV still on its way were declared stalled while it flew).
        let timeout = self.s.time.stall_timeout_s;
        let mut waiting = Vec::new();
        for (i, (goal, d)) in self.goals().into_iter().enumerate() {
            let p = &mut self.progress[i];
            if goal == Goal::Done {
                *p = Progress {
                    goal,
                    best_m: 0.0,
                    since_s: t,
                };
                continue;
            }
            if goal == Goal::None {
                // (waiting for V_L, or halted: no progress of its own to make)
                p.goal = goal;
                waiting.push(i);
            } else if goal != p.goal || d < p.best_m - STALL_PROGRESS_M {
                *p = Progress {
                    goal,
                    best_m: d,
                    since_s: t,
                };
                self.last_progress_s = t;
            } else {
                waiting.push(i);
            }
        }
        if waiting.is_empty() || t - self.last_progress_s < timeout - 1e-9 {
            return false;
        }
        // (each stuck vehicle's own last progress is in `stalled`)
        if waiting.iter().any(|&i| t - self.progress[i].since_s < timeout - 1e-9) {
            return false;
        }
        self.stalled = self.stuck(t, &waiting);
        true
    }

    /// The vehicles of `waiting` without progress for the stall timeout at `t`: who,
    /// where, in which phase, since when.
    fn stuck(&self, t: f64, waiting: &[usize]) -> Vec<crate::metrics::Stuck> {
        let timeout = self.s.time.stall_timeout_s;
        waiting
            .iter()
            .filter(|&&i| t - self.progress[i].since_s >= timeout - 1e-9)
            .map(|&i| {
                let at = self.position(i);
                crate::metrics::Stuck {
                    vehicle: VehicleId::from_index(i as u16).name(),
                    since_s: self.progress[i].since_s,
                    phase: (i > 0).then(|| self.ugvs[i - 1].phase.name().to_string()),
                    x_m: at.x,
                    y_m: at.y,
                }
            })
            .collect()
    }

    /// At the time limit: the vehicles that had stopped progressing (the others were
    /// still at it, or done).
    fn note_stuck_at_the_end(&mut self, t: f64) {
        let waiting: Vec<usize> = (0..self.progress.len())
            .filter(|&i| self.progress[i].goal != Goal::Done)
            .collect();
        self.stalled = self.stuck(t, &waiting);
    }

    /// Adds the bits of every body's state and applied command to the run's digest.
    fn update_digest(&mut self) {
        let b = &mut self.digest_buf;
        b.clear();
        let mut put = |v: f64| b.extend_from_slice(&v.to_bits().to_le_bytes());
        let q = &self.uav;
        for v in [q.pos, q.vel, q.att, q.att_rate] {
            v.iter().for_each(|x| put(*x));
        }
        self.uav_rotors.iter().for_each(|x| put(*x));
        for u in &self.ugvs {
            for x in [
                u.state.x_m,
                u.state.y_m,
                u.state.heading_rad,
                u.applied.u1_mps,
                u.applied.u2_radps,
            ] {
                put(x);
            }
        }
        b.push(self.uav_alive as u8);
        b.extend(self.ugvs.iter().map(|u| u.alive as u8));
        b.extend_from_slice(&self.tick.to_le_bytes());
        self.digest.update(b);
    }

    /// Contacts and the smallest gap, after every physics substep. Below
    /// [`SWEEP_MIN_UGVS`] UGVs every pair is checked; above, a sort-and-sweep on x checks
    /// only the UGV pairs close enough to matter, with exactly the same results (figures,
    /// overlap counts and contact flags bit for bit; see [`World::check_contacts_sweep`]).
    fn check_contacts(&mut self) {
        let n = self.ugvs.len();
        let nb = n + self.s.obstacles.len();
        // The sweep needs a finite smallest gap and no UGV pair in contact now.
        let sweep = n >= SWEEP_MIN_UGVS && self.min_gap_m.is_finite() && self.ugv_pairs_in_contact == 0;
        if !sweep {
            for i in 0..n {
                for j in (i + 1)..nb {
                    self.check_pair(i, j);
                }
            }
        } else {
            self.check_contacts_sweep();
        }
    }

    /// The sort-and-sweep check. A UGV pair changes something only when its gap falls below
    /// max(min_gap_m, 0): a new smallest gap or a contact (no UGV pair is in contact on
    /// entry, so a pair not checked keeps the `false` flag the full check would give it).
    /// Such a pair's centres are at most `reach` apart in x and in y (with a margin far
    /// above rounding), so sorting by x and stopping at `reach` finds every one of them;
    /// each is evaluated by the same [`World::check_pair`] as the full check, and the
    /// results do not depend on the order of the pairs. UGV–obstacle pairs are all checked.
    fn check_contacts_sweep(&mut self) {
        let r = self.s.ugv.body.radius_m;
        let n = self.ugvs.len();
        let nb = n + self.s.obstacles.len();
        let reach = (self.min_gap_m.max(0.0) + 2.0 * r) * (1.0 + 1e-9) + 1e-9;
        let mut order = std::mem::take(&mut self.sweep_order);
        sort_by_x(&mut order, &self.ugvs);
        // False for NaN too: NaN or infinite coordinates stop or skip here; their gap would
        // be NaN or infinite, which changes nothing in the full check either.
        let within = |d: f64| d <= reach;
        for (a, &(xa, ia)) in order.iter().enumerate() {
            for &(xb, ib) in &order[a + 1..] {
                if !within(xb - xa) {
                    break;
                }
                if within((self.ugvs[ia].state.y_m - self.ugvs[ib].state.y_m).abs()) {
                    self.check_pair(ia.min(ib), ia.max(ib));
                }
            }
        }
        self.sweep_order = order;
        for i in 0..n {
            for j in n..nb {
                self.check_pair(i, j);
            }
        }
    }

    /// One pair of bodies, UGV `i` and body `j` > `i` (a UGV, or obstacle `j - n`).
    fn check_pair(&mut self, i: usize, j: usize) {
        let r = self.s.ugv.body.radius_m;
        let n = self.ugvs.len();
        let nb = n + self.s.obstacles.len();
        let pi = Vector2::new(self.ugvs[i].state.x_m, self.ugvs[i].state.y_m);
        let (pj, rj) = if j < n {
            (Vector2::new(self.ugvs[j].state.x_m, self.ugvs[j].state.y_m), r)
        } else {
            let o = &self.s.obstacles[j - n];
            (Vector2::new(o.x_m, o.y_m), o.radius_m)
        };
        let gap = (pi - pj).norm() - r - rj;
        if gap < self.min_gap_m {
            self.min_gap_m = gap;
        }
        let c = &mut self.in_contact[i * nb + j];
        let was = *c;
        if gap < 0.0 {
            if !*c {
                *c = true;
                self.overlaps += 1;
            }
        } else {
            *c = false;
        }
        if j < n && was != *c {
            if *c {
                self.ugv_pairs_in_contact += 1;
            } else {
                self.ugv_pairs_in_contact -= 1;
            }
        }
    }

    fn evaluate(&mut self) {
        let truths: Vec<UgvTruth> = self
            .ugvs
            .iter()
            .filter(|u| u.alive)
            .map(|u| UgvTruth {
                pos: Vector2::new(u.state.x_m, u.state.y_m),
                heading_rad: u.state.heading_rad,
                u1_mps: u.applied.u1_mps,
                u2_radps: u.applied.u2_radps,
            })
            .collect();
        self.formation = metrics::formation(
            Vector2::new(self.s.target.x_m, self.s.target.y_m),
            self.s.target.d_t_m,
            Vector2::new(self.uav.pos.x, self.uav.pos.y),
            self.uav.vel.norm(),
            &truths,
            &self.s.thresholds,
        );
    }

    pub fn formation(&self) -> &Formation {
        &self.formation
    }

    /// Keeps a record of every radio copy sent from now on (a recording asks for it).
    pub fn set_radio_log(&mut self, on: bool) {
        self.radio.set_logging(on);
    }

    /// Moves the radio copies recorded since the last call to `out`.
    pub fn take_radio_log(&mut self, out: &mut Vec<crate::radio::CopyRecord>) {
        self.radio.take_log(out);
    }

    /// The radio's counters so far, by link class (as metrics.json's `links`).
    pub fn link_stats(&self) -> BTreeMap<String, crate::radio::LinkStats> {
        self.radio.stats()
    }

    /// A UGV's coordination phase as it last said (None for the UAV).
    pub fn phase(&self, id: VehicleId) -> Option<Phase> {
        match id {
            VehicleId::Uav => None,
            VehicleId::Ugv(k) => self.ugvs.get(k as usize).map(|u| u.phase),
        }
    }

    /// The UAV's true state and the rotor speeds in force.
    pub fn uav(&self) -> (&QuadState, [f64; 4]) {
        (&self.uav, self.uav_rotors)
    }

    /// Whether this tick is one of trajectory.csv's sampling ticks.
    pub fn is_sampling_tick(&self) -> bool {
        self.tick.is_multiple_of(self.traj_every)
    }

    /// Faults applied, deadlines missed and rejections, in order, so far.
    pub fn events(&self) -> &[crate::faults::EventRecord] {
        self.faults.events()
    }

    /// Every vehicle's state now as a trajectory row (whatever the tick).
    pub fn rows_now(&self, out: &mut Vec<TrajectoryRow>) {
        let t = self.t_s();
        out.push(TrajectoryRow {
            t_s: t,
            id: VehicleId::Uav,
            pos: self.uav.pos,
            heading_rad: self.uav.att.z,
            speed_mps: self.uav.vel.norm(),
            turn_radps: self.uav.att_rate.z,
            phase: None,
            alive: self.uav_alive,
        });
        for (k, u) in self.ugvs.iter().enumerate() {
            out.push(TrajectoryRow {
                t_s: t,
                id: VehicleId::Ugv(k as u16),
                pos: Vector3::new(u.state.x_m, u.state.y_m, 0.0),
                heading_rad: u.state.heading_rad,
                speed_mps: u.applied.u1_mps,
                turn_radps: u.applied.u2_radps,
                phase: Some(u.phase),
                alive: u.alive,
            });
        }
    }

    /// Trajectory rows of every vehicle, when this tick is a sampling tick.
    pub fn trajectory_rows(&self, out: &mut Vec<TrajectoryRow>) {
        if self.is_sampling_tick() {
            self.rows_now(out);
        }
    }

    /// The outcome figures now.
    pub fn metrics(&self, mode: &str, end: EndReason) -> Metrics {
        // a fault the run ended before is said, never silently dropped
        let mut events = self.faults.events().to_vec();
        let mut not_applied = 0;
        for (id, f) in self.faults.not_applied() {
            not_applied += 1;
            events.push(crate::faults::EventRecord {
                t_s: f.at_s(),
                vehicle: id.name(),
                event: format!("{} not applied: the run ended at {:.2} s", f.name(), self.t_s()),
            });
        }
        let f = &self.formation;
        let t = self.t_s();
        let held = self
            .ok_since
            .is_some_and(|since| t - since >= self.s.time.hold_s - 1e-9);
        let success = held && self.overlaps == 0;
        Metrics {
            scenario: self.s.name.clone(),
            model: self.s.model.name().to_string(),
            seed: self.s.seed,
            mode: mode.to_string(),
            success,
            end_reason: end,
            sim_time_s: self.t_s(),
            ticks: self.tick,
            time_to_formation_s: if success { self.ok_since } else { None },
            n_ugvs: self.ugvs.len(),
            n_ugvs_alive: self.ugvs.iter().filter(|u| u.alive).count(),
            radius_error_max_m: f.radius_error_max_m,
            spacing_error_max_deg: f.spacing_error_max_deg,
            heading_error_max_deg: f.heading_error_max_deg,
            uav_hover_error_m: f.uav_hover_error_m,
            uav_speed_mps: f.uav_speed_mps,
            // (parked: standing still by the thresholds, and in the parked phase)
            all_parked: f.all_parked && self.ugvs.iter().filter(|u| u.alive).all(|u| u.phase == Phase::Parked),
            min_separation_m: self.min_gap_m,
            overlaps: self.overlaps,
            links: self.radio.stats(),
            inbox_overflow: self.inbox_overflow,
            radio_frames: self.inputs.stats,
            events,
            failure: self.faults.failure().map(str::to_string),
            stalled: self.stalled.clone(),
            faults_not_applied: not_applied,
            rejected: self.rejected.clone(),
            world_stalls: self.world_stalls.clone(),
            lies: self.lies.told(),
            cpu: BTreeMap::new(),
            state_digest: format!("{:016x}", self.digest.digest()),
            wakeups: None,
        }
    }
}

/// One tick of the world between [`World::begin_tick`] and [`Applied::advance`]: the
/// tick's inputs (gathered once), then the vehicles' answers.
pub struct Tick<'w> {
    w: &'w mut World,
}

impl<'w> Tick<'w> {
    pub fn world(&self) -> &World {
        self.w
    }
    pub fn tick(&self) -> u64 {
        self.w.tick
    }
    pub fn t_s(&self) -> f64 {
        self.w.t_s()
    }
    pub fn n_vehicles(&self) -> usize {
        self.w.n_vehicles()
    }
    /// Whether vehicle `id` got an input this tick (it is up: alive, not frozen or down).
    pub fn expects_answer(&self, id: VehicleId) -> bool {
        self.w
            .inputs
            .gathered
            .get(id.index() as usize)
            .copied()
            .unwrap_or(false)
    }
    /// Every message due to some vehicle this tick, once each.
    pub fn frame(&self) -> &[Message] {
        &self.w.inputs.frame
    }
    /// Vehicle `id`'s input of this tick as its sensed state and its inbox of references
    /// into [`Tick::frame`]; None when it is not up.
    pub fn input_refs(&self, id: VehicleId) -> Option<(OwnState, &[InboxRef])> {
        let i = id.index() as usize;
        self.expects_answer(id)
            .then(|| (self.w.inputs.own[i], self.w.inputs.inbox[i].as_slice()))
    }
    /// Vehicle `id`'s input of this tick, its inbox resolved from the frame; None when it
    /// is not up.
    pub fn input(&self, id: VehicleId) -> Option<VehicleInput> {
        let (own, refs) = self.input_refs(id)?;
        let frame = &self.w.inputs.frame;
        let mut inbox = Vec::with_capacity(refs.len());
        // (the world's own references always resolve)
        let _ = swarm_controller::resolve_inbox(
            refs.iter().copied(),
            |k| frame.get(k as usize).map(|m| Ok::<_, std::convert::Infallible>(*m)),
            &mut inbox,
        );
        Some(VehicleInput {
            tick: self.w.tick,
            t_s: self.local_t_s(id),
            own,
            inbox,
        })
    }
    /// The time vehicle `id`'s own clock reads this tick (the world's time when its clock
    /// is ideal): the time of its input.
    pub fn local_t_s(&self, id: VehicleId) -> f64 {
        let i = id.index() as usize;
        if self.w.inputs.gathered.get(i).copied().unwrap_or(false) {
            self.w.inputs.t_s[i]
        } else {
            self.w.clocks.local(i, self.w.t_s())
        }
    }
    /// Records something that happened to a vehicle this tick (a missed deadline…).
    pub fn record_event(&mut self, id: VehicleId, event: &str) {
        self.w.record_event(id, event);
    }
    /// Realtime: the world skipped `missed_ticks` periods ([`World::record_world_stall`]).
    pub fn record_world_stall(&mut self, from_s: f64, to_s: f64, missed_ticks: u64) {
        self.w.record_world_stall(from_s, to_s, missed_ticks);
    }
    /// Counts (and the first time records) a sample of vehicle `id` that was rejected.
    pub fn record_rejected(&mut self, id: VehicleId, kind: &'static str, detail: &str) {
        self.w.record_rejected(id, kind, detail);
    }
    /// Applies the answers of this tick in vehicle-index order (`answers[i]`: vehicle
    /// `i`'s, None when it gave none; the last command stays in force until the motor
    /// watchdog stops it).
    pub fn apply(self, answers: &[Option<VehicleOutput>]) -> Applied<'w> {
        for (i, a) in answers.iter().enumerate() {
            let id = VehicleId::from_index(i as u16);
            match self.w.compute_delay.get(i).copied().unwrap_or(0) {
                0 => {
                    if let Some(out) = a {
                        self.w.apply_one(id, out);
                    }
                }
                // a compute delay: this answer goes in, the one of `d` ticks ago comes out
                d => {
                    self.w.held[i].push_back(a.clone());
                    if self.w.held[i].len() > d {
                        if let Some(Some(out)) = self.w.held[i].pop_front() {
                            self.w.apply_one(id, &out);
                        }
                    }
                }
            }
        }
        Applied { w: self.w }
    }
}

/// A tick whose answers are applied: what is left is to integrate it.
pub struct Applied<'w> {
    w: &'w mut World,
}

impl Applied<'_> {
    /// Integrates the control period, checks contacts and the formation, applies the fault
    /// schedule. Returns the end reason when the run is over.
    pub fn advance(self) -> Option<EndReason> {
        self.w.advance()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_model::Vector2;

    #[test]
    fn a_vehicle_cut_off_with_its_host_is_out_of_the_run_recorded_and_no_failure() {
        let s = swarm_scenario::default_scenario();
        let mut w = World::new(&s);
        let why = "host b unreachable: no keep-alive from its agent for 2 s";
        w.vehicle_died(VehicleId::Ugv(3), &format!("{LOST_PREFIX}{why}"));
        assert!(!w.is_alive(VehicleId::Ugv(3)));
        assert!(!w.expects_answer(VehicleId::Ugv(3)));
        assert!(w.is_alive(VehicleId::Ugv(2)));
        let lost: Vec<_> = w.events().iter().filter(|e| e.event.starts_with("lost: ")).collect();
        assert_eq!(lost.len(), 1);
        assert_eq!(lost[0].event, format!("lost: {why}"));
        // a second report changes nothing
        w.vehicle_died(VehicleId::Ugv(3), &format!("{LOST_PREFIX}{why}"));
        assert_eq!(w.events().len(), 1);
        let m = w.metrics("test", EndReason::Interrupted);
        assert_eq!(m.failure, None, "a lost vehicle is no failure of the run");
        assert_eq!(m.n_ugvs_alive, s.ugvs.len() - 1);
        // whereas a death with no fault scheduled, under restart.policy = never, is one
        w.vehicle_died(VehicleId::Ugv(1), "exit status 1");
        assert!(w.metrics("test", EndReason::Interrupted).failure.is_some());
    }

    /// The sort-and-sweep contact check (from `SWEEP_MIN_UGVS` UGVs on, while no UGV pair
    /// is in contact) gives what checking every pair gives: the smallest gap bit for bit,
    /// the contacts and the overlap count, on 40 UGVs wandering a small arena with two
    /// obstacles, touching and parting.
    #[test]
    fn the_contact_sweep_finds_what_checking_every_pair_finds() {
        use rand::{Rng, SeedableRng};
        let mut s = swarm_scenario::default_scenario();
        let one = s.ugvs[0];
        s.ugvs = vec![one; 40];
        s.obstacles.truncate(0);
        for k in 0..2 {
            s.obstacles.push(swarm_model::planning::CircleObstacle {
                x_m: 3.0 * k as f64,
                y_m: 1.0,
                radius_m: 0.4,
            });
        }
        let (mut a, mut b) = (World::new(&s), World::new(&s));
        let n = a.ugvs.len();
        let nb = n + s.obstacles.len();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut pos: Vec<(f64, f64)> = (0..n)
            .map(|_| (rng.gen_range(-6.0..6.0), rng.gen_range(-6.0..6.0)))
            .collect();
        let (mut swept, mut touching) = (0, 0);
        for _ in 0..3000 {
            for (k, p) in pos.iter_mut().enumerate() {
                p.0 = (p.0 + rng.gen_range(-0.2..0.2)).clamp(-6.0, 6.0);
                p.1 = (p.1 + rng.gen_range(-0.2..0.2)).clamp(-6.0, 6.0);
                for w in [&mut a, &mut b] {
                    w.ugvs[k].state.x_m = p.0;
                    w.ugvs[k].state.y_m = p.1;
                }
            }
            swept += usize::from(a.min_gap_m.is_finite() && a.ugv_pairs_in_contact == 0);
            a.check_contacts();
            for i in 0..n {
                for j in (i + 1)..nb {
                    b.check_pair(i, j);
                }
            }
            assert_eq!(a.min_gap_m.to_bits(), b.min_gap_m.to_bits());
            assert_eq!(a.overlaps, b.overlaps);
            assert_eq!(a.in_contact, b.in_contact);
            let pairs = (0..n)
                .map(|i| b.in_contact[i * nb + i + 1..i * nb + n].iter().filter(|&&c| c).count())
                .sum::<usize>();
            assert_eq!(a.ugv_pairs_in_contact, pairs);
            touching += usize::from(pairs > 0);
        }
        assert!(swept > 100 && touching > 100, "swept {swept}, touching {touching}");
        assert!(a.overlaps > 100, "{}", a.overlaps);
    }

    /// The sweep's order, kept from substep to substep: always every UGV once, sorted by
    /// x (NaN and infinities included), whether it came nearly sorted, reversed or new.
    #[test]
    fn the_sweep_order_is_every_ugv_sorted_by_x_whatever_it_started_from() {
        use rand::{Rng, SeedableRng};
        let s = swarm_scenario::default_scenario();
        let mut w = World::new(&s);
        let one = w.ugvs[0].state;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut order = Vec::new();
        let check = |order: &[(f64, usize)], ugvs: &[UgvBody]| {
            let mut idx: Vec<usize> = order.iter().map(|e| e.1).collect();
            idx.sort_unstable();
            assert_eq!(idx, (0..ugvs.len()).collect::<Vec<_>>(), "every UGV once");
            for e in order {
                assert_eq!(e.0.to_bits(), ugvs[e.1].state.x_m.to_bits(), "its current x");
            }
            assert!(order.windows(2).all(|p| p[0].0.total_cmp(&p[1].0).is_le()), "sorted");
        };
        for n in [1usize, 2, 17, 300] {
            w.ugvs = (0..n)
                .map(|_| UgvBody {
                    state: one,
                    ..w.ugvs[0]
                })
                .collect();
            for k in 0..n {
                w.ugvs[k].state.x_m = rng.gen_range(-50.0..50.0);
            }
            for step in 0..200 {
                match step % 50 {
                    // a shuffle: reversed order
                    13 => {
                        for k in 0..n {
                            w.ugvs[k].state.x_m = -(k as f64);
                        }
                    }
                    // figures no UGV should have, sorted all the same
                    29 => {
                        w.ugvs[0].state.x_m = f64::NAN;
                        w.ugvs[n - 1].state.x_m = f64::NEG_INFINITY;
                    }
                    // small moves (a substep's)
                    _ => {
                        for u in &mut w.ugvs {
                            if u.state.x_m.is_finite() {
                                u.state.x_m += rng.gen_range(-0.05..0.05);
                            } else {
                                u.state.x_m = rng.gen_range(-50.0..50.0);
                            }
                        }
                    }
                }
                sort_by_x(&mut order, &w.ugvs);
                check(&order, &w.ugvs);
            }
        }
    }

    #[test]
    fn a_broadcast_is_written_once_into_the_frame_and_referenced_by_each_recipient() {
        let mut s = swarm_scenario::default_scenario();
        s.radio.ugv_to_ugv.delay_s = 0.0;
        s.radio.ugv_to_ugv.loss = 0.0;
        let mut w = World::new(&s);
        let n = w.n_vehicles();
        let status = Payload::UgvStatus {
            pos: Vector2::new(1.0, 2.0),
            vel: Vector2::zeros(),
            phase: Phase::Approach,
        };
        let out = VehicleOutput {
            command: Command::Ugv(UgvCommand::STOP),
            outbox: vec![status],
        };
        let mut answers = vec![None; n];
        answers[VehicleId::Ugv(0).index() as usize] = Some(out);
        let applied = w.begin_tick().apply(&answers);
        assert_eq!(
            applied.w.radio.messages_in_flight(),
            1,
            "one stored message for all recipients"
        );
        applied.advance();
        let tick = w.begin_tick();
        assert_eq!(tick.frame().len(), 1, "written once");
        let mut refs = 0;
        for i in 1..n as u16 {
            let id = VehicleId::from_index(i);
            let (_, inbox) = tick.input_refs(id).unwrap();
            if id == VehicleId::Ugv(0) {
                assert!(inbox.is_empty());
                continue;
            }
            assert_eq!(inbox.len(), 1, "{id:?}");
            assert_eq!(inbox[0].frame_index, 0);
            refs += 1;
            let input = tick.input(id).unwrap();
            assert_eq!(input.inbox[0].payload, status);
            assert_eq!(input.inbox[0].sender, VehicleId::Ugv(0).index());
        }
        assert_eq!(refs, n - 2);
        assert_eq!(w.radio.messages_in_flight(), 0, "freed once every copy was taken");
        let m = w.metrics("test", EndReason::Interrupted);
        assert_eq!(
            m.radio_frames,
            FrameStats {
                frames: 1,
                messages: 1,
                copies: (n - 2) as u64,
                max_messages: 1
            }
        );
    }
}
