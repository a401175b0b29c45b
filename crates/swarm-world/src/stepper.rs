//! The one tick loop of every run. [`run`] drives the world over a [`Transport`]: begin
//! the tick (the world gathers every input once), hand each vehicle its input and collect
//! the answers through the transport, apply them in vehicle order, advance, pass the
//! process faults the world scheduled back to the transport, report. The in-process runner
//! ([`InProcess`]: the controllers called directly) and the world process (the iceoryx2
//! transport of `swarm-ipc-world`) are this loop with a different transport, so a lockstep
//! run is bit-for-bit the same both ways.

use crate::faults::Action;
use crate::metrics::{EndReason, Metrics};
use crate::output::TrajectoryRow;
use crate::radio::CopyRecord;
use crate::world::{Tick, World};
use std::sync::atomic::{AtomicBool, Ordering};
use swarm_controller::{BoxedController, BuildContext, Builtin, ControllerFactory, VehicleOutput};
use swarm_model::VehicleId;
use swarm_scenario::Scenario;

/// Whether a tick's exchange went through or the run was interrupted meanwhile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Go,
    Interrupted,
}

/// How the stepper reaches the vehicles.
pub trait Transport {
    type Error: std::error::Error + Send + Sync + 'static;
    /// The run's mode as metrics.json names it (`in-process`, `lockstep`, `realtime`).
    fn mode(&self) -> &'static str;
    /// Hands every vehicle that is up ([`Tick::expects_answer`]) its input of this tick
    /// and collects the answers: `answers[i]` is vehicle `i`'s, None when it gave none
    /// (it was reset to None by the stepper).
    fn exchange(&mut self, tick: &mut Tick<'_>, answers: &mut [Option<VehicleOutput>]) -> Result<Flow, Self::Error>;
    /// The process faults the world scheduled while it advanced (kill, freeze, restart…).
    fn faults(&mut self, world: &World, actions: &[(VehicleId, Action)]) -> Result<(), Self::Error>;
    /// The answers are applied (profiling).
    fn applied(&mut self) {}
    /// The world has advanced (profiling).
    fn advanced(&mut self) {}
    /// The tick is reported (profiling).
    fn tick_done(&mut self, _world: &World) {}
    /// Vehicles whose process died with no fault scheduled since the last call, and why
    /// (the supervisor tells the world process; in one process nothing dies alone).
    fn deaths(&mut self) -> Vec<(VehicleId, String)> {
        Vec::new()
    }
}

/// Receives what a run produces as it goes, so a crash loses nothing finished.
pub trait Observer {
    /// Trajectory rows of one sampling tick.
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()>;
    /// Called once before the first tick, on the world at t = 0.
    fn started(&mut self, _world: &World) {}
    /// Called after every tick (progress bars).
    fn tick(&mut self, _world: &World) {}
    /// Process faults the world scheduled this tick (the supervisor acts on them).
    fn actions(&mut self, _actions: &[(VehicleId, Action)]) {}
    /// Whether it wants every tick's inputs and answers ([`Observer::exchanged`]) and the
    /// radio's copies ([`Observer::radio`]): a recording does; asked once, at the start.
    fn records(&self) -> bool {
        false
    }
    /// This tick's inputs (read them from `tick`) and the answers the vehicles gave, before
    /// they are applied (only when [`Observer::records`]).
    fn exchanged(&mut self, _tick: &Tick<'_>, _answers: &[Option<VehicleOutput>]) {}
    /// The radio copies sent this tick and what became of each (only when
    /// [`Observer::records`]).
    fn radio(&mut self, _copies: &[CopyRecord]) {}
}

/// Two observers as one: every call goes to the first, then to the second.
pub struct Tee<'a>(pub &'a mut dyn Observer, pub &'a mut dyn Observer);

impl Observer for Tee<'_> {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        self.0.rows(rows)?;
        self.1.rows(rows)
    }
    fn started(&mut self, world: &World) {
        self.0.started(world);
        self.1.started(world);
    }
    fn tick(&mut self, world: &World) {
        self.0.tick(world);
        self.1.tick(world);
    }
    fn actions(&mut self, actions: &[(VehicleId, Action)]) {
        self.0.actions(actions);
        self.1.actions(actions);
    }
    fn records(&self) -> bool {
        self.0.records() || self.1.records()
    }
    fn exchanged(&mut self, tick: &Tick<'_>, answers: &[Option<VehicleOutput>]) {
        self.0.exchanged(tick, answers);
        self.1.exchanged(tick, answers);
    }
    fn radio(&mut self, copies: &[CopyRecord]) {
        self.0.radio(copies);
        self.1.radio(copies);
    }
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

/// Why a run stopped before its end.
#[derive(Debug, thiserror::Error)]
pub enum StepError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Transport(E),
    #[error("writing results")]
    Io(#[from] std::io::Error),
}

/// Runs `s` to its end over `transport`; returns its metrics (also on an interruption).
pub fn run<T: Transport>(
    s: &Scenario,
    transport: &mut T,
    shutdown: &AtomicBool,
    obs: &mut dyn Observer,
) -> Result<Metrics, StepError<T::Error>> {
    let mut world = World::new(s);
    let records = obs.records();
    world.set_radio_log(records);
    let mut copies = Vec::new();
    let mut rows = Vec::new();
    world.trajectory_rows(&mut rows);
    obs.rows(&rows)?;
    obs.started(&world);
    let mut answers: Vec<Option<VehicleOutput>> = vec![None; world.n_vehicles()];
    let end = loop {
        if shutdown.load(Ordering::Relaxed) {
            break EndReason::Interrupted;
        }
        for (id, why) in transport.deaths() {
            world.vehicle_died(id, &why);
        }
        let mut tick = world.begin_tick();
        answers.iter_mut().for_each(|a| *a = None);
        if transport
            .exchange(&mut tick, &mut answers)
            .map_err(StepError::Transport)?
            == Flow::Interrupted
        {
            break EndReason::Interrupted;
        }
        if records {
            obs.exchanged(&tick, &answers);
        }
        let applied = tick.apply(&answers);
        transport.applied();
        let end = applied.advance();
        transport.advanced();
        let actions = world.take_actions();
        if !actions.is_empty() {
            transport.faults(&world, &actions).map_err(StepError::Transport)?;
            obs.actions(&actions);
        }
        rows.clear();
        world.trajectory_rows(&mut rows);
        if !rows.is_empty() {
            obs.rows(&rows)?;
        }
        if records {
            copies.clear();
            world.take_radio_log(&mut copies);
            obs.radio(&copies);
        }
        obs.tick(&world);
        transport.tick_done(&world);
        if let Some(e) = end {
            break e;
        }
    };
    Ok(world.metrics(transport.mode(), end))
}

/// A controller that cannot be built.
#[derive(Debug, thiserror::Error)]
#[error("{vehicle}: {message}")]
pub struct BuildError {
    pub vehicle: String,
    pub message: String,
}

/// The in-process transport: every vehicle's controller is called directly, in vehicle
/// order. A restarted vehicle's controller is rebuilt from its first input after the
/// restart (what its sensors say, as a restarted process sees it).
pub struct InProcess {
    s: Scenario,
    factory: Box<dyn ControllerFactory>,
    vehicles: Vec<Option<BoxedController>>,
}

impl InProcess {
    /// Builds every onboard controller of `s`: the built-in ones. A scenario that names
    /// a user's executable for some vehicle cannot run in this process (use
    /// [`InProcess::with_factory`] with the controller's library).
    pub fn new(s: &Scenario) -> Result<Self, BuildError> {
        for i in 0..=s.ugvs.len() as u16 {
            let id = VehicleId::from_index(i);
            if let Some(c) = s.controller_for(id) {
                return Err(BuildError {
                    vehicle: id.name(),
                    message: format!(
                        "runs the executable `{}` (scenario [controllers]): an in-process run has only the built-in controllers",
                        c.command
                    ),
                });
            }
        }
        Self::with_factory(s, Box::new(Builtin))
    }

