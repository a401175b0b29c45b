//! The onboard controllers: what runs inside each vehicle process (and, unchanged, in the
//! in-process runner). An agent sees only what a real vehicle would: its own state, the
//! radio messages it received (sender, send time, payload) and the time passed in. It
//! never reads other vehicles' ground truth.
//!
//! UGV phases (3.3, 4.2, 3.4, 4.4): Waiting (nothing heard) → Approach (A) → Surround (B)
//! → ToSlot → Parked, with Halted when the UAV falls silent before reaching T.
//!
//! Parking (our design where the thesis is silent, SPEC "when to park decides the final
//! spacing"): after the UAV's on-target broadcast, once this UGV and every live neighbour
//! it hears are near the circle (or `park_wait_s` after on-target, whichever is first),
//! each UGV computes the evenly spaced slots that keep the current angular order around T
//! with the least rotation (the circular mean of θ_k − 2πk/n over the sorted angles) and
//! drives to its own slot with the virtual reference robot of (4.8–4.11). All UGVs
//! compute the same slots from what they hear, and recompute them every step, so the
//! slots settle as the UGVs do. Within `slot_capture_m` of its slot a UGV switches to the
//! parking law (2.14) with the pose facing T. When the set of live UGVs changes (one falls
//! silent), d_near and the slots are recomputed for n − 1 and parked UGVs leave their
//! slots again: re-formation.
//!
//! UAV loss: a UGV that has not heard the UAV for `uav_timeout_s` before the on-target
//! broadcast stops where it is (Halted; the governor keeps it from being hit); after the
//! on-target broadcast T is known, so the UGVs finish the formation without the UAV.

use crate::avoidance::{self, AvoidanceParams, Body, Yielding};
use crate::coordination::{self, DynamicParams, KinematicParams, Neighbour};
use crate::detour;
use crate::planning::{self, CircleObstacle, PlanError, PrmConfig, Trajectory};
use crate::quadrotor::{QuadController, QuadGains, QuadParams, QuadReference, QuadState};
use crate::radio::{Delivery, Payload, Phase};
use crate::slots;
use crate::tracking::{self, ParkingGains, Reference, TrackingGains};
use crate::unicycle::{self, UgvCommand, UgvParams, UgvState};
use crate::{wrap_pi, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Extra clearance of a slot from an obstacle beyond the stop gap, where the layout has
/// room: a slot exactly at the stop gap is reached only slowly (the governor's slow-down).
const SLOT_MARGIN_M: f64 = 0.1;

/// Which coordination model the UGVs run (chosen per scenario).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    Kinematic,
    Dynamic,
}

impl ModelKind {
    /// The name scenario files and results use.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Kinematic => "kinematic",
            ModelKind::Dynamic => "dynamic",
        }
    }
}

/// Parameters of the UGV onboard controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UgvAgentParams {
    pub kinematic: KinematicParams,
    pub dynamic: DynamicParams,
    pub tracking: TrackingGains,
    pub parking: ParkingGains,
    pub avoidance: AvoidanceParams,
    /// How often a UGV broadcasts its position and velocity.
    pub status_rate_hz: f64,
    /// A neighbour not heard for this long counts as failed.
    pub neighbour_timeout_s: f64,
    /// The UAV not heard for this long (before on-target) halts the UGVs.
    pub uav_timeout_s: f64,
    /// Fraction of the wheel limits the reference robot may use (tracking margin).
    pub reference_speed_frac: f64,
    /// The reference robot is kept within this distance of the real one.
    pub leash_m: f64,
    /// "Near the circle": | |p − T| − d_T | ≤ circle_tol_frac · d_T.
    pub circle_tol_frac: f64,
    /// Park anyway this long after the on-target broadcast.
    pub park_wait_s: f64,
    pub slot_speed_mps: f64,
    pub slot_gain: f64,
    pub slot_capture_m: f64,
    /// Longest extrapolation of a neighbour's reported position.
    pub max_extrapolation_s: f64,
}

