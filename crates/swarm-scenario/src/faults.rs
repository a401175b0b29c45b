//! Scheduled faults of a scenario, in simulation time: process faults (kill, freeze,
//! crash), sensor faults (noise, bias, dropout) and actuator faults (a stuck wheel, a weak
//! or dead UAV motor), plus the restart policy of crashed vehicles.
//!
//! ```toml
//! [[faults]]
//! kind = "kill"            # SIGKILL: the body stays where it stopped
//! vehicle = "ugv-2"
//! at_s = 30.0
//!
//! [[faults]]
//! kind = "freeze"          # SIGSTOP for duration_s, then SIGCONT
//! vehicle = "ugv-1"
//! at_s = 20.0
//! duration_s = 5.0
//!
//! [[faults]]
//! kind = "crash"           # the process dies (SIGABRT); [restart] decides what follows
//! vehicle = "ugv-0"
//! at_s = 12.0
//!
//! [[faults]]
//! kind = "sensor_noise"    # also "sensor_bias", "sensor_dropout"
//! vehicle = "ugv-3"
//! at_s = 10.0
//! duration_s = 20.0        # default: to the end of the run
//! sigma_m = 0.05           # noise: position sigma; heading sigma is sigma_rad
//!
//! [[faults]]
//! kind = "stuck_wheel"     # the wheel turns at speed_mps whatever is commanded
//! vehicle = "ugv-1"
//! at_s = 15.0
//! wheel = "left"
//! speed_mps = 0.0
//!
//! [[faults]]
//! kind = "motor"           # UAV motor 1..4 gives `efficiency` of its thrust (0: dead)
//! vehicle = "uav-0"
//! at_s = 5.0
//! motor = 2
//! efficiency = 0.7
//!
//! [[faults]]
//! kind = "byzantine"       # it keeps running but its radio messages lie (the world
//! vehicle = "ugv-2"        # rewrites them; the vehicle itself does not know)
//! at_s = 20.0
//! duration_s = 30.0        # default: to the end of the run
//! model = "offset"         # x_m, y_m added to the position it reports
//! x_m = 3.0                # "random": positions drawn from the arena (seeded)
//!                          # "stale": its reports of lag_s ago (lag_s = 5.0)
//!                          # "mimic": another UGV's report (target = "ugv-0")
//!                          # (user messages: their bytes flipped by a seeded mask)
//!
//! [[faults]]
//! kind = "cpu_throttle"    # its process's CPU budget is `cpu` (share of a core) for a while
//! vehicle = "ugv-3"
//! at_s = 20.0
//! duration_s = 10.0        # default: to the end of the run
//! cpu = 0.05
//!
//! [[faults]]
//! kind = "clock_step"      # the vehicle's clock jumps by step_s (an NTP step; may be < 0)
//! vehicle = "ugv-1"
//! at_s = 30.0
//! step_s = 0.5
//!
//! [restart]
//! policy = "on-failure"    # "never" (default)
//! max_restarts = 3         # at most this many restarts within window_s
//! window_s = 60.0
//! backoff_s = 0.5          # sim time the vehicle stays down before it restarts
//! ```

use serde::{Deserialize, Serialize};
use swarm_model::VehicleId;

/// How a byzantine vehicle's reports lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LieModel {
    /// A fixed error (`x_m`, `y_m`) added to the position it reports.
    Offset,
    /// Positions drawn uniformly from the arena, velocities up to the UGVs' top speed
    /// (from the vehicle's own seeded stream).
    Random,
    /// Its own reports of `lag_s` ago (the first one while the run is younger).
    Stale,
    /// The last report of another UGV (`target`).
    Mimic,
}

