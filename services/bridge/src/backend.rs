//! The robot behind the bridge: a [`Backend`] trait shaped after what a real Panda (libfranka)
//! can do, and the simulator as its first implementation ([`SimBackend`]).
//!
//! Why this shape:
//!
//! - **One `step` per 1 ms tick, command in, measured state out**, for a robot that steps on
//!   demand: the simulator. The bridge's [`crate::Bridge`] drives it, in lockstep or paced by
//!   its own [`unstuck_runtime::TickClock`] in realtime.
//! - **A robot that runs its own 1 kHz clock** (a Franka arm: it sends a state every
//!   millisecond and needs the command for its next cycle within it) does not implement this
//!   trait: the bridge runs its per-tick [`crate::Policy`] around each state it reads from the
//!   robot instead (`crate::robot`, the service's robot loop). The policy is the same code for
//!   both.
//! - **Capabilities are queried, not assumed** ([`Capabilities`]): whether the robot can run in
//!   lockstep, has ground truth, needs an explicit error recovery after a reflex.
//! - **A reflex is a state, not an error.** The robot refusing a command (libfranka's
//!   `ControlException` with `current_errors`) is reported in [`BackendState::mode`] and
//!   [`BackendState::error`]: the arm is held, the state stream goes on, and the bridge decides
//!   whether to recover. [`BackendError`] is for the link to the robot failing, after which no
//!   state can be had.

use unstuck_model::{JointVec, Limits, NJ};
use unstuck_msgs::{RobotModeCode, StateMsg, Text};
use unstuck_sim::{Command, RobotMode, Sim};

/// What a backend can and cannot do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capabilities {
    /// The backend steps only when asked (a simulator): lockstep is possible.
    pub lockstep: bool,
    /// Ground truth beyond the sensors exists (a simulator).
    pub ground_truth: bool,
    /// After a reflex the robot ignores commands until [`Backend::recover`] is called.
    pub needs_recovery: bool,
}

/// One tick's command to the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BackendCommand {
    /// Joint velocities (rad/s).
    Velocity(JointVec),
    /// Joint torques without gravity (Nm); the robot adds its gravity compensation.
    Torque(JointVec),
    /// No control loop: the robot holds its position.
    Idle,
}

/// The robot's mode (libfranka's `RobotMode`, the part the bridge uses).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendMode {
    /// Holding, no control loop.
    Idle,
    /// A control loop is running.
    Move,
    /// A reflex stopped the robot.
    Reflex,
}

/// The measured state after a tick (libfranka's `RobotState`, the fields unstuck uses).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackendState {
    /// Ticks stepped.
    pub tick: u64,
    /// Measured joint positions (rad).
    pub q: JointVec,
    /// Measured joint velocities (rad/s).
    pub dq: JointVec,
    /// Measured link-side joint torques (Nm).
    pub tau_j: JointVec,
    /// External torque the environment applies to the joints (Nm).
    pub tau_ext_hat: JointVec,
    /// Desired positions of the robot's motion generator (rad).
    pub q_d: JointVec,
    /// Velocity the robot last applied (rad/s): the last accepted velocity command; the
    /// measured velocity in the torque interface; 0 when holding.
    pub dq_d: JointVec,
    /// The robot's desired acceleration (rad/s²): the difference of its last two velocity
    /// commands over 1 ms (what its jerk check is relative to); 0 when not in the velocity
    /// interface or at the start of a motion.
    pub ddq_d: JointVec,
    /// Desired torque without gravity (Nm).
    pub tau_d: JointVec,
    /// The robot's gravity torque at `q` (Nm), from its own model.
    pub gravity: JointVec,
    /// Mode.
    pub mode: BackendMode,
    /// The reflex error, in words, while in [`BackendMode::Reflex`].
    pub error: Option<Text>,
}

impl BackendState {
    /// Whether the robot is at rest in its velocity interface: what it last applied (its
    /// `dq_d`, `ddq_d`) is zero.
    pub fn at_rest(&self) -> bool {
        self.dq_d.amax() < 1e-9 && self.ddq_d.amax() < 1e-9
    }

