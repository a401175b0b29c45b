//! Wire types of swarm: every sample that crosses a process boundary, as `#[repr(C)]`,
//! `ZeroCopySend`, fixed-size, with a versioned `#[type_name]` and units in the field
//! names, plus the service names and the lossless conversions to and from the model's
//! types (so a lockstep run over iceoryx2 is bit-for-bit the in-process run).
//!
//! Services of one run (all under the run's own iceoryx2 prefix):
//!
//! | service | pattern | payload | who |
//! |---|---|---|---|
//! | `swarm/radio` | publish-subscribe | [`FrameHeader`] + `[WireRadio]` frame | world → every vehicle |
//! | `swarm/in/<i>` | publish-subscribe | [`InHeader`] + `[WireRef]` inbox | world → vehicle i |
//! | `swarm/in/<i>` | event | tick ready / [`EVENT_STOP`] | world → vehicle i |
//! | `swarm/out/<i mod 16>` | publish-subscribe | [`OutHeader`] + `[WireRadio]` outbox | vehicle i → world ([`output_service`]) |
//! | `swarm/out` | event | reply ready | every vehicle → world |

use iceoryx2::prelude::*;
use swarm_controller::{Command, InboxRef, Message, OwnState, VehicleInput, VehicleOutput};
use swarm_model::quadrotor::QuadState;
use swarm_model::radio::{Delivery, Payload, Phase};
use swarm_model::unicycle::{UgvCommand, UgvState};
use swarm_model::{Vector2, Vector3};

/// Event id of "a new input is ready" / "a reply is ready".
pub const EVENT_DATA: usize = 0;
/// Event id by which the world tells a vehicle to stop.
pub const EVENT_STOP: usize = 1;

pub fn input_service(index: u16) -> String {
    format!("swarm/in/{index}")
}
/// The reply-ready event of every vehicle, and the stem of the output shards' names.
pub const OUTPUT_SERVICE: &str = "swarm/out";
/// How many publish-subscribe services the vehicles' replies are spread over: vehicle
/// `i` publishes on shard `i mod OUTPUT_SHARDS` ([`output_service`]). iceoryx2 0.10's
/// subscriber looks for a sample at every publisher from the first on each receive, so
/// one service for all made the world's collection of N replies O(N²) (at N = 256 about
/// 60 % of its 0.35 ms a tick, docs/BENCHMARKS.md); shards keep each look short.
pub const OUTPUT_SHARDS: u16 = 16;

/// The output shard of vehicle `index`.
pub fn output_shard(index: u16) -> u16 {
    index % OUTPUT_SHARDS
}

/// The publish-subscribe service vehicle `index` sends its replies on.
pub fn output_service(index: u16) -> String {
    format!("{OUTPUT_SERVICE}/{}", output_shard(index))
}

/// The radio frame: every message due to some vehicle at a tick, written once for all.
pub const FRAME_SERVICE: &str = "swarm/radio";

/// `OutHeader::tick` of a restarted vehicle's first sample: "I am connected again".
pub const TICK_HELLO: u64 = u64::MAX;

/// [`OutHeader::flags`] of a hello: this vehicle waits for its lockstep inputs on the
/// run's wake-up barrier (`swarm_ipc::barrier`) and counts its replies there, so the world
/// sends it no input event and expects no reply event from it. A vehicle whose hello
/// lacks it (a Python vehicle, any other client) gets and sends events as before.
pub const HELLO_BARRIER: u32 = 1;

/// What kind of body a state or command belongs to.
pub const KIND_UAV: u32 = 1;
pub const KIND_UGV: u32 = 2;

/// Radio payload kinds.
pub const RADIO_UAV_BEACON: u32 = 1;
pub const RADIO_UGV_STATUS: u32 = 2;
/// A user controller's message: `flag` is its tag, `data` its opaque block
/// ([`USER_PAYLOAD_MAX`] bytes, little-endian in the four f64 words' bits).
pub const RADIO_USER: u32 = 3;
pub use swarm_model::radio::USER_PAYLOAD_MAX;

/// The opaque block of a user message in the four words of [`WireRadio::data`].
pub fn user_words(bytes: &[u8; USER_PAYLOAD_MAX]) -> [f64; 4] {
    let mut w = [0.0; 4];
    for (k, chunk) in bytes.chunks_exact(8).enumerate() {
        let mut b = [0u8; 8];
        b.copy_from_slice(chunk);
        w[k] = f64::from_bits(u64::from_le_bytes(b));
    }
    w
}

