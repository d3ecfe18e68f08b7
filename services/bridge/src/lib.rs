#![doc = include_str!("../README.md")]

pub mod backend;
pub mod bridge;
pub mod config;
pub mod probe;
pub mod report;
#[cfg(feature = "robot")]
pub mod robot;
pub mod safe_stop;
pub mod service;

pub use backend::{
    Backend, BackendCommand, BackendError, BackendMode, BackendState, Capabilities, SimBackend,
};
pub use bridge::{Advance, Bridge, Policy};
pub use config::{BackendKind, BridgeConfig, InterfaceSetting, RealtimeSetting, RobotConfig};
pub use probe::{probe_arm, ProbeError};
pub use report::{Applied, LatencyHistogram, RunStats, STILL_VELOCITY};
pub use safe_stop::{rate_limit, SafeStop, SAFE_STOP_SCALE};
pub use service::{run, run_with, Outcome};
