//! Vehicles on several hosts. This crate says which vehicle runs where (the hosts file,
//! [`HostsFile`]), what supervisor and agents say to each other ([`proto`], JSON over
//! Zenoh queries) and how a run's samples cross a network ([`codec`]: the `#[repr(C)]`
//! wire types as their bytes, no serialiser), and how the supervisor's process loop sees
//! the other hosts ([`cluster`]: the `Hosts` and `RemoteHost` traits, `HostError`). With
//! the `net` feature it also holds the two ends of the bridge over Zenoh ([`net`]): the
//! *gateway* beside the world, which stands in for every remote vehicle on the world's
//! iceoryx2 services, and the *relay* in each `swarm agent`, which stands in for the world
//! on that host's own services; and the two ends of the control: `swarm agent` itself
//! (`net::agent`) and the supervisor's side (`net::remote::Cluster`).
//!
//! Inside a host everything stays zero-copy on iceoryx2; only the hop between hosts
//! copies bytes. The radio's delay, jitter and loss stay the world's: in lockstep the
//! world waits for every reply whatever the network does, so a lockstep run across hosts
//! gives the same trajectory as on one host.

pub mod cluster;
pub mod codec;
pub mod proto;

#[cfg(feature = "net")]
pub mod net;

use serde::Deserialize;
use std::path::Path;
use swarm_model::VehicleId;
use swarm_scenario::Scenario;

/// The largest hosts file read (bytes).
pub const MAX_FILE_BYTES: u64 = 64 * 1024;

/// Why a hosts file was refused.
#[derive(Debug, thiserror::Error)]
pub enum HostsError {
    #[error("{path}: cannot read: {why}")]
    Read { path: String, why: String },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}{}: invalid hosts file: field `{field}`: {message}", at.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default())]
    Invalid {
        path: String,
        at: Option<(usize, usize)>,
        field: String,
        message: String,
    },
}

/// `--hosts FILE`: the hosts other than the world's and the vehicles each runs; every
/// vehicle not named runs beside the world.
///
/// ```toml
/// lease_s = 2.0             # a host silent this long is lost (Zenoh's lease)
/// [[hosts]]
/// name = "b"
/// endpoint = "tcp/10.77.0.2:7447"   # where its `swarm agent --listen` listens
/// vehicles = ["ugv-3", "ugv-4"]
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostsFile {
    /// How long a host may stay silent before it is lost (Zenoh's lease, seconds).
    #[serde(default = "default_lease")]
    pub lease_s: f64,
    /// How long a host's agent gets to answer a request (seconds).
    #[serde(default = "default_request")]
    pub request_timeout_s: f64,
    pub hosts: Vec<Host>,
}

fn default_lease() -> f64 {
    2.0
}
fn default_request() -> f64 {
    5.0
}

/// One host other than the world's.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// Its name in keys, logs and `processes.json` (`[a-z0-9-]`, at most 32).
    pub name: String,
    /// The Zenoh endpoint its agent listens on (`tcp/ADDRESS:PORT`).
    pub endpoint: String,
    /// The vehicles it runs (`uav-0`, `ugv-3`).
    pub vehicles: Vec<String>,
}

/// What crossed the link to one host during a run (`hosts.json` in the run directory).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HostFigures {
    pub host: String,
    /// Zenoh messages sent to the host (frames, inputs, stops of one wake-up each).
    pub batches_down: u64,
    /// Replies (and hellos) that came back and were published on the world's services.
    pub replies: u64,
    /// Replies refused: for a vehicle of another host, or bytes that are no replies.
    pub refused: u64,
    /// Input → reply: from the world's send of a tick's input to a vehicle of the host
    /// until that vehicle's reply to it is back beside the world (µs; one clock, the
    /// world's host's). In lockstep: the cost of the hop per tick (two network crossings
    /// and the vehicle's step). In realtime: also the wait for the vehicle's next control
    /// step (up to one period).
    pub input_to_reply_us: Percentiles,
    /// Each input's age on arrival at the host, by the host's clock minus the world's
    /// stamp (µs): the one-way lag, but only where both hosts read one monotonic clock
    /// (network namespaces of one machine, as in the tests and `scripts/bench-hosts.sh`);
    /// between real machines it means nothing and is left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_way_same_clock_us: Option<Percentiles>,
}

/// A distribution's summary (µs).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub mean: f64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
}

/// The most hosts a hosts file may name.
pub const MAX_HOSTS: usize = 64;

impl HostsFile {
    /// Reads, parses and checks `path` against the scenario it will place.
    pub fn load(path: &Path, s: &Scenario) -> Result<Self, HostsError> {
        let origin = path.display().to_string();
        let text = swarm_scenario::read_text(path, MAX_FILE_BYTES).map_err(|e| HostsError::Read {
            path: origin.clone(),
            why: match e {
                swarm_scenario::ReadError::Io(e) => e.to_string(),
                swarm_scenario::ReadError::Not(why) => why,
            },
        })?;
        Self::parse(&text, &origin, s)
    }

