#![doc = include_str!("../README.md")]

#[path = "../../../dashboards/blueprint.rs"]
pub mod blueprint;
pub mod config;
pub mod recorder;
pub mod series;
pub mod service;

pub use config::{check_loopback_url, RecorderConfig};
pub use recorder::{summary, Counters, Outcome, Recorder, Stream};
pub use service::{open_stream, run};

/// The iceoryx2 node name of the recorder.
pub const PROCESS: &str = "recorder";

/// The Rerun timeline every entity is logged on: stack time, tick · 1 ms, as a duration.
pub const TIMELINE: &str = "sim_time";

/// The Rerun application id of every recording.
pub const APPLICATION_ID: &str = "unstuck";
