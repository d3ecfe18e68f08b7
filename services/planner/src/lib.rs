#![doc = include_str!("../README.md")]

mod active_set;
pub mod config;
pub mod node;
pub mod planner;
mod qp;
pub mod schedule;
pub mod section;
pub mod service;

pub use config::{ConfigError, GoalUpdate, InitialStateMode, PlannerConfig, SolverKind, R_WEIGHT};
pub use node::{Dropped, Output, PlannerNode};
pub use planner::{JointState, PlanError, Planner, PlanningLimits, SolveInfo, MIN_STEP};
pub use qp::SolverFailure;
pub use schedule::{initial_state, Mpc, ReplanEvent, Schedule};

const _: () = assert!(unstuck_model::NJ == unstuck_trajectory::NJ);
