#![doc = include_str!("../README.md")]

pub mod config;
pub mod gate;
pub mod modes;
pub mod offset;
pub mod service;
mod supervisor;

pub use config::SupervisorConfig;
pub use gate::{Gate, GateSettings};
pub use modes::ModeMachine;
pub use offset::OffsetEstimator;
pub use service::run;
pub use supervisor::{Output, StepError, Supervisor};
pub use unstuck_runtime::RateLimited;

/// The process name (iceoryx2 node, logs).
pub const PROCESS: &str = "supervisor";
