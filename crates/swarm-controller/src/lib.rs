//! The controller interface of swarm, which is also the boundary between a vehicle and
//! the world: the one vocabulary every process of a run shares. What a vehicle receives
//! each control step ([`VehicleInput`]: its own sensed state, the radio messages
//! delivered to it, sim time), what it answers ([`VehicleOutput`]: its actuator command,
//! the messages it sends), the radio message as the world stores it once for all
//! recipients ([`Message`]) and a recipient's reference to it ([`InboxRef`]), and the
//! controller interface ([`Controller`], [`ControllerFactory`], [`BuildError`]) with the
//! thesis's two onboard controllers ([`Vehicle`]). A controller's author depends on the
//! SDK `swarm-vehicle`, which re-exports all of it.
//!
//! It sits low in the crate graph (above the pure models and the scenario, below the wire
//! types and the world), so that a vehicle process links none of the world's physics,
//! radio medium or result writing. The world's stepper, its in-process transport and the
//! vehicle process all call [`Controller::step`] on the same inputs, which is what makes a
//! lockstep run bit-for-bit the same in one process and as many.

use swarm_model::agent::{UavAgent, UgvAgent};
use swarm_model::planning::PlanError;
use swarm_model::quadrotor::QuadState;
use swarm_model::radio::{Delivery, Payload};
use swarm_model::unicycle::{UgvCommand, UgvState};
use swarm_model::{Vector2, Vector3, VehicleId};
use swarm_scenario::Scenario;

/// A vehicle's own state, as its sensors give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OwnState {
    Uav(QuadState),
    Ugv(UgvState),
}

/// A vehicle's actuator command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Rotor speeds (rad/s), (2.22).
    Uav([f64; 4]),
    /// (u1, u2), (2.1).
    Ugv(UgvCommand),
}

/// Everything one vehicle gets for one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleInput {
    pub tick: u64,
    pub t_s: f64,
    pub own: OwnState,
    pub inbox: Vec<Delivery>,
}

/// Everything one vehicle answers.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleOutput {
    pub command: Command,
    pub outbox: Vec<Payload>,
}

/// An onboard controller.
#[derive(Debug, Clone)]
pub enum Vehicle {
    Uav(Box<UavAgent>),
    Ugv(Box<UgvAgent>),
    /// Answers every input at once with a zero command and no messages (benchmarks of
    /// the IPC and the world alone).
    Trivial,
}

impl Vehicle {
    /// Builds the onboard controller of `id` from the scenario (the UAV plans its path here).
    pub fn build(s: &Scenario, id: VehicleId) -> Result<Self, PlanError> {
        Self::rejoin(s, id, 0.0, None)
    }

    /// Builds the controller of a vehicle (re)starting at `t0_s` from its body's current
    /// state `own` (a restarted process): the UAV plans from where it is; a UGV starts its
    /// reference robot at its own pose on its first step anyway.
    pub fn rejoin(s: &Scenario, id: VehicleId, t0_s: f64, own: Option<OwnState>) -> Result<Self, PlanError> {
        let target = Vector2::new(s.target.x_m, s.target.y_m);
        match id {
            VehicleId::Uav => {
                let st = match own {
                    Some(OwnState::Uav(q)) => [q.pos.x, q.pos.y, q.pos.z],
                    _ => s.uav.start_m,
                };
                let agent = UavAgent::new(
                    s.uav.agent,
                    s.uav.body,
                    Vector3::new(st[0], st[1], st[2]),
                    target,
                    &s.obstacles,
                    (
                        Vector2::new(s.arena.min_m[0], s.arena.min_m[1]),
                        Vector2::new(s.arena.max_m[0], s.arena.max_m[1]),
                    ),
                    stream_seed(s.seed, "uav/prm"),
                    t0_s,
                )?;
                Ok(Vehicle::Uav(Box::new(agent)))
            }
            VehicleId::Ugv(_) => Ok(Vehicle::Ugv(Box::new(UgvAgent::new(
                id.index(),
                s.model,
                s.target.d_t_m,
                s.ugv.agent,
                s.ugv.body,
                s.obstacles.clone(),
            )))),
        }
    }

