//! Property tests of the sweep loader: any mutation of a valid sweep file gives a plan or
//! an error naming the file, never a panic (nor an allocation that aborts).

use proptest::prelude::*;
use std::path::PathBuf;

const SMOKE: &str = include_str!("../../../configs/sweeps/smoke.toml");

fn dir(tag: &str) -> PathBuf {
    // the smoke sweep names its scenario relative to configs/sweeps/: the same depth here
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../target/fuzz-sweep")
        .join(format!("{}-{tag}", std::process::id()))
        .join("a/b");
    std::fs::create_dir_all(&d).unwrap();
    let scenario = d.join("../../tests/data");
    std::fs::create_dir_all(&scenario).unwrap();
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/short.toml");
    std::fs::copy(src, scenario.join("short.toml")).unwrap();
    d
}

use swarm_scenario::fuzz::mutate;

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn any_mutation_of_a_sweep_file_gives_a_plan_or_an_error(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..10),
        k in 0u32..1_000_000
    ) {
        let d = dir("mutations");
        let f = d.join(format!("s{k}.toml"));
        std::fs::write(&f, mutate(SMOKE, &edits)).unwrap();
        if let Err(e) = swarm_sweep::plan(&f) {
            prop_assert!(e.to_string().contains(".toml"), "{}", e);
        }
        let _ = std::fs::remove_file(&f);
    }
}

#[test]
fn a_grid_too_large_is_refused_not_allocated() {
    let d = dir("huge");
    let f = d.join("huge.toml");
    let values: Vec<String> = (0..1000).map(|i| format!("{:.3}", i as f64 * 0.001)).collect();
    let v = values.join(", ");
    let text = format!(
        "name = \"huge\"\nscenario = \"../../tests/data/short.toml\"\nseeds = 1000\n\
         [[parameters]]\npath = \"radio.uav_to_ugv.delay_s\"\nvalues = [{v}]\n\
         [[parameters]]\npath = \"radio.ugv_to_ugv.delay_s\"\nvalues = [{v}]\n"
    );
    std::fs::write(&f, text).unwrap();
    let e = match swarm_sweep::plan(&f) {
        Ok(_) => panic!("a grid of 10⁹ runs was planned"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("100000 runs"), "{e}");
}
