#![doc = include_str!("../README.md")]

pub mod cli;
pub mod clock;
pub mod config;
pub mod intake;
pub mod ipc;
pub mod logging;
pub mod ratelimit;
pub mod realtime;

pub use cli::{exit_code, start, start_loop, ProcessArgs};
pub use clock::TickClock;
pub use config::{load_config, ClockSetting, ConfigFile, StackSection};
pub use iceoryx2::prelude::ZeroCopySend;
pub use intake::{Intake, Tally, Ticked};
pub use ipc::{GoalClient, GoalServer, Ipc, Message, Publisher, Subscriber, Topic, POLL_PERIOD};
pub use ratelimit::{InputWatch, RateLimited, WAITING_LOG, WAIT_SLICE};
pub use realtime::{LoopStage, RuntimeSection};