    /// One control step.
    pub fn step(&mut self, dt_s: f64, input: &VehicleInput) -> VehicleOutput {
        let mut outbox = Vec::new();
        let command = match (self, input.own) {
            (Vehicle::Uav(a), OwnState::Uav(s)) => Command::Uav(a.step(input.t_s, dt_s, &s, &input.inbox, &mut outbox)),
            (Vehicle::Ugv(a), OwnState::Ugv(s)) => {
                Command::Ugv(a.step(input.t_s, dt_s, &s, &input.inbox, &mut outbox).cmd)
            }
            // A state of the wrong kind is a wiring bug; answer with a safe command.
            (Vehicle::Uav(_), _) => Command::Uav([0.0; 4]),
            (Vehicle::Ugv(_), _) | (Vehicle::Trivial, OwnState::Ugv(_)) => Command::Ugv(UgvCommand::STOP),
            (Vehicle::Trivial, OwnState::Uav(_)) => Command::Uav([0.0; 4]),
        };
        VehicleOutput { command, outbox }
    }
}

/// How a run is timed: the one representation every crate and process uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Mode {
    /// The world is the clock: every live vehicle answers each control period before the
    /// world advances. Bit-for-bit reproducible.
    #[default]
    Lockstep,
    /// The world steps on the wall clock; each vehicle runs its own loop.
    Realtime,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A mode name that is none.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown mode `{0}` (expected lockstep or realtime)")]
pub struct UnknownMode(pub String);

impl std::str::FromStr for Mode {
    type Err = UnknownMode;
    fn from_str(s: &str) -> Result<Self, UnknownMode> {
        match s {
            "lockstep" => Ok(Mode::Lockstep),
            "realtime" => Ok(Mode::Realtime),
            _ => Err(UnknownMode(s.to_string())),
        }
    }
}

/// A posted radio message: its content, stored once for all its recipients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Message {
    /// Dense vehicle index of the sender.
    pub sender: u16,
    pub sent_s: f64,
    pub payload: Payload,
}

/// A reference to one message of a tick's frame, as a vehicle's inbox holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InboxRef {
    /// Index into the tick's frame.
    pub frame_index: u32,
    /// When this copy arrived (the recipient's own delay).
    pub delivered_s: f64,
}

/// How many messages a vehicle's receive queue holds per control step (the size of the
/// inbox slice on the wire, and of a vehicle's outbox, too).
pub fn inbox_capacity(n_vehicles: usize) -> usize {
    4 * n_vehicles + 16
}

/// An inbox reference that points outside its tick's frame (the frame was lost or the
/// reference is corrupt): the message it stands for is not delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("inbox reference {frame_index} points outside a frame of {frame_len} messages")]
pub struct Unresolved {
    pub frame_index: u32,
    pub frame_len: usize,
}

/// Resolves an inbox of references against its tick's frame into deliveries (appended to
/// `out`, in inbox order). `lookup(i)` gives message `i` of the frame. This is the one
/// implementation every side uses (the world's in-process transport and the vehicle
/// process). References that resolve to nothing are skipped and counted: the result is
/// the number of them and the first.
pub fn resolve_inbox<E>(
    refs: impl IntoIterator<Item = InboxRef>,
    mut lookup: impl FnMut(u32) -> Option<Result<Message, E>>,
    out: &mut Vec<Delivery>,
) -> Result<(), (usize, ResolveError<E>)> {
    let mut bad = 0usize;
    let mut first = None;
    for r in refs {
        match lookup(r.frame_index) {
            Some(Ok(m)) => out.push(Delivery {
                sender: m.sender,
                sent_s: m.sent_s,
                delivered_s: r.delivered_s,
                payload: m.payload,
            }),
            Some(Err(e)) => {
                bad += 1;
                first.get_or_insert(ResolveError::Decode(e));
            }
            None => {
                bad += 1;
                first.get_or_insert(ResolveError::Missing(r.frame_index));
            }
        }
    }
    match first {
        None => Ok(()),
        Some(e) => Err((bad, e)),
    }
}

/// Why an inbox reference gave no delivery.
#[derive(Debug, Clone, PartialEq)]
pub enum ResolveError<E> {
    /// The frame holds no message at this index.
    Missing(u32),
    /// The frame's message does not decode.
    Decode(E),
}

