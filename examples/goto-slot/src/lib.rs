//! goto-slot: an example of a user's own UGV controller for swarm (docs/USAGE.md, "Your own
//! controller").
//!
//! Each UGV waits for the UAV to say it hovers on T, then the UGVs agree by consensus on
//! the rotation θ of n evenly spaced slots on the circle of d_T around T, UGV k taking slot
//! `θ + 2πk/n`: every UGV broadcasts its estimate of θ in a user radio message (tag
//! [`TAG_THETA`], the f64 in the first 8 bytes) and replaces it with the circular mean of
//! its own and the latest it heard from each neighbour. Meanwhile it drives to its slot
//! (turn towards it, forward speed ∝ distance), turns to face T and reports itself parked
//! in the thesis's status message, which the world reads for the success figures. Swarm's
//! own collision governor ([`swarm_vehicle::model::avoidance::govern`]) keeps it off
//! its neighbours.
//!
//! Parameters (`[controllers.ugv.params]`): `gain` (1/s, default 0.8), `speed_mps`
//! (default 0.4), and two test hooks: `panic_at_s` (the first process of the vehicle
//! panics at that sim time, so that the scenario's restart policy can be seen at work) and
//! `hang_at_s` (the controller stops answering at that sim time, as a controller caught in
//! an endless loop would, so that the world's deadline can be seen at work).

use swarm_vehicle::model::avoidance::{self, AvoidanceParams, Body};
use swarm_vehicle::model::radio::{Payload, Phase, USER_PAYLOAD_MAX};
use swarm_vehicle::model::unicycle::UgvCommand;
use swarm_vehicle::model::{wrap_pi, Vector2, VehicleId};
use swarm_vehicle::{
    BoxedController, BuildContext, BuildError, Builtin, Command, Controller, ControllerFactory, OwnState, VehicleInput,
    VehicleOutput,
};

/// The tag of the θ consensus message.
pub const TAG_THETA: u32 = 0x7e7a;

/// Builds the controller of a UGV from the scenario (the factory `main` hands to
/// [`swarm_vehicle::controller_main`]).
pub fn build(ctx: &BuildContext<'_>) -> Result<BoxedController, BuildError> {
    let VehicleId::Ugv(k) = ctx.id else {
        return Err("goto-slot drives UGVs only".into());
    };
    let s = ctx.scenario;
    if s.radio.user_payload_bytes < 8 {
        return Err(BuildError::new(format!(
            "needs radio.user_payload_bytes ≥ 8 for its consensus message, the scenario has {}",
            s.radio.user_payload_bytes
        )));
    }
    let param = |name: &str, default: f64| -> Result<f64, String> {
        match ctx.params().and_then(|p| p.get(name)) {
            None => Ok(default),
            Some(v) => match v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) {
                Some(x) if x.is_finite() && x > 0.0 && x <= 1e4 => Ok(x),
                _ => Err(format!("parameter `{name}` must be a number in (0, 1e4], got {v}")),
            },
        }
    };
    let known = ["gain", "speed_mps", "panic_at_s", "hang_at_s"];
    if let Some(p) = ctx.params() {
        if let Some(k) = p.keys().find(|k| !known.contains(&k.as_str())) {
            return Err(format!("unknown parameter `{k}` (known: {})", known.join(", ")).into());
        }
    }
    let gain = param("gain", 0.8)?;
    let speed = param("speed_mps", 0.4)?.min(s.ugv.body.max_speed_mps);
    // the hook fires in the vehicle's first process only, not after a restart
    let panic_at_s = match ctx.params().and_then(|p| p.get("panic_at_s")) {
        Some(_) if ctx.own.is_none() => Some(param("panic_at_s", 1.0)?),
        _ => None,
    };
    let hang_at_s = match ctx.params().and_then(|p| p.get("hang_at_s")) {
        Some(_) => Some(param("hang_at_s", 1.0)?),
        None => None,
    };
    Ok(Box::new(GotoSlot {
        hang_at_s,
        k: k as usize,
        n: s.ugvs.len(),
        d_t_m: s.target.d_t_m,
        radius_m: s.ugv.body.radius_m,
        max_turn_radps: s.ugv.body.max_turn_radps,
        gain,
        speed_mps: speed,
        avoidance: s.ugv.agent.avoidance,
        panic_at_s,
        target: None,
        theta: None,
        heard: vec![None; s.ugvs.len()],
        neighbours: vec![None; s.ugvs.len()],
        next_send_s: 0.0,
    }))
}

/// The factory of a whole run in one process (`swarm_world::run_in_process_with`):
/// goto-slot for the UGVs, the thesis's agent for the UAV.
pub fn with_thesis_uav(ctx: &BuildContext<'_>) -> Result<BoxedController, BuildError> {
    match ctx.id {
        VehicleId::Uav => Builtin.build(ctx),
        VehicleId::Ugv(_) => build(ctx),
    }
}

