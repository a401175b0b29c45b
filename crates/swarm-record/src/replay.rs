//! Replay of one vehicle: its recorded inputs fed to a controller in this process, every
//! answer compared with the recorded one bit for bit, the first difference reported.
//!
//! The controller is built as the vehicle's process built it: from the scenario before
//! the first input, and again on the first input after each restart (the input says
//! `rebuilt`). Inputs the vehicle gave no recorded answer to (a missed deadline, in a run
//! as processes) are still stepped on and counted as `unanswered`: the process may or may
//! not have stepped on them, so a divergence after one is reported as possibly caused by
//! it.

use crate::read::Recording;
use crate::schema::{Field, InputRec, OutputRec};
use crate::RecordError;
use std::collections::BTreeMap;
use std::fmt;
use swarm_controller::{BuildContext, ControllerFactory};
use swarm_model::VehicleId;
use swarm_scenario::Scenario;

/// The first answer that differs from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub tick: u64,
    pub t_s: f64,
    /// Which figure (`command.u1_mps`, `outbox[0].pos_m[1]`, `outbox.len`…).
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    pub vehicle: String,
    /// Inputs fed to the controller.
    pub steps: usize,
    /// Answers compared (bit for bit).
    pub compared: usize,
    /// Controllers built on a restart.
    pub rebuilds: usize,
    /// Ticks whose input got no recorded answer.
    pub unanswered: Vec<u64>,
    pub divergence: Option<Divergence>,
}

impl ReplayReport {
    pub fn identical(&self) -> bool {
        self.divergence.is_none()
    }
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.divergence {
            None => write!(
                f,
                "{}: {} steps replayed, {} answers compared: all identical bit for bit",
                self.vehicle, self.steps, self.compared
            )?,
            Some(d) => write!(
                f,
                "{}: DIVERGED at tick {} (t = {:.2} s), field {}: recorded {}, replayed {} ({} answers identical before it)",
                self.vehicle, d.tick, d.t_s, d.field, d.recorded, d.replayed, self.compared
            )?,
        }
        if self.rebuilds > 0 {
            write!(f, "; {} restart(s) rebuilt the controller", self.rebuilds)?;
        }
        if !self.unanswered.is_empty() {
            write!(
                f,
                "; {} input(s) had no recorded answer (first at tick {}): the vehicle's process may not have stepped on them",
                self.unanswered.len(),
                self.unanswered[0]
            )?;
        }
        Ok(())
    }
}

/// Replays vehicle `id` of recording `rec` with controllers built by `factory` for
/// scenario `s` (the recorded one, or one with changed parameters).
pub fn replay(
    rec: &Recording,
    s: &Scenario,
    id: VehicleId,
    factory: &mut dyn ControllerFactory,
) -> Result<ReplayReport, RecordError> {
    let name = id.name();
    let in_topic = format!("/vehicle/{name}/input");
    let out_topic = format!("/vehicle/{name}/output");
    if !rec.messages.contains_key(&in_topic) {
        return Err(RecordError::NoInputs(name));
    }
    let inputs: Vec<(f64, InputRec)> = rec.decode(&in_topic)?;
    let outputs: BTreeMap<u64, OutputRec> = rec
        .decode::<OutputRec>(&out_topic)?
        .into_iter()
        .map(|(_, o)| (o.tick, o))
        .collect();
    let dt = s.time.dt_s();
    let build_err = |e: swarm_controller::BuildError| RecordError::Build {
        vehicle: name.clone(),
        message: e.chain(),
    };
    let mut ctl = factory
        .build(&BuildContext {
            scenario: s,
            id,
            t0_s: 0.0,
            own: None,
        })
        .map_err(build_err)?;
    let mut report = ReplayReport {
        vehicle: name.clone(),
        steps: 0,
        compared: 0,
        rebuilds: 0,
        unanswered: Vec::new(),
        divergence: None,
    };
    for (k, (_, r)) in inputs.iter().enumerate() {
        let input = r.to_input().map_err(|message| RecordError::Decode {
            topic: in_topic.clone(),
            sequence: k as u32,
            message,
        })?;
        if r.rebuilt {
            ctl = factory
                .build(&BuildContext {
                    scenario: s,
                    id,
                    t0_s: input.t_s,
                    own: Some(input.own),
                })
                .map_err(build_err)?;
            report.rebuilds += 1;
        }
        let out = ctl.step(dt, &input);
        report.steps += 1;
        let Some(recorded) = outputs.get(&r.tick) else {
            report.unanswered.push(r.tick);
            continue;
        };
        let replayed = OutputRec::new(r.tick, r.t_s, &out);
        if let Some(d) = first_difference(recorded, &replayed) {
            report.divergence = Some(d);
            return Ok(report);
        }
        report.compared += 1;
    }
    Ok(report)
}

/// The first figure in which two answers differ (bit for bit).
pub fn first_difference(recorded: &OutputRec, replayed: &OutputRec) -> Option<Divergence> {
    let a = recorded.fields();
    let b = replayed.fields();
    let missing = || ("-".to_string(), Field::Text("(none)".into()));
    for i in 0..a.len().max(b.len()) {
        let (fa, va) = a.get(i).cloned().unwrap_or_else(missing);
        let (fb, vb) = b.get(i).cloned().unwrap_or_else(missing);
        if fa != fb || !va.same(&vb) {
            return Some(Divergence {
                tick: recorded.tick,
                t_s: recorded.t_s,
                field: if fa == "-" { fb } else { fa },
                recorded: va.to_string(),
                replayed: vb.to_string(),
            });
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::{CommandRec, Num, PayloadRec};

    fn out(u1: f64, outbox: Vec<PayloadRec>) -> OutputRec {
        OutputRec {
            tick: 12,
            t_s: 0.24,
            command: CommandRec::Ugv {
                u1_mps: Num(u1),
                u2_radps: Num(0.0),
            },
            outbox,
        }
    }

    #[test]
    fn the_first_difference_names_the_field_and_both_values() {
        let a = out(0.5, vec![]);
        assert_eq!(first_difference(&a, &a.clone()), None);
        let d = first_difference(&a, &out(0.5000000000000001, vec![])).unwrap();
        assert_eq!(d.field, "command.u1_mps");
        assert_eq!(d.tick, 12);
        assert!(d.recorded.starts_with("0.5 "), "{}", d.recorded);
        assert!(d.replayed.starts_with("0.5000000000000001"), "{}", d.replayed);
        // -0.0 is not 0.0, bit for bit
        assert!(first_difference(&out(0.0, vec![]), &out(-0.0, vec![])).is_some());
        let beacon = PayloadRec::UavBeacon {
            vl_m: [Num(1.0), Num(2.0)],
            on_target: false,
        };
        let d = first_difference(&a, &out(0.5, vec![beacon])).unwrap();
        assert_eq!(d.field, "outbox.len");
    }
}
