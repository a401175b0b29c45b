//! Scheduled faults in the world, in simulation time (the world is the clock, so a
//! lockstep run with faults is still bit-for-bit reproducible).
//!
//! Process faults change a vehicle's [`Status`] and ask the process layer for an
//! [`Action`] (the supervisor sends the signal; the in-process runner only follows the
//! status): kill → Dead (its body stays where it stopped, an obstacle for the others);
//! freeze → Frozen until the end of the window, then Up again; crash → Down for the
//! restart back-off and then restarted (policy `on-failure`, within the restart limit),
//! Dead (policy `never`), or the run fails (limit exceeded). While a vehicle is not Up
//! the world neither sends it inputs nor waits for it; the motor watchdog stops its wheels.
//!
//! Sensor faults change the state a vehicle is given (noise from its own seeded stream,
//! bias, dropout = the last reading repeated); actuator faults change what its command
//! does (a stuck wheel; a weak or dead UAV motor).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use swarm_controller::stream_seed;
use swarm_controller::OwnState;
use swarm_model::unicycle::{self, UgvCommand, UgvParams};
use swarm_model::VehicleId;
use swarm_scenario::faults::{Fault, RestartConfig, RestartPolicy, Wheel};
use swarm_scenario::Scenario;

/// A vehicle's process status, as the world schedules it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Status {
    Up,
    Frozen { until_s: f64 },
    Down { until_s: f64 },
    Dead,
}

/// What the process layer must do to a vehicle's process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Kill,
    Freeze,
    Resume,
    Crash,
    Restart,
    /// Its CPU budget becomes the one of the `cpu_throttle` fault starting now (the
    /// supervisor takes the faults of each vehicle in time order).
    Throttle,
    /// Its CPU budget is its `[compute]` one again (or none).
    Unthrottle,
}

impl Action {
    pub fn name(self) -> &'static str {
        match self {
            Action::Kill => "kill",
            Action::Freeze => "freeze",
            Action::Resume => "resume",
            Action::Crash => "crash",
            Action::Restart => "restart",
            Action::Throttle => "throttle",
            Action::Unthrottle => "unthrottle",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "kill" => Action::Kill,
            "freeze" => Action::Freeze,
            "resume" => Action::Resume,
            "crash" => Action::Crash,
            "restart" => Action::Restart,
            "throttle" => Action::Throttle,
            "unthrottle" => Action::Unthrottle,
            _ => return None,
        })
    }
}

/// One thing that happened to a vehicle, for metrics.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    pub t_s: f64,
    pub vehicle: String,
    pub event: String,
}

pub struct Faults {
    list: Vec<(VehicleId, Fault)>,
    started: Vec<bool>,
    status: Vec<Status>,
    crashes: Vec<Vec<f64>>,
    restart: RestartConfig,
    noise: Vec<ChaCha8Rng>,
    last_reading: Vec<Option<OwnState>>,
    actions: Vec<(VehicleId, Action)>,
    events: Vec<EventRecord>,
    failure: Option<String>,
    /// Per vehicle: when its `cpu_throttle` window ends, while one is on.
    throttled_until: Vec<Option<f64>>,
}

impl Faults {
    pub fn new(s: &Scenario) -> Self {
        let n = s.ugvs.len() + 1;
        let list = s
            .faults
            .iter()
            .filter_map(|f| VehicleId::parse(f.vehicle()).map(|id| (id, f.clone())))
            .collect::<Vec<_>>();
        Self {
            started: vec![false; list.len()],
            list,
            status: vec![Status::Up; n],
            crashes: vec![Vec::new(); n],
            restart: s.restart,
            noise: (0..n)
                .map(|i| {
                    ChaCha8Rng::seed_from_u64(stream_seed(
                        s.seed,
                        &format!("sensor/{}/noise", VehicleId::from_index(i as u16)),
                    ))
                })
                .collect(),
            last_reading: vec![None; n],
            actions: Vec::new(),
            events: Vec::new(),
            failure: None,
            throttled_until: vec![None; n],
        }
    }

    pub fn status(&self, id: VehicleId) -> Status {
        self.status.get(id.index() as usize).copied().unwrap_or(Status::Dead)
    }

    /// The faults whose time had not come when the run ended.
    pub fn not_applied(&self) -> impl Iterator<Item = &(VehicleId, Fault)> {
        self.list
            .iter()
            .zip(&self.started)
            .filter(|(_, s)| !**s)
            .map(|(f, _)| f)
    }

    pub fn record(&mut self, t_s: f64, id: VehicleId, event: &str) {
        self.record_named(t_s, &id.name(), event);
    }