/// The inverse of [`user_words`] (bit for bit).
pub fn user_bytes(words: &[f64; 4]) -> [u8; USER_PAYLOAD_MAX] {
    let mut out = [0u8; USER_PAYLOAD_MAX];
    for (k, w) in words.iter().enumerate() {
        out[8 * k..8 * k + 8].copy_from_slice(&w.to_bits().to_le_bytes());
    }
    out
}

/// One radio message on the wire (sent or delivered).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("swarm.WireRadio.v1")]
pub struct WireRadio {
    pub sender: u32,
    /// [`RADIO_UAV_BEACON`] or [`RADIO_UGV_STATUS`].
    pub kind: u32,
    pub sent_s: f64,
    pub delivered_s: f64,
    /// Beacon: V_L x, y (m). Status: x, y (m), vx, vy (m/s).
    pub data: [f64; 4],
    /// Beacon: on-target (0/1). Status: phase.
    pub flag: u32,
    pub _pad: u32,
}

/// One message of a vehicle's inbox: a reference into the tick's radio frame (the
/// content is written once per tick for all recipients) and this copy's arrival time.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("swarm.WireRef.v1")]
pub struct WireRef {
    /// Index into the frame of the same tick.
    pub frame_index: u32,
    pub _pad: u32,
    pub delivered_s: f64,
}

/// Header of a radio frame; its messages (each once, `delivered_s` unused) follow as
/// the slice payload. Published once per tick that has a message due, before the inputs.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("swarm.FrameHeader.v1")]
pub struct FrameHeader {
    pub tick: u64,
    pub sent_mono_ns: u64,
    pub n_messages: u32,
    pub _pad: u32,
}

/// Header of the world's sample to one vehicle; the inbox ([`WireRef`]s into the radio
/// frame of the same tick) follows as the slice payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("swarm.InHeader.v2")]
pub struct InHeader {
    pub tick: u64,
    pub t_s: f64,
    /// Monotonic clock (ns) when the world sent it, for latency figures.
    pub sent_mono_ns: u64,
    /// [`KIND_UAV`] or [`KIND_UGV`].
    pub kind: u32,
    /// Number of valid inbox references in the slice.
    pub n_inbox: u32,
    /// UAV: pos (m), vel (m/s), att φ θ ψ (rad), att rates (rad/s). UGV: x, y (m), heading (rad).
    pub state: [f64; 12],
}

/// Header of a vehicle's reply; its outbox follows as the slice payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("swarm.OutHeader.v2")]
pub struct OutHeader {
    pub tick: u64,
    pub sent_mono_ns: u64,
    /// Dense vehicle index.
    pub vehicle: u32,
    pub kind: u32,
    pub n_outbox: u32,
    /// The hello's flags ([`HELLO_BARRIER`]); 0 in every other sample.
    pub flags: u32,
    /// UAV: rotor speeds (rad/s). UGV: u1 (m/s), u2 (rad/s), 0, 0.
    pub command: [f64; 4],
    /// The hello's proof of identity: the token the supervisor gave this vehicle's
    /// process ([`TOKEN_ENV`]); zero in every other sample.
    pub token: Token,
}

/// A vehicle's identity token: 128 random bits that the supervisor draws for each
/// vehicle of a run and hands only to the process it starts for it (and to the world).
/// A hello without it is refused: knowing a run's service names is not enough to speak
/// as one of its vehicles.
pub type Token = [u64; 2];

/// The environment variable that gives a vehicle process its [`Token`] (32 hex digits,
/// [`token_hex`]). The environment of a process is readable by its own user only.
pub const TOKEN_ENV: &str = "SWARM_VEHICLE_TOKEN";

/// The environment variable that gives the world every vehicle's [`Token`], in vehicle
/// order, separated by commas.
pub const TOKENS_ENV: &str = "SWARM_VEHICLE_TOKENS";

/// A token as 32 lower-case hex digits.
pub fn token_hex(t: &Token) -> String {
    format!("{:016x}{:016x}", t[0], t[1])
}

