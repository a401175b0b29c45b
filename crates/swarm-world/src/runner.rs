//! The in-process runner: the same world and vehicle code as the multi-process system,
//! stepped in sequence in one process (vehicles in index order, as the lockstep world
//! applies their answers).

use crate::faults::Action;
use crate::vehicle::Vehicle;
use crate::world::{EndReason, Metrics, TrajectoryRow, World};
use std::sync::atomic::{AtomicBool, Ordering};
use swarm_model::planning::PlanError;
use swarm_model::VehicleId;
use swarm_scenario::Scenario;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{vehicle}: cannot plan its path: {source}")]
    Plan {
        vehicle: String,
        #[source]
        source: PlanError,
    },
    #[error("writing results: {0}")]
    Io(#[from] std::io::Error),
}

/// Receives what a run produces as it goes, so a crash loses nothing finished.
pub trait Observer {
    /// Trajectory rows of one sampling tick.
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()>;
    /// Called after every tick (progress bars).
    fn tick(&mut self, _world: &World) {}
    /// Process faults the world scheduled this tick (the supervisor acts on them).
    fn actions(&mut self, _actions: &[(swarm_model::VehicleId, Action)]) {}
}

/// Discards everything.
pub struct NullObserver;
impl Observer for NullObserver {
    fn rows(&mut self, _rows: &[TrajectoryRow]) -> std::io::Result<()> {
        Ok(())
    }
}

/// Collects the rows in memory (tests).
#[derive(Default)]
pub struct Collect(pub Vec<TrajectoryRow>);
impl Observer for Collect {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        self.0.extend_from_slice(rows);
        Ok(())
    }
}

/// Builds every onboard controller of a scenario, in vehicle-index order.
pub fn build_vehicles(s: &Scenario) -> Result<Vec<Vehicle>, RunError> {
    (0..=s.ugvs.len() as u16)
        .map(|i| {
            let id = VehicleId::from_index(i);
            Vehicle::build(s, id).map_err(|source| RunError::Plan {
                vehicle: id.name(),
                source,
            })
        })
        .collect()
}

/// Runs a scenario to its end in this process.
pub fn run_in_process(s: &Scenario, shutdown: &AtomicBool, obs: &mut dyn Observer) -> Result<Metrics, RunError> {
    let mut vehicles = build_vehicles(s)?;
    let mut world = World::new(s);
    let dt = world.dt_s();
    let mut rows = Vec::new();
    world.trajectory_rows(&mut rows);
    obs.rows(&rows)?;
    let end = loop {
        if shutdown.load(Ordering::Relaxed) {
            break EndReason::Interrupted;
        }
        for (i, v) in vehicles.iter_mut().enumerate() {
            let id = VehicleId::from_index(i as u16);
            if !world.expects_answer(id) {
                continue;
            }
            let input = world.input(id);
            let out = v.step(dt, &input);
            world.apply(id, &out);
        }
        let end = world.advance();
        // Process faults: in one process only a restart needs doing (a fresh controller).
        for (id, action) in world.take_actions() {
            if action == Action::Restart {
                let v = Vehicle::rejoin(s, id, world.t_s(), Some(world.own_state(id))).map_err(|source| {
                    RunError::Plan {
                        vehicle: id.name(),
                        source,
                    }
                })?;
                vehicles[id.index() as usize] = v;
            }
        }
        rows.clear();
        world.trajectory_rows(&mut rows);
        if !rows.is_empty() {
            obs.rows(&rows)?;
        }
        obs.tick(&world);
        if let Some(e) = end {
            break e;
        }
    };
    Ok(world.metrics("in-process", end))
}
