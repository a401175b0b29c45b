//! The messages of a recording: the records of swarm's own channels (serde, JSON), the
//! Foxglove well-known messages the scene is drawn with, and the JSON Schema of each
//! channel's messages.
//!
//! Floats that come from a vehicle ([`OutputRec`]) may be anything a process sent, NaN
//! included: they are [`Num`]s, written as a JSON number when finite and as the string
//! `"NaN"`, `"inf"` or `"-inf"` otherwise, so a recording never loses or invents one.
//! Every finite float is written so that it reads back bit for bit (serde_json's
//! shortest round-trip form, parsed with `float_roundtrip`).

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::borrow::Cow;
use swarm_controller::{Command, OwnState, VehicleInput, VehicleOutput};
use swarm_model::radio::{Delivery, Payload, Phase, USER_PAYLOAD_MAX};
use swarm_model::unicycle::{UgvCommand, UgvState};
use swarm_model::{Vector2, Vector3};

/// A float from another process: finite as a number, else spelled out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl Serialize for Num {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            F(f64),
            S(String),
        }
        match Raw::deserialize(d)? {
            Raw::F(v) => Ok(Num(v)),
            Raw::S(s) => match s.as_str() {
                "NaN" => Ok(Num(f64::NAN)),
                "inf" => Ok(Num(f64::INFINITY)),
                "-inf" => Ok(Num(f64::NEG_INFINITY)),
                _ => Err(serde::de::Error::custom(format!("not a number: {s:?}"))),
            },
        }
    }
}

fn nums<const N: usize>(a: [f64; N]) -> [Num; N] {
    a.map(Num)
}
fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A vehicle's own sensed state as its controller got it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OwnRec {
    Uav {
        pos_m: [f64; 3],
        vel_mps: [f64; 3],
        att_rad: [f64; 3],
        att_rate_radps: [f64; 3],
    },
    Ugv {
        x_m: f64,
        y_m: f64,
        heading_rad: f64,
    },
}

/// A radio message's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PayloadRec {
    UavBeacon {
        vl_m: [Num; 2],
        on_target: bool,
    },
    UgvStatus {
        pos_m: [Num; 2],
        vel_mps: [Num; 2],
        phase: String,
    },
    User {
        tag: u32,
        bytes: Vec<u8>,
    },
}

/// One message in a vehicle's inbox.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeliveryRec {
    pub sender: String,
    pub sent_s: f64,
    pub delivered_s: f64,
    pub payload: PayloadRec,
}

/// `/vehicle/<name>/input`: everything one vehicle's controller got for one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputRec {
    pub tick: u64,
    pub t_s: f64,
    /// The controller was (re)built on this input: a restart (false on the first input
    /// of the run, which the controller is built before).
    pub rebuilt: bool,
    pub own: OwnRec,
    pub inbox: Vec<DeliveryRec>,
}

/// A vehicle's actuator command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CommandRec {
    Uav { rotors_radps: [Num; 4] },
    Ugv { u1_mps: Num, u2_radps: Num },
}

/// `/vehicle/<name>/output`: what one vehicle answered for one step, as the world got it
/// (before its checks).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputRec {
    pub tick: u64,
    pub t_s: f64,
    pub command: CommandRec,
    pub outbox: Vec<PayloadRec>,
}

/// `/vehicle/<name>/state`: a body's true state (the world's), at trajectory.csv's rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateRec {
    pub t_s: f64,
    pub pos_m: [f64; 3],
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    pub speed_mps: f64,
    pub turn_radps: f64,
    /// A UGV's coordination phase (none for the UAV).
    pub phase: Option<String>,
    pub alive: bool,
}

/// `/formation`: the formation figures (SPEC "Success") after a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationRec {
    pub t_s: f64,
    pub radius_error_max_m: f64,
    pub spacing_error_max_deg: f64,
    pub heading_error_max_deg: f64,
    pub uav_hover_error_m: f64,
    pub uav_speed_mps: f64,
    pub all_parked: bool,
    pub ok: bool,
}

