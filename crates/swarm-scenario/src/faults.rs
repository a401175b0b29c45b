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
//! [restart]
//! policy = "on-failure"    # "never" (default)
//! max_restarts = 3         # at most this many restarts within window_s
//! window_s = 60.0
//! backoff_s = 0.5          # sim time the vehicle stays down before it restarts
//! ```

use serde::{Deserialize, Serialize};
use swarm_model::VehicleId;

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
            | Fault::Motor { vehicle, .. } => vehicle,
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
            | Fault::Motor { at_s, .. } => *at_s,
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
            | Fault::Freeze { duration_s, .. } => *duration_s,
            Fault::Kill { .. } | Fault::Crash { .. } => f64::INFINITY,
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

/// Checks the faults against a scenario with `n_ugvs` UGVs; the error is (field, message).
pub fn validate(faults: &[Fault], restart: &RestartConfig, n_ugvs: usize) -> Result<(), (String, String)> {
    for (i, f) in faults.iter().enumerate() {
        let field = |k: &str| format!("faults[{i}].{k}");
        let id = VehicleId::parse(f.vehicle()).filter(|id| match id {
            VehicleId::Uav => true,
            VehicleId::Ugv(k) => (*k as usize) < n_ugvs,
        });
        let Some(id) = id else {
            return Err((
                field("vehicle"),
                format!("no vehicle `{}` in this scenario", f.vehicle()),
            ));
        };
        if !(f.at_s().is_finite() && f.at_s() >= 0.0) {
            return Err((field("at_s"), format!("must be a time ≥ 0, got {}", f.at_s())));
        }
        match f {
            Fault::Freeze { duration_s, .. } if !(duration_s.is_finite() && *duration_s > 0.0) => {
                return Err((
                    field("duration_s"),
                    format!("must be a positive time, got {duration_s}"),
                ));
            }
            Fault::SensorNoise { duration_s, .. }
            | Fault::SensorBias { duration_s, .. }
            | Fault::SensorDropout { duration_s, .. }
            | Fault::StuckWheel { duration_s, .. }
            | Fault::Motor { duration_s, .. }
                if duration_s.is_nan() || *duration_s <= 0.0 =>
            {
                return Err((field("duration_s"), format!("must be positive, got {duration_s}")));
            }
            Fault::SensorNoise { sigma_m, sigma_rad, .. } if *sigma_m < 0.0 || *sigma_rad < 0.0 => {
                return Err((field("sigma_m"), "noise sigmas must be ≥ 0".into()));
            }
            Fault::StuckWheel { .. } if id == VehicleId::Uav => {
                return Err((field("vehicle"), "a stuck wheel needs a UGV".into()));
            }
            Fault::Motor { .. } if id != VehicleId::Uav => {
                return Err((field("vehicle"), "a motor fault needs the UAV (uav-0)".into()));
            }
            Fault::Motor { motor, .. } if !(1..=4).contains(motor) => {
                return Err((field("motor"), format!("the UAV has motors 1..4, got {motor}")));
            }
            Fault::Motor { efficiency, .. } if !(0.0..=1.0).contains(efficiency) => {
                return Err((field("efficiency"), format!("must be in [0, 1], got {efficiency}")));
            }
            _ => {}
        }
    }
    if restart.policy == RestartPolicy::OnFailure && !(restart.window_s > 0.0 && restart.backoff_s >= 0.0) {
        return Err(("restart".into(), "window_s must be > 0 and backoff_s ≥ 0".into()));
    }
    Ok(())
}
