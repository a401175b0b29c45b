//! The shared monotonic clock (CLOCK_MONOTONIC, the same in every process of a machine).
//! Used only for timing figures and realtime pacing, never inside the models.

pub use swarm_profile::mono_ns;