/// `/radio/sent` (every copy) and `/radio/dropped` (the dropped ones): one radio copy
/// from a sender to one recipient and what became of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CopyRec<'a> {
    pub t_s: f64,
    pub link: Cow<'a, str>,
    pub sender: Cow<'a, str>,
    pub recipient: Cow<'a, str>,
    pub kind: Cow<'a, str>,
    /// The metrics.json counter it was dropped under (`dropped_loss`…), none when it is
    /// on its way.
    pub dropped: Option<Cow<'a, str>>,
    /// When it arrives (none when dropped).
    pub delivered_s: Option<f64>,
    /// Copies on their way (2 when duplicated).
    pub copies: u8,
}

/// `/radio/stats`: the radio's counters so far (metrics.json's `links`), at
/// trajectory.csv's rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioStatsRec {
    pub t_s: f64,
    pub links: std::collections::BTreeMap<String, swarm_world::radio::LinkStats>,
}

/// `/radio/delivered`: a message handed to its recipient (in that step's input).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeliveredRec<'a> {
    pub t_s: f64,
    pub sender: Cow<'a, str>,
    pub recipient: Cow<'a, str>,
    pub kind: Cow<'a, str>,
    pub sent_s: f64,
    pub delivered_s: f64,
}

/// The name recordings give a payload's kind.
pub fn payload_kind(p: &Payload) -> &'static str {
    match p {
        Payload::UavBeacon { .. } => "uav_beacon",
        Payload::UgvStatus { .. } => "ugv_status",
        Payload::User { .. } => "user",
    }
}

/// Phase by the name [`Phase::name`] gives it.
pub fn phase_by_name(name: &str) -> Option<Phase> {
    [
        Phase::Waiting,
        Phase::Approach,
        Phase::Surround,
        Phase::ToSlot,
        Phase::Parked,
        Phase::Halted,
    ]
    .into_iter()
    .find(|p| p.name() == name)
}

impl From<&Payload> for PayloadRec {
    fn from(p: &Payload) -> Self {
        match *p {
            Payload::UavBeacon { vl, on_target } => PayloadRec::UavBeacon {
                vl_m: nums([vl.x, vl.y]),
                on_target,
            },
            Payload::UgvStatus { pos, vel, phase } => PayloadRec::UgvStatus {
                pos_m: nums([pos.x, pos.y]),
                vel_mps: nums([vel.x, vel.y]),
                phase: phase.name().to_string(),
            },
            Payload::User { tag, bytes } => PayloadRec::User {
                tag,
                bytes: bytes.to_vec(),
            },
        }
    }
}

impl PayloadRec {
    /// The payload this record holds.
    pub fn to_payload(&self) -> Result<Payload, String> {
        Ok(match self {
            PayloadRec::UavBeacon { vl_m, on_target } => Payload::UavBeacon {
                vl: Vector2::new(vl_m[0].0, vl_m[1].0),
                on_target: *on_target,
            },
            PayloadRec::UgvStatus { pos_m, vel_mps, phase } => Payload::UgvStatus {
                pos: Vector2::new(pos_m[0].0, pos_m[1].0),
                vel: Vector2::new(vel_mps[0].0, vel_mps[1].0),
                phase: phase_by_name(phase).ok_or_else(|| format!("unknown phase {phase:?}"))?,
            },
            PayloadRec::User { tag, bytes } => {
                if bytes.len() != USER_PAYLOAD_MAX {
                    return Err(format!(
                        "a user message holds {USER_PAYLOAD_MAX} bytes, this one {}",
                        bytes.len()
                    ));
                }
                let mut b = [0u8; USER_PAYLOAD_MAX];
                b.copy_from_slice(bytes);
                Payload::User { tag: *tag, bytes: b }
            }
        })
    }
}