impl Default for UgvAgentParams {
    fn default() -> Self {
        Self {
            kinematic: KinematicParams::default(),
            dynamic: DynamicParams::default(),
            tracking: TrackingGains::default(),
            parking: ParkingGains::default(),
            avoidance: AvoidanceParams::default(),
            status_rate_hz: 10.0,
            neighbour_timeout_s: 1.5,
            uav_timeout_s: 5.0,
            reference_speed_frac: 0.85,
            leash_m: 0.4,
            circle_tol_frac: 0.25,
            park_wait_s: 30.0,
            slot_speed_mps: 0.4,
            slot_gain: 0.8,
            slot_capture_m: 0.03,
            max_extrapolation_s: 0.6,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Heard {
    pos: Vector2<f64>,
    vel: Vector2<f64>,
    sent_s: f64,
    phase: Phase,
}

/// A UGV's way round the obstacles, as planned at `planned_s` for `goal`.
#[derive(Debug, Clone, Copy)]
struct Detour {
    planned_s: f64,
    goal: Vector2<f64>,
    waypoint: Option<Vector2<f64>>,
}

/// How often a UGV replans its way round the obstacles.
const DETOUR_REPLAN_S: f64 = 0.5;

#[derive(Debug, Clone, Copy)]
struct Leader {
    vl: Vector2<f64>,
    sent_s: f64,
}

/// The UGV onboard controller.
#[derive(Debug, Clone)]
pub struct UgvAgent {
    /// Dense vehicle index (`ugv-k` has k + 1).
    index: u16,
    model: ModelKind,
    d_t_m: f64,
    p: UgvAgentParams,
    body: UgvParams,
    obstacles: Vec<CircleObstacle>,
    started: bool,
    reference: UgvState,
    mass_pos: Vector2<f64>,
    mass_vel: Vector2<f64>,
    leader: Option<Leader>,
    on_target_since: Option<f64>,
    /// The latest status heard from each UGV, by sender index (dense, so iterating it goes
    /// in sender order).
    neighbours: Vec<Option<Heard>>,
    /// Scratch of `step` (kept to spare an allocation per step).
    alive: Vec<Neighbour>,
    bodies: Vec<Body>,
    /// What does not move, as this UGV knows it: the mapped obstacles and the last
    /// positions of the neighbours fallen silent (dead bodies, mostly). The slots turn off
    /// them and the way to a slot goes round them.
    still: Vec<CircleObstacle>,
    phase: Phase,
    /// The time of the step being decided.
    now_s: f64,
    parked_n: usize,
    /// Rule 4 of collision avoidance: backing off when held back too long.
    yielding: Yielding,
    /// The way round the obstacles to the slot, as last planned.
    detour: Option<Detour>,
    last_cmd: UgvCommand,
    next_status_s: f64,
}

/// What an agent decided in one step, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UgvDecision {
    pub cmd: UgvCommand,
    pub phase: Phase,
    pub n_alive: usize,
}

impl UgvAgent {
    pub fn new(
        index: u16,
        model: ModelKind,
        d_t_m: f64,
        p: UgvAgentParams,
        body: UgvParams,
        obstacles: Vec<CircleObstacle>,
    ) -> Self {
        Self {
            index,
            model,
            d_t_m,
            p,
            body,
            obstacles,
            started: false,
            reference: UgvState::default(),
            mass_pos: Vector2::zeros(),
            mass_vel: Vector2::zeros(),
            leader: None,
            on_target_since: None,
            neighbours: Vec::new(),
            alive: Vec::new(),
            bodies: Vec::new(),
            still: Vec::new(),
            phase: Phase::Waiting,
            now_s: 0.0,
            parked_n: 0,
            yielding: Yielding::default(),
            detour: None,
            last_cmd: UgvCommand::STOP,
            next_status_s: 0.0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    fn ingest(&mut self, t_s: f64, inbox: &[Delivery]) {
        for d in inbox {
            match d.payload {
                Payload::UavBeacon { vl, on_target } => {
                    if self.leader.is_none_or(|l| d.sent_s >= l.sent_s) {
                        self.leader = Some(Leader { vl, sent_s: d.sent_s });
                        if on_target && self.on_target_since.is_none() {
                            self.on_target_since = Some(t_s);
                        }
                    }
                }
                Payload::UgvStatus { pos, vel, phase } => {
                    if d.sender == self.index {
                        continue;
                    }
                    let k = d.sender as usize;
                    if self.neighbours.len() <= k {
                        self.neighbours.resize(k + 1, None);
                    }
                    let slot = &mut self.neighbours[k];
                    if slot.is_none_or(|h| d.sent_s >= h.sent_s) {
                        *slot = Some(Heard {
                            pos,
                            vel,
                            sent_s: d.sent_s,
                            phase,
                        });
                    }
                }
                // (the thesis's agents speak only the thesis's kinds)
                Payload::User { .. } => {}
            }
        }
    }

    /// One control step at time `t_s` (period `dt_s`): returns the wheel command and
    /// pushes the radio messages to send onto `out`.
    pub fn step(
        &mut self,
        t_s: f64,
        dt_s: f64,
        own: &UgvState,
        inbox: &[Delivery],
        out: &mut Vec<Payload>,
    ) -> UgvDecision {
        self.ingest(t_s, inbox);
        self.now_s = t_s;
        let me = Vector2::new(own.x_m, own.y_m);
        if !self.started {
            self.started = true;
            self.reference = *own;
            self.mass_pos = me;
            self.mass_vel = Vector2::zeros();
        }
        // Neighbours: alive ones extrapolated; silent ones become static bodies.
        let mut alive = std::mem::take(&mut self.alive);
        let mut bodies = std::mem::take(&mut self.bodies);
        alive.clear();
        bodies.clear();
        bodies.extend(self.obstacles.iter().map(|o| Body {
            pos: Vector2::new(o.x_m, o.y_m),
            radius_m: o.radius_m,
            moving: false,
            id: None,
        }));
        // (the figures in locals and room made first: this loop runs over every UGV heard,
        // each step)
        let (timeout_s, max_extrapolation_s, radius_m) = (
            self.p.neighbour_timeout_s,
            self.p.max_extrapolation_s,
            self.body.radius_m,
        );
        // Only a neighbour within reach of some avoidance rule can act on this step: the
        // rules look from this UGV, its reference robot and (dynamic model) its mass, and
        // skip every body beyond their reach exactly (`avoidance`'s prefilter), so one
        // farther from here than the longest reach plus the farthest of those points, with
        // a millimetre to spare, is left out of `bodies` — the same command bit for bit, and
        // at 255 UGVs a list of a few bodies instead of all of them. Obstacles always stay;
        // `alive` keeps every neighbour (the formation needs them all).
        let keep_m = {
            let a = &self.p.avoidance;
            let reach = a.steer_range_m.max(a.stop_gap_m).max(a.slow_gap_m) + 2.0 * radius_m;
            let from_ref = (Vector2::new(self.reference.x_m, self.reference.y_m) - me).norm();
            reach + from_ref.max((self.mass_pos - me).norm()) + 1e-3
        };
        // (the rules' own test, with its margin; a NaN anywhere keeps the body)
        let in_reach = |pos: Vector2<f64>| !avoidance::surely_beyond(pos - me, keep_m);
        alive.reserve(self.neighbours.len());
        for (id, h) in self.neighbours.iter().enumerate() {
            let Some(h) = h else { continue };
            let id = id as u16;
            let age = (t_s - h.sent_s).max(0.0);
            if age <= timeout_s {
                let pos = h.pos + h.vel * age.min(max_extrapolation_s);
                alive.push(Neighbour { id, pos, vel: h.vel });
                if in_reach(pos) {
                    bodies.push(Body {
                        pos,
                        radius_m,
                        moving: h.phase != Phase::Parked,
                        id: Some(id),
                    });
                }
            } else if in_reach(h.pos) {
                bodies.push(Body {
                    pos: h.pos,
                    radius_m,
                    moving: false,
                    id: Some(id),
                });
            }
        }
        let n_alive = alive.len() + 1;
        self.still.clear();
        self.still.extend_from_slice(&self.obstacles);
        for h in self.neighbours.iter().flatten() {
            if t_s - h.sent_s > timeout_s {
                self.still.push(CircleObstacle {
                    x_m: h.pos.x,
                    y_m: h.pos.y,
                    radius_m,
                });
            }
        }
        let cmd = self.decide(t_s, dt_s, own, me, &alive, &bodies);
        let cmd = avoidance::govern(
            own,
            cmd.saturate(&self.body),
            self.body.radius_m,
            &bodies,
            &self.p.avoidance,
        );
        self.alive = alive;
        self.bodies = bodies;
        self.last_cmd = cmd;
        if t_s + 1e-9 >= self.next_status_s {
            let dir = Vector2::new(own.heading_rad.cos(), own.heading_rad.sin());
            out.push(Payload::UgvStatus {
                pos: me,
                vel: dir * cmd.u1_mps,
                phase: self.phase,
            });
            self.next_status_s += 1.0 / self.p.status_rate_hz;
            if self.next_status_s <= t_s {
                self.next_status_s = t_s + 1.0 / self.p.status_rate_hz;
            }
        }
        UgvDecision {
            cmd,
            phase: self.phase,
            n_alive,
        }
    }

    fn decide(
        &mut self,
        t_s: f64,
        dt_s: f64,
        own: &UgvState,
        me: Vector2<f64>,
        alive: &[Neighbour],
        bodies: &[Body],
    ) -> UgvCommand {
        let Some(leader) = self.leader else {
            self.phase = Phase::Waiting;
            self.reference = *own;
            return UgvCommand::STOP;
        };
        let target_known = self.on_target_since.is_some();
        if !target_known && t_s - leader.sent_s > self.p.uav_timeout_s {
            self.phase = Phase::Halted;
            self.reference = *own;
            self.mass_pos = me;
            self.mass_vel = Vector2::zeros();
            return UgvCommand::STOP;
        }
        if self.phase == Phase::Halted {
            // the UAV is heard again: carry on from where we stand
            self.phase = Phase::Approach;
        }
        let n_alive = alive.len() + 1;
        let d_near = coordination::d_near(self.d_t_m, n_alive);
        let vl = leader.vl;
        // Parking decision.
        if target_known && self.phase < Phase::ToSlot {
            let near = |p: Vector2<f64>| ((p - vl).norm() - self.d_t_m).abs() <= self.p.circle_tol_frac * self.d_t_m;
            let waited = self.on_target_since.is_some_and(|s| t_s - s >= self.p.park_wait_s);
            if (near(me) && alive.iter().all(|n| near(n.pos))) || waited {
                self.phase = Phase::ToSlot;
            }
        }
        if self.phase == Phase::Parked && self.parked_n != n_alive {
            self.phase = Phase::ToSlot; // re-formation
        }
        if self.phase >= Phase::ToSlot {
            let slot = self.slot(vl, me, alive);
            if self.phase == Phase::Parked && (slot - me).norm() > self.p.slot_capture_m * 3.0 {
                self.phase = Phase::ToSlot; // the others settled elsewhere: follow the slots
            }
            if self.phase == Phase::ToSlot && (slot - me).norm() <= self.p.slot_capture_m {
                self.phase = Phase::Parked;
                self.parked_n = n_alive;
            }
            if self.phase == Phase::Parked {
                let face = (vl - slot).y.atan2((vl - slot).x);
                self.reference = *own;
                return tracking::park(own, slot.x, slot.y, face, t_s, &self.p.parking);
            }
            if (slot - Vector2::new(self.reference.x_m, self.reference.y_m)).norm() <= self.p.slot_capture_m {
                // The reference robot is on the slot but this UGV is not: tracking a
                // reference at rest cannot remove a sideways error (a unicycle), so the
                // UGV would stand beside its slot for ever (regression: 1 of 2 700 stress
                // runs stalled so, 0.05 m off). The reference starts again from where the
                // UGV is.
                self.reference = *own;
            }
            let pr = Vector2::new(self.reference.x_m, self.reference.y_m);
            let dist = (slot - pr).norm();
            let to = self.waypoint(t_s, me, slot) - pr;
            let v_des = if to.norm() > 1e-9 {
                to / to.norm() * (self.p.slot_gain * dist).min(self.p.slot_speed_mps)
            } else {
                Vector2::zeros()
            };
            let v_des = avoidance::steer(me, self.body.radius_m, v_des, bodies, &self.p.avoidance);
            return self.kinematic_track(dt_s, own, me, v_des, bodies);
        }
        let d_i2vl = (vl - Vector2::new(self.reference.x_m, self.reference.y_m)).norm();
        let relax = match self.model {
            ModelKind::Kinematic => self.p.kinematic.d_relax_m,
            ModelKind::Dynamic => self.p.dynamic.d_relax_m,
        };
        self.phase = if d_i2vl < relax {
            Phase::Surround
        } else {
            Phase::Approach
        };
        match self.model {
            ModelKind::Kinematic => {
                let pr = Vector2::new(self.reference.x_m, self.reference.y_m);
                let v_des = coordination::kinematic_v_des(&self.p.kinematic, pr, vl, self.d_t_m, d_near, alive);
                let v_des = avoidance::steer(me, self.body.radius_m, v_des, bodies, &self.p.avoidance);
                self.kinematic_track(dt_s, own, me, v_des, bodies)
            }
            ModelKind::Dynamic => self.dynamic_track(dt_s, own, me, vl, d_near, alive, bodies),
        }
    }

    /// The evenly spaced slot of this UGV (see the module doc).
    fn slot(&self, t: Vector2<f64>, me: Vector2<f64>, alive: &[Neighbour]) -> Vector2<f64> {
        let mut angles: Vec<(f64, u16)> = alive
            .iter()
            .map(|n| ((n.pos - t).y.atan2((n.pos - t).x), n.id))
            .collect();
        angles.push(((me - t).y.atan2((me - t).x), self.index));
        angles.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let n = angles.len() as f64;
        let step = std::f64::consts::TAU / n;
        let (mut s, mut c) = (0.0, 0.0);
        let mut rank = 0usize;
        for (k, (a, id)) in angles.iter().enumerate() {
            let off = a - step * k as f64;
            s += off.sin();
            c += off.cos();
            if *id == self.index {
                rank = k;
            }
        }
        let phi = self.slot_rotation(t, angles.len(), s.atan2(c)) + step * rank as f64;
        t + self.d_t_m * Vector2::new(phi.cos(), phi.sin())
    }

    /// The slots' rotation, moved off the obstacles and the dead bodies ([`crate::slots`]):
    /// every slot keeps a UGV's radius plus the stop gap (and a margin, where the layout
    /// leaves room) from every one of them, so that the governor never stops a UGV short
    /// of its slot.
    fn slot_rotation(&self, t: Vector2<f64>, n: usize, phi0: f64) -> f64 {
        let still = &self.still;
        if still.is_empty() {
            return phi0;
        }
        let need = self.body.radius_m + self.p.avoidance.stop_gap_m;
        let roomy = slots::rotation(t, self.d_t_m, n, phi0, need + SLOT_MARGIN_M, still);
        if slots::min_clearance(t, self.d_t_m, n, roomy, still).0 >= need + SLOT_MARGIN_M - 1e-9 {
            roomy
        } else {
            slots::rotation(t, self.d_t_m, n, phi0, need, still)
        }
    }

    fn limits(&self) -> (f64, f64) {
        (
            self.body.max_speed_mps * self.p.reference_speed_frac,
            self.body.max_turn_radps * self.p.reference_speed_frac,
        )
    }

    /// Virtual reference robot (4.8–4.11) driven by v_des, tracked with (2.11).
    fn kinematic_track(
        &mut self,
        dt_s: f64,
        own: &UgvState,
        me: Vector2<f64>,
        v_des: Vector2<f64>,
        bodies: &[Body],
    ) -> UgvCommand {
        let (vmax, wmax) = self.limits();
        let t_s = self.now_s;
        let v_des = self.back_off(t_s, me, v_des, bodies);
        let (u1, u2) = coordination::kinematic_reference_inputs(&self.p.kinematic, self.reference.heading_rad, v_des);
        let u1 = u1.clamp(-vmax, vmax);
        let u2 = u2.clamp(-wmax, wmax);
        let pr = Vector2::new(self.reference.x_m, self.reference.y_m);
        let asked = u1;
        let (u1, by) = avoidance::govern_speed_by(
            pr,
            self.reference.heading_rad,
            u1,
            self.body.radius_m,
            bodies,
            &self.p.avoidance,
        );
        self.yielding.observe(
            t_s,
            self.index,
            me,
            asked,
            u1,
            by.map(|i| &bodies[i]),
            avoidance::Around {
                radius_m: self.body.radius_m,
                bodies,
            },
            &self.p.avoidance,
        );
        let r = Reference {
            x_m: self.reference.x_m,
            y_m: self.reference.y_m,
            heading_rad: self.reference.heading_rad,
            u1_mps: u1,
            u2_radps: u2,
        };
        let cmd = tracking::track(own, &r, &self.p.tracking);
        self.reference = unicycle::step_exact(
            &self.reference,
            UgvCommand {
                u1_mps: u1,
                u2_radps: u2,
            },
            dt_s,
        );
        self.leash(me);
        cmd
    }

    #[allow(clippy::too_many_arguments)]
    fn dynamic_track(
        &mut self,
        dt_s: f64,
        own: &UgvState,
        me: Vector2<f64>,
        vl: Vector2<f64>,
        d_near: f64,
        alive: &[Neighbour],
        bodies: &[Body],
    ) -> UgvCommand {
        let (vmax, wmax) = self.limits();
        let dp = &self.p.dynamic;
        let f = coordination::dynamic_force(dp, self.mass_pos, self.mass_vel, vl, self.d_t_m, d_near, alive);
        // (3.3), semi-implicit Euler at the control period.
        let mut v = self.mass_vel + f / dp.mass_kg * dt_s;
        if v.norm() > vmax {
            v *= vmax / v.norm();
        }
        let v = avoidance::steer(me, self.body.radius_m, v, bodies, &self.p.avoidance);
        let t_s = self.now_s;
        let v = self.back_off(t_s, me, v, bodies);
        let speed = v.norm();
        // (3.4), driving backwards when the mass moves behind the robot (the thesis shows
        // a UGV backing up to avoid a collision, 5.1.2).
        let prev = self.reference.heading_rad;
        let (heading, signed) = if speed < 0.02 {
            (prev, 0.0)
        } else {
            let a = v.y.atan2(v.x);
            if wrap_pi(a - own.heading_rad).abs() > std::f64::consts::FRAC_PI_2 + 0.2 {
                (wrap_pi(a + std::f64::consts::PI), -speed)
            } else {
                (a, speed)
            }
        };
        let u2 = (wrap_pi(heading - prev) / dt_s).clamp(-wmax, wmax);
        let heading = wrap_pi(prev + u2 * dt_s);
        let asked = signed;
        let (signed, by) = avoidance::govern_speed_by(
            self.mass_pos,
            heading,
            signed,
            self.body.radius_m,
            bodies,
            &self.p.avoidance,
        );
        self.yielding.observe(
            t_s,
            self.index,
            me,
            asked,
            signed,
            by.map(|i| &bodies[i]),
            avoidance::Around {
                radius_m: self.body.radius_m,
                bodies,
            },
            &self.p.avoidance,
        );
        let moved = if speed > 1e-9 { v / speed * signed.abs() } else { v };
        self.mass_vel = moved;
        let r = Reference {
            x_m: self.mass_pos.x,
            y_m: self.mass_pos.y,
            heading_rad: heading,
            u1_mps: signed,
            u2_radps: u2,
        };
        let cmd = tracking::track(own, &r, &self.p.tracking);
        self.mass_pos += moved * dt_s;
        self.reference = UgvState {
            x_m: self.mass_pos.x,
            y_m: self.mass_pos.y,
            heading_rad: heading,
        };
        self.leash(me);
        self.mass_pos = Vector2::new(self.reference.x_m, self.reference.y_m);
        cmd
    }

    /// Where to head for on the way to `goal`: the goal itself when the straight way is
    /// clear of the mapped obstacles and the dead bodies, else the first point of the way
    /// round them
    /// ([`crate::detour`]), replanned every [`DETOUR_REPLAN_S`], when the goal moves or when
    /// the point is reached.
    fn waypoint(&mut self, t_s: f64, me: Vector2<f64>, goal: Vector2<f64>) -> Vector2<f64> {
        if self.still.is_empty() {
            return goal;
        }
        let fresh = self.detour.is_some_and(|d| {
            t_s - d.planned_s < DETOUR_REPLAN_S
                && (d.goal - goal).norm() < 0.2
                && d.waypoint.is_none_or(|w| (w - me).norm() > 0.25)
        });
        if !fresh {
            let clearance = self.body.radius_m + self.p.avoidance.stop_gap_m + 0.05;
            self.detour = Some(Detour {
                planned_s: t_s,
                goal,
                waypoint: detour::first_waypoint(me, goal, &self.still, clearance),
            });
        }
        self.detour.and_then(|d| d.waypoint).unwrap_or(goal)
    }

    /// Rule 4 of collision avoidance: while backing off, the desired velocity is the
    /// back-off direction at the slot speed (steered, so that backing off avoids the rest).
    fn back_off(&self, t_s: f64, me: Vector2<f64>, v_des: Vector2<f64>, bodies: &[Body]) -> Vector2<f64> {
        match self.yielding.backing_off(t_s) {
            Some(dir) => avoidance::steer(
                me,
                self.body.radius_m,
                dir * self.p.slot_speed_mps,
                bodies,
                &self.p.avoidance,
            ),
            None => v_des,
        }
    }

    fn leash(&mut self, me: Vector2<f64>) {
        let pr = Vector2::new(self.reference.x_m, self.reference.y_m);
        let d = (pr - me).norm();
        if d > self.p.leash_m {
            let p = me + (pr - me) * (self.p.leash_m / d);
            self.reference.x_m = p.x;
            self.reference.y_m = p.y;
        }
    }
}

/// How the UAV gets from its start to the point above T.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavAgentParams {
    /// Hover altitude above T.
    pub altitude_m: f64,
    /// Duration of the single quintic (3.5, 4.5) when no obstacles are planned around.
    pub flight_time_s: f64,
    /// Plan around obstacles with the PRM and chain quintic segments through its via
    /// points (4.5).
    pub via_points: bool,
    /// Speed limit of the via-point trajectory (SPEC: 1.2× the UGV speed).
    pub via_speed_mps: f64,
    pub prm_samples: usize,
    pub prm_connect_radius_m: f64,
    pub prm_clearance_m: f64,
    /// The UAV's beacon rate (chapter 5: 3 Hz dynamic, 1 Hz kinematic).
    pub beacon_rate_hz: f64,
    /// The UAV calls itself on target (and says so) within these.
    pub on_target_error_m: f64,
    pub on_target_speed_mps: f64,
    pub gains: QuadGains,
}

impl Default for UavAgentParams {
    fn default() -> Self {
        Self {
            altitude_m: 3.0,
            flight_time_s: 15.0,
            via_points: false,
            via_speed_mps: 1.2,
            prm_samples: 300,
            prm_connect_radius_m: 6.0,
            prm_clearance_m: 1.5,
            beacon_rate_hz: 1.0,
            on_target_error_m: 0.05,
            on_target_speed_mps: 0.05,
            gains: QuadGains::default(),
        }
    }
}

/// The UAV onboard controller: plans once at start, then tracks its trajectory with the
/// cascaded PID and broadcasts its ground position (V_L) and on-target flag.
#[derive(Debug, Clone)]
pub struct UavAgent {
    p: UavAgentParams,
    quad: QuadParams,
    target: Vector2<f64>,
    trajectory: Trajectory,
    controller: QuadController,
    next_beacon_s: f64,
    on_target: bool,
}

impl UavAgent {
    /// Plans the flight from `start` (at time `t0_s`) to above `target` (PRM over
    /// `obstacles` inside `bounds` when `via_points`, seeded by `seed`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        p: UavAgentParams,
        quad: QuadParams,
        start: Vector3<f64>,
        target: Vector2<f64>,
        obstacles: &[CircleObstacle],
        bounds: (Vector2<f64>, Vector2<f64>),
        seed: u64,
        t0_s: f64,
    ) -> Result<Self, PlanError> {
        let goal = Vector3::new(target.x, target.y, p.altitude_m);
        let trajectory = if p.via_points {
            let cfg = PrmConfig {
                samples: p.prm_samples,
                connect_radius_m: p.prm_connect_radius_m,
                clearance_m: p.prm_clearance_m,
                bounds_min: bounds.0,
                bounds_max: bounds.1,
                seed,
            };
            let path = planning::prm_plan(Vector2::new(start.x, start.y), target, obstacles, &cfg)?;
            let mut pts = vec![start];
            pts.extend(path.iter().skip(1).map(|q| Vector3::new(q.x, q.y, p.altitude_m)));
            if let Some(last) = pts.last_mut() {
                *last = goal;
            }
            Trajectory::through_via_points(&pts, t0_s, p.via_speed_mps, 1.0)
        } else {
            Trajectory::quintic(start, goal, t0_s, p.flight_time_s)
        };
        Ok(Self {
            p,
            quad,
            target,
            trajectory,
            controller: QuadController::new(p.gains),
            next_beacon_s: t0_s,
            on_target: false,
        })
    }

    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    pub fn on_target(&self) -> bool {
        self.on_target
    }

    /// The position controller's last asked attitude (φ_d, θ_d, ψ_d) (rad).
    pub fn desired_attitude(&self) -> Vector3<f64> {
        self.controller.desired_attitude()
    }

    /// One control step: rotor speeds, and the beacon pushed onto `out` when due.
    pub fn step(
        &mut self,
        t_s: f64,
        dt_s: f64,
        own: &QuadState,
        _inbox: &[Delivery],
        out: &mut Vec<Payload>,
    ) -> [f64; 4] {
        let tp = self.trajectory.eval(t_s);
        let r = QuadReference {
            pos: tp.pos,
            vel: tp.vel,
            acc: tp.acc,
            yaw_rad: 0.0,
        };
        let rotors = self.controller.step(&self.quad, own, &r, dt_s);
        let ground = Vector2::new(own.pos.x, own.pos.y);
        let speed = own.vel.norm();
        self.on_target = t_s >= self.trajectory.end_time_s()
            && (ground - self.target).norm() <= self.p.on_target_error_m
            && speed <= self.p.on_target_speed_mps;
        if t_s + 1e-9 >= self.next_beacon_s {
            out.push(Payload::UavBeacon {
                vl: ground,
                on_target: self.on_target,
            });
            self.next_beacon_s += 1.0 / self.p.beacon_rate_hz;
            if self.next_beacon_s <= t_s {
                self.next_beacon_s = t_s + 1.0 / self.p.beacon_rate_hz;
            }
        }
        rotors
    }
}
