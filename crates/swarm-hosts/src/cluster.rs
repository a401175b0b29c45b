//! The other hosts of a run as the supervisor's process loop sees them: [`Hosts`] (start,
//! which host runs a vehicle, hosts lost, end) and [`RemoteHost`] (one host's agent:
//! start or signal a vehicle there, its exits). The Zenoh implementation is
//! `net::remote::Cluster` (feature `net`); the supervisor knows only these traits.

use crate::HostFigures;
use std::sync::Arc;
use swarm_controller::Mode;
use swarm_model::VehicleId;
use swarm_scenario::Scenario;

/// Why another host did not do what the run asked (its agent's answer, a lost link, a
/// Zenoh error), with the causes as its [`source`](std::error::Error::source) chain.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct HostError(Box<dyn std::error::Error + Send + Sync + 'static>);

impl HostError {
    /// An error of a host, from any error or message.
    pub fn new(e: impl Into<Box<dyn std::error::Error + Send + Sync + 'static>>) -> Self {
        HostError(e.into())
    }
}

#[cfg(feature = "net")]
impl From<anyhow::Error> for HostError {
    fn from(e: anyhow::Error) -> Self {
        HostError(e.into())
    }
}

/// The agent of another host, as the supervisor's processes see it.
pub trait RemoteHost: Send + Sync {
    fn name(&self) -> &str;
    /// Starts (or restarts) the vehicle's process there; its pid.
    fn spawn(&self, id: VehicleId, rejoin: bool) -> Result<u32, HostError>;
    /// Sends a signal to the vehicle's latest process there.
    fn signal(&self, id: VehicleId, sig: i32) -> Result<(), HostError>;
    /// The raw wait status of process `pid` there, once it was reaped.
    fn exit_of(&self, pid: u32) -> Option<i32>;
    /// Why the host is lost (unreachable), once it is.
    fn lost(&self) -> Option<String>;
}

/// The other hosts of a run (`--hosts`), as the supervisor's process loop uses them.
pub trait Hosts {
    /// Starts the run on every host, once the world's services exist (`prefix`); the
    /// gateway of each host says its vehicles' hellos with their `tokens` (every
    /// vehicle's, in vehicle order: the remote processes never see one).
    fn start(&mut self, s: &Scenario, mode: Mode, prefix: &str, tokens: &[swarm_wire::Token]) -> Result<(), HostError>;
    /// The host that runs vehicle `id`, if not this one.
    fn host_of(&self, id: VehicleId) -> Option<Arc<dyn RemoteHost>>;
    /// Hosts lost since the last call, and why.
    fn newly_lost(&mut self) -> Vec<(String, String)>;
    /// Ends the run on every host still reachable: what was left behind, said in words,
    /// and what crossed each host's link.
    fn end(&mut self) -> (Vec<String>, Vec<HostFigures>);
}
