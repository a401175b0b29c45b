//! Scenario files of swarm: the serde types of a scenario (TOML), `validate()` with
//! messages that name the file and field, `load()` with located parse errors, and the
//! embedded default scenario (kinematic-5).
//!
//! Everything a run needs is in the scenario plus a seed: the same file and seed give a
//! bit-identical run.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use swarm_model::agent::{ModelKind, UavAgentParams, UgvAgentParams};
use swarm_model::coordination::d_near;
use swarm_model::metrics::Thresholds;
use swarm_model::planning::CircleObstacle;
use swarm_model::quadrotor::QuadParams;
use swarm_model::unicycle::UgvParams;

pub mod compact;
pub mod compute;
pub mod controllers;
pub mod faults;
pub mod fuzz;
pub mod layouts;
pub mod locate;
mod radio;
pub use radio::*;

/// The embedded default scenario, the same text as `configs/thesis/kinematic-5.toml`.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../configs/thesis/kinematic-5.toml");
pub const DEFAULT_SCENARIO_NAME: &str = "kinematic-5 (embedded default)";

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{path}: cannot read: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}{}: invalid scenario: field `{field}`: {message}", at.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default())]
    Invalid {
        path: String,
        /// Line and column of the field (or of the nearest table the file has).
        at: Option<(usize, usize)>,
        field: String,
        message: String,
    },
    #[error("{path}: cannot read: {why}")]
    NotAFile { path: String, why: String },
    #[error("cannot encode the scenario: {0}")]
    Encode(String),
}

/// The largest scenario file read (bytes).
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Timing of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeConfig {
    /// Control rate of every vehicle (and the lockstep tick rate).
    pub control_rate_hz: f64,
    /// Physics substeps per control period (RK4 for the quadrotor, exact arcs for UGVs).
    pub physics_substeps: u32,
    pub time_limit_s: f64,
    /// The formation must hold this long to count; the run then stops if `stop_on_formation`.
    pub hold_s: f64,
    pub stop_on_formation: bool,
    /// Rows per second and vehicle in trajectory.csv.
    pub trajectory_rate_hz: f64,
    /// The run ends `stalled` when no live vehicle that is not done (a UGV not parked, the
    /// UAV before it hovers on T) has come closer to its goal for this long.
    pub stall_timeout_s: f64,
}

impl Default for TimeConfig {
    fn default() -> Self {
        Self {
            control_rate_hz: 50.0,
            physics_substeps: 20,
            time_limit_s: 180.0,
            hold_s: 2.0,
            stop_on_formation: true,
            trajectory_rate_hz: 10.0,
            stall_timeout_s: 60.0,
        }
    }
}

