//! The compact copy of a run's resolved scenario that its built-in vehicle processes
//! read: MessagePack with named fields, the same serde types as the TOML. A run starts
//! its vehicles by the hundred, each reading the whole scenario; parsing the TOML of a
//! 256-vehicle scenario took a vehicle about 1 ms (a sixth of its start-up), decoding
//! this copy and checking it takes a fifth of that (docs/BENCHMARKS.md).
//!
//! A decoded scenario gets the same checks as a parsed one: every number of it (the
//! tree the TOML would hold, [`crate::locate::bad_number`]) and
//! [`Scenario::validate`]. Only the line and column are missing from an error: the
//! copy has none (the run's scenario.toml beside it has).

use crate::{locate, read_bytes, Scenario, ScenarioError, MAX_FILE_BYTES};
use std::path::Path;

/// The file name extension of a compact scenario (`config/scenario.msgpack` in a run).
pub const EXTENSION: &str = "msgpack";

impl Scenario {
    /// This scenario as its compact copy.
    pub fn to_compact(&self) -> Result<Vec<u8>, ScenarioError> {
        rmp_serde::to_vec_named(self).map_err(|e| ScenarioError::Encode(e.to_string()))
    }
}

/// Decodes and checks a compact scenario; `origin` names it in errors.
pub fn parse_compact(bytes: &[u8], origin: &str) -> Result<Scenario, ScenarioError> {
    let s: Scenario = rmp_serde::from_slice(bytes).map_err(|e| ScenarioError::Parse {
        path: origin.to_string(),
        message: format!("not a compact scenario: {e}"),
    })?;
    // the numbers as the TOML tree holds them, so that the check is the TOML's own
    let tree = toml::Table::try_from(&s).map_err(|e| ScenarioError::Parse {
        path: origin.to_string(),
        message: format!("not a scenario: {e}"),
    })?;
    if let Some((field, message)) = locate::bad_number(&tree) {
        return Err(ScenarioError::Invalid {
            path: origin.to_string(),
            at: None,
            field,
            message,
        });
    }
    s.validate(origin)?;
    Ok(s)
}

/// Reads, decodes and checks a compact scenario file (a regular file of at most
/// [`MAX_FILE_BYTES`]).
pub fn load_compact(path: &Path) -> Result<Scenario, ScenarioError> {
    let origin = path.display().to_string();
    let bytes = read_bytes(path, MAX_FILE_BYTES).map_err(|e| e.of_scenario(&origin))?;
    parse_compact(&bytes, &origin)
}

/// A scenario file of either kind: a compact copy when its name ends in
/// `.`[`EXTENSION`], else TOML ([`crate::load`]).
pub fn load_any(path: &Path) -> Result<Scenario, ScenarioError> {
    if path.extension().is_some_and(|e| e == EXTENSION) {
        load_compact(path)
    } else {
        crate::load(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{default_scenario, parse};

    fn bench_like() -> Scenario {
        // a scenario with every optional part: faults, radio overrides, a user
        // controller, infinite figures
        let mut text = crate::DEFAULT_SCENARIO.to_string();
        text.push_str(
            "\n[[faults]]\nkind = \"kill\"\nvehicle = \"ugv-1\"\nat_s = 3.0\n\n[controllers.ugv]\ncommand = \"/bin/true\"\nargs = [\"--fast\"]\n",
        );
        parse(&text, "t.toml").unwrap()
    }

    #[test]
    fn a_compact_copy_decodes_to_the_same_scenario() {
        for s in [default_scenario(), bench_like()] {
            let bytes = s.to_compact().unwrap();
            let back = parse_compact(&bytes, "c").unwrap();
            assert_eq!(back, s);
            assert_eq!(back.to_toml(), s.to_toml());
        }
    }

    #[test]
    fn a_compact_copy_gets_the_checks_of_a_scenario_file() {
        // a figure only the catch-all check sees, and one validate() sees
        let mut s = default_scenario();
        s.target.x_m = 2e7;
        let e = parse_compact(&s.to_compact().unwrap(), "c.msgpack")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.msgpack") && e.contains("target.x_m") && e.contains("magnitude"),
            "{e}"
        );
        let mut s = default_scenario();
        s.time.time_limit_s = f64::NAN;
        let e = parse_compact(&s.to_compact().unwrap(), "c.msgpack")
            .unwrap_err()
            .to_string();
        assert!(e.contains("time.time_limit_s"), "{e}");
        let mut s = default_scenario();
        s.time.control_rate_hz = -50.0;
        let e = parse_compact(&s.to_compact().unwrap(), "c.msgpack")
            .unwrap_err()
            .to_string();
        assert!(e.contains("time.control_rate_hz"), "{e}");
        // bytes that are no scenario, cut short, or a TOML file
        let bytes = default_scenario().to_compact().unwrap();
        for bad in [&bytes[..bytes.len() / 2], b"name = \"x\"\n".as_slice(), &[]] {
            let e = parse_compact(bad, "c.msgpack").unwrap_err();
            assert!(matches!(e, ScenarioError::Parse { .. }), "{e}");
        }
    }

    #[test]
    fn load_any_reads_either_kind_by_its_extension() {
        let dir = std::env::temp_dir().join(format!("swarm-compact-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = bench_like();
        let c = dir.join("scenario.msgpack");
        let t = dir.join("scenario.toml");
        std::fs::write(&c, s.to_compact().unwrap()).unwrap();
        std::fs::write(&t, s.to_toml()).unwrap();
        assert_eq!(load_any(&c).unwrap(), s);
        assert_eq!(load_any(&t).unwrap(), s);
        // a TOML file named as a compact one is not read as TOML
        std::fs::write(&c, s.to_toml()).unwrap();
        assert!(matches!(load_any(&c), Err(ScenarioError::Parse { .. })));
        // not a regular file
        assert!(matches!(load_any(&dir), Err(ScenarioError::NotAFile { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
