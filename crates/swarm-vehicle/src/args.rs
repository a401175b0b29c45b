//! The command line of a vehicle process: [`VehicleArgs`] builds it
//! ([`VehicleArgs::to_args`]) for the supervisor and parses it (clap) in the vehicle, so
//! both share one definition of every flag (a round-trip test checks it).

use std::path::PathBuf;
use swarm_controller::Mode;
use swarm_model::VehicleId;

/// The subcommand that runs a vehicle process (`<exe> vehicle NAME …`).
pub const VEHICLE_SUBCOMMAND: &str = "vehicle";

/// The environment variable that gives a child of a run (the world, a vehicle) the run's
/// iceoryx2 prefix. The supervisor passes it there, not as `--prefix` (which is accepted
/// too), because every local user can read a process's command line (`/proc/<pid>/cmdline`)
/// but only its own user its environment: a prefix known to another user lets them make
/// the run's files first.
pub const PREFIX_ENV: &str = "SWARM_PREFIX";

/// A child's command line with its `--prefix P` taken out, and P: the supervisor starts
/// every child with P in [`PREFIX_ENV`] instead.
pub fn prefix_off_the_command_line(args: &[String]) -> (Vec<String>, Option<String>) {
    let mut out = Vec::with_capacity(args.len());
    let mut prefix = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--prefix" {
            prefix = it.next().cloned();
        } else if let Some(p) = a.strip_prefix("--prefix=") {
            prefix = Some(p.to_string());
        } else {
            out.push(a.clone());
        }
    }
    (out, prefix)
}

/// A number of seconds from a command line: finite and positive, at most a day.
pub fn seconds(v: &str) -> Result<f64, String> {
    match v.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= 86_400.0 => Ok(s),
        _ => Err(format!("`{v}`: expected seconds, more than 0 and at most 86400")),
    }
}

/// µs to poll before blocking: at most one second.
pub fn spin_micros(v: &str) -> Result<u64, String> {
    match v.trim().parse::<u64>() {
        Ok(us) if us <= 1_000_000 => Ok(us),
        _ => Err(format!("`{v}`: expected µs, 0 to 1000000")),
    }
}

pub fn vehicle_name(v: &str) -> Result<VehicleId, String> {
    VehicleId::parse(v).ok_or_else(|| format!("`{v}` is not a vehicle name (uav-0, ugv-0, ugv-1, …)"))
}

pub fn flag(v: &mut Vec<String>, on: bool, name: &str) {
    if on {
        v.push(name.to_string());
    }
}

/// `swarm vehicle NAME`: one vehicle's process (`uav-0`, `ugv-3`, …).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct VehicleArgs {
    /// The vehicle: uav-0, ugv-0, ugv-1, …
    #[arg(value_parser = vehicle_name)]
    pub name: VehicleId,
    /// The run's iceoryx2 prefix (the supervisor gives it in the environment).
    #[arg(long, env = PREFIX_ENV, hide_env_values = true)]
    pub prefix: String,
    /// The scenario: a scenario.toml, or a compact copy (`*.msgpack`: the run's
    /// config/scenario.msgpack, which the supervisor hands its built-in vehicles);
    /// default: the embedded kinematic-5.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// The world's pid: exit when it is gone.
    #[arg(long)]
    pub world_pid: Option<i32>,
    /// Seconds to look for the world's services before giving up.
    #[arg(long, default_value_t = swarm_ipc::timeouts::WORLD_CONNECT.as_secs_f64(), value_parser = seconds)]
    pub connect_timeout_s: f64,
    /// A restart: say hello to the world, and build the controller from the body's
    /// current state on the first input.
    #[arg(long)]
    pub rejoin: bool,
    /// Where profile, trace and live files go (default: the current directory).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Lockstep: µs to poll for the next sample before blocking on its event.
    #[arg(long, default_value_t = 0, value_parser = spin_micros)]
    pub spin_us: u64,
    /// Measure this process; write profile-<name>-<pid>.json at exit.
    #[arg(long)]
    pub profile: bool,
    /// Record a timeline; write trace-<name>-<pid>.json at exit.
    #[arg(long)]
    pub trace: bool,
    /// Rewrite live-<name>.json every 0.5 s (`swarm top`).
    #[arg(long)]
    pub live: bool,
}

impl VehicleArgs {
    /// The command line (after the executable) that starts this vehicle process.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec![
            VEHICLE_SUBCOMMAND.to_string(),
            self.name.name(),
            "--prefix".into(),
            self.prefix.clone(),
            "--mode".into(),
            self.mode.to_string(),
            "--connect-timeout-s".into(),
            self.connect_timeout_s.to_string(),
            "--spin-us".into(),
            self.spin_us.to_string(),
        ];
        if let Some(s) = &self.scenario {
            v.push("--scenario".into());
            v.push(s.display().to_string());
        }
        if let Some(pid) = self.world_pid {
            v.push("--world-pid".into());
            v.push(pid.to_string());
        }
        if let Some(d) = &self.run_dir {
            v.push("--run-dir".into());
            v.push(d.display().to_string());
        }
        flag(&mut v, self.rejoin, "--rejoin");
        flag(&mut v, self.profile, "--profile");
        flag(&mut v, self.trace, "--trace");
        flag(&mut v, self.live, "--live");
        v
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_prefix_comes_off_the_command_line_whichever_way_it_was_written() {
        let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let (rest, p) =
            super::prefix_off_the_command_line(&v(&["vehicle", "ugv-1", "--prefix", "swarm_1_2_", "--rejoin"]));
        assert_eq!(
            (rest, p.as_deref()),
            (v(&["vehicle", "ugv-1", "--rejoin"]), Some("swarm_1_2_"))
        );
        let (rest, p) = super::prefix_off_the_command_line(&v(&["world", "--prefix=swarm_3_"]));
        assert_eq!((rest, p.as_deref()), (v(&["world"]), Some("swarm_3_")));
        let (rest, p) = super::prefix_off_the_command_line(&v(&["vehicle", "uav-0"]));
        assert_eq!((rest, p), (v(&["vehicle", "uav-0"]), None));
    }
}