impl LieModel {
    pub fn name(self) -> &'static str {
        match self {
            LieModel::Offset => "offset",
            LieModel::Random => "random",
            LieModel::Stale => "stale",
            LieModel::Mimic => "mimic",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Wheel {
    Left,
    Right,
}

/// One scheduled fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    Kill {
        vehicle: String,
        at_s: f64,
    },
    Freeze {
        vehicle: String,
        at_s: f64,
        duration_s: f64,
    },
    Crash {
        vehicle: String,
        at_s: f64,
    },
    SensorNoise {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        #[serde(default)]
        sigma_m: f64,
        #[serde(default)]
        sigma_rad: f64,
    },
    SensorBias {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        #[serde(default)]
        x_m: f64,
        #[serde(default)]
        y_m: f64,
        #[serde(default)]
        heading_rad: f64,
    },
    /// The vehicle gets no fresh state: its last reading is repeated.
    SensorDropout {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
    },
    StuckWheel {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        wheel: Wheel,
        #[serde(default)]
        speed_mps: f64,
    },
    Motor {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        motor: u8,
        efficiency: f64,
    },
    /// The vehicle's process gets `cpu` of a core (a cgroup quota) for `duration_s`.
    CpuThrottle {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        cpu: f64,
    },
    /// The vehicle's clock jumps by `step_s` (see `compute` for its offset and drift).
    ClockStep {
        vehicle: String,
        at_s: f64,
        step_s: f64,
    },
    /// The vehicle runs on, but the world rewrites what its radio messages say.
    Byzantine {
        vehicle: String,
        at_s: f64,
        #[serde(default = "forever")]
        duration_s: f64,
        model: LieModel,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        x_m: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        y_m: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lag_s: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target: Option<String>,
    },
}

fn forever() -> f64 {
    f64::INFINITY
}

impl Fault {
    pub fn vehicle(&self) -> &str {
        match self {
            Fault::Kill { vehicle, .. }
            | Fault::Freeze { vehicle, .. }
            | Fault::Crash { vehicle, .. }
            | Fault::SensorNoise { vehicle, .. }
            | Fault::SensorBias { vehicle, .. }
            | Fault::SensorDropout { vehicle, .. }
            | Fault::StuckWheel { vehicle, .. }
            | Fault::Motor { vehicle, .. }
            | Fault::ClockStep { vehicle, .. }
            | Fault::CpuThrottle { vehicle, .. }
            | Fault::Byzantine { vehicle, .. } => vehicle,
        }
    }
    pub fn at_s(&self) -> f64 {
        match self {
            Fault::Kill { at_s, .. }
            | Fault::Freeze { at_s, .. }
            | Fault::Crash { at_s, .. }
            | Fault::SensorNoise { at_s, .. }
            | Fault::SensorBias { at_s, .. }
            | Fault::SensorDropout { at_s, .. }
            | Fault::StuckWheel { at_s, .. }
            | Fault::Motor { at_s, .. }
            | Fault::ClockStep { at_s, .. }
            | Fault::CpuThrottle { at_s, .. }
            | Fault::Byzantine { at_s, .. } => *at_s,
        }
    }
    /// The window [at_s, at_s + duration_s) of a fault that lasts (sensor, actuator).
    pub fn active_at(&self, t_s: f64) -> bool {
        let d = match self {
            Fault::SensorNoise { duration_s, .. }
            | Fault::SensorBias { duration_s, .. }
            | Fault::SensorDropout { duration_s, .. }
            | Fault::StuckWheel { duration_s, .. }
            | Fault::Motor { duration_s, .. }
            | Fault::Byzantine { duration_s, .. }
            | Fault::CpuThrottle { duration_s, .. }
            | Fault::Freeze { duration_s, .. } => *duration_s,
            Fault::Kill { .. } | Fault::Crash { .. } | Fault::ClockStep { .. } => f64::INFINITY,
        };
        t_s + 1e-9 >= self.at_s() && t_s + 1e-9 < self.at_s() + d
    }
    pub fn name(&self) -> &'static str {
        match self {
            Fault::Kill { .. } => "kill",
            Fault::Freeze { .. } => "freeze",
            Fault::Crash { .. } => "crash",
            Fault::SensorNoise { .. } => "sensor_noise",
            Fault::SensorBias { .. } => "sensor_bias",
            Fault::SensorDropout { .. } => "sensor_dropout",
            Fault::StuckWheel { .. } => "stuck_wheel",
            Fault::Motor { .. } => "motor",
            Fault::ClockStep { .. } => "clock_step",
            Fault::CpuThrottle { .. } => "cpu_throttle",
            Fault::Byzantine { .. } => "byzantine",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    #[default]
    Never,
    OnFailure,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartConfig {
    pub policy: RestartPolicy,
    pub max_restarts: u32,
    pub window_s: f64,
    pub backoff_s: f64,
}

impl Default for RestartConfig {
    fn default() -> Self {
        Self {
            policy: RestartPolicy::Never,
            max_restarts: 3,
            window_s: 60.0,
            backoff_s: 0.5,
        }
    }
}

/// A field of the faults or the restart policy that is invalid, and why (the limit in
/// the message).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

/// Largest sensor bias (m) a fault may add.
pub const MAX_BIAS_M: f64 = 100.0;
/// Largest position noise sigma (m).
pub const MAX_SIGMA_M: f64 = 10.0;
/// Largest wheel speed (m/s) a stuck wheel may turn at.
pub const MAX_STUCK_SPEED_MPS: f64 = 10.0;
/// Longest lag (s) of a `stale` byzantine vehicle's reports.
pub const MAX_LAG_S: f64 = 600.0;
/// Most restarts a policy may allow.
pub const MAX_RESTARTS: u32 = 1000;

/// `v` lies in [lo, hi] (both finite).
fn within(field: String, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), FieldError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(FieldError {
            field,
            message: format!("must be {what} in [{lo}, {hi}], got {v}"),
        })
    }
}