impl TimeConfig {
    pub fn dt_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    pub x_m: f64,
    pub y_m: f64,
    /// Radius of the formation circle (the thesis never gives it: SPEC).
    pub d_t_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UgvStart {
    pub x_m: f64,
    pub y_m: f64,
    #[serde(default)]
    pub heading_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavConfig {
    /// Start position (hovering, chapter 5).
    pub start_m: [f64; 3],
    #[serde(default)]
    pub body: QuadParams,
    #[serde(default)]
    pub agent: UavAgentParams,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UgvConfig {
    #[serde(default)]
    pub body: UgvParams,
    #[serde(default)]
    pub agent: UgvAgentParams,
}

/// The planar arena (bounds of the PRM's samples).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArenaConfig {
    pub min_m: [f64; 2],
    pub max_m: [f64; 2],
}

impl Default for ArenaConfig {
    fn default() -> Self {
        Self {
            min_m: [-30.0, -30.0],
            max_m: [30.0, 30.0],
        }
    }
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub seed: u64,
    pub model: ModelKind,
    #[serde(default)]
    pub time: TimeConfig,
    pub target: TargetConfig,
    pub uav: UavConfig,
    #[serde(default = "default_ugv")]
    pub ugv: UgvConfig,
    pub ugvs: Vec<UgvStart>,
    #[serde(default)]
    pub radio: RadioConfig,
    #[serde(default)]
    pub obstacles: Vec<CircleObstacle>,
    #[serde(default)]
    pub arena: ArenaConfig,
    #[serde(default)]
    pub thresholds: Thresholds,
    #[serde(default)]
    pub faults: Vec<faults::Fault>,
    #[serde(default)]
    pub restart: faults::RestartConfig,
    /// User controllers by class or vehicle ([`controllers`]); none: the built-in ones.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub controllers: controllers::Controllers,
    /// Onboard computers by class or vehicle ([`compute`]); none: answers applied at once.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub compute: compute::Compute,
}

fn default_ugv() -> UgvConfig {
    UgvConfig {
        body: UgvParams::default(),
        agent: UgvAgentParams::default(),
    }
}

/// The most PRM samples the UAV may plan with (20 000 plan in about a second here).
pub const MAX_PRM_SAMPLES: usize = 20_000;

/// The longest scenario name (bytes): `runs/<name>-<time>-<k>/` stays within a file
/// name's 255 bytes.
pub const MAX_NAME_BYTES: usize = 200;

/// Parses scenario text; `origin` names the file in errors, which give the line and
/// column of the field.
pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    // a syntax or type error: its place and its field, where the field can be told
    let parse_err = |e: toml::de::Error| match e.span().and_then(|s| Some((s.start, locate::field_at(text, s.start)?)))
    {
        Some((at, field)) => ScenarioError::Invalid {
            path: origin.to_string(),
            at: Some(locate::line_col(text, at)),
            field,
            message: e.message().trim_end().to_string(),
        },
        None => ScenarioError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        },
    };
    let tree: toml::Table = toml::from_str(text).map_err(parse_err)?;
    if let Some((field, message)) = locate::bad_number(&tree) {
        return Err(ScenarioError::Invalid {
            path: origin.to_string(),
            at: locate::locate(text, &field),
            field,
            message,
        });
    }
    // Deserialised from the tree already parsed (every process of a run parses the
    // scenario: a second parse of the text was 40 % of a vehicle's start-up parse at
    // N = 256); only a scenario that does not deserialise is parsed again, for the error's
    // line and column.
    let s: Scenario = match toml::Value::Table(tree).try_into() {
        Ok(s) => s,
        Err(_) => toml::from_str(text).map_err(parse_err)?,
    };
    s.validate(origin).map_err(|e| match e {
        ScenarioError::Invalid {
            path, field, message, ..
        } => ScenarioError::Invalid {
            at: locate::locate(text, &field),
            path,
            field,
            message,
        },
        e => e,
    })?;
    Ok(s)
}

/// Reads, parses and validates a scenario file. Only a regular file of at most
/// [`MAX_FILE_BYTES`] is read (a FIFO would block, /dev/zero never end).
pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
    let origin = path.display().to_string();
    let text = read_text(path, MAX_FILE_BYTES).map_err(|e| e.of_scenario(&origin))?;
    parse(&text, &origin)
}

/// Why a text file was not read.
#[derive(Debug)]
pub enum ReadError {
    Io(std::io::Error),
    Not(String),
}

impl ReadError {
    /// This error as the error of reading the scenario file `origin`.
    pub fn of_scenario(self, origin: &str) -> ScenarioError {
        match self {
            ReadError::Io(err) => ScenarioError::Io {
                path: origin.to_string(),
                err,
            },
            ReadError::Not(why) => ScenarioError::NotAFile {
                path: origin.to_string(),
                why,
            },
        }
    }
}

/// Reads `path` as UTF-8 text if it is a regular file of at most `max` bytes.
pub fn read_text(path: &Path, max: u64) -> Result<String, ReadError> {
    String::from_utf8(read_bytes(path, max)?)
        .map_err(|e| ReadError::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, e.utf8_error())))
}

/// Reads `path` if it is a regular file of at most `max` bytes. The file's type is
/// checked on what was opened, not on its name: opened without blocking (a FIFO or a
/// device swapped in under the name between a look and the open neither blocks nor is
/// read), then looked at.
pub fn read_bytes(path: &Path, max: u64) -> Result<Vec<u8>, ReadError> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(ReadError::Io)?;
    let m = f.metadata().map_err(ReadError::Io)?;
    if !m.file_type().is_file() {
        return Err(ReadError::Not("it is not a regular file".into()));
    }
    if m.len() > max {
        return Err(ReadError::Not(format!(
            "{} bytes is more than the {max} bytes allowed",
            m.len()
        )));
    }
    let mut bytes = Vec::with_capacity(m.len() as usize);
    f.take(max + 1).read_to_end(&mut bytes).map_err(ReadError::Io)?;
    if bytes.len() as u64 > max {
        return Err(ReadError::Not(format!("more than the {max} bytes allowed")));
    }
    Ok(bytes)
}

