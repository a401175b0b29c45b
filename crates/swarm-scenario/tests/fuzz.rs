//! Property tests of the scenario loader: any text, or any mutation of a valid file,
//! gives a scenario or an error, never a panic; a valid scenario round-trips.

use proptest::prelude::*;

use swarm_scenario::fuzz::mutate;

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, .. ProptestConfig::default() })]

    #[test]
    fn any_text_gives_ok_or_an_error(text in "\\PC{0,400}") {
        let _ = swarm_scenario::parse(&text, "fuzz.toml");
    }

    #[test]
    fn any_mutation_of_a_valid_file_gives_ok_or_an_error(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..12)
    ) {
        let text = mutate(swarm_scenario::DEFAULT_SCENARIO, &edits);
        match swarm_scenario::parse(&text, "fuzz.toml") {
            // what validates is a runnable scenario, and round-trips
            Ok(s) => {
                let again = swarm_scenario::parse(&s.to_toml(), "resolved.toml");
                prop_assert_eq!(again.ok(), Some(s));
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.toml"), "{}", e),
        }
    }
}

#[test]
fn a_valid_scenario_round_trips() {
    let s = swarm_scenario::default_scenario();
    let again = swarm_scenario::parse(&s.to_toml(), "resolved.toml").unwrap();
    assert_eq!(s, again);
}

/// Every table of a scenario refuses a key it does not know, naming it (regression:
/// `[[obstacles]]` took a `height_m` and ignored it).
#[test]
fn an_unknown_key_in_any_table_is_refused_by_name() {
    let mut s = swarm_scenario::default_scenario();
    s.obstacles.push(swarm_model::planning::CircleObstacle {
        x_m: 8.0,
        y_m: 8.0,
        radius_m: 0.5,
    });
    s.faults.push(swarm_scenario::faults::Fault::Kill {
        vehicle: "ugv-0".into(),
        at_s: 100.0,
    });
    s.radio.pairs.push(swarm_scenario::PairConfig {
        from: "ugv-0".into(),
        to: "ugv-1".into(),
        ..Default::default()
    });
    let tree: toml::Table = toml::from_str(&s.to_toml()).unwrap();
    assert!(swarm_scenario::parse(&s.to_toml(), "ok.toml").is_ok());
    // every table path: (path, index into an array of tables)
    fn tables(t: &toml::Table, path: Vec<(String, Option<usize>)>, out: &mut Vec<Vec<(String, Option<usize>)>>) {
        out.push(path.clone());
        for (k, v) in t {
            match v {
                toml::Value::Table(sub) => {
                    let mut p = path.clone();
                    p.push((k.clone(), None));
                    tables(sub, p, out);
                }
                toml::Value::Array(a) => {
                    for (i, x) in a.iter().enumerate() {
                        if let toml::Value::Table(sub) = x {
                            let mut p = path.clone();
                            p.push((k.clone(), Some(i)));
                            tables(sub, p, out);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    let mut all = Vec::new();
    tables(&tree, Vec::new(), &mut all);
    assert!(all.len() > 15, "{}", all.len());
    for path in all {
        let mut t = tree.clone();
        let mut at = &mut t;
        for (k, i) in &path {
            let v = at.get_mut(k).unwrap();
            at = match (v, i) {
                (toml::Value::Table(x), None) => x,
                (toml::Value::Array(a), Some(i)) => a[*i].as_table_mut().unwrap(),
                _ => unreachable!(),
            };
        }
        at.insert("bogus_key".into(), toml::Value::Integer(1));
        let text = toml::to_string(&t).unwrap();
        let e = swarm_scenario::parse(&text, "bogus.toml").expect_err(&format!("{path:?} took an unknown key"));
        assert!(e.to_string().contains("bogus_key"), "{path:?}: {e}");
    }
}
