//! Which controller runs each vehicle: the thesis's built-in agents, or a user's
//! executable (docs/USAGE.md, "Your own controller").
//!
//! ```toml
//! [controllers.ugv]                          # every UGV ("uav" for the UAV)
//! command = "target/release/goto-slot"      # the vehicle executable
//! [controllers.ugv.params]                  # handed to the controller as they are
//! gain = 0.8
//!
//! [controllers."ugv-3"]                     # one vehicle: overrides its class
//! command = ".venv/bin/python"              # an interpreter…
//! args = ["python/examples/goto_slot.py"]   # …and its script, before the vehicle's args
//! ```
//!
//! A vehicle without an entry (by name, then by class) runs the built-in controller. The
//! command is started with the arguments of `swarm vehicle` (the vehicle's name, the run's
//! iceoryx2 prefix, the scenario file…): a program whose `main` calls
//! `swarm_vehicle::controller_main` with its controller. A path with a `/` is
//! taken relative to the current directory; a bare name is looked up in `PATH`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarm_model::VehicleId;

/// One `[controllers.*]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// The vehicle executable.
    pub command: String,
    /// Arguments put before the vehicle's own (e.g. the script, for an interpreter).
    #[serde(default)]
    pub args: Vec<String>,
    /// The controller's own parameters (checked by the controller when it is built).
    #[serde(default)]
    pub params: toml::Table,
}

/// The longest command accepted (bytes).
pub const MAX_COMMAND_BYTES: usize = 4096;

/// The `[controllers]` table, by key.
pub type Controllers = BTreeMap<String, ControllerConfig>;

/// Why `key` of a per-vehicle table is neither a class (`uav`, `ugv`) nor a vehicle of a
/// scenario of `n_ugvs` UGVs; None when it is one.
pub fn unknown_key(key: &str, n_ugvs: usize) -> Option<String> {
    let known = match key {
        "uav" | "ugv" => true,
        k => match VehicleId::parse(k) {
            Some(VehicleId::Uav) => k == "uav-0",
            Some(VehicleId::Ugv(i)) => (i as usize) < n_ugvs && k == VehicleId::Ugv(i).name(),
            None => false,
        },
    };
    (!known).then(|| {
        format!(
            "`{key}` is neither a class (uav, ugv) nor a vehicle of this scenario (uav-0, ugv-0 … ugv-{})",
            n_ugvs.saturating_sub(1)
        )
    })
}

/// The entry that applies to `id`: its own, else its class's (`uav` / `ugv`).
pub fn controller_for(c: &Controllers, id: VehicleId) -> Option<&ControllerConfig> {
    entry_for(c, id)
}

/// The entry of a per-vehicle table (`[controllers]`, `[compute]`) that applies to
/// `id`: its own, else its class's (`uav` / `ugv`).
pub fn entry_for<T>(table: &BTreeMap<String, T>, id: VehicleId) -> Option<&T> {
    let class = match id {
        VehicleId::Uav => "uav",
        VehicleId::Ugv(_) => "ugv",
    };
    table.get(&id.name()).or_else(|| table.get(class))
}

/// Checks the keys (a class or a vehicle of the scenario) and commands: the field and
/// what is wrong.
pub fn validate(c: &Controllers, n_ugvs: usize) -> Result<(), (String, String)> {
    for (key, cfg) in c {
        let field = format!("controllers.{key}");
        if let Some(why) = unknown_key(key, n_ugvs) {
            return Err((field, why));
        }
        let cmd = &cfg.command;
        if cmd.trim().is_empty() {
            return Err((format!("{field}.command"), "must name an executable".into()));
        }
        if let Some((i, _)) = cfg
            .args
            .iter()
            .enumerate()
            .find(|(_, a)| a.len() > MAX_COMMAND_BYTES || a.contains('\0'))
        {
            return Err((
                format!("{field}.args[{i}]"),
                format!("must be at most {MAX_COMMAND_BYTES} bytes without NUL"),
            ));
        }
        if cfg.args.len() > 64 {
            return Err((
                format!("{field}.args"),
                format!("at most 64 arguments, got {}", cfg.args.len()),
            ));
        }
        if cmd.len() > MAX_COMMAND_BYTES || cmd.contains('\0') {
            return Err((
                format!("{field}.command"),
                format!("must be a path of at most {MAX_COMMAND_BYTES} bytes without NUL"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(cmd: &str) -> ControllerConfig {
        ControllerConfig {
            command: cmd.into(),
            args: Vec::new(),
            params: toml::Table::new(),
        }
    }

    #[test]
    fn a_vehicle_entry_overrides_its_class() {
        let mut c = Controllers::new();
        c.insert("ugv".into(), cfg("a"));
        c.insert("ugv-2".into(), cfg("b"));
        assert_eq!(
            controller_for(&c, VehicleId::Ugv(0)).map(|c| c.command.as_str()),
            Some("a")
        );
        assert_eq!(
            controller_for(&c, VehicleId::Ugv(2)).map(|c| c.command.as_str()),
            Some("b")
        );
        assert_eq!(controller_for(&c, VehicleId::Uav), None);
        assert!(validate(&c, 3).is_ok());
        assert!(validate(&c, 2).unwrap_err().0 == "controllers.ugv-2");
    }

    #[test]
    fn unknown_keys_and_empty_commands_are_refused() {
        for (key, cmd, field) in [
            ("ugvs", "a", "controllers.ugvs"),
            ("ugv-01", "a", "controllers.ugv-01"),
            ("uav-1", "a", "controllers.uav-1"),
            ("ugv", " ", "controllers.ugv.command"),
        ] {
            let mut c = Controllers::new();
            c.insert(key.into(), cfg(cmd));
            assert_eq!(validate(&c, 4).unwrap_err().0, field, "{key}");
        }
    }
}