    /// An event of `who` (a vehicle's name, or `world`).
    pub fn record_named(&mut self, t_s: f64, who: &str, event: &str) {
        self.events.push(EventRecord {
            t_s,
            vehicle: who.to_string(),
            event: event.to_string(),
        });
    }

    fn act(&mut self, t_s: f64, id: VehicleId, a: Action) {
        self.actions.push((id, a));
        self.record(t_s, id, a.name());
    }

    /// Applies the schedule at time `t_s` (start of a tick). Returns the vehicles that
    /// died now (the world keeps their bodies).
    pub fn on_tick(&mut self, t_s: f64) -> Vec<VehicleId> {
        let mut died = Vec::new();
        // windows ending
        for i in 0..self.status.len() {
            let id = VehicleId::from_index(i as u16);
            match self.status[i] {
                Status::Frozen { until_s } if t_s + 1e-9 >= until_s => {
                    self.status[i] = Status::Up;
                    self.act(t_s, id, Action::Resume);
                }
                Status::Down { until_s } if t_s + 1e-9 >= until_s => {
                    self.status[i] = Status::Up;
                    self.act(t_s, id, Action::Restart);
                }
                _ => {}
            }
            if self.throttled_until[i].is_some_and(|until_s| t_s + 1e-9 >= until_s) {
                self.throttled_until[i] = None;
                self.actions.push((id, Action::Unthrottle));
                self.record(t_s, id, "cpu_throttle ended");
            }
        }
        for k in 0..self.list.len() {
            if self.started[k] || t_s + 1e-9 < self.list[k].1.at_s() {
                continue;
            }
            self.started[k] = true;
            let (id, f) = self.list[k].clone();
            let i = id.index() as usize;
            if self.status[i] == Status::Dead {
                continue;
            }
            match f {
                Fault::Kill { .. } => {
                    self.status[i] = Status::Dead;
                    self.act(t_s, id, Action::Kill);
                    died.push(id);
                }
                Fault::Freeze { duration_s, .. } => {
                    if self.status[i] == Status::Up {
                        self.status[i] = Status::Frozen {
                            until_s: t_s + duration_s,
                        };
                        self.act(t_s, id, Action::Freeze);
                    }
                }
                Fault::Crash { .. } => {
                    self.act(t_s, id, Action::Crash);
                    match self.restart.policy {
                        RestartPolicy::Never => {
                            self.status[i] = Status::Dead;
                            died.push(id);
                        }
                        RestartPolicy::OnFailure => {
                            if self.count_crash(t_s, id, "crashed", "") {
                                died.push(id);
                            }
                        }
                    }
                }
                Fault::CpuThrottle { duration_s, cpu, .. } => {
                    self.throttled_until[i] = Some(t_s + duration_s);
                    self.actions.push((id, Action::Throttle));
                    self.record(t_s, id, &format!("cpu_throttle ({cpu} of a core)"));
                }
                Fault::ClockStep { step_s, .. } => self.record(t_s, id, &format!("clock_step ({step_s:+} s)")),
                Fault::Byzantine { model, .. } => self.record(t_s, id, &format!("byzantine ({})", model.name())),
                // continuous faults act where they apply (sense, actuate); record the start
                other => self.record(t_s, id, other.name()),
            }
        }
        died
    }

    /// A vehicle's process died with no fault scheduled (its controller crashed: `why` is
    /// the exit status), as the supervisor reports it: handled like a crash under the
    /// restart policy, except that the process is gone already. With the `never` policy
    /// it fails the run: nothing in the scenario said this vehicle would die. Returns
    /// whether it is dead for good (the world keeps its body).
    pub fn died_unexpectedly(&mut self, t_s: f64, id: VehicleId, why: &str) -> bool {
        let i = id.index() as usize;
        if i >= self.status.len() || matches!(self.status[i], Status::Dead | Status::Down { .. }) {
            return false;
        }
        self.record(t_s, id, &format!("died without a scheduled fault ({why})"));
        match self.restart.policy {
            RestartPolicy::Never => {
                self.status[i] = Status::Dead;
                self.failure.get_or_insert_with(|| {
                    format!("{id} died without a scheduled fault ({why}) and restart.policy is never")
                });
                true
            }
            RestartPolicy::OnFailure => self.count_crash(t_s, id, "died", &format!(" (last: {why})")),
        }
    }

    /// A vehicle cut off from the world: its host is unreachable (its link went down, a
    /// partition). It is out of the run for good, like a killed vehicle (the world keeps
    /// its body, stopped; the others, which hear it no more, re-form without it), and it is
    /// recorded (`lost: <why>`), but it is no failure of the run: surviving the loss is what
    /// such a run shows. Returns whether it was still in the run.
    pub fn lost(&mut self, t_s: f64, id: VehicleId, why: &str) -> bool {
        let i = id.index() as usize;
        if i >= self.status.len() || self.status[i] == Status::Dead {
            return false;
        }
        self.record(t_s, id, &format!("lost: {why}"));
        self.status[i] = Status::Dead;
        true
    }

