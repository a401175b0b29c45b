//! Recordings of runs: every run directory's `run.mcap`, for Foxglove, Lichtblick and
//! PlotJuggler, for `swarm plot` and for `swarm replay`.
//!
//! - [`writer::Recorder`] is an observer of the stepper: the world process (and the
//!   in-process runner) records, in sim time, the scene (`foxglove.SceneUpdate`,
//!   `foxglove.FrameTransforms`), faults, phase changes and rejections (`foxglove.Log`),
//!   every vehicle's true state, every input each controller got and every answer it gave,
//!   every radio copy sent, dropped (with the reason) and delivered, and the formation
//!   figures; JSON messages with JSON Schemas ([`schema`]), zstd chunks.
//! - [`read::Recording`] reads one back (the whole file, by topic).
//! - [`replay::replay`] feeds one vehicle's recorded inputs to a controller in this
//!   process and compares every answer with the recorded one bit for bit.

pub mod live;
// (plain std: built and tested with or without the feature, used with it)
#[cfg_attr(not(feature = "live-view"), allow(dead_code))]
mod live_front;
pub mod read;
pub mod replay;
pub mod schema;
pub mod writer;

pub use read::Recording;
pub use replay::{replay, Divergence, ReplayReport};
pub use writer::{Detail, Recorder, RECORDING_FILE};

use std::path::PathBuf;

/// What can go wrong with a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Mcap { path: PathBuf, message: String },
    #[error("{topic} message {sequence}: {message}")]
    Decode {
        topic: String,
        sequence: u32,
        message: String,
    },
    #[error("the recording has no channel {0} (a run of another scenario, or recorded by an older swarm?)")]
    Missing(String),
    #[error("the recording holds no inputs of {0}: replay needs a run recorded with `swarm run --record`")]
    NoInputs(String),
    #[error("this swarm was built without the live view: build it with `cargo build --release --features live-view`")]
    NoLiveView,
    #[error("live view on {addr}: {message}")]
    LiveView { addr: String, message: String },
    #[error("{vehicle}: the controller cannot be built: {message}")]
    Build { vehicle: String, message: String },
}
