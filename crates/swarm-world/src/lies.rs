//! Byzantine vehicles: the world, as the radio medium, rewrites what a lying vehicle's
//! messages say before any neighbour gets a copy. The vehicle itself runs on unchanged
//! (its own state, inputs and commands are the truth) and does not know.
//!
//! The models ([`LieModel`]): `offset` adds a fixed error to the position it reports,
//! `random` reports positions drawn from the arena, `stale` repeats its own report of
//! `lag_s` ago, `mimic` repeats another UGV's last report. A user message's bytes (those
//! the scenario's `radio.user_payload_bytes` count) are flipped by a mask from the
//! vehicle's seeded stream, whatever the model. Every draw comes from the vehicle's own
//! stream (`byzantine/<vehicle>`), so a lockstep run with lies is bit-for-bit reproducible.

use std::collections::{BTreeMap, VecDeque};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_controller::stream_seed;
use swarm_model::radio::Payload;
use swarm_model::{Vector2, VehicleId};
use swarm_scenario::faults::{Fault, LieModel};
use swarm_scenario::Scenario;

/// One scheduled lie, resolved (its window is its fault's, in [`Lies::windows`]).
#[derive(Debug, Clone, Copy)]
struct Lie {
    liar: usize,
    model: LieModel,
    offset_m: [f64; 2],
    lag_s: f64,
    target: usize,
}

/// The lies of a run and what they need: the true reports (for `stale` and `mimic`)
/// and each liar's stream.
pub struct Lies {
    lies: Vec<Lie>,
    /// Each lie's fault, for its window ([`Fault::active_at`]).
    windows: Vec<Fault>,
    /// Per vehicle (dense index): its true reports with their times, kept as far back as
    /// its longest `stale` lag (only for vehicles with such a lie).
    history: Vec<VecDeque<(f64, Payload)>>,
    keep_s: Vec<f64>,
    /// Per vehicle: its last true report (position and velocity kinds only).
    last: Vec<Option<Payload>>,
    streams: Vec<Option<ChaCha8Rng>>,
    arena: ([f64; 2], [f64; 2]),
    max_speed_mps: f64,
    user_bytes: usize,
    /// Messages rewritten, per vehicle (dense index).
    told: Vec<u64>,
}

impl Lies {
    pub fn new(s: &Scenario) -> Self {
        let n = s.ugvs.len() + 1;
        let mut keep_s = vec![0.0_f64; n];
        let mut streams: Vec<Option<ChaCha8Rng>> = (0..n).map(|_| None).collect();
        let mut lies = Vec::new();
        let mut windows = Vec::new();
        for f in &s.faults {
            let Fault::Byzantine {
                vehicle,
                model,
                x_m,
                y_m,
                lag_s,
                target,
                ..
            } = f
            else {
                continue;
            };
            let Some(id) = VehicleId::parse(vehicle).filter(|id| (id.index() as usize) < n) else {
                continue;
            };
            let liar = id.index() as usize;
            let target = target
                .as_deref()
                .and_then(VehicleId::parse)
                .map_or(liar, |t| t.index() as usize);
            let lag_s = lag_s.unwrap_or(0.0);
            if *model == LieModel::Stale {
                keep_s[liar] = keep_s[liar].max(lag_s);
            }
            streams[liar].get_or_insert_with(|| {
                ChaCha8Rng::seed_from_u64(stream_seed(s.seed, &format!("byzantine/{}", id.name())))
            });
            windows.push(f.clone());
            lies.push(Lie {
                liar,
                model: *model,
                offset_m: [x_m.unwrap_or(0.0), y_m.unwrap_or(0.0)],
                lag_s,
                target: if target < n { target } else { liar },
            });
        }
        Self {
            lies,
            windows,
            history: vec![VecDeque::new(); n],
            keep_s,
            last: vec![None; n],
            streams,
            arena: (s.arena.min_m, s.arena.max_m),
            max_speed_mps: s.ugv.body.max_speed_mps,
            user_bytes: s.radio.user_payload_bytes.min(swarm_model::radio::USER_PAYLOAD_MAX),
            told: vec![0; n],
        }
    }

    /// Whether the run has any lie at all (else [`Lies::tell`] is never needed).
    pub fn any(&self) -> bool {
        !self.lies.is_empty()
    }

