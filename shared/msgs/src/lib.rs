#![doc = include_str!("../README.md")]

/// A message's code enum: `#[repr(u32)]`, every variant with its code, and `from_code`, the
/// code back to its variant (`None` for a code no variant has), made from the same list so
/// that the two cannot disagree.
macro_rules! codes {
    (
        $(#[$doc:meta])*
        pub enum $name:ident {
            $($(#[$vdoc:meta])* $variant:ident = $code:literal,)+
        }
    ) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vdoc])* $variant = $code,)+
        }

        impl $name {
            /// From the wire code.
            pub fn from_code(c: u32) -> Option<Self> {
                match c {
                    $($code => Some(Self::$variant),)+
                    _ => None,
                }
            }
        }
    };
}

mod bridge;
mod command;
mod friction;
mod goal;
mod mark;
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
pub use mark::MarkMsg;
pub use mode::{Mode, ModeEvent, ModeReason, ModeRequest};
pub use plan::{PlanMsg, PlanStatus, PlannerState, PlannerStatus, ARM_FR3, ARM_PANDA};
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
    /// Operator marks during a lead-through (`unstuck mark`, read by `unstuck teach`).
    pub const MARK: &str = "unstuck/mark";
    /// Suffix of the event service that wakes a topic's subscribers.
    pub const EVENT_SUFFIX: &str = "/event";
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every variant comes back from its own code; the code after the last is no variant.
    fn round_trip<E: Copy + PartialEq + std::fmt::Debug>(
        all: &[E],
        code: impl Fn(E) -> u32,
        from: impl Fn(u32) -> Option<E>,
    ) {
        for &e in all {
            assert_eq!(from(code(e)), Some(e));
        }
        assert_eq!(from(all.len() as u32), None);
        assert_eq!(from(u32::MAX), None);
    }

    #[test]
    fn every_code_decodes_to_its_variant_and_no_other_code_does() {
        use BridgeEventKind as B;
        round_trip(
            &[
                B::Started,
                B::SafeStop,
                B::Resumed,
                B::Reflex,
                B::LockstepTimeout,
                B::Finished,
                B::BadInput,
            ],
            |e| e as u32,
            B::from_code,
        );
        use CommandKind as C;
        round_trip(&[C::Velocity, C::Torque], |e| e as u32, C::from_code);
        use GoalStatus as G;
        round_trip(&[G::Accepted, G::Rejected], |e| e as u32, G::from_code);
        round_trip(
            &[Mode::Trajectory, Mode::Admittance],
            |e| e as u32,
            Mode::from_code,
        );
        use ModeReason as R;
        round_trip(
            &[R::ExternalTorque, R::OperatorRequest],
            |e| e as u32,
            R::from_code,
        );
        use PlanStatus as P;
        round_trip(&[P::Solved, P::KeptPrevious], |e| e as u32, P::from_code);
        use PlannerState as S;
        round_trip(
            &[S::Idle, S::Pending, S::Active, S::Suspended, S::Finishing],
            |e| e as u32,
            S::from_code,
        );
        use ClockMode as K;
        round_trip(&[K::Lockstep, K::Realtime], |e| e as u32, K::from_code);
        use RobotModeCode as M;
        round_trip(
            &[M::Idle, M::Move, M::Reflex, M::SafeStop],
            |e| e as u32,
            M::from_code,
        );
    }
}