/// Why a token does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    #[error("a vehicle token is 32 hex digits, not {0:?}")]
    Malformed(String),
    #[error("the token list holds {got} tokens for {expected} vehicles")]
    Count { got: usize, expected: usize },
}

/// The inverse of [`token_hex`]; an all-zero token (the mark of "no token") is refused.
pub fn parse_token(s: &str) -> Result<Token, TokenError> {
    let bad = || TokenError::Malformed(s.chars().take(40).collect());
    if s.len() != 32 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad());
    }
    let hi = u64::from_str_radix(&s[..16], 16).map_err(|_| bad())?;
    let lo = u64::from_str_radix(&s[16..], 16).map_err(|_| bad())?;
    if hi == 0 && lo == 0 {
        return Err(bad());
    }
    Ok([hi, lo])
}

/// The world's list of tokens ([`TOKENS_ENV`]) for a run of `n_vehicles`.
pub fn parse_tokens(s: &str, n_vehicles: usize) -> Result<Vec<Token>, TokenError> {
    let tokens = s.split(',').map(parse_token).collect::<Result<Vec<_>, _>>()?;
    if tokens.len() != n_vehicles {
        return Err(TokenError::Count {
            got: tokens.len(),
            expected: n_vehicles,
        });
    }
    Ok(tokens)
}

pub fn encode_payload(sender: u16, sent_s: f64, delivered_s: f64, p: &Payload) -> WireRadio {
    match *p {
        Payload::UavBeacon { vl, on_target } => WireRadio {
            sender: sender as u32,
            kind: RADIO_UAV_BEACON,
            sent_s,
            delivered_s,
            data: [vl.x, vl.y, 0.0, 0.0],
            flag: u32::from(on_target),
            _pad: 0,
        },
        Payload::UgvStatus { pos, vel, phase } => WireRadio {
            sender: sender as u32,
            kind: RADIO_UGV_STATUS,
            sent_s,
            delivered_s,
            data: [pos.x, pos.y, vel.x, vel.y],
            flag: phase as u32,
            _pad: 0,
        },
        Payload::User { tag, bytes } => WireRadio {
            sender: sender as u32,
            kind: RADIO_USER,
            sent_s,
            delivered_s,
            data: user_words(&bytes),
            flag: tag,
            _pad: 0,
        },
    }
}

/// Why a sample from another process does not decode: it is rejected and counted, never
/// read as some default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("unknown body kind {0} (expected {KIND_UAV} = UAV or {KIND_UGV} = UGV)")]
    BodyKind(u32),
    #[error("unknown radio payload kind {0}")]
    PayloadKind(u32),
    #[error("unknown mission phase {0}")]
    Phase(u32),
    #[error("the header counts {said} entries, the sample holds {held}")]
    Count { said: u32, held: usize },
    #[error("inbox reference {index} points outside the tick's frame of {len} messages")]
    Reference { index: u32, len: usize },
    #[error("the radio frame of the tick is missing")]
    NoFrame,
}

impl DecodeError {
    /// A short stable name of the kind of error (metrics.json keys).
    pub fn kind(&self) -> &'static str {
        match self {
            DecodeError::BodyKind(_) => "body_kind",
            DecodeError::PayloadKind(_) => "payload_kind",
            DecodeError::Phase(_) => "phase",
            DecodeError::Count { .. } => "count",
            DecodeError::Reference { .. } => "reference",
            DecodeError::NoFrame => "no_frame",
        }
    }
}

pub fn decode_payload(w: &WireRadio) -> Result<Payload, DecodeError> {
    match w.kind {
        RADIO_UAV_BEACON => Ok(Payload::UavBeacon {
            vl: Vector2::new(w.data[0], w.data[1]),
            on_target: w.flag != 0,
        }),
        RADIO_UGV_STATUS => Ok(Payload::UgvStatus {
            pos: Vector2::new(w.data[0], w.data[1]),
            vel: Vector2::new(w.data[2], w.data[3]),
            phase: u8::try_from(w.flag)
                .ok()
                .and_then(Phase::from_u8)
                .ok_or(DecodeError::Phase(w.flag))?,
        }),
        RADIO_USER => Ok(Payload::User {
            tag: w.flag,
            bytes: user_bytes(&w.data),
        }),
        k => Err(DecodeError::PayloadKind(k)),
    }
}