    /// Messages rewritten so far, per vehicle name (metrics.json's `lies`: the vehicles
    /// that lied).
    pub fn told(&self) -> BTreeMap<String, u64> {
        (self.told.iter().enumerate())
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| (VehicleId::from_index(i as u16).name(), *n))
            .collect()
    }

    /// What vehicle `from`'s message `truth`, sent at `t_s`, says on the air: the truth,
    /// or (while a lie of `from` is active) its rewrite (`Some`). Every true report is
    /// remembered for the `stale` and `mimic` lies that need it.
    pub fn tell(&mut self, from: VehicleId, t_s: f64, truth: Payload) -> Option<Payload> {
        let i = from.index() as usize;
        if i >= self.last.len() {
            return None;
        }
        if !matches!(truth, Payload::User { .. }) {
            self.remember(i, t_s, truth);
        }
        let k = (0..self.lies.len()).find(|&k| self.lies[k].liar == i && self.windows[k].active_at(t_s))?;
        let lie = self.lies[k];
        let told = self.rewrite(&lie, t_s, truth)?;
        self.told[i] += 1;
        Some(told)
    }

    fn remember(&mut self, i: usize, t_s: f64, truth: Payload) {
        self.last[i] = Some(truth);
        let keep = self.keep_s[i];
        if keep <= 0.0 {
            return;
        }
        let h = &mut self.history[i];
        h.push_back((t_s, truth));
        // keep the newest report that is at least `keep` old, and everything after it
        while h.len() >= 2 && h[1].0 <= t_s - keep + 1e-9 {
            h.pop_front();
        }
    }

    fn rewrite(&mut self, lie: &Lie, t_s: f64, truth: Payload) -> Option<Payload> {
        let rng = self.streams[lie.liar].as_mut()?;
        if let Payload::User { tag, mut bytes } = truth {
            for b in bytes.iter_mut().take(self.user_bytes) {
                *b ^= rng.gen::<u8>();
            }
            return Some(Payload::User { tag, bytes });
        }
        match lie.model {
            LieModel::Offset => Some(moved(truth, |p| p + Vector2::new(lie.offset_m[0], lie.offset_m[1]))),
            LieModel::Random => {
                let (lo, hi) = self.arena;
                let p = Vector2::new(rng.gen_range(lo[0]..=hi[0]), rng.gen_range(lo[1]..=hi[1]));
                let (speed, dir): (f64, f64) = (
                    rng.gen_range(0.0..=self.max_speed_mps),
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                );
                Some(match truth {
                    Payload::UgvStatus { phase, .. } => Payload::UgvStatus {
                        pos: p,
                        vel: Vector2::new(speed * dir.cos(), speed * dir.sin()),
                        phase,
                    },
                    Payload::UavBeacon { on_target, .. } => Payload::UavBeacon { vl: p, on_target },
                    user => user,
                })
            }
            LieModel::Stale => {
                let h = &self.history[lie.liar];
                let old = h
                    .iter()
                    .rev()
                    .find(|(t, _)| *t <= t_s - lie.lag_s + 1e-9)
                    .or_else(|| h.front())
                    .map(|(_, p)| *p)?;
                Some(old)
            }
            LieModel::Mimic => match (truth, self.last[lie.target]) {
                (Payload::UgvStatus { .. }, Some(other @ Payload::UgvStatus { .. })) => Some(other),
                _ => None,
            },
        }
    }
}

