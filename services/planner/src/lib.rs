#![doc = include_str!("../README.md")]

pub mod config;
pub mod planner;
mod qp;
pub mod schedule;

pub use config::{ConfigError, InitialStateMode, PlannerConfig, R_WEIGHT};
pub use planner::{JointState, PlanError, Planner, PlanningLimits, SolveInfo, MIN_STEP};
pub use qp::SolverFailure;
pub use schedule::{initial_state, Mpc, ReplanEvent, Schedule};

const _: () = assert!(unstuck_model::NJ == unstuck_trajectory::NJ);
