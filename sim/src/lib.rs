#![doc = include_str!("../README.md")]

mod config;
mod dynamics;
mod friction;
mod operator;
mod rng;
mod sim;
mod state;

pub use config::{
    ConfigError, ControllerConfig, FrictionConfig, ReflexConfig, SensorConfig, SimConfig,
};
pub use friction::{DEFAULT_BREAKAWAY, GAZ_PHI1, GAZ_PHI2, GAZ_PHI3};
pub use operator::{Guide, Push};
pub use sim::{velocity_interface_torque, Sim, SimError, DT};
pub use state::{Command, ReflexError, RobotMode, RobotState, Truth};