/// A 64-bit seed for the stream `name` of a run seeded with `seed` (splitmix64 over an
/// FNV-1a hash of the name): independent streams, stable across versions.
pub fn stream_seed(seed: u64, name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = seed ^ h;
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A vehicle's onboard controller: a function of its own sensed state, the radio messages
/// it received and sim time (all in [`VehicleInput`]) to its actuator command and the
/// messages it sends ([`VehicleOutput`]). Its parameters come from the scenario when it is
/// built. Deterministic controllers keep lockstep runs bit-for-bit reproducible.
pub trait Controller {
    /// One control step of `dt_s` seconds.
    fn step(&mut self, dt_s: f64, input: &VehicleInput) -> VehicleOutput;
}

impl Controller for Vehicle {
    fn step(&mut self, dt_s: f64, input: &VehicleInput) -> VehicleOutput {
        Vehicle::step(self, dt_s, input)
    }
}

/// A controller of any kind, as the vehicle loop and the in-process runner hold it.
pub type BoxedController = Box<dyn Controller + Send>;

/// What a controller is built from.
#[derive(Debug, Clone, Copy)]
pub struct BuildContext<'a> {
    pub scenario: &'a Scenario,
    pub id: VehicleId,
    /// When it starts: 0 at the start of the run, later for a restarted vehicle.
    pub t0_s: f64,
    /// The body's state when a restarted vehicle rejoins (None at the start: the
    /// scenario's start applies).
    pub own: Option<OwnState>,
}

impl BuildContext<'_> {
    /// The `params` of the vehicle's `[controllers]` entry (by name, then by class).
    pub fn params(&self) -> Option<&toml::Table> {
        self.scenario.controller_for(self.id).map(|c| &c.params)
    }
}

/// Why a controller could not be built: a message for the user (shown as the vehicle's
/// failure) and, where there is one, the error under it.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct BuildError {
    pub message: String,
    #[source]
    pub source: Option<Box<dyn std::error::Error + Send + Sync + 'static>>,
}

impl BuildError {
    /// A reason of its own.
    pub fn new(message: impl Into<String>) -> Self {
        BuildError {
            message: message.into(),
            source: None,
        }
    }

    /// A reason with the error that caused it.
    pub fn with_source(message: impl Into<String>, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        BuildError {
            message: message.into(),
            source: Some(Box::new(source)),
        }
    }

    /// The message and every source under it, `: `-separated.
    pub fn chain(&self) -> String {
        let mut out = self.message.clone();
        let mut next = std::error::Error::source(self);
        while let Some(e) = next {
            out.push_str(": ");
            out.push_str(&e.to_string());
            next = e.source();
        }
        out
    }
}

impl From<String> for BuildError {
    fn from(message: String) -> Self {
        BuildError::new(message)
    }
}

impl From<&str> for BuildError {
    fn from(message: &str) -> Self {
        BuildError::new(message)
    }
}

impl From<PlanError> for BuildError {
    fn from(e: PlanError) -> Self {
        BuildError::with_source("cannot plan its path", e)
    }
}