/// A frame message as the world stored it.
pub fn decode_message(w: &WireRadio) -> Result<Message, DecodeError> {
    Ok(Message {
        sender: w.sender as u16,
        sent_s: w.sent_s,
        payload: decode_payload(w)?,
    })
}

pub fn encode_delivery(d: &Delivery) -> WireRadio {
    encode_payload(d.sender, d.sent_s, d.delivered_s, &d.payload)
}

pub fn decode_delivery(w: &WireRadio) -> Result<Delivery, DecodeError> {
    Ok(Delivery {
        sender: w.sender as u16,
        sent_s: w.sent_s,
        delivered_s: w.delivered_s,
        payload: decode_payload(w)?,
    })
}

/// A frame message on the wire.
pub fn encode_message(m: &Message) -> WireRadio {
    encode_payload(m.sender, m.sent_s, 0.0, &m.payload)
}

pub fn encode_ref(r: &InboxRef) -> WireRef {
    WireRef {
        frame_index: r.frame_index,
        _pad: 0,
        delivered_s: r.delivered_s,
    }
}

/// Fills an input header for tick `tick` with `n_inbox` references (the inbox is written
/// separately into the slice).
pub fn encode_input_header(tick: u64, t_s: f64, own: &OwnState, n_inbox: usize, sent_mono_ns: u64) -> InHeader {
    let mut state = [0.0; 12];
    let kind = match own {
        OwnState::Uav(s) => {
            state[0..3].copy_from_slice(s.pos.as_slice());
            state[3..6].copy_from_slice(s.vel.as_slice());
            state[6..9].copy_from_slice(s.att.as_slice());
            state[9..12].copy_from_slice(s.att_rate.as_slice());
            KIND_UAV
        }
        OwnState::Ugv(s) => {
            state[0] = s.x_m;
            state[1] = s.y_m;
            state[2] = s.heading_rad;
            KIND_UGV
        }
    };
    InHeader {
        tick,
        t_s,
        sent_mono_ns,
        kind,
        n_inbox: n_inbox as u32,
        state,
    }
}

/// A vehicle's input rebuilt from the wire, and what of its inbox was lost.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedInput {
    pub input: VehicleInput,
    /// Inbox entries that gave no delivery (a missing frame, a bad reference, a message
    /// that does not decode), and the first reason.
    pub lost: usize,
    pub first_error: Option<DecodeError>,
}

/// Rebuilds the vehicle's input from a header, its inbox references and the frame of the
/// same tick (`None`: no frame for the tick). The state must decode; inbox entries that do
/// not are counted in [`DecodedInput::lost`], never guessed.
pub fn decode_input(h: &InHeader, inbox: &[WireRef], frame: Option<&[WireRadio]>) -> Result<DecodedInput, DecodeError> {
    decode_input_into(h, inbox, frame, Vec::new())
}

/// [`decode_input`] into `deliveries` (emptied first), so that a vehicle can hand back
/// the previous input's inbox and decode without an allocation per step.
pub fn decode_input_into(
    h: &InHeader,
    inbox: &[WireRef],
    frame: Option<&[WireRadio]>,
    mut deliveries: Vec<swarm_model::radio::Delivery>,
) -> Result<DecodedInput, DecodeError> {
    deliveries.clear();
    let s = &h.state;
    let own = match h.kind {
        KIND_UAV => OwnState::Uav(QuadState {
            pos: Vector3::new(s[0], s[1], s[2]),
            vel: Vector3::new(s[3], s[4], s[5]),
            att: Vector3::new(s[6], s[7], s[8]),
            att_rate: Vector3::new(s[9], s[10], s[11]),
        }),
        KIND_UGV => OwnState::Ugv(UgvState {
            x_m: s[0],
            y_m: s[1],
            heading_rad: s[2],
        }),
        k => return Err(DecodeError::BodyKind(k)),
    };
    let said = h.n_inbox as usize;
    let n = said.min(inbox.len());
    let mut lost = said - n;
    let mut first_error = (lost > 0).then_some(DecodeError::Count {
        said: h.n_inbox,
        held: inbox.len(),
    });
    deliveries.reserve(n);
    if n > 0 {
        match frame {
            None => {
                lost += n;
                first_error.get_or_insert(DecodeError::NoFrame);
            }
            Some(frame) => {
                let refs = inbox[..n].iter().map(|r| InboxRef {
                    frame_index: r.frame_index,
                    delivered_s: r.delivered_s,
                });
                if let Err((bad, e)) = swarm_controller::resolve_inbox(
                    refs,
                    |k| frame.get(k as usize).map(decode_message),
                    &mut deliveries,
                ) {
                    lost += bad;
                    first_error.get_or_insert(match e {
                        swarm_controller::ResolveError::Missing(index) => DecodeError::Reference {
                            index,
                            len: frame.len(),
                        },
                        swarm_controller::ResolveError::Decode(e) => e,
                    });
                }
            }
        }
    }
    Ok(DecodedInput {
        input: VehicleInput {
            tick: h.tick,
            t_s: h.t_s,
            own,
            inbox: deliveries,
        },
        lost,
        first_error,
    })
}