    /// Builds every vehicle's controller of `s` with `factory`.
    pub fn with_factory(s: &Scenario, mut factory: Box<dyn ControllerFactory>) -> Result<Self, BuildError> {
        let vehicles = (0..=s.ugvs.len() as u16)
            .map(|i| {
                let id = VehicleId::from_index(i);
                let ctx = BuildContext {
                    scenario: s,
                    id,
                    t0_s: 0.0,
                    own: None,
                };
                factory.build(&ctx).map(Some).map_err(|e| BuildError {
                    vehicle: id.name(),
                    message: e.chain(),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            s: s.clone(),
            factory,
            vehicles,
        })
    }
}

impl Transport for InProcess {
    type Error = BuildError;
    fn mode(&self) -> &'static str {
        "in-process"
    }
    fn exchange(&mut self, tick: &mut Tick<'_>, answers: &mut [Option<VehicleOutput>]) -> Result<Flow, BuildError> {
        let dt = self.s.time.dt_s();
        for (i, (v, a)) in self.vehicles.iter_mut().zip(answers.iter_mut()).enumerate() {
            let id = VehicleId::from_index(i as u16);
            let Some(input) = tick.input(id) else {
                continue;
            };
            if v.is_none() {
                // (as a rejoining vehicle process does on its first input)
                let ctx = BuildContext {
                    scenario: &self.s,
                    id,
                    t0_s: input.t_s,
                    own: Some(input.own),
                };
                let built = self.factory.build(&ctx).map_err(|e| BuildError {
                    vehicle: id.name(),
                    message: e.chain(),
                })?;
                *v = Some(built);
            }
            if let Some(v) = v {
                *a = Some(v.step(dt, &input));
            }
        }
        Ok(Flow::Go)
    }
    fn faults(&mut self, _world: &World, actions: &[(VehicleId, Action)]) -> Result<(), BuildError> {
        // In one process only a restart needs doing: a fresh controller, built on its
        // first input.
        for (id, a) in actions {
            if *a == Action::Restart {
                if let Some(v) = self.vehicles.get_mut(id.index() as usize) {
                    *v = None;
                }
            }
        }
        Ok(())
    }
}

/// Runs a scenario to its end in this process, with the built-in controllers.
pub fn run_in_process(s: &Scenario, shutdown: &AtomicBool, obs: &mut dyn Observer) -> Result<Metrics, RunError> {
    let t = InProcess::new(s)?;
    run_transport(s, t, shutdown, obs)
}

/// Runs a scenario to its end in this process, every controller built by `factory` (a
/// user's controllers, linked in as a library: the same steps as their vehicle processes
/// take in a lockstep run, so the results are bit-for-bit the same).
pub fn run_in_process_with(
    s: &Scenario,
    factory: Box<dyn ControllerFactory>,
    shutdown: &AtomicBool,
    obs: &mut dyn Observer,
) -> Result<Metrics, RunError> {
    let t = InProcess::with_factory(s, factory)?;
    run_transport(s, t, shutdown, obs)
}

fn run_transport(
    s: &Scenario,
    mut t: InProcess,
    shutdown: &AtomicBool,
    obs: &mut dyn Observer,
) -> Result<Metrics, RunError> {
    run(s, &mut t, shutdown, obs).map_err(|e| match e {
        StepError::Transport(b) => RunError::Build(b),
        StepError::Io(e) => RunError::Io(e),
    })
}

/// Why an in-process run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("writing results")]
    Io(#[from] std::io::Error),
}