/// A fault's duration: positive, finite or the default "to the end of the run" (inf).
fn duration(field: String, v: f64) -> Result<(), FieldError> {
    if v > 0.0 && !v.is_nan() {
        Ok(())
    } else {
        Err(FieldError {
            field,
            message: format!("must be a positive time (s), or left out for \"to the end of the run\", got {v}"),
        })
    }
}

/// Checks the faults against a scenario with `n_ugvs` UGVs and a time limit of
/// `time_limit_s`: every number finite and in range (the limit in the message), every
/// vehicle one of the scenario's, every fault scheduled before the time limit.
pub fn validate(faults: &[Fault], restart: &RestartConfig, n_ugvs: usize, time_limit_s: f64) -> Result<(), FieldError> {
    let pi = std::f64::consts::PI;
    for (i, f) in faults.iter().enumerate() {
        let field = |k: &str| format!("faults[{i}].{k}");
        let err = |k: &str, message: String| FieldError {
            field: field(k),
            message,
        };
        let id = VehicleId::parse(f.vehicle()).filter(|id| match id {
            VehicleId::Uav => true,
            VehicleId::Ugv(k) => (*k as usize) < n_ugvs,
        });
        let Some(id) = id else {
            return Err(err("vehicle", format!("no vehicle `{}` in this scenario", f.vehicle())));
        };
        if !(f.at_s().is_finite() && f.at_s() >= 0.0 && f.at_s() < time_limit_s) {
            return Err(err(
                "at_s",
                format!(
                    "must be a time ≥ 0 and before time.time_limit_s = {time_limit_s} s (a later fault would never be applied), got {}",
                    f.at_s()
                ),
            ));
        }
        match f {
            Fault::Kill { .. } | Fault::Crash { .. } => {}
            Fault::Freeze { duration_s, .. } => {
                within(field("duration_s"), *duration_s, f64::MIN_POSITIVE, 1e6, "a time (s)")?
            }
            Fault::SensorNoise {
                duration_s,
                sigma_m,
                sigma_rad,
                ..
            } => {
                duration(field("duration_s"), *duration_s)?;
                within(field("sigma_m"), *sigma_m, 0.0, MAX_SIGMA_M, "a noise sigma (m)")?;
                within(field("sigma_rad"), *sigma_rad, 0.0, pi, "a noise sigma (rad)")?;
            }
            Fault::SensorBias {
                duration_s,
                x_m,
                y_m,
                heading_rad,
                ..
            } => {
                duration(field("duration_s"), *duration_s)?;
                within(field("x_m"), *x_m, -MAX_BIAS_M, MAX_BIAS_M, "a bias (m)")?;
                within(field("y_m"), *y_m, -MAX_BIAS_M, MAX_BIAS_M, "a bias (m)")?;
                within(field("heading_rad"), *heading_rad, -pi, pi, "a bias (rad)")?;
            }
            Fault::SensorDropout { duration_s, .. } => duration(field("duration_s"), *duration_s)?,
            Fault::StuckWheel {
                duration_s, speed_mps, ..
            } => {
                if id == VehicleId::Uav {
                    return Err(err("vehicle", "a stuck wheel needs a UGV".into()));
                }
                duration(field("duration_s"), *duration_s)?;
                within(
                    field("speed_mps"),
                    *speed_mps,
                    -MAX_STUCK_SPEED_MPS,
                    MAX_STUCK_SPEED_MPS,
                    "a wheel speed (m/s)",
                )?;
            }
            Fault::Motor {
                duration_s,
                motor,
                efficiency,
                ..
            } => {
                if id != VehicleId::Uav {
                    return Err(err("vehicle", "a motor fault needs the UAV (uav-0)".into()));
                }
                duration(field("duration_s"), *duration_s)?;
                if !(1..=4).contains(motor) {
                    return Err(err("motor", format!("the UAV has motors 1..4, got {motor}")));
                }
                within(field("efficiency"), *efficiency, 0.0, 1.0, "an efficiency")?;
            }
            Fault::CpuThrottle { duration_s, .. } => duration(field("duration_s"), *duration_s)?,
            Fault::ClockStep { step_s, .. } => check_step(*step_s, field("step_s"))?,
            Fault::Byzantine { duration_s, .. } => {
                duration(field("duration_s"), *duration_s)?;
                validate_lie(f, id, n_ugvs, &field)?;
            }
        }
    }
    within(
        "restart.window_s".into(),
        restart.window_s,
        f64::MIN_POSITIVE,
        1e6,
        "a time (s)",
    )?;
    within(
        "restart.backoff_s".into(),
        restart.backoff_s,
        0.0,
        time_limit_s,
        "a time (s) within the time limit",
    )?;
    if restart.max_restarts > MAX_RESTARTS {
        return Err(FieldError {
            field: "restart.max_restarts".into(),
            message: format!("must be at most {MAX_RESTARTS}, got {}", restart.max_restarts),
        });
    }
    Ok(())
}

