#![doc = include_str!("../README.md")]

pub mod config;
pub mod estimator;
pub mod node;
pub mod savgol;
pub mod service;
pub mod stats;

pub use config::{FrictionConfig, TorqueFilter, DEFAULT_BIN_EDGES};
pub use estimator::{Estimate, FrictionEstimator};
pub use node::{FrictionNode, NodeCounters, RESTART_TICKS};
pub use savgol::{SavitzkyGolay, MAX_HALF_WINDOW};
pub use service::run;
pub use stats::{dispersion, validate_stats, Dispersion, VelocityStats};
pub use unstuck_runtime::RateLimited;

/// The process name (iceoryx2 node, logs).
pub const PROCESS: &str = "friction";