/// The embedded default scenario (kinematic-5).
pub fn default_scenario() -> Scenario {
    match parse(DEFAULT_SCENARIO, DEFAULT_SCENARIO_NAME) {
        Ok(s) => s,
        // The embedded text is checked by a unit test.
        Err(e) => panic!("embedded default scenario is invalid: {e}"),
    }
}

/// Where a scenario came from (for run directories and messages).
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    Embedded,
    File(PathBuf),
}

impl Scenario {
    pub fn n_ugvs(&self) -> usize {
        self.ugvs.len()
    }

    /// The user controller of `id`, if the scenario names one ([`controllers`]).
    pub fn controller_for(&self, id: swarm_model::VehicleId) -> Option<&controllers::ControllerConfig> {
        controllers::controller_for(&self.controllers, id)
    }

    /// The resolved scenario as TOML (every default filled in).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"))
    }

    /// Checks the physics of the scenario; the error names the field. The checks run in
    /// the order of the file (the first one that fails is the error): each group of
    /// figures is a table of (field, figure, check) rows ([`Figure`]), followed by the
    /// checks that relate figures to each other.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let checks: [fn(&Scenario) -> Checked; 9] = [
            Scenario::check_name,
            Scenario::check_time,
            Scenario::check_ugv_group,
            Scenario::check_avoidance,
            Scenario::check_uav,
            Scenario::check_radio_and_arena,
            Scenario::check_obstacles,
            Scenario::check_starts,
            Scenario::check_faults_and_controllers,
        ];
        for check in checks {
            check(self).map_err(|(field, message)| ScenarioError::Invalid {
                path: origin.to_string(),
                at: None,
                field,
                message,
            })?;
        }
        Ok(())
    }

    fn check_name(&self) -> Checked {
        if self.name.trim().is_empty() {
            return bad("name", "must not be empty".into());
        }
        if self.name.len() > MAX_NAME_BYTES {
            return bad(
                "name",
                format!(
                    "{} bytes is longer than the {MAX_NAME_BYTES} bytes allowed (a run directory is named after it)",
                    self.name.len()
                ),
            );
        }
        Ok(())
    }

    fn check_time(&self) -> Checked {
        let t = &self.time;
        check_figures(
            self,
            &[
                ("time.control_rate_hz", |s| s.time.control_rate_hz, Check::Positive),
                (
                    "time.control_rate_hz",
                    |s| s.time.control_rate_hz,
                    Check::AtMostHz(2000.0),
                ),
            ],
        )?;
        if t.physics_substeps == 0 || t.physics_substeps > 1000 {
            return bad(
                "time.physics_substeps",
                format!("must be 1..=1000, got {}", t.physics_substeps),
            );
        }
        let physics_dt = t.dt_s() / t.physics_substeps as f64;
        if physics_dt > 0.005 {
            return bad(
                "time.physics_substeps",
                format!("physics step {physics_dt:.4} s is too coarse for the quadrotor (at most 0.005 s)"),
            );
        }
        check_figures(
            self,
            &[
                ("time.time_limit_s", |s| s.time.time_limit_s, Check::Positive),
                ("time.hold_s", |s| s.time.hold_s, Check::NonNegative),
                (
                    "time.trajectory_rate_hz",
                    |s| s.time.trajectory_rate_hz,
                    Check::Positive,
                ),
                ("time.stall_timeout_s", |s| s.time.stall_timeout_s, Check::Positive),
                ("target.d_t_m", |s| s.target.d_t_m, Check::Positive),
            ],
        )
    }

    fn check_ugv_group(&self) -> Checked {
        if self.ugvs.is_empty() {
            return bad("ugvs", "a scenario needs at least one UGV".into());
        }
        if self.ugvs.len() > 1024 {
            return bad("ugvs", format!("{} UGVs is above the limit of 1024", self.ugvs.len()));
        }
        check_figures(
            self,
            &[
                ("ugv.body.max_speed_mps", |s| s.ugv.body.max_speed_mps, Check::Positive),
                (
                    "ugv.body.max_turn_radps",
                    |s| s.ugv.body.max_turn_radps,
                    Check::Positive,
                ),
                ("ugv.body.half_axle_m", |s| s.ugv.body.half_axle_m, Check::Positive),
                ("ugv.body.radius_m", |s| s.ugv.body.radius_m, Check::Positive),
                (
                    "ugv.body.command_timeout_s",
                    |s| s.ugv.body.command_timeout_s,
                    Check::Positive,
                ),
            ],
        )?;
        let b = &self.ugv.body;
        let n = self.ugvs.len();
        let dn = d_near(self.target.d_t_m, n);
        let need = 2.0 * b.radius_m + 2.0 * self.ugv.agent.avoidance.stop_gap_m;
        if n >= 2 && dn < need {
            return bad(
                "target.d_t_m",
                format!(
                    "circle too small: {n} UGVs of radius {} m on d_T = {} m are only {dn:.2} m apart (need ≥ {need:.2} m)",
                    b.radius_m, self.target.d_t_m,
                ),
            );
        }
        Ok(())
    }

    fn check_avoidance(&self) -> Checked {
        let av = &self.ugv.agent.avoidance;
        check_figures(
            self,
            &[
                (
                    "ugv.agent.avoidance.stop_gap_m",
                    |s| s.ugv.agent.avoidance.stop_gap_m,
                    Check::Positive,
                ),
                (
                    "ugv.agent.avoidance.yield_after_s",
                    |s| s.ugv.agent.avoidance.yield_after_s,
                    Check::Positive,
                ),
                (
                    "ugv.agent.avoidance.back_off_s",
                    |s| s.ugv.agent.avoidance.back_off_s,
                    Check::Positive,
                ),
                (
                    "ugv.agent.avoidance.sector_half_angle_rad",
                    |s| s.ugv.agent.avoidance.sector_half_angle_rad,
                    Check::BelowRightAngle,
                ),
            ],
        )?;
        for (field, v) in [
            ("ugv.agent.avoidance.slow_gap_m", av.slow_gap_m),
            ("ugv.agent.avoidance.steer_range_m", av.steer_range_m),
        ] {
            if v <= av.stop_gap_m {
                return bad(field, format!("must be above stop_gap_m ({}), got {v}", av.stop_gap_m));
            }
        }
        if av.stubborn_after_s < av.yield_after_s {
            return bad(
                "ugv.agent.avoidance.stubborn_after_s",
                format!(
                    "must be at least yield_after_s ({}), got {}",
                    av.yield_after_s, av.stubborn_after_s
                ),
            );
        }
        check_figures(
            self,
            &[
                (
                    "ugv.agent.status_rate_hz",
                    |s| s.ugv.agent.status_rate_hz,
                    Check::Positive,
                ),
                (
                    "ugv.agent.neighbour_timeout_s",
                    |s| s.ugv.agent.neighbour_timeout_s,
                    Check::Positive,
                ),
                (
                    "ugv.agent.uav_timeout_s",
                    |s| s.ugv.agent.uav_timeout_s,
                    Check::Positive,
                ),
                (
                    "ugv.agent.reference_speed_frac",
                    |s| s.ugv.agent.reference_speed_frac,
                    Check::Fraction,
                ),
            ],
        )
    }

    fn check_uav(&self) -> Checked {
        let u = &self.uav;
        check_figures(
            self,
            &[
                ("uav.body.mass_kg", |s| s.uav.body.mass_kg, Check::Positive),
                ("uav.body.thrust_factor", |s| s.uav.body.thrust_factor, Check::Positive),
                (
                    "uav.body.max_rotor_speed_radps",
                    |s| s.uav.body.max_rotor_speed_radps,
                    Check::Positive,
                ),
            ],
        )?;
        if u.body.max_thrust_n() <= u.body.mass_kg * u.body.gravity_mps2 * 1.2 {
            return bad(
                "uav.body.max_rotor_speed_radps",
                format!(
                    "the rotors give at most {:.2} N against a weight of {:.2} N: the UAV cannot fly",
                    u.body.max_thrust_n(),
                    u.body.mass_kg * u.body.gravity_mps2
                ),
            );
        }
        check_figures(
            self,
            &[
                ("uav.agent.altitude_m", |s| s.uav.agent.altitude_m, Check::Positive),
                (
                    "uav.agent.flight_time_s",
                    |s| s.uav.agent.flight_time_s,
                    Check::Positive,
                ),
                (
                    "uav.agent.beacon_rate_hz",
                    |s| s.uav.agent.beacon_rate_hz,
                    Check::Positive,
                ),
            ],
        )?;
        if u.agent.via_points {
            check_figures(
                self,
                &[(
                    "uav.agent.via_speed_mps",
                    |s| s.uav.agent.via_speed_mps,
                    Check::Positive,
                )],
            )?;
            if !(1..=MAX_PRM_SAMPLES).contains(&u.agent.prm_samples) {
                return bad(
                    "uav.agent.prm_samples",
                    format!(
                        "must be 1 to {MAX_PRM_SAMPLES} (more takes longer to plan than a vehicle gets to start), got {}",
                        u.agent.prm_samples
                    ),
                );
            }
        }
        if !u.start_m.iter().all(|v| v.is_finite()) || u.start_m[2] < 0.0 {
            return bad("uav.start_m", format!("must be finite with z ≥ 0, got {:?}", u.start_m));
        }
        Ok(())
    }

    fn check_radio_and_arena(&self) -> Checked {
        self.radio.validate(self.ugvs.len()).map_err(|e| (e.field, e.message))?;
        let ar = &self.arena;
        if !(ar.min_m[0] < ar.max_m[0] && ar.min_m[1] < ar.max_m[1]) {
            return bad(
                "arena",
                format!("min_m {:?} must be below max_m {:?}", ar.min_m, ar.max_m),
            );
        }
        let inside =
            |x: f64, y: f64| (ar.min_m[0]..=ar.max_m[0]).contains(&x) && (ar.min_m[1]..=ar.max_m[1]).contains(&y);
        if !inside(self.target.x_m, self.target.y_m) {
            return bad(
                "target",
                format!(
                    "({}, {}) lies outside the arena [{}, {}] × [{}, {}] m, where the UAV plans its path",
                    self.target.x_m, self.target.y_m, ar.min_m[0], ar.max_m[0], ar.min_m[1], ar.max_m[1]
                ),
            );
        }
        Ok(())
    }

    fn check_obstacles(&self) -> Checked {
        for (i, o) in self.obstacles.iter().enumerate() {
            if !(o.radius_m > 0.0 && o.radius_m.is_finite() && o.x_m.is_finite() && o.y_m.is_finite()) {
                return bad(
                    &format!("obstacles[{i}]"),
                    format!("needs a finite centre and a positive radius, got {o:?}"),
                );
            }
        }
        // Every slot must be reachable: the slots rotate off the obstacles (see
        // swarm_model::slots); a layout where no rotation leaves a UGV's radius plus the
        // avoidance stop gap between every slot and every obstacle is refused (an
        // obstacle 0.05 m clear of the circle would leave the UGV beside it unparked).
        if self.obstacles.is_empty() || self.ugvs.is_empty() {
            return Ok(());
        }
        let gap = self.ugv.agent.avoidance.stop_gap_m;
        let radius = self.ugv.body.radius_m;
        let need = radius + gap;
        let t = swarm_model::Vector2::new(self.target.x_m, self.target.y_m);
        let n = self.ugvs.len();
        let best = swarm_model::slots::best_clearance(t, self.target.d_t_m, n, &self.obstacles);
        if best.clearance_m < need {
            let i = best.obstacle.unwrap_or(0);
            return bad(
                &format!("obstacles[{i}]"),
                format!(
                    "leaves no room for {n} evenly spaced slots on the circle of d_T {} m around the target: every slot needs at least {need:.3} m of clearance from every obstacle (a UGV's radius {radius} + the avoidance stop gap {gap}), and the best rotation of the slots leaves only {:.3} m from this one",
                    self.target.d_t_m,
                    best.clearance_m
                ),
            );
        }
        Ok(())
    }

    fn check_starts(&self) -> Checked {
        let r = self.ugv.body.radius_m;
        for (i, s) in self.ugvs.iter().enumerate() {
            if !(s.x_m.is_finite() && s.y_m.is_finite() && s.heading_deg.is_finite()) {
                return bad(&format!("ugvs[{i}]"), "start pose must be finite".into());
            }
            for (j, o) in self.ugvs.iter().enumerate().take(i) {
                let d = ((s.x_m - o.x_m).powi(2) + (s.y_m - o.y_m).powi(2)).sqrt();
                if d < 2.0 * r {
                    return bad(
                        &format!("ugvs[{i}]"),
                        format!("starts overlapping ugvs[{j}] ({d:.2} m apart)"),
                    );
                }
            }
            for (j, o) in self.obstacles.iter().enumerate() {
                let d = ((s.x_m - o.x_m).powi(2) + (s.y_m - o.y_m).powi(2)).sqrt();
                if d < o.radius_m + r {
                    return bad(&format!("ugvs[{i}]"), format!("starts inside obstacles[{j}]"));
                }
            }
        }
        Ok(())
    }

    fn check_faults_and_controllers(&self) -> Checked {
        let t = &self.time;
        faults::validate(&self.faults, &self.restart, self.ugvs.len(), t.time_limit_s)
            .and_then(|()| faults::validate_cpu(&self.faults, t.dt_s()))
            .map_err(|e| (e.field, e.message))?;
        if t.hold_s >= t.time_limit_s {
            return bad("time.hold_s", "must be shorter than time.time_limit_s".into());
        }
        controllers::validate(&self.controllers, self.ugvs.len())?;
        compute::validate(&self.compute, self.ugvs.len(), self.time.dt_s())
    }
}

