//! Byzantine vehicles in the in-process runner (the same world code as the processes):
//! for each lie model, the liar's own run is unchanged when it starts lying, its
//! neighbours' inboxes hold the lie (and the truth outside its window), and a run with
//! it is reproducible bit for bit.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use swarm_controller::VehicleOutput;
use swarm_model::radio::Payload;
use swarm_model::{Vector2, VehicleId};
use swarm_scenario::faults::{Fault, LieModel};
use swarm_scenario::Scenario;
use swarm_world::stepper::Observer;
use swarm_world::{run_in_process, Metrics, Tick, TrajectoryRow};

const LIAR: VehicleId = VehicleId::Ugv(1);
const LISTENER: VehicleId = VehicleId::Ugv(0);
const AT_S: f64 = 10.0;
const UNTIL_S: f64 = 20.0;

/// What the liar said (its answers: the truth) and what the listener heard from it.
#[derive(Default)]
struct Ears {
    /// Per tick time (bits): the liar's own messages, as its controller sent them.
    said: BTreeMap<u64, Vec<Payload>>,
    /// Per tick time (bits): every UGV's own messages, for `mimic`.
    said_by: BTreeMap<(u16, u64), Vec<Payload>>,
    /// (sent_s, payload) of every delivery from the liar to the listener.
    heard: Vec<(f64, Payload)>,
    /// The liar's trajectory rows (time, every figure).
    rows: Vec<(f64, String)>,
}

impl Observer for Ears {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        for r in rows.iter().filter(|r| r.id == LIAR) {
            self.rows.push((r.t_s, format!("{r:?}")));
        }
        Ok(())
    }
    fn records(&self) -> bool {
        true
    }
    fn exchanged(&mut self, tick: &Tick<'_>, answers: &[Option<VehicleOutput>]) {
        let t = tick.t_s();
        if let Some(input) = tick.input(LISTENER) {
            for d in input.inbox.iter().filter(|d| d.sender == LIAR.index()) {
                self.heard.push((d.sent_s, d.payload));
            }
        }
        for (i, a) in answers.iter().enumerate() {
            if let Some(a) = a {
                let mine: Vec<Payload> = a
                    .outbox
                    .iter()
                    .copied()
                    .filter(|p| !matches!(p, Payload::User { .. }))
                    .collect();
                if i == LIAR.index() as usize {
                    self.said.insert(t.to_bits(), mine.clone());
                }
                self.said_by.insert((i as u16, t.to_bits()), mine);
            }
        }
    }
}

fn scenario(model: LieModel, x_m: Option<f64>, lag_s: Option<f64>, target: Option<&str>) -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/thesis/kinematic-5.toml");
    let mut s = swarm_scenario::load(&p).expect("kinematic-5 loads");
    s.time.time_limit_s = 30.0;
    s.faults.push(Fault::Byzantine {
        vehicle: LIAR.name(),
        at_s: AT_S,
        duration_s: UNTIL_S - AT_S,
        model,
        x_m,
        y_m: None,
        lag_s,
        target: target.map(str::to_string),
    });
    s.validate("test").expect("valid");
    s
}

fn run(s: &Scenario) -> (Metrics, Ears) {
    let mut ears = Ears::default();
    let m = run_in_process(s, &AtomicBool::new(false), &mut ears).expect("run");
    (m, ears)
}

fn pos(p: &Payload) -> Vector2<f64> {
    match p {
        Payload::UgvStatus { pos, .. } => *pos,
        other => panic!("a UGV status, not {other:?}"),
    }
}