/// Builds a vehicle's controller, at the start of the run and again after each restart.
/// An error is the reason, shown to the user as the vehicle's failure.
pub trait ControllerFactory {
    fn build(&mut self, ctx: &BuildContext<'_>) -> Result<BoxedController, BuildError>;
}

impl<F, E> ControllerFactory for F
where
    F: FnMut(&BuildContext<'_>) -> Result<BoxedController, E>,
    E: Into<BuildError>,
{
    fn build(&mut self, ctx: &BuildContext<'_>) -> Result<BoxedController, BuildError> {
        self(ctx).map_err(Into::into)
    }
}

/// The thesis's agents ([`Vehicle`]): the built-in controllers.
#[derive(Debug, Clone, Copy, Default)]
pub struct Builtin;

impl ControllerFactory for Builtin {
    fn build(&mut self, ctx: &BuildContext<'_>) -> Result<BoxedController, BuildError> {
        Ok(Box::new(Vehicle::rejoin(ctx.scenario, ctx.id, ctx.t0_s, ctx.own)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use swarm_model::radio::{Payload, Phase, USER_PAYLOAD_MAX};

    /// A frame of one message of each kind: a beacon, a status, a user message.
    fn frame() -> Vec<Message> {
        let mut bytes = [0u8; USER_PAYLOAD_MAX];
        bytes[..3].copy_from_slice(&[1, 2, 3]);
        vec![
            Message {
                sender: 0,
                sent_s: 1.0,
                payload: Payload::UavBeacon {
                    vl: Vector2::new(1.0, 2.0),
                    on_target: false,
                },
            },
            Message {
                sender: 2,
                sent_s: 1.1,
                payload: Payload::UgvStatus {
                    pos: Vector2::new(-3.0, 4.0),
                    vel: Vector2::new(0.5, 0.0),
                    phase: Phase::Waiting,
                },
            },
            Message {
                sender: 3,
                sent_s: 1.2,
                payload: Payload::User { tag: 0x7e7a, bytes },
            },
        ]
    }

    fn r(frame_index: u32, delivered_s: f64) -> InboxRef {
        InboxRef {
            frame_index,
            delivered_s,
        }
    }

    /// What `resolve_inbox` says: the unresolved references' count and the first.
    type Resolved = Result<(), (usize, ResolveError<String>)>;

    /// `resolve_inbox` over `frame` as the world and the vehicle look messages up.
    fn resolve(frame: &[Message], refs: &[InboxRef]) -> (Vec<Delivery>, Resolved) {
        let mut out = Vec::new();
        let r = resolve_inbox(
            refs.iter().copied(),
            |k| frame.get(k as usize).map(|m| Ok(*m)),
            &mut out,
        );
        (out, r)
    }

    #[test]
    fn every_kind_of_message_resolves_in_inbox_order_with_the_recipients_own_delivery_time() {
        let f = frame();
        // out of frame order, one message twice (a duplicated copy)
        let refs = [r(2, 1.5), r(0, 1.4), r(1, 1.3), r(2, 1.6)];
        let (out, res) = resolve(&f, &refs);
        assert_eq!(res, Ok(()));
        assert_eq!(out.len(), 4);
        for (d, rf) in out.iter().zip(&refs) {
            let m = f[rf.frame_index as usize];
            assert_eq!((d.sender, d.sent_s, d.payload), (m.sender, m.sent_s, m.payload));
            assert_eq!(d.delivered_s, rf.delivered_s);
        }
        // appended: what `out` held stays first
        let mut out = vec![out[0]];
        let kept = out[0];
        assert!(resolve_inbox([r(1, 2.0)], |k| f.get(k as usize).map(|m| Ok::<_, ()>(*m)), &mut out).is_ok());
        assert_eq!(out[0], kept);
        assert_eq!(out[1].sender, 2);
        // an empty inbox delivers nothing
        let (out, res) = resolve(&f, &[]);
        assert!(out.is_empty() && res.is_ok());
    }

    #[test]
    fn out_of_range_and_stale_references_are_skipped_and_counted_the_rest_delivered() {
        let f = frame();
        // a reference past the frame (corrupt), one far past it, and one of an earlier,
        // longer tick's frame (stale: this tick's frame has only 3 messages)
        let refs = [r(0, 1.0), r(3, 1.0), r(1, 1.0), r(u32::MAX, 1.0), r(7, 1.0), r(2, 1.0)];
        let (out, res) = resolve(&f, &refs);
        assert_eq!(out.iter().map(|d| d.sender).collect::<Vec<_>>(), [0, 2, 3]);
        assert_eq!(res, Err((3, ResolveError::Missing(3))), "the count and the first");
        // a lost frame: every reference is unresolved
        let (out, res) = resolve(&[], &refs);
        assert!(out.is_empty());
        assert_eq!(res, Err((6, ResolveError::Missing(0))));
    }

    #[test]
    fn a_message_that_does_not_decode_is_skipped_and_reported_as_such() {
        let f = frame();
        let mut out = Vec::new();
        let res = resolve_inbox(
            [r(0, 1.0), r(1, 1.0), r(5, 1.0), r(2, 1.0)],
            |k| match k {
                1 => Some(Err(format!("message {k}: a NaN position"))),
                k => f.get(k as usize).map(|m| Ok(*m)),
            },
            &mut out,
        );
        assert_eq!(out.iter().map(|d| d.sender).collect::<Vec<_>>(), [0, 3]);
        assert_eq!(
            res,
            Err((2, ResolveError::Decode("message 1: a NaN position".to_string())))
        );
    }

    #[test]
    fn a_build_error_keeps_its_source_and_says_the_whole_chain() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "weights.bin");
        let e = BuildError::with_source("cannot load the model", io);
        assert_eq!(e.to_string(), "cannot load the model");
        assert_eq!(e.chain(), "cannot load the model: weights.bin");
        let src = std::error::Error::source(&e).expect("a source");
        assert_eq!(src.to_string(), "weights.bin");
        let plain: BuildError = "goto-slot drives UGVs only".into();
        assert!(std::error::Error::source(&plain).is_none());
        assert_eq!(plain.chain(), "goto-slot drives UGVs only");
    }

    #[test]
    fn a_closure_of_any_error_into_build_error_is_a_factory() {
        let s = swarm_scenario::default_scenario();
        let ctx = BuildContext {
            scenario: &s,
            id: VehicleId::Ugv(0),
            t0_s: 0.0,
            own: None,
        };
        let mut by_string = |_: &BuildContext<'_>| -> Result<BoxedController, String> { Err("no".into()) };
        let e = ControllerFactory::build(&mut by_string, &ctx).err().expect("an error");
        assert_eq!(e.chain(), "no");
        let mut builtin = Builtin;
        assert!(builtin.build(&ctx).is_ok());
    }
}
