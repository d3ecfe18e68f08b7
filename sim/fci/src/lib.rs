#![doc = include_str!("../README.md")]

pub mod cli;
pub mod config;
pub mod robot;
pub mod robot_model;
pub mod server;
pub mod wire;

pub use config::{Clock, FciConfig, InputError};
pub use robot::{Robot, Stats};
pub use server::{Server, StartError};