/// The controller of one UGV.
#[derive(Debug, Clone)]
pub struct GotoSlot {
    k: usize,
    n: usize,
    d_t_m: f64,
    radius_m: f64,
    max_turn_radps: f64,
    gain: f64,
    speed_mps: f64,
    avoidance: AvoidanceParams,
    panic_at_s: Option<f64>,
    hang_at_s: Option<f64>,
    target: Option<Vector2<f64>>,
    theta: Option<f64>,
    /// The latest θ heard from each UGV (by UGV index) and when it was sent.
    heard: Vec<Option<(f64, f64)>>,
    /// The latest position heard from each UGV.
    neighbours: Vec<Option<Vector2<f64>>>,
    next_send_s: f64,
}

fn theta_message(theta: f64) -> Payload {
    let mut bytes = [0u8; USER_PAYLOAD_MAX];
    bytes[..8].copy_from_slice(&theta.to_le_bytes());
    Payload::User { tag: TAG_THETA, bytes }
}

impl Controller for GotoSlot {
    fn step(&mut self, _dt_s: f64, input: &VehicleInput) -> VehicleOutput {
        if self.hang_at_s.is_some_and(|t| input.t_s >= t) {
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
        if self.panic_at_s.is_some_and(|t| input.t_s >= t) {
            panic!("goto-slot: panic_at_s reached at t = {} s (test hook)", input.t_s);
        }
        let OwnState::Ugv(own) = input.own else {
            return VehicleOutput {
                command: Command::Ugv(UgvCommand::STOP),
                outbox: Vec::new(),
            };
        };
        for d in &input.inbox {
            let from = d.sender as usize;
            match d.payload {
                Payload::UavBeacon { vl, on_target: true } if self.target.is_none() => self.target = Some(vl),
                Payload::User { tag: TAG_THETA, bytes } if from >= 1 && from <= self.n => {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&bytes[..8]);
                    let th = f64::from_le_bytes(b);
                    let newer = self.heard[from - 1].is_none_or(|(_, at)| d.sent_s >= at);
                    if th.is_finite() && newer {
                        self.heard[from - 1] = Some((th, d.sent_s));
                    }
                }
                Payload::UgvStatus { pos, .. } if from >= 1 && from <= self.n => {
                    self.neighbours[from - 1] = Some(pos);
                }
                _ => {}
            }
        }
        let me = Vector2::new(own.x_m, own.y_m);
        let mut outbox = Vec::new();
        let Some(t) = self.target else {
            return VehicleOutput {
                command: Command::Ugv(UgvCommand::STOP),
                outbox,
            };
        };
        let step = std::f64::consts::TAU / self.n as f64;
        // consensus on θ: the circular mean of own estimate and every neighbour's latest
        let own_guess = (me - t).y.atan2((me - t).x) - step * self.k as f64;
        let mine = self.theta.unwrap_or(own_guess);
        let (mut sx, mut sy) = (mine.cos(), mine.sin());
        for (j, h) in self.heard.iter().enumerate() {
            if let (true, Some((th, _))) = (j != self.k, h) {
                sx += th.cos();
                sy += th.sin();
            }
        }
        let theta = sy.atan2(sx);
        self.theta = Some(theta);
        let slot_a = theta + step * self.k as f64;
        let slot = t + self.d_t_m * Vector2::new(slot_a.cos(), slot_a.sin());
        let to = slot - me;
        let dist = to.norm();
        let face = (t - slot).y.atan2((t - slot).x);
        let parked = dist < 0.02 && wrap_pi(face - own.heading_rad).abs() < 0.02;
        let cmd = if dist > 0.01 {
            let along = to.y.atan2(to.x);
            let e = wrap_pi(along - own.heading_rad);
            UgvCommand {
                u1_mps: (self.gain * dist).min(self.speed_mps) * e.cos().max(0.0),
                u2_radps: (2.0 * e).clamp(-self.max_turn_radps, self.max_turn_radps),
            }
        } else {
            UgvCommand {
                u1_mps: 0.0,
                u2_radps: (2.0 * wrap_pi(face - own.heading_rad)).clamp(-self.max_turn_radps, self.max_turn_radps),
            }
        };
        let bodies: Vec<Body> = self
            .neighbours
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != self.k)
            .filter_map(|(j, p)| {
                p.map(|pos| Body {
                    pos,
                    radius_m: self.radius_m,
                    moving: true,
                    id: Some(j as u16 + 1),
                })
            })
            .collect();
        let cmd = avoidance::govern(&own, cmd, self.radius_m, &bodies, &self.avoidance);
        if input.t_s + 1e-9 >= self.next_send_s {
            self.next_send_s = input.t_s + 0.1;
            outbox.push(theta_message(theta));
            let dir = Vector2::new(own.heading_rad.cos(), own.heading_rad.sin());
            outbox.push(Payload::UgvStatus {
                pos: me,
                vel: dir * cmd.u1_mps,
                phase: if parked { Phase::Parked } else { Phase::ToSlot },
            });
        }
        VehicleOutput {
            command: Command::Ugv(cmd),
            outbox,
        }
    }
}