/// `p` with its reported position moved by `f`.
fn moved(p: Payload, f: impl Fn(Vector2<f64>) -> Vector2<f64>) -> Payload {
    match p {
        Payload::UgvStatus { pos, vel, phase } => Payload::UgvStatus {
            pos: f(pos),
            vel,
            phase,
        },
        Payload::UavBeacon { vl, on_target } => Payload::UavBeacon { vl: f(vl), on_target },
        user => user,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_model::radio::Phase;

    /// The default scenario with ugv-1 lying from 1 s for 2 s.
    fn scenario(model: LieModel, x_m: Option<f64>, lag_s: Option<f64>, target: Option<&str>) -> Scenario {
        let mut s = swarm_scenario::default_scenario();
        s.faults.push(Fault::Byzantine {
            vehicle: "ugv-1".into(),
            at_s: 1.0,
            duration_s: 2.0,
            model,
            x_m,
            y_m: None,
            lag_s,
            target: target.map(str::to_string),
        });
        s.validate("test").expect("a valid scenario");
        s
    }

    fn status(x: f64) -> Payload {
        Payload::UgvStatus {
            pos: Vector2::new(x, 2.0),
            vel: Vector2::new(0.5, 0.0),
            phase: Phase::Approach,
        }
    }

    #[test]
    fn each_model_rewrites_only_within_its_window() {
        let ugv1 = VehicleId::Ugv(1);
        let mut off = Lies::new(&scenario(LieModel::Offset, Some(3.0), None, None));
        assert_eq!(off.tell(ugv1, 0.5, status(1.0)), None, "before at_s: the truth");
        assert_eq!(off.tell(ugv1, 1.0, status(1.0)), Some(status(4.0)));
        assert_eq!(
            off.tell(VehicleId::Ugv(0), 1.5, status(1.0)),
            None,
            "only the liar lies"
        );
        assert_eq!(off.tell(ugv1, 3.0, status(1.0)), None, "after the window: the truth");
        assert_eq!(off.told().get("ugv-1"), Some(&1));

        let mut stale = Lies::new(&scenario(LieModel::Stale, None, Some(0.5), None));
        for k in 0..30 {
            let t = k as f64 * 0.1;
            let told = stale.tell(ugv1, t, status(t));
            if (1.0..3.0).contains(&t) {
                let Some(Payload::UgvStatus { pos, .. }) = told else {
                    panic!("{t}: {told:?}")
                };
                assert!(
                    (pos.x - (t - 0.5)).abs() < 1e-9,
                    "{t}: reported {} (of 0.5 s ago)",
                    pos.x
                );
            } else {
                assert_eq!(told, None, "{t}");
            }
        }

        let mut mimic = Lies::new(&scenario(LieModel::Mimic, None, None, Some("ugv-3")));
        assert_eq!(mimic.tell(VehicleId::Ugv(3), 1.2, status(7.0)), None);
        assert_eq!(mimic.tell(ugv1, 1.3, status(1.0)), Some(status(7.0)));
    }

    #[test]
    fn random_reports_lie_in_the_arena_and_repeat_with_the_seed() {
        let s = scenario(LieModel::Random, None, None, None);
        let (lo, hi) = (s.arena.min_m, s.arena.max_m);
        let draw = |s: &Scenario| {
            let mut l = Lies::new(s);
            (0..50)
                .filter_map(|k| l.tell(VehicleId::Ugv(1), 1.0 + k as f64 * 0.01, status(1.0)))
                .collect::<Vec<_>>()
        };
        let a = draw(&s);
        assert_eq!(a.len(), 50);
        assert_eq!(a, draw(&s), "same seed, same lies");
        for p in &a {
            let Payload::UgvStatus { pos, vel, .. } = p else {
                panic!("{p:?}")
            };
            assert!(
                (lo[0]..=hi[0]).contains(&pos.x) && (lo[1]..=hi[1]).contains(&pos.y),
                "{p:?}"
            );
            assert!(vel.norm() <= s.ugv.body.max_speed_mps + 1e-12);
        }
        let mut other = s.clone();
        other.seed += 1;
        assert_ne!(a, draw(&other), "another seed, other lies");
    }

    #[test]
    fn a_liars_user_message_has_its_counted_bytes_flipped() {
        let mut s = scenario(LieModel::Offset, Some(1.0), None, None);
        s.radio.user_payload_bytes = 8;
        let mut l = Lies::new(&s);
        let truth = Payload::User { tag: 7, bytes: [0; 32] };
        let Some(Payload::User { tag, bytes }) = l.tell(VehicleId::Ugv(1), 1.5, truth) else {
            panic!("a user message of a liar is rewritten")
        };
        assert_eq!(tag, 7);
        assert!(bytes[..8].iter().any(|&b| b != 0), "{bytes:?}");
        assert!(
            bytes[8..].iter().all(|&b| b == 0),
            "beyond the counted bytes nothing changes"
        );
    }
}
