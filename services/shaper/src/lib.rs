#![doc = include_str!("../README.md")]

pub mod config;
pub mod service;
mod shaper;

pub use config::{Qa, ShaperConfig, STILL_JOINT};
pub use service::run;
pub use shaper::{GoalStart, Shaper, ShaperStats, PLAN_QUEUE};
pub use unstuck_runtime::RateLimited;

/// The process name (iceoryx2 node, logs).
pub const PROCESS: &str = "shaper";
