#![doc = include_str!("../README.md")]

pub mod config;
pub mod profile;
pub mod service;
mod shaper;

pub use config::{NullspaceProfile, Qa, ShaperConfig, STILL_JOINT};
pub use profile::{Outlook, Sustained, SustainedSettings};
pub use service::run;
pub use shaper::{GoalStart, Shaper, ShaperStats, PLAN_QUEUE};
pub use unstuck_runtime::RateLimited;

/// The process name (iceoryx2 node, logs).
pub const PROCESS: &str = "shaper";