/// The checks every model shares; returns the run and the heard copies within the window,
/// each with what the liar really said then.
fn check_common(s: &Scenario) -> (Metrics, Ears, Vec<(f64, Payload, Payload)>) {
    let mut honest = s.clone();
    honest.faults.clear();
    let (m0, e0) = run(&honest);
    let (m, e) = run(s);
    // the liar's own run is unchanged when it starts lying: the same trajectory and the
    // same messages up to and including the first tick of the window
    let n_rows = e0.rows.iter().take_while(|r| r.0 <= AT_S + 1e-9).count();
    assert!(n_rows > 10, "{n_rows}");
    assert_eq!(
        e.rows[..n_rows],
        e0.rows[..n_rows],
        "the liar's trajectory up to {AT_S} s"
    );
    let upto = |e: &Ears| {
        e.said
            .range(..=AT_S.to_bits())
            .map(|(k, v)| (*k, v.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(upto(&e), upto(&e0), "what the liar itself says up to {AT_S} s");
    // outside the window its neighbours hear the truth
    let mut within = Vec::new();
    for (sent_s, heard) in &e.heard {
        let said = e
            .said
            .get(&sent_s.to_bits())
            .unwrap_or_else(|| panic!("nothing said at {sent_s}"));
        assert_eq!(said.len(), 1, "{said:?}");
        if (AT_S - 1e-9..UNTIL_S - 1e-9).contains(sent_s) {
            within.push((*sent_s, *heard, said[0]));
        } else {
            assert_eq!(*heard, said[0], "the truth outside the window, at {sent_s}");
        }
    }
    assert!(
        within.len() >= 20,
        "the listener heard the liar during the window: {}",
        within.len()
    );
    assert!(e.heard.len() > within.len() + 20);
    // counted, marked, reproducible
    let told = m.lies.get("ugv-1").copied().unwrap_or(0);
    assert!(
        told >= within.len() as u64,
        "metrics.json counts the lies: {:?}",
        m.lies
    );
    assert!(m.links["ugv_to_ugv"].lies >= within.len() as u64, "{:?}", m.links);
    assert!(m0.lies.is_empty() && m0.links["ugv_to_ugv"].lies == 0);
    assert!(
        m.events
            .iter()
            .any(|ev| ev.vehicle == "ugv-1" && ev.event.starts_with("byzantine (") && ev.t_s == AT_S),
        "{:?}",
        m.events
    );
    let (again, _) = run(s);
    assert_eq!(again.state_digest, m.state_digest);
    assert_eq!(again.digest(), m.digest(), "bit for bit");
    (m, e, within)
}

#[test]
fn an_offset_liars_neighbours_hear_its_position_moved() {
    let (_, _, within) = check_common(&scenario(LieModel::Offset, Some(3.0), None, None));
    for (t, heard, said) in within {
        assert_eq!(pos(&heard), pos(&said) + Vector2::new(3.0, 0.0), "at {t}");
    }
}

#[test]
fn a_random_liars_neighbours_hear_positions_from_the_arena() {
    let s = scenario(LieModel::Random, None, None, None);
    let (lo, hi) = (s.arena.min_m, s.arena.max_m);
    let (_, _, within) = check_common(&s);
    let mut distinct = std::collections::BTreeSet::new();
    for (t, heard, said) in &within {
        let p = pos(heard);
        assert_ne!(p, pos(said), "at {t}");
        assert!(
            (lo[0]..=hi[0]).contains(&p.x) && (lo[1]..=hi[1]).contains(&p.y),
            "{p:?}"
        );
        distinct.insert((p.x.to_bits(), p.y.to_bits()));
    }
    assert_eq!(distinct.len(), within.len(), "a new draw each message");
}

#[test]
fn a_stale_liars_neighbours_hear_its_reports_of_lag_s_ago() {
    let (_, e, within) = check_common(&scenario(LieModel::Stale, None, Some(2.0), None));
    for (t, heard, _) in within {
        // its newest report at least 2 s old
        let (_, old) = e
            .said
            .range(..=(t - 2.0 + 1e-9).to_bits())
            .rfind(|(_, v)| !v.is_empty())
            .expect("a report of 2 s ago");
        assert_eq!(heard, old[0], "at {t}");
    }
}

#[test]
fn a_mimic_liars_neighbours_hear_another_ugvs_report() {
    let target = VehicleId::Ugv(3);
    let (_, e, within) = check_common(&scenario(LieModel::Mimic, None, None, Some("ugv-3")));
    for (t, heard, said) in within {
        assert_ne!(heard, said, "at {t}");
        let theirs: Vec<Payload> = e
            .said_by
            .range((target.index(), 0)..(target.index(), t.to_bits()))
            .flat_map(|(_, v)| v.iter().copied())
            .collect();
        assert_eq!(theirs.last(), Some(&heard), "ugv-3's last report, at {t}");
    }
}
