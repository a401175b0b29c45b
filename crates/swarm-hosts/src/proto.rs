//! What the supervisor and the agents say to each other: JSON requests and replies over
//! Zenoh queries (`swarm/agent/<host>/ctl`), exit reports published by the agents, and the
//! key expressions of a run. Everything an agent receives is checked before it acts: the
//! run's id and vehicles, the signal (only stop, continue, terminate, kill, and only to a
//! process it started for that run), the scenario (parsed and validated as any file).

use serde::{Deserialize, Serialize};

/// Version of this protocol: both ends must speak the same.
pub const PROTOCOL: u32 = 1;

/// The largest request or reply read (bytes): a scenario is at most 1 MiB.
pub const MAX_MESSAGE: usize = (1 << 20) + 64 * 1024;

/// The agent's queryable.
pub fn ctl_key(host: &str) -> String {
    format!("swarm/agent/{host}/ctl")
}
/// The agent's liveliness token: while it is there, the host is reachable.
pub fn agent_alive_key(host: &str) -> String {
    format!("swarm/agent/{host}/alive")
}
/// The supervisor's liveliness token for a run: when it goes, the agents end the run.
pub fn supervisor_alive_key(run: &str) -> String {
    format!("swarm/run/{run}/supervisor")
}
/// World's host → vehicle's host: frames, inputs, stops.
pub fn down_key(run: &str, host: &str) -> String {
    format!("swarm/run/{run}/{host}/down")
}
/// Vehicle's host → world's host: replies and hellos.
pub fn up_key(run: &str, host: &str) -> String {
    format!("swarm/run/{run}/{host}/up")
}
/// The agent's reports of its processes' exits.
pub fn exit_key(run: &str, host: &str) -> String {
    format!("swarm/run/{run}/{host}/exit")
}

/// A run's id in keys: letters, digits, `_` and `-`, at most 64.
pub fn valid_run(run: &str) -> bool {
    (1..=64).contains(&run.len()) && run.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// What a run needs from an agent to start its vehicles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRun {
    pub run: String,
    /// The host's name in the hosts file (the agent checks it is its own).
    pub host: String,
    /// The resolved scenario.toml of the run.
    pub scenario_toml: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// The vehicles this host runs.
    pub vehicles: Vec<String>,
    /// The supervisor's byte order (the samples cross as bytes).
    pub little_endian: bool,
    /// The wire types' sizes, in order: FrameHeader, InHeader, OutHeader, WireRadio, WireRef.
    pub wire_sizes: [u32; 5],
    /// How long the agent waits for a vanished supervisor before it ends the run (s).
    pub lease_s: f64,
}

/// The sizes [`StartRun::wire_sizes`] compares.
pub fn wire_sizes() -> [u32; 5] {
    use std::mem::size_of;
    use swarm_wire::*;
    [
        size_of::<FrameHeader>() as u32,
        size_of::<InHeader>() as u32,
        size_of::<OutHeader>() as u32,
        size_of::<WireRadio>() as u32,
        size_of::<WireRef>() as u32,
    ]
}

/// A request to an agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// Who are you (name, protocol, version)?
    Hello,
    /// Create the run's services on this host and relay them.
    StartRun(StartRun),
    /// Start (or restart, `rejoin`) a vehicle's process.
    Spawn { run: String, vehicle: String, rejoin: bool },
    /// Send `signal` to the vehicle's latest process.
    Signal { run: String, vehicle: String, signal: i32 },
    /// Stop the run's processes (the world's stop came first), reap them, remove its
    /// files; the reply lists every process.
    EndRun { run: String },
}

/// A process of a run on an agent's host, as `processes.json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteProcess {
    pub vehicle: String,
    pub pid: u32,
    /// The raw wait status when it was reaped.
    pub wait_status: Option<i32>,
}

/// An agent's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reply", rename_all = "snake_case", deny_unknown_fields)]
pub enum Reply {
    Hello {
        host: String,
        protocol: u32,
        version: String,
    },
    Started,
    Spawned {
        pid: u32,
    },
    Signalled,
    Ended {
        processes: Vec<RemoteProcess>,
        leftovers: Vec<String>,
        /// Each input's age on arrival at the agent's host (µs), by that host's clock:
        /// a one-way lag only where both hosts read one clock (namespaces of one machine).
        input_age_us: Option<crate::Percentiles>,
    },
    Error {
        message: String,
    },
}

/// An agent's report that one of a run's processes ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExitReport {
    pub vehicle: String,
    pub pid: u32,
    pub wait_status: i32,
}

/// Parses a JSON message of at most [`MAX_MESSAGE`] bytes.
pub fn parse<T: for<'de> Deserialize<'de>>(b: &[u8]) -> Result<T, String> {
    if b.len() > MAX_MESSAGE {
        return Err(format!("a message of {} bytes, more than {MAX_MESSAGE}", b.len()));
    }
    serde_json::from_slice(b).map_err(|e| e.to_string())
}

/// The signals a supervisor may ask for.
pub fn allowed_signal(sig: i32) -> bool {
    [19, 18, 15, 9].contains(&sig) // SIGSTOP, SIGCONT, SIGTERM, SIGKILL (Linux)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_unknown_fields_are_refused() {
        let r = Request::Signal {
            run: "swarm_1_2".into(),
            vehicle: "ugv-3".into(),
            signal: 19,
        };
        let j = serde_json::to_vec(&r).unwrap();
        assert_eq!(parse::<Request>(&j), Ok(r));
        assert!(parse::<Request>(br#"{"op":"end_run","run":"x","extra":1}"#).is_err());
        assert!(parse::<Request>(br#"{"op":"format_disk"}"#).is_err());
        assert!(parse::<Request>(&vec![b' '; MAX_MESSAGE + 1]).is_err());
        assert!(valid_run("swarm_12_ab34") && !valid_run("a/b") && !valid_run("") && !valid_run("*"));
        assert!(allowed_signal(9) && !allowed_signal(11));
    }
}
