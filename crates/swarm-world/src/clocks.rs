//! Each vehicle's own clock: what it reads when the world's time is t.
//!
//! `local(t) = t + offset + drift·t + error·sin(2πt / period) + Σ steps with at_s ≤ t`,
//! from the scenario's `[compute.*]` clock figures and its `clock_step` faults. The world
//! gives a vehicle its clock's time with each input and the arrival times of its inbox,
//! and stamps the vehicle's messages with its clock's time when they were sent: what a
//! real vehicle with that clock would see and send. A pure function of t, so a lockstep
//! run with clock faults is reproducible bit for bit; an ideal clock reads t exactly.

use swarm_model::VehicleId;
use swarm_scenario::compute::compute_for;
use swarm_scenario::faults::Fault;
use swarm_scenario::Scenario;

/// One vehicle's clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clock {
    pub offset_s: f64,
    pub drift: f64,
    pub error_s: f64,
    pub error_period_s: f64,
    /// (at_s, step_s), in time order.
    pub steps: Vec<(f64, f64)>,
}

impl Clock {
    /// Whether it reads the world's time.
    pub fn is_ideal(&self) -> bool {
        self.offset_s == 0.0 && self.drift == 0.0 && self.error_s == 0.0 && self.steps.is_empty()
    }

    /// What it reads at the world's time `t_s`.
    pub fn local(&self, t_s: f64) -> f64 {
        if self.is_ideal() {
            return t_s;
        }
        let mut l = t_s + self.offset_s + self.drift * t_s;
        if self.error_s != 0.0 {
            l += self.error_s * (std::f64::consts::TAU * t_s / self.error_period_s).sin();
        }
        for (at_s, step_s) in &self.steps {
            if t_s + 1e-9 >= *at_s {
                l += step_s;
            }
        }
        l
    }
}

/// The clocks of every vehicle of a run (dense index).
#[derive(Debug, Clone)]
pub struct Clocks {
    clocks: Vec<Clock>,
    any: bool,
}

impl Clocks {
    pub fn new(s: &Scenario) -> Self {
        let n = s.ugvs.len() + 1;
        let mut clocks: Vec<Clock> = (0..n)
            .map(|i| {
                let id = VehicleId::from_index(i as u16);
                compute_for(&s.compute, id).map_or_else(Clock::default, |c| Clock {
                    offset_s: c.clock_offset_s,
                    drift: c.clock_drift_ppm * 1e-6,
                    error_s: c.clock_error_s,
                    error_period_s: c.clock_error_period_s,
                    steps: Vec::new(),
                })
            })
            .collect();
        for f in &s.faults {
            if let Fault::ClockStep {
                vehicle, at_s, step_s, ..
            } = f
            {
                if let Some(c) = VehicleId::parse(vehicle).and_then(|id| clocks.get_mut(id.index() as usize)) {
                    c.steps.push((*at_s, *step_s));
                }
            }
        }
        for c in &mut clocks {
            c.steps.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let any = clocks.iter().any(|c| !c.is_ideal());
        Self { clocks, any }
    }

    /// Whether some vehicle's clock is not the world's.
    pub fn any(&self) -> bool {
        self.any
    }

    /// What vehicle `i`'s (dense index) clock reads at the world's time `t_s`.
    pub fn local(&self, i: usize, t_s: f64) -> f64 {
        self.clocks.get(i).map_or(t_s, |c| c.local(t_s))
    }

    pub fn of(&self, id: VehicleId) -> Option<&Clock> {
        self.clocks.get(id.index() as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clock_offsets_drifts_wobbles_and_steps() {
        let c = Clock {
            offset_s: 0.2,
            drift: 500e-6,
            error_s: 0.0,
            error_period_s: 0.0,
            steps: vec![(30.0, -1.0)],
        };
        assert_eq!(c.local(0.0), 0.2);
        assert!((c.local(10.0) - 10.205).abs() < 1e-12);
        assert!((c.local(29.98) - (29.98 + 0.2 + 0.01499)).abs() < 1e-12);
        assert!(
            (c.local(30.0) - (30.0 + 0.2 + 0.015 - 1.0)).abs() < 1e-12,
            "the step from its time on"
        );
        let w = Clock {
            error_s: 0.01,
            error_period_s: 60.0,
            ..Clock::default()
        };
        assert!(
            (w.local(15.0) - 15.01).abs() < 1e-12,
            "a quarter period: the full error"
        );
        assert!((w.local(30.0) - 30.0).abs() < 1e-12);
        let ideal = Clock::default();
        for t in [0.0, 0.02, 1e6, 12.345] {
            assert_eq!(ideal.local(t).to_bits(), t.to_bits(), "an ideal clock reads t exactly");
        }
    }

    #[test]
    fn a_vehicle_takes_its_own_clock_then_its_class_and_its_steps() {
        let mut s = swarm_scenario::default_scenario();
        use swarm_scenario::compute::ComputeConfig;
        s.compute.insert(
            "ugv".into(),
            ComputeConfig {
                clock_drift_ppm: 100.0,
                ..ComputeConfig::default()
            },
        );
        s.compute.insert(
            "ugv-2".into(),
            ComputeConfig {
                clock_offset_s: 1.0,
                ..ComputeConfig::default()
            },
        );
        s.faults.push(Fault::ClockStep {
            vehicle: "ugv-0".into(),
            at_s: 5.0,
            step_s: 2.0,
        });
        let c = Clocks::new(&s);
        assert!(c.any());
        assert_eq!(c.local(0, 10.0), 10.0, "the UAV's clock is ideal");
        assert!(
            (c.local(1, 10.0) - (10.0 + 0.001 + 2.0)).abs() < 1e-12,
            "ugv-0: class drift and its step"
        );
        assert_eq!(c.local(3, 10.0), 11.0, "ugv-2: its own entry only");
        assert!(!Clocks::new(&swarm_scenario::default_scenario()).any());
    }
}