    /// Parses hosts-file text; `origin` names it in errors (with line and column).
    pub fn parse(text: &str, origin: &str, s: &Scenario) -> Result<Self, HostsError> {
        let h: HostsFile = toml::from_str(text).map_err(|e| HostsError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        h.validate(s).map_err(|(field, message)| HostsError::Invalid {
            path: origin.to_string(),
            at: swarm_scenario::locate::locate(text, &field),
            field,
            message,
        })?;
        Ok(h)
    }

    /// Checks every field: names, endpoints, vehicles of the scenario, each on one host.
    pub fn validate(&self, s: &Scenario) -> Result<(), (String, String)> {
        if !(self.lease_s.is_finite() && (0.2..=60.0).contains(&self.lease_s)) {
            return Err((
                "lease_s".into(),
                format!("must be in [0.2, 60] s, got {}", self.lease_s),
            ));
        }
        if !(self.request_timeout_s.is_finite() && (0.1..=60.0).contains(&self.request_timeout_s)) {
            return Err((
                "request_timeout_s".into(),
                format!("must be in [0.1, 60] s, got {}", self.request_timeout_s),
            ));
        }
        if self.hosts.is_empty() || self.hosts.len() > MAX_HOSTS {
            return Err((
                "hosts".into(),
                format!("needs 1 to {MAX_HOSTS} hosts, got {}", self.hosts.len()),
            ));
        }
        let n = s.ugvs.len() + 1;
        let mut placed = vec![None::<usize>; n];
        for (k, h) in self.hosts.iter().enumerate() {
            let f = |x: &str| format!("hosts[{k}].{x}");
            if !valid_name(&h.name) {
                return Err((f("name"), format!("{:?}: 1 to 32 of a-z, 0-9 and -", h.name)));
            }
            if self.hosts[..k].iter().any(|o| o.name == h.name) {
                return Err((f("name"), format!("host {:?} is named twice", h.name)));
            }
            check_endpoint(&h.endpoint).map_err(|m| (f("endpoint"), m))?;
            if h.vehicles.is_empty() {
                return Err((f("vehicles"), "names no vehicle".into()));
            }
            for v in &h.vehicles {
                let id = VehicleId::parse(v)
                    .filter(|id| (id.index() as usize) < n)
                    .ok_or_else(|| {
                        (
                            f("vehicles"),
                            format!("{v:?} is no vehicle of the scenario (uav-0, ugv-0 … ugv-{})", n - 2),
                        )
                    })?;
                let i = id.index() as usize;
                if let Some(other) = placed[i] {
                    return Err((
                        f("vehicles"),
                        format!("{v} is placed twice (also on host {:?})", self.hosts[other].name),
                    ));
                }
                placed[i] = Some(k);
            }
        }
        Ok(())
    }

    /// The host that runs vehicle `id`, if not the world's.
    pub fn host_of(&self, id: VehicleId) -> Option<&Host> {
        let name = id.name();
        self.hosts.iter().find(|h| h.vehicles.contains(&name))
    }
}

impl Host {
    /// Its vehicles, as ids (checked by [`HostsFile::validate`]).
    pub fn ids(&self) -> Vec<VehicleId> {
        self.vehicles.iter().filter_map(|v| VehicleId::parse(v)).collect()
    }
}

/// A host's name: 1 to 32 of `a-z`, `0-9`, `-` (it is part of Zenoh keys).
pub fn valid_name(name: &str) -> bool {
    (1..=32).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

/// `tcp/ADDRESS:PORT` (the only transport this build of Zenoh carries).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some(rest) = e.strip_prefix("tcp/") else {
        return Err(format!("{e:?}: must be tcp/ADDRESS:PORT"));
    };
    let Some((addr, port)) = rest.rsplit_once(':') else {
        return Err(format!("{e:?}: no :PORT"));
    };
    if !port.parse::<u16>().is_ok_and(|p| p > 0) {
        return Err(format!("{e:?}: port {port:?} is not in 1..65535"));
    }
    let ok = |b: u8| b.is_ascii_alphanumeric() || b".-:[]".contains(&b);
    if addr.is_empty() || addr.len() > 253 || !addr.bytes().all(ok) {
        return Err(format!("{e:?}: {addr:?} is no address"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        swarm_scenario::default_scenario()
    }

    #[test]
    fn a_hosts_file_places_vehicles() {
        let h = HostsFile::parse(
            "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/10.0.0.2:7447\"\nvehicles = [\"ugv-3\", \"ugv-4\"]\n",
            "h.toml",
            &scenario(),
        )
        .unwrap();
        assert_eq!(h.host_of(VehicleId::Ugv(3)).map(|h| h.name.as_str()), Some("b"));
        assert_eq!(h.host_of(VehicleId::Ugv(0)), None);
        assert_eq!(h.hosts[0].ids(), vec![VehicleId::Ugv(3), VehicleId::Ugv(4)]);
        assert_eq!(h.lease_s, 2.0);
    }

    #[test]
    fn bad_hosts_files_name_file_line_and_field() {
        let s = scenario();
        let cases = [
            ("[[hosts]]\nname = \"B!\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\n", "hosts[0].name", 2),
            ("[[hosts]]\nname = \"b\"\nendpoint = \"udp/a:1\"\nvehicles = [\"ugv-0\"]\n", "hosts[0].endpoint", 3),
            ("[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:0\"\nvehicles = [\"ugv-0\"]\n", "hosts[0].endpoint", 3),
            ("[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-9\"]\n", "hosts[0].vehicles", 4),
            (
                "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\n[[hosts]]\nname = \"c\"\nendpoint = \"tcp/a:2\"\nvehicles = [\"ugv-0\"]\n",
                "hosts[1].vehicles",
                8,
            ),
            ("lease_s = nan\n[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\n", "lease_s", 1),
            ("hosts = []\n", "hosts", 1),
        ];
        for (text, field, line) in cases {
            match HostsFile::parse(text, "h.toml", &s) {
                Err(HostsError::Invalid { field: f, at, path, .. }) => {
                    assert_eq!(f, field, "{text}");
                    assert_eq!(path, "h.toml");
                    assert_eq!(at.map(|a| a.0), Some(line), "{text}");
                }
                other => panic!("{text}: {other:?}"),
            }
        }
        assert!(matches!(
            HostsFile::parse("[[hosts]]\nname = \"b\"\nport = 3\n", "h.toml", &s),
            Err(HostsError::Parse { .. })
        ));
    }
}