impl InputRec {
    pub fn new(input: &VehicleInput, rebuilt: bool) -> Self {
        let own = match &input.own {
            OwnState::Uav(q) => OwnRec::Uav {
                pos_m: v3(&q.pos),
                vel_mps: v3(&q.vel),
                att_rad: v3(&q.att),
                att_rate_radps: v3(&q.att_rate),
            },
            OwnState::Ugv(u) => OwnRec::Ugv {
                x_m: u.x_m,
                y_m: u.y_m,
                heading_rad: u.heading_rad,
            },
        };
        InputRec {
            tick: input.tick,
            t_s: input.t_s,
            rebuilt,
            own,
            inbox: input
                .inbox
                .iter()
                .map(|d| DeliveryRec {
                    sender: swarm_model::VehicleId::from_index(d.sender).name(),
                    sent_s: d.sent_s,
                    delivered_s: d.delivered_s,
                    payload: PayloadRec::from(&d.payload),
                })
                .collect(),
        }
    }

    /// The input this record holds, as the controller got it.
    pub fn to_input(&self) -> Result<VehicleInput, String> {
        let own = match &self.own {
            OwnRec::Uav {
                pos_m,
                vel_mps,
                att_rad,
                att_rate_radps,
            } => OwnState::Uav(swarm_model::quadrotor::QuadState {
                pos: Vector3::from(*pos_m),
                vel: Vector3::from(*vel_mps),
                att: Vector3::from(*att_rad),
                att_rate: Vector3::from(*att_rate_radps),
            }),
            OwnRec::Ugv { x_m, y_m, heading_rad } => OwnState::Ugv(UgvState {
                x_m: *x_m,
                y_m: *y_m,
                heading_rad: *heading_rad,
            }),
        };
        let mut inbox = Vec::with_capacity(self.inbox.len());
        for d in &self.inbox {
            let sender = swarm_model::VehicleId::parse(&d.sender)
                .ok_or_else(|| format!("unknown sender {:?}", d.sender))?
                .index();
            inbox.push(Delivery {
                sender,
                sent_s: d.sent_s,
                delivered_s: d.delivered_s,
                payload: d.payload.to_payload()?,
            });
        }
        Ok(VehicleInput {
            tick: self.tick,
            t_s: self.t_s,
            own,
            inbox,
        })
    }
}

impl OutputRec {
    pub fn new(tick: u64, t_s: f64, out: &VehicleOutput) -> Self {
        OutputRec {
            tick,
            t_s,
            command: match out.command {
                Command::Uav(r) => CommandRec::Uav { rotors_radps: nums(r) },
                Command::Ugv(UgvCommand { u1_mps, u2_radps }) => CommandRec::Ugv {
                    u1_mps: Num(u1_mps),
                    u2_radps: Num(u2_radps),
                },
            },
            outbox: out.outbox.iter().map(PayloadRec::from).collect(),
        }
    }