pub fn encode_output_header(vehicle: u16, tick: u64, out: &VehicleOutput, sent_mono_ns: u64) -> OutHeader {
    let (kind, command) = match out.command {
        Command::Uav(r) => (KIND_UAV, r),
        Command::Ugv(c) => (KIND_UGV, [c.u1_mps, c.u2_radps, 0.0, 0.0]),
    };
    OutHeader {
        tick,
        sent_mono_ns,
        vehicle: vehicle as u32,
        kind,
        n_outbox: out.outbox.len() as u32,
        flags: 0,
        command,
        token: [0; 2],
    }
}

/// A vehicle's answer rebuilt from the wire. Anything that does not decode rejects the
/// whole answer (the world counts and records it).
pub fn decode_output(h: &OutHeader, outbox: &[WireRadio]) -> Result<VehicleOutput, DecodeError> {
    let command = match h.kind {
        KIND_UAV => Command::Uav(h.command),
        KIND_UGV => Command::Ugv(UgvCommand {
            u1_mps: h.command[0],
            u2_radps: h.command[1],
        }),
        k => return Err(DecodeError::BodyKind(k)),
    };
    if h.n_outbox as usize != outbox.len() {
        return Err(DecodeError::Count {
            said: h.n_outbox,
            held: outbox.len(),
        });
    }
    Ok(VehicleOutput {
        command,
        outbox: outbox.iter().map(decode_payload).collect::<Result<_, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_goes_through_its_hex_and_back_and_nothing_else_parses() {
        let t = [0x0123_4567_89ab_cdef, 0xfedc_ba98_7654_3210];
        assert_eq!(parse_token(&token_hex(&t)), Ok(t));
        for bad in [
            "",
            "0123",
            &"0".repeat(32),
            &"g".repeat(32),
            &"a".repeat(33),
            "+123456789abcdef0123456789abcdef",
        ] {
            assert!(parse_token(bad).is_err(), "{bad:?} parsed");
        }
        let list = format!("{},{}", token_hex(&t), token_hex(&[1, 2]));
        assert_eq!(parse_tokens(&list, 2), Ok(vec![t, [1, 2]]));
        assert_eq!(parse_tokens(&list, 3), Err(TokenError::Count { got: 2, expected: 3 }));
    }

    #[test]
    fn every_vehicle_has_one_output_shard_and_the_shards_are_even() {
        for n in [1usize, 2, 5, 15, 16, 17, 31, 64, 256, 257, 1000] {
            let shards = n.min(OUTPUT_SHARDS as usize);
            let mut count = vec![0usize; shards];
            for i in 0..n as u16 {
                let k = output_shard(i) as usize;
                assert!(k < shards, "vehicle {i} of {n} on shard {k} of {shards}");
                assert_eq!(output_service(i), format!("swarm/out/{k}"));
                count[k] += 1;
            }
            for (k, c) in count.iter().enumerate() {
                assert!(c.abs_diff(n / shards) <= 1, "shard {k} of a run of {n}: {c} vehicles");
                assert!(*c > 0, "shard {k} of a run of {n} is empty");
            }
        }
    }

    #[test]
    fn conversions_are_lossless() {
        let d = Delivery {
            sender: 3,
            sent_s: 0.1 + 0.2,
            delivered_s: 1.0 / 3.0,
            payload: Payload::UgvStatus {
                pos: Vector2::new(1.0e-7, -3.25),
                vel: Vector2::new(0.1, std::f64::consts::PI),
                phase: Phase::ToSlot,
            },
        };
        assert_eq!(decode_delivery(&encode_delivery(&d)), Ok(d));
        let b = Delivery {
            payload: Payload::UavBeacon {
                vl: Vector2::new(2.0, 1.0),
                on_target: true,
            },
            ..d
        };
        assert_eq!(decode_delivery(&encode_delivery(&b)), Ok(b));
        let input = VehicleInput {
            tick: 7,
            t_s: 0.14,
            own: OwnState::Uav(QuadState {
                pos: Vector3::new(1.0, 2.0, 3.0),
                vel: Vector3::new(0.1, 0.2, 0.3),
                att: Vector3::new(0.01, -0.02, 0.03),
                att_rate: Vector3::new(1e-9, 2e-9, 3e-9),
            }),
            inbox: vec![d, b],
        };
        let h = encode_input_header(input.tick, input.t_s, &input.own, 2, 0);
        // the frame holds each message once; the inbox refers to it (here in reverse)
        let frame: Vec<WireRadio> = input.inbox.iter().rev().map(encode_delivery).collect();
        let refs: Vec<WireRef> = input
            .inbox
            .iter()
            .enumerate()
            .map(|(k, d)| WireRef {
                frame_index: (input.inbox.len() - 1 - k) as u32,
                _pad: 0,
                delivered_s: d.delivered_s,
            })
            .collect();
        let got = decode_input(&h, &refs, Some(&frame)).unwrap();
        assert_eq!((got.input, got.lost, got.first_error), (input.clone(), 0, None));
        // decoding into the previous step's inbox gives the same, nothing of it left over
        let stale = vec![b, b, d];
        let reused = decode_input_into(&h, &refs, Some(&frame), stale).unwrap();
        assert_eq!(reused.input, input);
        let short = decode_input(&h, &refs, Some(&frame[..1])).unwrap();
        assert_eq!(short.lost, 1);
        assert_eq!(short.first_error, Some(DecodeError::Reference { index: 1, len: 1 }));
        let none = decode_input(&h, &refs, None).unwrap();
        assert_eq!((none.lost, none.first_error), (2, Some(DecodeError::NoFrame)));
        let out = VehicleOutput {
            command: Command::Ugv(UgvCommand {
                u1_mps: 0.3,
                u2_radps: -0.7,
            }),
            outbox: vec![d.payload],
        };
        let oh = encode_output_header(2, 7, &out, 0);
        let w: Vec<WireRadio> = out.outbox.iter().map(|p| encode_payload(2, 0.0, 0.0, p)).collect();
        assert_eq!(decode_output(&oh, &w), Ok(out));
    }

    #[test]
    fn what_does_not_decode_is_an_error_never_a_default() {
        // (unknown payload kinds were dropped, unknown phases read as Waiting, any kind
        // but the UAV's decoded as a UGV)
        let status = Payload::UgvStatus {
            pos: Vector2::zeros(),
            vel: Vector2::zeros(),
            phase: Phase::Parked,
        };
        let mut w = encode_payload(1, 0.0, 0.0, &status);
        w.flag = 9;
        assert_eq!(decode_payload(&w), Err(DecodeError::Phase(9)));
        w.kind = 77;
        assert_eq!(decode_payload(&w), Err(DecodeError::PayloadKind(77)));
        let out = VehicleOutput {
            command: Command::Ugv(UgvCommand::STOP),
            outbox: vec![],
        };
        let mut oh = encode_output_header(2, 7, &out, 0);
        oh.kind = 3;
        assert_eq!(decode_output(&oh, &[]), Err(DecodeError::BodyKind(3)));
        oh.kind = KIND_UGV;
        oh.n_outbox = 2;
        assert_eq!(decode_output(&oh, &[]), Err(DecodeError::Count { said: 2, held: 0 }));
        oh.n_outbox = 1;
        assert_eq!(decode_output(&oh, &[w]), Err(DecodeError::PayloadKind(77)));
        let mut ih = encode_input_header(1, 0.02, &OwnState::Ugv(UgvState::default()), 0, 0);
        ih.kind = 0;
        assert_eq!(decode_input(&ih, &[], None), Err(DecodeError::BodyKind(0)));
    }
}