/// What a check of [`Scenario::validate`] says: nothing, or the field and what is wrong.
type Checked = Result<(), (String, String)>;

fn bad(field: &str, message: String) -> Checked {
    Err((field.to_string(), message))
}

/// How a figure is checked.
#[derive(Debug, Clone, Copy)]
enum Check {
    /// A finite number > 0.
    Positive,
    /// A finite number ≥ 0.
    NonNegative,
    /// A rate of at most this many Hz.
    AtMostHz(f64),
    /// In (0, 1].
    Fraction,
    /// In (0, π/2).
    BelowRightAngle,
}

impl Check {
    /// What is wrong with `v`, if anything.
    fn fails(self, v: f64) -> Option<String> {
        let ok = match self {
            Check::Positive => v.is_finite() && v > 0.0,
            Check::NonNegative => v.is_finite() && v >= 0.0,
            Check::AtMostHz(max) => v <= max,
            Check::Fraction => v > 0.0 && v <= 1.0,
            Check::BelowRightAngle => v > 0.0 && v < std::f64::consts::FRAC_PI_2,
        };
        (!ok).then(|| match self {
            Check::Positive => format!("must be a positive number, got {v}"),
            Check::NonNegative => format!("must be ≥ 0, got {v}"),
            Check::AtMostHz(max) => format!("{v} Hz is above the {max} Hz limit"),
            Check::Fraction => format!("must be in (0, 1], got {v}"),
            Check::BelowRightAngle => format!("must be in (0, π/2), got {v}"),
        })
    }
}