    /// Every figure of the answer as (field, value) in a fixed order, floats as their bits
    /// (for a bit-for-bit comparison that names the first field that differs).
    pub fn fields(&self) -> Vec<(String, Field)> {
        let mut f = Vec::new();
        match &self.command {
            CommandRec::Uav { rotors_radps } => {
                f.push(("command.kind".into(), Field::Text("uav".into())));
                for (i, r) in rotors_radps.iter().enumerate() {
                    f.push((format!("command.rotors_radps[{i}]"), Field::Float(r.0)));
                }
            }
            CommandRec::Ugv { u1_mps, u2_radps } => {
                f.push(("command.kind".into(), Field::Text("ugv".into())));
                f.push(("command.u1_mps".into(), Field::Float(u1_mps.0)));
                f.push(("command.u2_radps".into(), Field::Float(u2_radps.0)));
            }
        }
        f.push(("outbox.len".into(), Field::Int(self.outbox.len() as i64)));
        for (i, p) in self.outbox.iter().enumerate() {
            let k = format!("outbox[{i}]");
            match p {
                PayloadRec::UavBeacon { vl_m, on_target } => {
                    f.push((format!("{k}.kind"), Field::Text("uav_beacon".into())));
                    f.push((format!("{k}.vl_m[0]"), Field::Float(vl_m[0].0)));
                    f.push((format!("{k}.vl_m[1]"), Field::Float(vl_m[1].0)));
                    f.push((format!("{k}.on_target"), Field::Int(i64::from(*on_target))));
                }
                PayloadRec::UgvStatus { pos_m, vel_mps, phase } => {
                    f.push((format!("{k}.kind"), Field::Text("ugv_status".into())));
                    f.push((format!("{k}.pos_m[0]"), Field::Float(pos_m[0].0)));
                    f.push((format!("{k}.pos_m[1]"), Field::Float(pos_m[1].0)));
                    f.push((format!("{k}.vel_mps[0]"), Field::Float(vel_mps[0].0)));
                    f.push((format!("{k}.vel_mps[1]"), Field::Float(vel_mps[1].0)));
                    f.push((format!("{k}.phase"), Field::Text(phase.clone())));
                }
                PayloadRec::User { tag, bytes } => {
                    f.push((format!("{k}.kind"), Field::Text("user".into())));
                    f.push((format!("{k}.tag"), Field::Int(i64::from(*tag))));
                    f.push((format!("{k}.bytes"), Field::Text(format!("{bytes:02x?}"))));
                }
            }
        }
        f
    }
}

/// One figure of an answer, compared bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub enum Field {
    Float(f64),
    Int(i64),
    Text(String),
}

impl Field {
    /// Bit-for-bit equality (two NaNs with the same bits are equal; 0.0 and -0.0 are not).
    pub fn same(&self, o: &Field) -> bool {
        match (self, o) {
            (Field::Float(a), Field::Float(b)) => a.to_bits() == b.to_bits(),
            _ => self == o,
        }
    }
}

impl std::fmt::Display for Field {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Field::Float(v) => write!(f, "{v:?} (bits {:016x})", v.to_bits()),
            Field::Int(v) => write!(f, "{v}"),
            Field::Text(v) => write!(f, "{v}"),
        }
    }
}

// ---- Foxglove's well-known messages (JSON encoding), the parts swarm fills in, as
// plain structs (serialised straight into the recording's buffer, no JSON tree).

/// `foxglove.Time`: sim time as `{sec, nsec}`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u64,
}

