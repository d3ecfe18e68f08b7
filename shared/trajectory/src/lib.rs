#![doc = include_str!("../README.md")]

pub mod plan;

pub use plan::{JointSample, Plan, PlanError, Sample};

/// Number of arm joints (the same as `unstuck_model::NJ`; kept here so that the message crate
/// depends on nothing but `thiserror`).
pub const NJ: usize = 7;
/// MPC prediction horizon `H` (ARCHITECTURE §3.1).
pub const HORIZON: usize = 25;
/// Knots per joint in a plan: `H + 1` (knot 0 is the initial state at `t_k`).
pub const KNOTS: usize = HORIZON + 1;
