#![doc = include_str!("../README.md")]

mod bridge;
mod command;
mod friction;
mod goal;
mod mode;
mod plan;
mod state;
mod text;
mod trajectory;
mod validate;

pub use bridge::{BridgeEvent, BridgeEventKind, RunReport};
pub use command::{CommandKind, CommandMsg};
pub use friction::{FrictionMsg, FrictionStatsMsg, MAX_VELOCITY_BINS};
pub use goal::{GoalRequest, GoalResponse, GoalStatus};
pub use mode::{Mode, ModeEvent, ModeReason, ModeRequest};
pub use plan::{PlanMsg, PlanStatus, PlannerState, PlannerStatus};
pub use state::{ClockMode, RobotModeCode, StateMsg};
pub use text::Text;
pub use trajectory::TrajectoryMsg;
pub use unstuck_trajectory::{Plan, HORIZON, KNOTS};
pub use validate::{
    check_finite, check_joints, check_range, MsgError, SessionChange, SessionWatch, TickOrder,
    MAX_ABS_DDQ, MAX_ABS_DQ, MAX_ABS_JERK, MAX_ABS_Q, MAX_ABS_TAU, MAX_TICK, MAX_TICKS_PER_MS,
    MAX_TICK_JUMP, SESSION_SILENCE,
};

/// Number of arm joints.
pub const NJ: usize = 7;

/// Version of this message contract, carried by the state message.
pub const PROTOCOL_VERSION: u32 = 1;

/// Robot tick period (s): 1 kHz, as on the Panda.
pub const TICK: f64 = 1e-3;

/// "No tick" in tick fields (`u64::MAX`).
pub const NO_TICK: u64 = u64::MAX;

/// The service names, relative to the stack's namespace (the iceoryx2 prefix).
pub mod service {
    /// Robot state, every tick.
    pub const STATE: &str = "unstuck/state";
    /// MPC plans.
    pub const PLAN: &str = "unstuck/plan";
    /// Planner status and lockstep acknowledgements.
    pub const PLANNER_STATUS: &str = "unstuck/planner_status";
    /// The shaper's 1 kHz reference.
    pub const TRAJECTORY: &str = "unstuck/trajectory";
    /// The supervisor's command to the robot.
    pub const COMMAND: &str = "unstuck/command";
    /// Mode switches of the supervisor.
    pub const MODE: &str = "unstuck/mode";
    /// Bridge events: safe stops, reflexes, lockstep timeouts, end of run.
    pub const BRIDGE_EVENT: &str = "unstuck/bridge_event";
    /// Operator requests to switch mode.
    pub const MODE_REQUEST: &str = "unstuck/mode_request";
    /// Run statistics kept by the bridge.
    pub const RUN_REPORT: &str = "unstuck/run_report";
    /// Goal request/response.
    pub const GOAL: &str = "unstuck/goal";
    /// Friction estimate, every tick.
    pub const FRICTION: &str = "unstuck/friction";
    /// Friction dispersion statistics, periodically.
    pub const FRICTION_STATS: &str = "unstuck/friction_stats";
    /// Suffix of the event service that wakes a topic's subscribers.
    pub const EVENT_SUFFIX: &str = "/event";
}
