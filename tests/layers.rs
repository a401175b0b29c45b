//! The crates are layered by what they know (docs/ARCHITECTURE.md, "Crates"): the
//! controller interface (`swarm-controller`) sits below the wire types, and nothing a
//! vehicle process runs on (`swarm-controller`, `swarm-wire`, `swarm-ipc`, the SDK
//! `swarm-vehicle`) depends on the world's physics, radio medium or result writing
//! (`swarm-world`) — as `cargo tree -p swarm-ipc` shows. This test reads the manifests,
//! so a dependency added the wrong way fails here; and every crate under examples/ (a
//! user's controller) links, by `cargo tree`, none of the world, the recorder, the
//! pictures, the hosts or the supervisor.

mod common;

use std::collections::{BTreeMap, BTreeSet};

/// Each workspace crate's swarm-* dependencies (normal ones, not dev-dependencies).
fn graph() -> BTreeMap<String, Vec<String>> {
    let mut g = BTreeMap::new();
    for e in std::fs::read_dir(common::repo().join("crates")).unwrap().flatten() {
        let text = std::fs::read_to_string(e.path().join("Cargo.toml")).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        let name = t["package"]["name"].as_str().unwrap().to_string();
        let deps = t
            .get("dependencies")
            .and_then(|d| d.as_table())
            .map(|d| d.keys().filter(|k| k.starts_with("swarm")).cloned().collect())
            .unwrap_or_default();
        g.insert(name, deps);
    }
    g
}

fn closure(g: &BTreeMap<String, Vec<String>>, of: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut stack = vec![of.to_string()];
    while let Some(c) = stack.pop() {
        for d in g.get(&c).into_iter().flatten() {
            if seen.insert(d.clone()) {
                stack.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn a_vehicle_links_nothing_of_the_world() {
    let g = graph();
    for vehicle_side in ["swarm-controller", "swarm-wire", "swarm-ipc", "swarm-vehicle"] {
        let deps = closure(&g, vehicle_side);
        for world_side in [
            "swarm-world",
            "swarm-ipc-world",
            "swarm-supervisor",
            "swarm-sweep",
            "swarm-cli",
            "swarm-record",
            "swarm-plot",
            "swarm-hosts",
        ] {
            assert!(
                !deps.contains(world_side),
                "{vehicle_side} depends on {world_side}: {deps:?}"
            );
        }
    }
    let wire = closure(&g, "swarm-wire");
    assert_eq!(
        wire,
        ["swarm-model", "swarm-scenario", "swarm-controller"]
            .map(String::from)
            .into(),
        "swarm-wire depends on nothing above the seam"
    );
}

#[test]
fn the_world_is_below_its_transports_and_the_supervisor() {
    let g = graph();
    let world = closure(&g, "swarm-world");
    for above in [
        "swarm-wire",
        "swarm-ipc",
        "swarm-ipc-world",
        "swarm-supervisor",
        "swarm-profile",
    ] {
        assert!(!world.contains(above), "swarm-world depends on {above}");
    }
    assert!(closure(&g, "swarm-ipc-world").contains("swarm-world"));
    // no cycles
    for c in g.keys() {
        assert!(!closure(&g, c).contains(c), "{c} depends on itself");
    }
}

/// The supervisor does one job (one run: its processes, faults, results): sweeps, the
/// command line and the multi-host agent are crates above or beside it.
#[test]
fn the_supervisor_knows_neither_sweeps_nor_the_command_line_nor_the_agent() {
    let g = graph();
    let sup = closure(&g, "swarm-supervisor");
    for above in ["swarm-sweep", "swarm-cli", "swarm-bench"] {
        assert!(!sup.contains(above), "swarm-supervisor depends on {above}: {sup:?}");
    }
    for crate_ in ["swarm-hosts", "swarm-plot"] {
        let deps = closure(&g, crate_);
        for above in ["swarm-supervisor", "swarm-sweep", "swarm-cli"] {
            assert!(!deps.contains(above), "{crate_} depends on {above}: {deps:?}");
        }
    }
    assert!(closure(&g, "swarm-sweep").contains("swarm-supervisor"));
    let cli = closure(&g, "swarm-cli");
    for below in ["swarm-supervisor", "swarm-sweep", "swarm-hosts"] {
        assert!(cli.contains(below), "swarm-cli does not call {below}");
    }
    // the agent and the supervisor's remote side are the hosts crate's
    let src = common::repo().join("crates/swarm-supervisor/src");
    for gone in ["agent.rs", "remote.rs", "cli.rs", "sweep"] {
        assert!(!src.join(gone).exists(), "crates/swarm-supervisor/src/{gone} is back");
    }
}

#[test]
fn a_users_controller_crate_links_nothing_of_the_world_or_the_supervisor() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut examples = 0;
    for e in std::fs::read_dir(common::repo().join("examples")).unwrap().flatten() {
        let manifest = e.path().join("Cargo.toml");
        if !manifest.is_file() {
            continue;
        }
        let t: toml::Table = toml::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        let name = t["package"]["name"].as_str().unwrap().to_string();
        let out = std::process::Command::new(&cargo)
            .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "-p", &name])
            .current_dir(common::repo())
            .output()
            .expect("cargo tree");
        assert!(
            out.status.success(),
            "cargo tree -p {name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let tree: BTreeSet<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.split_whitespace().next().map(str::to_string))
            .collect();
        assert!(tree.contains("swarm-vehicle"), "{name} does not use the SDK: {tree:?}");
        for forbidden in [
            "swarm-world",
            "swarm-ipc-world",
            "swarm-record",
            "swarm-plot",
            "swarm-hosts",
            "swarm-supervisor",
            "swarm-sweep",
            "swarm-cli",
            "swarm",
            "plotters",
            "chrono",
            "indicatif",
            "mcap",
        ] {
            assert!(!tree.contains(forbidden), "{name} links {forbidden}: {tree:?}");
        }
        examples += 1;
    }
    assert!(examples > 0, "no crate under examples/");
}
