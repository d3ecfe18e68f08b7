#![doc = include_str!("../README.md")]

pub mod backend;
pub mod bridge;
pub mod config;
#[cfg(feature = "panda")]
pub mod panda;
pub mod probe;
pub mod report;
pub mod safe_stop;
pub mod service;

pub use backend::{
    Backend, BackendCommand, BackendError, BackendMode, BackendState, Capabilities, SimBackend,
};
pub use bridge::{Advance, Bridge, Policy};
pub use config::{BackendKind, BridgeConfig, PandaConfig, RealtimeSetting};
pub use probe::{probe_arm, ProbeError};
pub use report::{Applied, LatencyHistogram, RunStats, STILL_VELOCITY};
pub use safe_stop::{rate_limit, SafeStop, SAFE_STOP_SCALE};
pub use service::{run, run_with, Outcome};