impl Time {
    pub fn from_ns(t_ns: u64) -> Self {
        Time {
            sec: t_ns / 1_000_000_000,
            nsec: t_ns % 1_000_000_000,
        }
    }
    pub const ZERO: Time = Time { sec: 0, nsec: 0 };
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct V3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for V3 {
    fn from(p: [f64; 3]) -> Self {
        V3 {
            x: p[0],
            y: p[1],
            z: p[2],
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quat {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quat {
    pub const IDENTITY: Quat = Quat {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
    /// From roll, pitch, yaw (Z-Y-X, the thesis's convention).
    pub fn from_euler(roll: f64, pitch: f64, yaw: f64) -> Self {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        Quat {
            x: sr * cp * cy - cr * sp * sy,
            y: cr * sp * cy + sr * cp * sy,
            z: cr * cp * sy - sr * sp * cy,
            w: cr * cp * cy + sr * sp * sy,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pose {
    pub position: V3,
    pub orientation: Quat,
}

impl Pose {
    pub fn at(p: [f64; 3], q: Quat) -> Self {
        Pose {
            position: p.into(),
            orientation: q,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

pub const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

#[derive(Debug, Clone, Serialize)]
pub struct KeyValue<'a> {
    pub key: &'a str,
    pub value: &'a str,
}

#[derive(Debug, Clone, Serialize)]
pub struct Arrow {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

/// `foxglove.CubePrimitive` / `foxglove.SpherePrimitive`.
#[derive(Debug, Clone, Serialize)]
pub struct Solid {
    pub pose: Pose,
    pub size: V3,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize)]
pub struct Cylinder {
    pub pose: Pose,
    pub size: V3,
    pub bottom_scale: f64,
    pub top_scale: f64,
    pub color: Color,
}

/// `foxglove.LinePrimitive` (`type` 0: a strip through the points).
#[derive(Debug, Clone, Serialize)]
pub struct Line<'a> {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: &'a [V3],
    pub color: Color,
    pub colors: [Color; 0],
    pub indices: [u32; 0],
}

#[derive(Debug, Clone, Serialize)]
pub struct Label<'a> {
    pub pose: Pose,
    pub billboard: bool,
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: &'a str,
}

/// `foxglove.SceneEntity`.
#[derive(Debug, Clone, Serialize)]
pub struct Entity<'a> {
    pub timestamp: Time,
    pub frame_id: &'a str,
    pub id: &'a str,
    /// Zero: until replaced (same id) or deleted.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValue<'a>>,
    pub arrows: Vec<Arrow>,
    pub cubes: Vec<Solid>,
    pub spheres: Vec<Solid>,
    pub cylinders: Vec<Cylinder>,
    pub lines: Vec<Line<'a>>,
    pub triangles: [u8; 0],
    pub texts: Vec<Label<'a>>,
    pub models: [u8; 0],
}

impl<'a> Entity<'a> {
    pub fn new(t_ns: u64, id: &'a str) -> Self {
        Entity {
            timestamp: Time::from_ns(t_ns),
            frame_id: "world",
            id,
            lifetime: Time::ZERO,
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: [],
            texts: Vec::new(),
            models: [],
        }
    }
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Clone, Serialize)]
pub struct SceneUpdate<'a> {
    pub deletions: [u8; 0],
    pub entities: &'a [Entity<'a>],
}

/// `foxglove.FrameTransform`.
#[derive(Debug, Clone, Serialize)]
pub struct FrameTransform<'a> {
    pub timestamp: Time,
    pub parent_frame_id: &'a str,
    pub child_frame_id: &'a str,
    pub translation: V3,
    pub rotation: Quat,
}

/// `foxglove.FrameTransforms`.
#[derive(Debug, Clone, Serialize)]
pub struct FrameTransforms<'a> {
    pub transforms: &'a [FrameTransform<'a>],
}

/// `foxglove.Log`.
#[derive(Debug, Clone, Serialize)]
pub struct Log<'a> {
    pub timestamp: Time,
    pub level: u8,
    pub message: &'a str,
    pub name: &'a str,
    pub file: &'a str,
    pub line: u32,
}

/// Foxglove `Log.level`.
#[derive(Debug, Clone, Copy)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}

// ---- JSON Schemas.

fn obj(props: Value, required: &[&str]) -> Value {
    json!({ "type": "object", "properties": props, "required": required })
}

fn num() -> Value {
    json!({ "type": "number" })
}

fn num_or_spelled() -> Value {
    json!({ "oneOf": [ { "type": "number" }, { "type": "string", "enum": ["NaN", "inf", "-inf"] } ] })
}

fn arr(items: Value, n: usize) -> Value {
    json!({ "type": "array", "items": items, "minItems": n, "maxItems": n })
}

fn time_schema() -> Value {
    obj(
        json!({ "sec": { "type": "integer", "minimum": 0 }, "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 } }),
        &["sec", "nsec"],
    )
}

fn vec3_schema() -> Value {
    obj(json!({ "x": num(), "y": num(), "z": num() }), &["x", "y", "z"])
}

fn pose_schema() -> Value {
    obj(
        json!({ "position": vec3_schema(), "orientation": obj(json!({ "x": num(), "y": num(), "z": num(), "w": num() }), &["x", "y", "z", "w"]) }),
        &["position", "orientation"],
    )
}

fn color_schema() -> Value {
    obj(
        json!({ "r": num(), "g": num(), "b": num(), "a": num() }),
        &["r", "g", "b", "a"],
    )
}

fn payload_schema() -> Value {
    json!({ "oneOf": [
        obj(json!({ "kind": { "const": "uav_beacon" }, "vl_m": arr(num_or_spelled(), 2), "on_target": { "type": "boolean" } }), &["kind", "vl_m", "on_target"]),
        obj(json!({ "kind": { "const": "ugv_status" }, "pos_m": arr(num_or_spelled(), 2), "vel_mps": arr(num_or_spelled(), 2), "phase": { "type": "string" } }), &["kind", "pos_m", "vel_mps", "phase"]),
        obj(json!({ "kind": { "const": "user" }, "tag": { "type": "integer" }, "bytes": { "type": "array", "items": { "type": "integer", "minimum": 0, "maximum": 255 } } }), &["kind", "tag", "bytes"]),
    ] })
}

/// The JSON Schema (draft 2020-12) of each schema a recording names.
pub fn json_schema(name: &str) -> Option<Value> {
    let mut v = foxglove_schema(name).or_else(|| swarm_schema(name))?;
    if let Some(o) = v.as_object_mut() {
        o.insert("$schema".into(), json!("https://json-schema.org/draft/2020-12/schema"));
        o.insert("title".into(), json!(name));
    }
    Some(v)
}

/// The schemas of Foxglove's own messages that a recording uses (as Foxglove defines
/// them: tests/js/check-mcap.mjs validates the messages against Foxglove's).
fn foxglove_schema(name: &str) -> Option<Value> {
    Some(match name {
        "foxglove.SceneUpdate" => {
            let entity_parts = json!({
                "timestamp": time_schema(), "frame_id": { "type": "string" }, "id": { "type": "string" },
                "lifetime": time_schema(), "frame_locked": { "type": "boolean" },
                "metadata": { "type": "array", "items": obj(json!({ "key": { "type": "string" }, "value": { "type": "string" } }), &["key", "value"]) },
                "arrows": { "type": "array", "items": obj(json!({ "pose": pose_schema(), "shaft_length": num(), "shaft_diameter": num(), "head_length": num(), "head_diameter": num(), "color": color_schema() }), &["pose"]) },
                "cubes": { "type": "array", "items": obj(json!({ "pose": pose_schema(), "size": vec3_schema(), "color": color_schema() }), &["pose", "size"]) },
                "spheres": { "type": "array", "items": obj(json!({ "pose": pose_schema(), "size": vec3_schema(), "color": color_schema() }), &["pose", "size"]) },
                "cylinders": { "type": "array", "items": obj(json!({ "pose": pose_schema(), "size": vec3_schema(), "bottom_scale": num(), "top_scale": num(), "color": color_schema() }), &["pose", "size"]) },
                "lines": { "type": "array", "items": obj(json!({ "type": { "type": "integer", "enum": [0, 1, 2] }, "pose": pose_schema(), "thickness": num(), "scale_invariant": { "type": "boolean" }, "points": { "type": "array", "items": vec3_schema() }, "color": color_schema(), "colors": { "type": "array", "items": color_schema() }, "indices": { "type": "array", "items": { "type": "integer" } } }), &["type", "pose", "points"]) },
                "triangles": { "type": "array" },
                "texts": { "type": "array", "items": obj(json!({ "pose": pose_schema(), "billboard": { "type": "boolean" }, "font_size": num(), "scale_invariant": { "type": "boolean" }, "color": color_schema(), "text": { "type": "string" } }), &["pose", "text"]) },
                "models": { "type": "array" },
            });
            obj(
                json!({
                    "deletions": { "type": "array", "items": obj(json!({ "timestamp": time_schema(), "type": { "type": "integer", "enum": [0, 1] }, "id": { "type": "string" } }), &["timestamp", "type", "id"]) },
                    "entities": { "type": "array", "items": obj(entity_parts, &["timestamp", "frame_id", "id"]) },
                }),
                &["deletions", "entities"],
            )
        }
        "foxglove.FrameTransforms" => obj(
            json!({ "transforms": { "type": "array", "items": obj(json!({
                "timestamp": time_schema(), "parent_frame_id": { "type": "string" }, "child_frame_id": { "type": "string" },
                "translation": vec3_schema(), "rotation": obj(json!({ "x": num(), "y": num(), "z": num(), "w": num() }), &["x", "y", "z", "w"]),
            }), &["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]) } }),
            &["transforms"],
        ),
        "foxglove.Log" => obj(
            json!({ "timestamp": time_schema(), "level": { "type": "integer", "enum": [0, 1, 2, 3, 4, 5] }, "message": { "type": "string" }, "name": { "type": "string" }, "file": { "type": "string" }, "line": { "type": "integer", "minimum": 0 } }),
            &["timestamp", "level", "message", "name", "file", "line"],
        ),
        _ => return None,
    })
}

/// The schemas of swarm's own messages.
fn swarm_schema(name: &str) -> Option<Value> {
    Some(match name {
        "swarm.VehicleInput" => obj(
            json!({
                "tick": { "type": "integer", "minimum": 0 }, "t_s": num(), "rebuilt": { "type": "boolean" },
                "own": { "oneOf": [
                    obj(json!({ "kind": { "const": "uav" }, "pos_m": arr(num(), 3), "vel_mps": arr(num(), 3), "att_rad": arr(num(), 3), "att_rate_radps": arr(num(), 3) }), &["kind", "pos_m", "vel_mps", "att_rad", "att_rate_radps"]),
                    obj(json!({ "kind": { "const": "ugv" }, "x_m": num(), "y_m": num(), "heading_rad": num() }), &["kind", "x_m", "y_m", "heading_rad"]),
                ] },
                "inbox": { "type": "array", "items": obj(json!({ "sender": { "type": "string" }, "sent_s": num(), "delivered_s": num(), "payload": payload_schema() }), &["sender", "sent_s", "delivered_s", "payload"]) },
            }),
            &["tick", "t_s", "rebuilt", "own", "inbox"],
        ),
        "swarm.VehicleOutput" => obj(
            json!({
                "tick": { "type": "integer", "minimum": 0 }, "t_s": num(),
                "command": { "oneOf": [
                    obj(json!({ "kind": { "const": "uav" }, "rotors_radps": arr(num_or_spelled(), 4) }), &["kind", "rotors_radps"]),
                    obj(json!({ "kind": { "const": "ugv" }, "u1_mps": num_or_spelled(), "u2_radps": num_or_spelled() }), &["kind", "u1_mps", "u2_radps"]),
                ] },
                "outbox": { "type": "array", "items": payload_schema() },
            }),
            &["tick", "t_s", "command", "outbox"],
        ),
        "swarm.VehicleState" => obj(
            json!({ "t_s": num(), "pos_m": arr(num(), 3), "roll_rad": num(), "pitch_rad": num(), "yaw_rad": num(), "speed_mps": num(), "turn_radps": num(), "phase": { "type": ["string", "null"] }, "alive": { "type": "boolean" } }),
            &[
                "t_s",
                "pos_m",
                "roll_rad",
                "pitch_rad",
                "yaw_rad",
                "speed_mps",
                "turn_radps",
                "phase",
                "alive",
            ],
        ),
        "swarm.Formation" => obj(
            json!({ "t_s": num(), "radius_error_max_m": num(), "spacing_error_max_deg": num(), "heading_error_max_deg": num(), "uav_hover_error_m": num(), "uav_speed_mps": num(), "all_parked": { "type": "boolean" }, "ok": { "type": "boolean" } }),
            &[
                "t_s",
                "radius_error_max_m",
                "spacing_error_max_deg",
                "heading_error_max_deg",
                "uav_hover_error_m",
                "uav_speed_mps",
                "all_parked",
                "ok",
            ],
        ),
        "swarm.RadioCopy" => obj(
            json!({ "t_s": num(), "link": { "type": "string" }, "sender": { "type": "string" }, "recipient": { "type": "string" }, "kind": { "type": "string" }, "dropped": { "type": ["string", "null"] }, "delivered_s": { "type": ["number", "null"] }, "copies": { "type": "integer", "minimum": 0, "maximum": 2 } }),
            &[
                "t_s",
                "link",
                "sender",
                "recipient",
                "kind",
                "dropped",
                "delivered_s",
                "copies",
            ],
        ),
        "swarm.RadioStats" => {
            let counters: serde_json::Map<String, Value> = [
                "sent",
                "delivered",
                "dropped",
                "dropped_loss",
                "dropped_burst",
                "dropped_range",
                "dropped_partition",
                "rate_limited",
                "duplicated",
                "reordered",
            ]
            .iter()
            .map(|k| (k.to_string(), json!({ "type": "integer", "minimum": 0 })))
            .collect();
            obj(
                json!({ "t_s": num(), "links": { "type": "object", "additionalProperties": { "type": "object", "properties": counters } } }),
                &["t_s", "links"],
            )
        }
        "swarm.RadioDelivered" => obj(
            json!({ "t_s": num(), "sender": { "type": "string" }, "recipient": { "type": "string" }, "kind": { "type": "string" }, "sent_s": num(), "delivered_s": num() }),
            &["t_s", "sender", "recipient", "kind", "sent_s", "delivered_s"],
        ),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nums_round_trip_bit_for_bit_and_spell_out_the_non_finite() {
        for v in [0.1 + 0.2, -0.0, 1e-308, f64::MAX, 2.718281828459045e-7, 5e-324] {
            let s = serde_json::to_string(&Num(v)).unwrap();
            let back: Num = serde_json::from_str(&s).unwrap();
            assert_eq!(back.0.to_bits(), v.to_bits(), "{v} → {s}");
        }
        assert_eq!(serde_json::to_string(&Num(f64::NAN)).unwrap(), "\"NaN\"");
        assert_eq!(serde_json::to_string(&Num(f64::NEG_INFINITY)).unwrap(), "\"-inf\"");
        let back: Num = serde_json::from_str("\"inf\"").unwrap();
        assert_eq!(back.0, f64::INFINITY);
        assert!(serde_json::from_str::<Num>("\"fast\"").is_err());
    }

    #[test]
    fn an_input_reads_back_as_the_input_it_was() {
        let input = VehicleInput {
            tick: 7,
            t_s: 0.14,
            own: OwnState::Ugv(UgvState {
                x_m: 1.0 / 3.0,
                y_m: -2.5,
                heading_rad: 0.7,
            }),
            inbox: vec![
                Delivery {
                    sender: 0,
                    sent_s: 0.1,
                    delivered_s: 0.12000000000000001,
                    payload: Payload::UavBeacon {
                        vl: Vector2::new(0.3, 1e-9),
                        on_target: true,
                    },
                },
                Delivery {
                    sender: 2,
                    sent_s: 0.08,
                    delivered_s: 0.1,
                    payload: Payload::User {
                        tag: 9,
                        bytes: [3; USER_PAYLOAD_MAX],
                    },
                },
            ],
        };
        let text = serde_json::to_string(&InputRec::new(&input, true)).unwrap();
        let rec: InputRec = serde_json::from_str(&text).unwrap();
        assert!(rec.rebuilt);
        assert_eq!(rec.to_input().unwrap(), input);
    }

    #[test]
    fn every_schema_a_recording_names_exists() {
        for name in [
            "foxglove.SceneUpdate",
            "foxglove.FrameTransforms",
            "foxglove.Log",
            "swarm.VehicleInput",
            "swarm.VehicleOutput",
            "swarm.VehicleState",
            "swarm.Formation",
            "swarm.RadioCopy",
            "swarm.RadioDelivered",
            "swarm.RadioStats",
        ] {
            assert!(json_schema(name).is_some(), "{name}");
        }
        assert!(json_schema("swarm.Nothing").is_none());
    }
}
