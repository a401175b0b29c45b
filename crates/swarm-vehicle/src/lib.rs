//! The controller SDK of swarm: everything the author of a vehicle controller needs, and
//! nothing of the world, the recorder, the pictures or the supervisor.
//!
//! - The controller interface and its types (re-exported from `swarm-controller`):
//!   [`Controller`] (one `step` per control period: [`VehicleInput`] in, [`VehicleOutput`]
//!   out), [`BuildContext`], [`ControllerFactory`], [`BuildError`], the thesis's own
//!   onboard controllers ([`Vehicle`], [`Builtin`]) to delegate to.
//! - The vehicle runtime: [`controller_main`], the whole `main` of a user's vehicle
//!   executable, and [`runtime::vehicle_main_with`] under it: the command line the
//!   supervisor starts a vehicle with ([`args::VehicleArgs`]), the connection to the
//!   world, the lockstep or realtime loop, deadlines, faults, restarts and profiling,
//!   exactly as for a built-in vehicle.
//! - The pure models a controller computes with: [`model`] (states, commands, radio
//!   payloads, the avoidance governor…) and [`scenario`] (a controller reads its
//!   parameters from the run's scenario).
//!
//! ```no_run
//! use swarm_vehicle::{controller_main, BoxedController, BuildContext, BuildError, Vehicle};
//!
//! fn main() {
//!     std::process::exit(controller_main(|ctx: &BuildContext<'_>| -> Result<BoxedController, BuildError> {
//!         // the thesis's agent, as a stand-in for one's own
//!         Ok(Box::new(Vehicle::build(ctx.scenario, ctx.id)?))
//!     }))
//! }
//! ```

pub mod args;
pub mod runtime;

pub use runtime::{controller_main, vehicle_main, vehicle_main_with};
pub use swarm_controller::*;

/// The controller interface crate itself (the same items as this crate's root).
pub use swarm_controller as controller;
/// The pure models (states, commands, radio payloads, avoidance) a controller works with.
pub use swarm_model as model;
/// Scenarios, for a controller that reads its own parameters.
pub use swarm_scenario as scenario;

/// Exit status of a vehicle process that ran to the world's stop.
pub const EXIT_OK: i32 = 0;
/// Exit status of a vehicle process that failed (its controller, the world gone…).
pub const EXIT_FAILED: i32 = 1;
/// Exit status of a vehicle process started with an invalid command line.
pub const EXIT_INVALID: i32 = 2;
