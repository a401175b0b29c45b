//! Radio messages as the onboard controllers see them: what a vehicle broadcasts and
//! what it receives (sender, send time, delivery time, payload). The world process is
//! the medium that turns the one into the other (delay, loss…).

use crate::Vector2;

/// What a vehicle puts on the air.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Payload {
    /// The UAV's ground projection (the virtual leader V_L) and whether it hovers on T.
    UavBeacon { vl: Vector2<f64>, on_target: bool },
    /// A UGV's position and velocity (the thesis: UGVs exchange position and velocity;
    /// nobody shares orientation) and its coordination phase.
    UgvStatus {
        pos: Vector2<f64>,
        vel: Vector2<f64>,
        phase: Phase,
    },
    /// A message of a user's controller: a tag of its own and an opaque block, of which
    /// the scenario's `radio.user_payload_bytes` count (the rest must be zero). Carried,
    /// delayed, lost and counted like the others.
    User { tag: u32, bytes: [u8; USER_PAYLOAD_MAX] },
}

/// The largest opaque block of a user radio message (bytes).
pub const USER_PAYLOAD_MAX: usize = 32;

/// The phases of a UGV (3.3, 4.2), plus parking and a safe stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum Phase {
    /// No V_L heard yet: stand still.
    #[default]
    Waiting = 0,
    /// (A) approach V_L as a group.
    Approach = 1,
    /// (B) surround T on the circle of radius d_T.
    Surround = 2,
    /// Moving to its slot on the circle, after the UAV's on-target broadcast.
    ToSlot = 3,
    /// Parked on the circle facing T with (2.14).
    Parked = 4,
    /// The UAV fell silent before reaching T: stopped safely.
    Halted = 5,
}

impl Phase {
    /// The name trajectory.csv uses.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Waiting => "waiting",
            Phase::Approach => "approach",
            Phase::Surround => "surround",
            Phase::ToSlot => "toslot",
            Phase::Parked => "parked",
            Phase::Halted => "halted",
        }
    }

    /// The phase numbered `v` (as `phase as u8` numbers them), if there is one.
    pub fn from_u8(v: u8) -> Option<Phase> {
        Some(match v {
            0 => Phase::Waiting,
            1 => Phase::Approach,
            2 => Phase::Surround,
            3 => Phase::ToSlot,
            4 => Phase::Parked,
            5 => Phase::Halted,
            _ => return None,
        })
    }
}

/// A message delivered to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivery {
    /// Dense vehicle index of the sender ([`crate::VehicleId::index`]).
    pub sender: u16,
    pub sent_s: f64,
    pub delivered_s: f64,
    pub payload: Payload,
}

/// The link classes of chapter 5, each with its own delay, rate and loss figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum LinkClass {
    UavToUgv,
    UgvToUgv,
}

impl LinkClass {
    pub const ALL: [LinkClass; 2] = [LinkClass::UavToUgv, LinkClass::UgvToUgv];
    pub fn name(self) -> &'static str {
        match self {
            LinkClass::UavToUgv => "uav_to_ugv",
            LinkClass::UgvToUgv => "ugv_to_ugv",
        }
    }
}