/// A clock step: finite, within the largest offset, not 0.
fn check_step(step_s: f64, field: String) -> Result<(), FieldError> {
    let lim = crate::compute::MAX_CLOCK_OFFSET_S;
    within(field.clone(), step_s, -lim, lim, "a clock step (s)")?;
    if step_s == 0.0 {
        return Err(FieldError {
            field,
            message: "a step of 0 s is no fault: give the jump (s), < 0 for backwards".into(),
        });
    }
    Ok(())
}

/// The `cpu_throttle` faults for control period `dt_s`: each budget in range
/// ([`crate::compute::check_cpu`]), and no two windows of one vehicle overlapping (the
/// budget of each moment is one fault's).
pub fn validate_cpu(faults: &[Fault], dt_s: f64) -> Result<(), FieldError> {
    let mut windows: Vec<(usize, &str, f64, f64)> = Vec::new();
    for (i, f) in faults.iter().enumerate() {
        if let Fault::CpuThrottle {
            vehicle,
            at_s,
            duration_s,
            cpu,
        } = f
        {
            crate::compute::check_cpu(*cpu, dt_s).map_err(|message| FieldError {
                field: format!("faults[{i}].cpu"),
                message,
            })?;
            let end = at_s + duration_s;
            if let Some((j, ..)) = windows
                .iter()
                .find(|(_, v, a, e)| *v == vehicle.as_str() && *at_s < *e && *a < end)
            {
                return Err(FieldError {
                    field: format!("faults[{i}].at_s"),
                    message: format!("{vehicle}'s cpu_throttle overlaps faults[{j}]'s: one budget at a time"),
                });
            }
            windows.push((i, vehicle, *at_s, end));
        }
    }
    Ok(())
}