    /// A crash under `restart.policy = "on-failure"`: counted in its window; within the
    /// limit the vehicle is down for the backoff (false), over it dead for good and the
    /// run failed (true): "{id} {what} N times within W s{detail}; the restart limit is …".
    fn count_crash(&mut self, t_s: f64, id: VehicleId, what: &str, detail: &str) -> bool {
        let i = id.index() as usize;
        let window = self.restart.window_s;
        self.crashes[i].retain(|c| t_s - c < window);
        self.crashes[i].push(t_s);
        let restarts = self.crashes[i].len() as u32;
        if restarts > self.restart.max_restarts {
            self.status[i] = Status::Dead;
            let limit = self.restart.max_restarts;
            self.failure.get_or_insert_with(|| {
                format!(
                    "{id} {what} {restarts} times within {window} s{detail}; the restart limit is {limit} (restart.max_restarts): not restarted"
                )
            });
            true
        } else {
            self.status[i] = Status::Down {
                until_s: t_s + self.restart.backoff_s,
            };
            false
        }
    }

    pub fn take_actions(&mut self) -> Vec<(VehicleId, Action)> {
        std::mem::take(&mut self.actions)
    }

    pub fn events(&self) -> &[EventRecord] {
        &self.events
    }

    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// Sensor faults: the reading vehicle `id` gets at `t_s` instead of the truth.
    pub fn sense(&mut self, id: VehicleId, t_s: f64, truth: OwnState) -> OwnState {
        let i = id.index() as usize;
        let mut r = truth;
        let mut dropout = false;
        for (fid, f) in &self.list {
            if *fid != id || !f.active_at(t_s) {
                continue;
            }
            match f {
                Fault::SensorBias {
                    x_m, y_m, heading_rad, ..
                } => match &mut r {
                    OwnState::Ugv(s) => {
                        s.x_m += x_m;
                        s.y_m += y_m;
                        s.heading_rad = swarm_model::wrap_pi(s.heading_rad + heading_rad);
                    }
                    OwnState::Uav(s) => {
                        s.pos.x += x_m;
                        s.pos.y += y_m;
                    }
                },
                Fault::SensorNoise { sigma_m, sigma_rad, .. } => {
                    let rng = &mut self.noise[i];
                    let (a, b, c): (f64, f64, f64) = (
                        StandardNormal.sample(rng),
                        StandardNormal.sample(rng),
                        StandardNormal.sample(rng),
                    );
                    match &mut r {
                        OwnState::Ugv(s) => {
                            s.x_m += sigma_m * a;
                            s.y_m += sigma_m * b;
                            s.heading_rad = swarm_model::wrap_pi(s.heading_rad + sigma_rad * c);
                        }
                        OwnState::Uav(s) => {
                            s.pos.x += sigma_m * a;
                            s.pos.y += sigma_m * b;
                        }
                    }
                }
                Fault::SensorDropout { .. } => dropout = true,
                _ => {}
            }
        }
        if dropout {
            if let Some(last) = self.last_reading[i] {
                return last;
            }
        }
        self.last_reading[i] = Some(r);
        r
    }

    /// Actuator faults of a UGV: a stuck wheel turns at its fixed speed.
    pub fn actuate_ugv(&self, id: VehicleId, t_s: f64, cmd: UgvCommand, p: &UgvParams) -> UgvCommand {
        let mut c = cmd;
        for (fid, f) in &self.list {
            if let Fault::StuckWheel { wheel, speed_mps, .. } = f {
                if *fid == id && f.active_at(t_s) {
                    let (mut r, mut l) = unicycle::wheel_speeds(p, c);
                    match wheel {
                        Wheel::Left => l = *speed_mps,
                        Wheel::Right => r = *speed_mps,
                    }
                    c = unicycle::from_wheel_speeds(p, r, l);
                }
            }
        }
        c
    }

    /// Actuator faults of the UAV: motor k gives `efficiency` of its thrust.
    pub fn actuate_uav(&self, t_s: f64, rotors: [f64; 4]) -> [f64; 4] {
        let mut r = rotors;
        for (fid, f) in &self.list {
            if let Fault::Motor { motor, efficiency, .. } = f {
                if *fid == VehicleId::Uav && f.active_at(t_s) {
                    // thrust ∝ ω²: a motor at efficiency e acts like ω·√e
                    r[(*motor as usize - 1).min(3)] *= efficiency.max(0.0).sqrt();
                }
            }
        }
        r
    }
}
