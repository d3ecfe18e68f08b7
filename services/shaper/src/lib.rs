#![doc = include_str!("../README.md")]

pub mod config;
mod ratelimit;
pub mod service;
mod shaper;

pub use config::{Qa, ShaperConfig, STILL_JOINT};
pub use ratelimit::RateLimited;
pub use service::run;
pub use shaper::{GoalStart, Shaper, ShaperStats, PLAN_QUEUE};

/// The process name (iceoryx2 node, logs).
pub const PROCESS: &str = "shaper";