/// A byzantine fault's model and the fields it takes: exactly those of its model.
fn validate_lie(f: &Fault, id: VehicleId, n_ugvs: usize, field: &dyn Fn(&str) -> String) -> Result<(), FieldError> {
    let Fault::Byzantine {
        model,
        x_m,
        y_m,
        lag_s,
        target,
        ..
    } = f
    else {
        return Ok(());
    };
    let err = |k: &str, message: String| FieldError {
        field: field(k),
        message,
    };
    let given = [
        ("x_m", x_m.is_some(), LieModel::Offset),
        ("y_m", y_m.is_some(), LieModel::Offset),
        ("lag_s", lag_s.is_some(), LieModel::Stale),
        ("target", target.is_some(), LieModel::Mimic),
    ];
    for (k, present, owner) in given {
        if present && owner != *model {
            return Err(err(
                k,
                format!(
                    "belongs to model \"{}\", not \"{}\": leave it out",
                    owner.name(),
                    model.name()
                ),
            ));
        }
    }
    match model {
        LieModel::Offset => {
            let (x, y) = (x_m.unwrap_or(0.0), y_m.unwrap_or(0.0));
            within(field("x_m"), x, -MAX_BIAS_M, MAX_BIAS_M, "an offset (m)")?;
            within(field("y_m"), y, -MAX_BIAS_M, MAX_BIAS_M, "an offset (m)")?;
            if x == 0.0 && y == 0.0 {
                return Err(err("x_m", "an offset of (0, 0) m is no lie: give x_m or y_m".into()));
            }
        }
        LieModel::Random => {}
        LieModel::Stale => {
            let Some(lag) = lag_s else {
                return Err(err(
                    "lag_s",
                    "model \"stale\" needs lag_s: how old its reports are (s)".into(),
                ));
            };
            within(field("lag_s"), *lag, f64::MIN_POSITIVE, MAX_LAG_S, "a lag (s)")?;
        }
        LieModel::Mimic => {
            let Some(t) = target else {
                return Err(err(
                    "target",
                    "model \"mimic\" needs target: the UGV it reports to be".into(),
                ));
            };
            if id == VehicleId::Uav {
                return Err(err(
                    "model",
                    "\"mimic\" needs a UGV: the UAV has no other vehicle of its kind to pass for".into(),
                ));
            }
            match VehicleId::parse(t) {
                Some(VehicleId::Ugv(k)) if (k as usize) < n_ugvs && VehicleId::Ugv(k) != id => {}
                _ => {
                    return Err(err(
                        "target",
                        format!(
                            "must be another UGV of this scenario (ugv-0 … ugv-{}), got `{t}`",
                            n_ugvs.saturating_sub(1)
                        ),
                    ))
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(f: Fault) -> Result<(), FieldError> {
        validate(&[f], &RestartConfig::default(), 5, 180.0)
    }

    #[test]
    fn every_number_of_a_fault_is_finite_and_in_range() {
        // (regression: NaN, inf and 1e9 in fault parameters were accepted)
        let bias = |x_m: f64| Fault::SensorBias {
            vehicle: "ugv-1".into(),
            at_s: 1.0,
            duration_s: 5.0,
            x_m,
            y_m: 0.0,
            heading_rad: 0.0,
        };
        assert!(check(bias(0.3)).is_ok());
        for bad in [f64::NAN, f64::INFINITY, 1e9] {
            let e = check(bias(bad)).unwrap_err();
            assert_eq!(e.field, "faults[0].x_m", "{e}");
            assert!(e.message.contains("100"), "the limit is named: {e}");
        }
        let stuck = |speed_mps: f64| Fault::StuckWheel {
            vehicle: "ugv-0".into(),
            at_s: 1.0,
            duration_s: f64::INFINITY,
            wheel: Wheel::Left,
            speed_mps,
        };
        assert!(check(stuck(0.0)).is_ok(), "inf duration = to the end of the run");
        for bad in [f64::NAN, f64::NEG_INFINITY, 1e9] {
            assert_eq!(check(stuck(bad)).unwrap_err().field, "faults[0].speed_mps");
        }
        let noise = |sigma_m: f64, duration_s: f64| Fault::SensorNoise {
            vehicle: "uav-0".into(),
            at_s: 0.0,
            duration_s,
            sigma_m,
            sigma_rad: 0.0,
        };
        assert_eq!(check(noise(f64::NAN, 1.0)).unwrap_err().field, "faults[0].sigma_m");
        assert_eq!(check(noise(0.1, f64::NAN)).unwrap_err().field, "faults[0].duration_s");
        assert_eq!(check(noise(0.1, -1.0)).unwrap_err().field, "faults[0].duration_s");
        for backoff_s in [f64::INFINITY, f64::NAN, -1.0, 1e9] {
            let r = RestartConfig {
                backoff_s,
                ..RestartConfig::default()
            };
            let e = validate(&[], &r, 5, 180.0).unwrap_err();
            assert_eq!(e.field, "restart.backoff_s", "{e}");
        }
    }

    fn lie(model: LieModel) -> Fault {
        Fault::Byzantine {
            vehicle: "ugv-2".into(),
            at_s: 10.0,
            duration_s: f64::INFINITY,
            model,
            x_m: None,
            y_m: None,
            lag_s: None,
            target: None,
        }
    }

    fn with(
        f: Fault,
        edit: impl FnOnce(&mut Option<f64>, &mut Option<f64>, &mut Option<f64>, &mut Option<String>),
    ) -> Fault {
        let mut f = f;
        if let Fault::Byzantine {
            x_m,
            y_m,
            lag_s,
            target,
            ..
        } = &mut f
        {
            edit(x_m, y_m, lag_s, target);
        }
        f
    }

    #[test]
    fn a_byzantine_fault_takes_exactly_the_fields_of_its_model() {
        assert!(check(lie(LieModel::Random)).is_ok());
        assert!(check(with(lie(LieModel::Offset), |x, _, _, _| *x = Some(3.0))).is_ok());
        assert!(check(with(lie(LieModel::Stale), |_, _, l, _| *l = Some(5.0))).is_ok());
        assert!(check(with(lie(LieModel::Mimic), |_, _, _, t| *t = Some("ugv-0".into()))).is_ok());
        let cases: Vec<(Fault, &str, &str)> = vec![
            (lie(LieModel::Offset), "faults[0].x_m", "no lie"),
            (
                with(lie(LieModel::Offset), |x, _, _, _| *x = Some(f64::NAN)),
                "faults[0].x_m",
                "100",
            ),
            (
                with(lie(LieModel::Offset), |_, y, _, _| *y = Some(1e9)),
                "faults[0].y_m",
                "100",
            ),
            (lie(LieModel::Stale), "faults[0].lag_s", "needs lag_s"),
            (
                with(lie(LieModel::Stale), |_, _, l, _| *l = Some(-1.0)),
                "faults[0].lag_s",
                "600",
            ),
            (
                with(lie(LieModel::Stale), |_, _, l, _| *l = Some(f64::INFINITY)),
                "faults[0].lag_s",
                "600",
            ),
            (lie(LieModel::Mimic), "faults[0].target", "needs target"),
            (
                with(lie(LieModel::Mimic), |_, _, _, t| *t = Some("ugv-2".into())),
                "faults[0].target",
                "another UGV",
            ),
            (
                with(lie(LieModel::Mimic), |_, _, _, t| *t = Some("ugv-9".into())),
                "faults[0].target",
                "ugv-4",
            ),
            (
                with(lie(LieModel::Mimic), |_, _, _, t| *t = Some("uav-0".into())),
                "faults[0].target",
                "another UGV",
            ),
            (
                with(lie(LieModel::Random), |_, _, l, _| *l = Some(1.0)),
                "faults[0].lag_s",
                "\"stale\"",
            ),
            (
                with(lie(LieModel::Stale), |x, _, l, _| {
                    *l = Some(1.0);
                    *x = Some(1.0)
                }),
                "faults[0].x_m",
                "\"offset\"",
            ),
        ];
        for (f, field, says) in cases {
            let e = check(f.clone()).unwrap_err();
            assert_eq!(e.field, field, "{f:?}: {e}");
            assert!(e.message.contains(says), "{f:?}: {e}");
        }
        let mut uav = with(lie(LieModel::Mimic), |_, _, _, t| *t = Some("ugv-0".into()));
        if let Fault::Byzantine { vehicle, .. } = &mut uav {
            *vehicle = "uav-0".into();
        }
        assert_eq!(check(uav).unwrap_err().field, "faults[0].model");
    }

    #[test]
    fn cpu_throttles_are_in_range_and_one_at_a_time() {
        let t = |at_s: f64, duration_s: f64, cpu: f64| Fault::CpuThrottle {
            vehicle: "ugv-1".into(),
            at_s,
            duration_s,
            cpu,
        };
        assert_eq!(validate_cpu(&[t(1.0, 5.0, 0.1), t(6.0, 1.0, 0.5)], 0.02), Ok(()));
        let e = validate_cpu(&[t(1.0, 5.0, 0.1), t(5.0, 1.0, 0.5)], 0.02).unwrap_err();
        assert_eq!(e.field, "faults[1].at_s");
        assert!(e.message.contains("overlaps faults[0]"), "{e}");
        let e = validate_cpu(&[t(1.0, f64::INFINITY, 0.1), t(100.0, 1.0, 0.5)], 0.02).unwrap_err();
        assert_eq!(
            e.field, "faults[1].at_s",
            "to the end of the run overlaps everything after"
        );
        for bad in [0.0, 0.04, f64::NAN, 1e9] {
            assert_eq!(
                validate_cpu(&[t(1.0, 1.0, bad)], 0.02).unwrap_err().field,
                "faults[0].cpu"
            );
        }
        assert_eq!(check(t(1.0, -1.0, 0.1)).unwrap_err().field, "faults[0].duration_s");
    }

    #[test]
    fn a_fault_after_the_time_limit_is_refused() {
        // (regression: a kill at 59 s of a run that ended at 56.8 s was silently never applied;
        // one past the time limit cannot ever be)
        let kill = |at_s: f64| Fault::Kill {
            vehicle: "ugv-2".into(),
            at_s,
        };
        assert!(check(kill(179.0)).is_ok());
        for at_s in [180.0, 200.0, f64::INFINITY, f64::NAN, -1.0] {
            let e = check(kill(at_s)).unwrap_err();
            assert_eq!(e.field, "faults[0].at_s");
            assert!(e.message.contains("180"), "{e}");
        }
    }
}
