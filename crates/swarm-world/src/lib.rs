//! The world of swarm: the radio medium, the physics of every body, contacts and the
//! success figures, the fault schedule, and the one tick loop ([`stepper::run`]) that
//! drives every run over a [`Transport`]: the in-process transport
//! ([`stepper::InProcess`]) calls the controllers directly, the world process's iceoryx2
//! transport (`swarm-ipc-world`) reaches the vehicle processes. The vehicles' side of the
//! seam (inputs, answers, controllers) is `swarm-controller`, below this crate.

pub mod clocks;
pub mod faults;
pub mod lies;
pub mod metrics;
pub mod output;
pub mod radio;
pub mod stepper;
pub mod world;

pub use metrics::{EndReason, Metrics};
pub use output::TrajectoryRow;
pub use stepper::{run_in_process, run_in_process_with, Observer, RunError, Transport};
pub use world::{Applied, Tick, World, LOST_PREFIX};