    /// This reading as the state message of stack tick `tick`, as the bridge publishes it with
    /// nothing of its own on it: lockstep, session 0, nothing missed, no command applied, no
    /// safe stop ([`crate::Bridge`] stamps its own). With [`SimBackend`] it is the one mapping
    /// of a simulator state to a state message: tests that drive the simulator without a
    /// bridge take their states from here.
    pub fn state_msg(&self, tick: u64) -> StateMsg {
        let a = |v: &JointVec| -> [f64; NJ] { (*v).into() };
        let mode = match self.mode {
            BackendMode::Idle => RobotModeCode::Idle,
            BackendMode::Move => RobotModeCode::Move,
            BackendMode::Reflex => RobotModeCode::Reflex,
        };
        StateMsg {
            q: a(&self.q),
            dq: a(&self.dq),
            tau_j: a(&self.tau_j),
            tau_ext_hat: a(&self.tau_ext_hat),
            q_d: a(&self.q_d),
            dq_d: a(&self.dq_d),
            tau_d: a(&self.tau_d),
            gravity: a(&self.gravity),
            robot_mode: mode as u32,
            ..StateMsg::zeroed(tick)
        }
    }
}

/// The link to the robot failed; no further state can be had.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackendError {
    /// The robot is unreachable or stopped answering.
    #[error("robot connection lost: {0}")]
    Connection(String),
    /// No connection could be made: refused, no answer, another protocol version.
    #[error("cannot connect to the robot: {0}")]
    Connect(String),
    /// The control loop cannot run on this machine (no realtime kernel with `enforce`).
    #[error("cannot run the control loop: {0}")]
    Realtime(String),
    /// The robot refused to recover from an error.
    #[error("error recovery failed: {0}")]
    Recovery(String),
}

/// A robot the bridge can drive.
pub trait Backend {
    /// Short name for logs (`sim`, `robot`).
    fn name(&self) -> &'static str;
    /// What it can do.
    fn capabilities(&self) -> Capabilities;
    /// The robot's limits (the bridge checks command ranges and measured states against them).
    fn limits(&self) -> &Limits;
    /// The last measured state (before the first step: the state at start).
    fn state(&self) -> &BackendState;
    /// Applies `command` for one tick and returns the state measured at its end.
    /// Allocation-free.
    fn step(&mut self, command: &BackendCommand) -> Result<&BackendState, BackendError>;
    /// Leaves a reflex (libfranka's `automaticErrorRecovery`): the robot holds where it is, in
    /// [`BackendMode::Idle`]. Does nothing outside a reflex.
    fn recover(&mut self) -> Result<(), BackendError>;
}

/// The simulator as a backend.
#[derive(Debug, Clone)]
pub struct SimBackend {
    sim: Sim,
    state: BackendState,
}

impl SimBackend {
    /// Wraps a simulator.
    pub fn new(sim: Sim) -> Self {
        let mut b = SimBackend {
            state: BackendState {
                tick: 0,
                q: JointVec::zeros(),
                dq: JointVec::zeros(),
                tau_j: JointVec::zeros(),
                tau_ext_hat: JointVec::zeros(),
                q_d: JointVec::zeros(),
                dq_d: JointVec::zeros(),
                ddq_d: JointVec::zeros(),
                tau_d: JointVec::zeros(),
                gravity: JointVec::zeros(),
                mode: BackendMode::Idle,
                error: None,
            },
            sim,
        };
        b.refresh();
        b
    }

