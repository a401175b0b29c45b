//! The vehicle side of the lockstep seam: what a vehicle receives each control step
//! (its state and inbox), what it answers (its command and outbox), and the onboard
//! agent built from the scenario. The vehicle process and the in-process runner both
//! call [`Vehicle::step`], so they compute exactly the same thing.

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
                    crate::radio::stream_seed(s.seed, "uav/prm"),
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