/// One row of a table of figures: its field, how it is read, its check.
type Figure = (&'static str, fn(&Scenario) -> f64, Check);

/// Checks the rows of `table` in order: the first that fails is the error.
fn check_figures(s: &Scenario, table: &[Figure]) -> Checked {
    for (field, read, check) in table {
        if let Some(message) = check.fails(read(s)) {
            return bad(field, message);
        }
    }
    Ok(())
}

/// A scenario with `n` UGVs at seeded random, non-overlapping starts 8–14 m from T
/// (random headings), the UAV hovering near them, and d_T chosen so the circle has room
/// (d_near ≥ 2 m, d_T ≥ 1.2 m). Used for the beyond-the-thesis success tables and sweeps.
pub fn random_starts(model: ModelKind, n: usize, seed: u64) -> Scenario {
    use rand::{Rng, SeedableRng};
    let mut s = default_scenario();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed0f_57a7_u64.wrapping_mul(n as u64 + 1));
    s.name = format!("random-{}-{n}-s{seed}", format!("{model:?}").to_lowercase());
    s.description = "seeded random starts".into();
    s.seed = seed;
    s.model = model;
    s.target = TargetConfig {
        x_m: 0.0,
        y_m: 0.0,
        d_t_m: if n >= 2 {
            (1.0 / (std::f64::consts::PI / n as f64).sin()).max(1.2)
        } else {
            1.2
        },
    };
    let bearing: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    let mut starts: Vec<UgvStart> = Vec::with_capacity(n);
    let min_gap = 1.0;
    let mut tries = 0;
    while starts.len() < n && tries < 100_000 {
        tries += 1;
        let r: f64 = rng.gen_range(8.0..14.0);
        let a: f64 = bearing + rng.gen_range(-0.6..0.6);
        let (x, y) = (r * a.cos(), r * a.sin());
        if starts
            .iter()
            .all(|o| ((o.x_m - x).powi(2) + (o.y_m - y).powi(2)).sqrt() >= min_gap)
        {
            starts.push(UgvStart {
                x_m: x,
                y_m: y,
                heading_deg: rng.gen_range(-180.0..180.0),
            });
        }
    }
    let cx = starts.iter().map(|u| u.x_m).sum::<f64>() / starts.len().max(1) as f64;
    let cy = starts.iter().map(|u| u.y_m).sum::<f64>() / starts.len().max(1) as f64;
    s.uav.start_m = [cx * 0.85, cy * 0.85, 3.0];
    s.ugvs = starts;
    if model == ModelKind::Dynamic {
        s.uav.agent.beacon_rate_hz = 3.0;
        s.radio.uav_to_ugv.delay_s = 0.1;
    }
    s.time.time_limit_s = 240.0;
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: the reader looked at the file's type by name and then opened it by
    /// name, so a symlink flipped between a small file and a FIFO in that window blocked
    /// it in `open` for ever. Flipped as fast as possible during 100 000 reads, every read
    /// ends (a file's bytes, or "not a regular file"), within a watchdog.
    #[test]
    fn a_fifo_swapped_in_under_the_name_never_blocks_the_reader() {
        use std::sync::atomic::{AtomicBool, Ordering};
        use std::sync::Arc;
        let dir = std::env::temp_dir().join(format!("swarm-fifo-swap-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (file, fifo, link) = (dir.join("file"), dir.join("fifo"), dir.join("link"));
        std::fs::write(&file, "name = \"x\"\n").unwrap();
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads the NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        std::os::unix::fs::symlink(&file, &link).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flipper = {
            let (stop, dir) = (stop.clone(), dir.clone());
            std::thread::spawn(move || {
                let tmp = dir.join("link.tmp");
                let mut k = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    let target = if k.is_multiple_of(2) { &fifo } else { &file };
                    let _ = std::fs::remove_file(&tmp);
                    let _ = std::os::unix::fs::symlink(target, &tmp);
                    let _ = std::fs::rename(&tmp, dir.join("link"));
                    k += 1;
                }
            })
        };
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let reader = std::thread::spawn(move || {
            let (mut read, mut refused) = (0, 0);
            for _ in 0..100_000 {
                match read_bytes(&link, 1024) {
                    Ok(b) => {
                        assert_eq!(b, b"name = \"x\"\n");
                        read += 1;
                    }
                    Err(_) => refused += 1,
                }
            }
            let _ = done_tx.send((read, refused));
        });
        let got = done_rx.recv_timeout(std::time::Duration::from_secs(60));
        stop.store(true, Ordering::Relaxed);
        let _ = flipper.join();
        let (read, refused) = got.expect("a read blocked on the FIFO swapped in under its name");
        let _ = reader.join();
        assert_eq!(read + refused, 100_000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn embedded_default_is_valid() {
        let s = default_scenario();
        assert_eq!(s.name, "kinematic-5");
        assert_eq!(s.n_ugvs(), 5);
    }

    #[test]
    fn every_config_file_loads() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut seen = 0;
        let mut stack = vec![root];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).expect("configs dir") {
                let p = e.expect("entry").path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "toml") && dir.file_name().is_some_and(|d| d != "sweeps") {
                    load(&p).unwrap_or_else(|e| panic!("{e}"));
                    seen += 1;
                }
            }
        }
        assert!(seen >= 6, "only {seen} scenario files found");
    }

    #[test]
    fn unknown_field_is_reported_with_its_line() {
        let text = DEFAULT_SCENARIO.replace("[target]", "[target]\nradius_typo = 3");
        let e = parse(&text, "x.toml").expect_err("must fail");
        let m = e.to_string();
        assert!(m.starts_with("x.toml:"), "{m}");
        assert!(m.contains("radius_typo") && m.contains("line"), "{m}");
    }

    #[test]
    fn an_obstacle_near_the_circle_is_accepted_when_the_slots_can_rotate_off_it() {
        // (regression: 0.05 m of clearance from the circle was accepted but the slots
        // never moved, and the UGV beside it never parked; now the slots rotate off it)
        let base = default_scenario();
        let b = base.ugv.body.radius_m;
        let mut s = base.clone();
        s.obstacles = vec![CircleObstacle {
            x_m: s.target.x_m + s.target.d_t_m + b + 0.5 + 0.05,
            y_m: s.target.y_m,
            radius_m: 0.5,
        }];
        s.validate("f.toml")
            .expect("one obstacle beside the circle leaves room");
    }

    #[test]
    fn a_layout_where_no_slot_rotation_is_clear_is_refused_naming_the_obstacle_and_both_clearances() {
        let mut s = default_scenario();
        let (d, n) = (s.target.d_t_m, s.ugvs.len());
        assert_eq!(n, 5);
        // obstacles on the circle every 18° (a quarter of the 72° slot spacing): wherever
        // the slots go, one lies about 9° from an obstacle
        s.obstacles = (0..4)
            .map(|k| {
                let a = (18.0 * k as f64).to_radians();
                CircleObstacle {
                    x_m: s.target.x_m + d * a.cos(),
                    y_m: s.target.y_m + d * a.sin(),
                    radius_m: 0.15,
                }
            })
            .collect();
        let e = s.validate("f.toml").unwrap_err().to_string();
        let need = s.ugv.body.radius_m + s.ugv.agent.avoidance.stop_gap_m;
        assert!(e.contains("f.toml") && e.contains("obstacles["), "{e}");
        assert!(e.contains(&format!("at least {need:.3} m")), "{e}");
        let best = swarm_model::slots::best_clearance(
            swarm_model::Vector2::new(s.target.x_m, s.target.y_m),
            d,
            n,
            &s.obstacles,
        );
        assert!(best.clearance_m < need);
        assert!(e.contains(&format!("leaves only {:.3} m", best.clearance_m)), "{e}");
        // two obstacles 18° apart leave a gap the slots fit in
        s.obstacles.truncate(2);
        s.validate("f.toml").expect("two obstacles leave room");
    }

    #[test]
    fn physics_errors_name_the_field() {
        let mut s = default_scenario();
        s.radio.ugv_to_ugv.loss = 1.5;
        let m = s.validate("f.toml").expect_err("loss").to_string();
        assert!(m.contains("radio.ugv_to_ugv.loss"), "{m}");
        let mut s = default_scenario();
        s.target.d_t_m = 0.3;
        let m = s.validate("f.toml").expect_err("d_t").to_string();
        assert!(m.contains("target.d_t_m") && m.contains("too small"), "{m}");
        let mut s = default_scenario();
        s.ugvs[1] = s.ugvs[0];
        let m = s.validate("f.toml").expect_err("overlap").to_string();
        assert!(m.contains("ugvs[1]"), "{m}");
        let mut s = default_scenario();
        s.uav.body.max_rotor_speed_radps = 100.0;
        assert!(s.validate("f.toml").is_err());
    }

    #[test]
    fn resolved_toml_round_trips() {
        let s = default_scenario();
        let back = parse(&s.to_toml(), "resolved").expect("resolved scenario parses");
        assert_eq!(back, s);
    }
}
