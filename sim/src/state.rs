//! What goes into the robot each tick ([`Command`]) and what comes out ([`RobotState`]), shaped
//! after libfranka so that a real-Panda backend can sit beside the simulator.

use unstuck_model::{JointVec, LimitViolation};

/// One tick's command, as libfranka's control loops take it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Joint-velocity interface: the desired joint velocities (rad/s), integrated to a desired
    /// position and tracked by the robot's joint impedance controller.
    Velocity(JointVec),
    /// Torque interface: the desired joint torques (Nm) *without* gravity; the robot adds its own
    /// gravity compensation.
    Torque(JointVec),
    /// No motion generator or controller: the robot holds its position.
    Idle,
}

/// The robot's mode, as libfranka's `RobotMode` (the subset the simulator has).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotMode {
    /// Holding position, no control loop running.
    Idle,
    /// A control loop is running (velocity or torque interface).
    Move,
    /// A reflex stopped the robot; commands are ignored until [`crate::Sim::recover`].
    Reflex,
}

/// Why the robot refused a command and stopped. The names are libfranka's error flags.
///
/// libfranka's naming for the velocity interface: a jump in commanded velocity is a
/// *velocity discontinuity* (implied acceleration above q̈_max); a jump in implied acceleration
/// is an *acceleration discontinuity* (implied jerk above the jerk limit).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReflexError {
    /// The measured joint position left its limits while moving outward.
    #[error("joint_position_limits_violation: {0}")]
    JointPositionLimitsViolation(LimitViolation),
    /// A commanded joint velocity above q̇_max.
    #[error("joint_motion_generator_velocity_limits_violation: {0}")]
    JointMotionGeneratorVelocityLimitsViolation(LimitViolation),
    /// Successive velocity commands imply an acceleration above q̈_max.
    #[error("joint_motion_generator_velocity_discontinuity: {0}")]
    JointMotionGeneratorVelocityDiscontinuity(LimitViolation),
    /// Successive velocity commands imply a jerk above the jerk limit.
    #[error("joint_motion_generator_acceleration_discontinuity: {0}")]
    JointMotionGeneratorAccelerationDiscontinuity(LimitViolation),
    /// A commanded torque (plus gravity compensation) above τ_max.
    #[error("tau_j_range_violation: {0}")]
    TauJRangeViolation(LimitViolation),
    /// Successive torque commands change faster than τ̇_max.
    #[error("controller_torque_discontinuity: {0}")]
    ControllerTorqueDiscontinuity(LimitViolation),
    /// A command with NaN or infinity in it.
    #[error("non-finite command: {0}")]
    NonFiniteCommand(LimitViolation),
}

impl ReflexError {
    /// The offending joint, limit and value.
    pub fn violation(&self) -> &LimitViolation {
        match self {
            ReflexError::JointPositionLimitsViolation(v)
            | ReflexError::JointMotionGeneratorVelocityLimitsViolation(v)
            | ReflexError::JointMotionGeneratorVelocityDiscontinuity(v)
            | ReflexError::JointMotionGeneratorAccelerationDiscontinuity(v)
            | ReflexError::TauJRangeViolation(v)
            | ReflexError::ControllerTorqueDiscontinuity(v)
            | ReflexError::NonFiniteCommand(v) => v,
        }
    }
}

/// The measured robot state after a tick, as libfranka's `RobotState` (the fields unstuck uses).
/// Everything here is what the robot's sensors report: quantised and noisy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Tick number: the number of 1 ms steps done.
    pub tick: u64,
    /// Time (s) = tick · 1 ms.
    pub time: f64,
    /// Measured joint positions (rad): quantised and noisy.
    pub q: JointVec,
    /// Measured joint velocities (rad/s): noisy.
    pub dq: JointVec,
    /// Measured link-side joint torques τ_J (Nm): motor torque minus joint friction, noisy.
    pub tau_j: JointVec,
    /// Estimated external torque (Nm), noisy. Sign: the torque the environment applies to the
    /// joints, τ_ext in M q̈ + C q̇ + g + τ_f = τ_motor + τ_ext (libfranka's `tau_ext_hat_filtered`
    /// is the opposite sign; the Panda backend converts).
    pub tau_ext_hat: JointVec,
    /// Desired joint positions of the motion generator (rad); the hold position in Idle/Reflex.
    pub q_d: JointVec,
    /// Desired joint velocities (rad/s): the last accepted velocity command, 0 when holding.
    pub dq_d: JointVec,
    /// Desired joint accelerations (rad/s²): the difference of the last two velocity commands.
    pub ddq_d: JointVec,
    /// Desired joint torque without gravity (Nm), libfranka's `tau_J_d`: the torque command in the
    /// torque interface, the internal controller's torque minus g(q) otherwise.
    pub tau_j_d: JointVec,
    /// The robot's mode.
    pub mode: RobotMode,
    /// The error that put the robot into [`RobotMode::Reflex`], if it is there.
    pub error: Option<ReflexError>,
}

/// Ground truth at the end of a tick, for tests and for checking estimators. Not measurable on
/// the real robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// True joint positions (rad).
    pub q: JointVec,
    /// True joint velocities (rad/s).
    pub dq: JointVec,
    /// True joint accelerations (rad/s²) at the end of the tick, from the dynamics.
    pub ddq: JointVec,
    /// True joint friction torque (Nm) at the end of the tick: the sliding law for sliding
    /// joints, the holding torque for stuck ones. With [`Truth::ddq`] it satisfies
    /// M q̈ + C q̇ + g + τ_f = τ_motor + τ_ext exactly.
    pub tau_fric: JointVec,
    /// The motor torque applied during the tick (Nm), gravity compensation included.
    pub tau_motor: JointVec,
    /// The operator's joint torque Jᵀ w at the end of the tick (Nm).
    pub tau_ext: JointVec,
    /// The operator's wrench [moment (Nm); force (N)] at the end of the tick, base frame.
    pub wrench: nalgebra::Vector6<f64>,
    /// Which joints are stuck (held by stiction).
    pub stuck: [bool; unstuck_model::NJ],
    /// Breakaway level of each joint (Nm): of the current sticking episode for a stuck joint,
    /// of the next one for a sliding joint.
    pub breakaway: JointVec,
}
