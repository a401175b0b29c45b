//! The world of swarm: the radio medium, the physics of every body, contacts and the
//! success figures, and the in-process runner that steps the same world and vehicle code
//! in one process. The world process of the multi-process system is a thin shell around
//! [`world::World`]; the vehicle processes around [`vehicle::Vehicle`].

pub mod faults;
pub mod output;
pub mod radio;
pub mod runner;
pub mod vehicle;
pub mod world;

pub use runner::{run_in_process, Observer, RunError};
pub use world::{EndReason, Metrics, World};