    /// The simulator (ground truth, config).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    fn refresh(&mut self) {
        let s = self.sim.state();
        let mode = match s.mode {
            RobotMode::Idle => BackendMode::Idle,
            RobotMode::Move => BackendMode::Move,
            RobotMode::Reflex => BackendMode::Reflex,
        };
        // The error text is formatted once, when the reflex happens (no allocation per tick).
        let error = match (mode, self.state.error) {
            (BackendMode::Reflex, Some(t)) => Some(t),
            (BackendMode::Reflex, None) => Some(Text::new(
                &s.error.map(|e| e.to_string()).unwrap_or_default(),
            )),
            _ => None,
        };
        self.state = BackendState {
            tick: s.tick,
            q: s.q,
            dq: s.dq,
            tau_j: s.tau_j,
            tau_ext_hat: s.tau_ext_hat,
            q_d: s.q_d,
            dq_d: s.dq_d,
            ddq_d: s.ddq_d,
            tau_d: s.tau_j_d,
            gravity: self.sim.panda().gravity(&s.q),
            mode,
            error,
        };
    }
}

impl Backend for SimBackend {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            lockstep: true,
            ground_truth: true,
            needs_recovery: true,
        }
    }

    fn limits(&self) -> &Limits {
        self.sim.panda().limits()
    }

    fn state(&self) -> &BackendState {
        &self.state
    }

    fn step(&mut self, command: &BackendCommand) -> Result<&BackendState, BackendError> {
        let c = match command {
            BackendCommand::Velocity(v) => Command::Velocity(*v),
            BackendCommand::Torque(t) => Command::Torque(*t),
            BackendCommand::Idle => Command::Idle,
        };
        self.sim.step(&c);
        self.refresh();
        Ok(&self.state)
    }

    fn recover(&mut self) -> Result<(), BackendError> {
        self.sim.recover();
        self.refresh();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_model::ArmModel;
    use unstuck_sim::SimConfig;

    #[test]
    fn sim_backend_reports_gravity_and_reflex_once_formatted() {
        let sim = Sim::new(ArmModel::panda().expect("model"), SimConfig::default()).expect("sim");
        let mut b = SimBackend::new(sim);
        let g = b.sim().panda().gravity(&b.state().q);
        assert_eq!(b.state().gravity, g);
        assert_eq!(b.state().mode, BackendMode::Idle);
        let s = *b
            .step(&BackendCommand::Velocity(JointVec::from_element(0.001)))
            .expect("step");
        assert_eq!(s.mode, BackendMode::Move);
        assert_eq!(s.tick, 1);
        // A jump far above q̈_max: the robot refuses it.
        let s = *b
            .step(&BackendCommand::Velocity(JointVec::from_element(1.0)))
            .expect("step");
        assert_eq!(s.mode, BackendMode::Reflex);
        let text = s.error.expect("error text");
        assert!(
            text.as_str().contains("velocity_discontinuity"),
            "{}",
            text.as_str()
        );
        b.recover().expect("recover");
        assert_eq!(b.state().mode, BackendMode::Idle);
        assert!(b.state().error.is_none());
    }

    #[test]
    fn a_simulator_state_maps_to_the_state_message_field_by_field() {
        let sim = Sim::new(ArmModel::panda().expect("model"), SimConfig::default()).expect("sim");
        let mut b = SimBackend::new(sim);
        let reading = *b
            .step(&BackendCommand::Velocity(JointVec::from_element(0.001)))
            .expect("step");
        let s = *b.sim().state();
        let m = reading.state_msg(42);
        m.validate().expect("valid");
        assert_eq!((m.tick, m.time, m.session), (42, 0.042, 0));
        assert_eq!(m.applied_command_tick, unstuck_msgs::NO_TICK);
        let a = |v: JointVec| -> [f64; NJ] { v.into() };
        assert_eq!((m.q, m.dq, m.tau_j), (a(s.q), a(s.dq), a(s.tau_j)));
        assert_eq!((m.q_d, m.dq_d), (a(s.q_d), a(s.dq_d)));
        assert_eq!(m.tau_ext_hat, a(s.tau_ext_hat));
        assert_eq!(
            m.tau_d,
            a(s.tau_j_d),
            "without gravity, as the robot reports it"
        );
        assert_eq!(m.gravity, a(b.sim().panda().gravity(&s.q)));
        assert_eq!(m.mode(), Ok(unstuck_msgs::RobotModeCode::Move));
    }
}
