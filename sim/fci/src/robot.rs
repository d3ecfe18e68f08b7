//! The emulated robot: the simulator behind the FCI's modes, motions, reflexes, setters and
//! state fields. No sockets here: the [`crate::server`] feeds it requests and commands and
//! sends what it produces (replies in [`Robot::pop_reply`], states from [`Robot::state_msg`]).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix4, SMatrix, Vector3, Vector6};
use unstuck_model::{Arm, ArmModel, Jacobian, JointVec, LimitKind, LimitViolation, Limits, NJ};
use unstuck_sim::{Command as SimCommand, ReflexError, RobotMode as SimMode, Sim, SimError, DT};

use crate::wire::{
    self, CollisionBehavior, Command, ControllerMode, Error, MotionGeneratorMode,
    MoveControllerMode, MoveMotionGeneratorMode, Protocol, Reply, ReplyBody, Request,
    RobotCommandMsg, RobotMode, RobotStateMsg, Status, NUM_ERRORS,
};

/// Consecutive cycles without a fresh command after which a motion is aborted with
/// `communication_constraints_violation` (realtime clock).
pub const MISS_LIMIT: u32 = 20;
/// Window (cycles) over which `control_command_success_rate` is computed.
pub const SUCCESS_WINDOW: usize = 100;
/// The arm is at rest when every true joint speed is below this (rad/s) …
pub const REST_SPEED: f64 = 1e-3;
/// … for this many consecutive ticks.
pub const REST_TICKS: u32 = 10;
/// A stop is stepped through for at most this many ticks (5 s) before it counts as done.
pub const MAX_SETTLE_TICKS: u32 = 5000;
/// A StopMove ends the motion no earlier than this many ticks after it (the robot brakes; it
/// also keeps the StopMove reply and the Move reply at least this far apart on the wire).
pub const MIN_STOP_TICKS: u32 = 5;
/// Lockstep, in a motion before its first command: the second state is sent this many ms after
/// the first, later ones every [`LOCKSTEP_RESEND_MS`] (see the README, "Clocks").
pub const LOCKSTEP_SECOND_STATE_MS: u64 = 3;
/// See [`LOCKSTEP_SECOND_STATE_MS`].
pub const LOCKSTEP_RESEND_MS: u64 = 100;

/// The Franka Hand's flange-to-nominal-end-effector transform (the Panda URDF's
/// `panda_hand_joint` and `panda_hand_tcp_joint`): rotation −π/4 about z, 0.1034 m along z.
pub fn f_t_ne() -> Matrix4<f64> {
    let (s, c) = (-std::f64::consts::FRAC_PI_4).sin_cos();
    Matrix4::new(
        c, -s, 0.0, 0.0, //
        s, c, 0.0, 0.0, //
        0.0, 0.0, 1.0, 0.1034, //
        0.0, 0.0, 0.0, 1.0,
    )
}

/// The Franka Hand's mass (kg), centre of mass in the flange frame (m) and inertia (kg m²,
/// column-major), from the Panda URDF's `panda_hand` link.
pub const M_EE: f64 = 0.73;
/// See [`M_EE`].
pub const F_X_CEE: [f64; 3] = [-0.01, 0.0, 0.03];
/// See [`M_EE`].
pub const I_EE: [f64; 9] = [0.001, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0017];

/// The end effector the robot is configured with (Desk's end-effector settings), as the state
/// reports it: flange → nominal end effector, mass, centre of mass, inertia.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndEffector {
    /// `F_T_NE`.
    pub f_t_ne: Matrix4<f64>,
    /// `m_ee` (kg).
    pub m: f64,
    /// `F_x_Cee` (m).
    pub com: [f64; 3],
    /// `I_ee` (kg m², column-major).
    pub inertia: [f64; 9],
}

impl EndEffector {
    /// What `arm`'s model carries: the Panda's URDF has the Franka Hand (merged into link 7 of
    /// its model), the vendored FR3 description has none (flange = nominal end effector).
    pub fn of_arm(arm: Arm) -> EndEffector {
        match arm {
            Arm::Panda => EndEffector {
                f_t_ne: f_t_ne(),
                m: M_EE,
                com: F_X_CEE,
                inertia: I_EE,
            },
            Arm::Fr3 => EndEffector {
                f_t_ne: Matrix4::identity(),
                m: 0.0,
                com: [0.0; 3],
                inertia: [0.0; 9],
            },
        }
    }
}

/// Maximum payload (kg) SetLoad accepts (3 kg, the Panda's and the FR3's).
pub const MAX_LOAD: f64 = 3.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Generator {
    JointPosition,
    JointVelocity,
    /// Version 10's `kNone`: the external controller alone, ended by `torque_command_finished`.
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Controller {
    JointImpedance,
    External,
}

#[derive(Debug, Clone)]
struct Motion {
    /// The Move request's command id (its final reply echoes it).
    command_id: u32,
    generator: Generator,
    controller: Controller,
    /// A command has been applied.
    started: bool,
    /// Received, not yet applied (realtime).
    pending: Option<RobotCommandMsg>,
    /// Message id of the newest command received.
    newest_id: Option<u64>,
    /// The command applied last, as the simulator saw it.
    last_sim: SimCommand,
    /// Position interface: the position command the robot tracks (extrapolated on a miss).
    q_c: JointVec,
    misses_in_row: u32,
    /// Lockstep: timer ticks (≈ ms) since the last command (or the start).
    idle_ticks: u64,
    /// Lockstep, before the first command: states sent and ticks since the last one.
    pre_states: u32,
    pre_ticks: u64,
    /// Ticks since a StopMove, if one came.
    stopping: Option<u32>,
    /// Message id of the motion's first state: older commands belong to no one.
    min_id: u64,
}

#[derive(Debug, Clone)]
enum Phase {
    Idle,
    Motion(Box<Motion>),
    Reflex,
    Recovering { command_id: u32 },
}

/// Values the Set* commands store.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// SetCollisionBehavior (default: libfranka's `setDefaultBehavior` values).
    pub collision: CollisionBehavior,
    /// SetJointImpedance K_theta (Nm/rad).
    pub joint_impedance: [f64; 7],
    /// SetCartesianImpedance K_x.
    pub cartesian_impedance: [f64; 6],
    /// SetFilters (Hz).
    pub filters: [f64; 5],
    /// SetGuidingMode axes and null-space flag.
    pub guiding_mode: ([bool; 6], bool),
    /// SetNEToEE, column-major.
    pub ne_t_ee: Matrix4<f64>,
    /// SetEEToK, column-major.
    pub ee_t_k: Matrix4<f64>,
    /// SetLoad mass (kg).
    pub m_load: f64,
    /// SetLoad centre of mass in the flange frame (m).
    pub f_x_cload: [f64; 3],
    /// SetLoad inertia (kg m², column-major).
    pub i_load: [f64; 9],
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            collision: CollisionBehavior {
                lower_torque_thresholds_acceleration: [20.0; 7],
                upper_torque_thresholds_acceleration: [20.0; 7],
                lower_torque_thresholds_nominal: [10.0; 7],
                upper_torque_thresholds_nominal: [10.0; 7],
                lower_force_thresholds_acceleration: [20.0; 6],
                upper_force_thresholds_acceleration: [20.0; 6],
                lower_force_thresholds_nominal: [10.0; 6],
                upper_force_thresholds_nominal: [10.0; 6],
            },
            joint_impedance: [3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0],
            cartesian_impedance: [3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0],
            filters: [1000.0; 5],
            guiding_mode: ([true; 6], false),
            ne_t_ee: Matrix4::identity(),
            ee_t_k: Matrix4::identity(),
            m_load: 0.0,
            f_x_cload: [0.0; 3],
            i_load: [0.0; 9],
        }
    }
}

/// Counters, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Physics steps (1 ms each) done.
    pub steps: u64,
    /// States built (= message ids used).
    pub states: u64,
    /// Motion cycles whose command was missing or late (realtime).
    pub misses: u64,
    /// Commands applied.
    pub commands: u64,
    /// Motions started.
    pub motions: u64,
    /// Reflexes (motion aborts by an error flag).
    pub reflexes: u64,
}

/// The emulated robot (a Panda or an FR3).
#[derive(Debug)]
pub struct Robot {
    sim: Sim,
    arm: Arm,
    protocol: Protocol,
    ee: EndEffector,
    /// What GetRobotModel serves (version 10).
    urdf: String,
    limits: Limits,
    lockstep: bool,
    lockstep_timeout_ticks: u64,
    phase: Phase,
    message_id: u64,
    /// The arm is at rest (lockstep: nothing to step through).
    settled: bool,
    rest_count: u32,
    settle_ticks: u32,
    outbox: VecDeque<Reply>,
    /// The final reply of a motion that ended is queued: the state keeps the motion's modes
    /// until it is on the wire (it must precede the first state showing the end).
    ended_modes: Option<(MotionGeneratorMode, ControllerMode)>,
    current_errors: [bool; NUM_ERRORS],
    last_motion_errors: [bool; NUM_ERRORS],
    settings: Settings,
    dtau_j: JointVec,
    /// A recovery that ended: its command id, answered after the next tick's state.
    recovered: Option<u32>,
    /// The declared load's gravity torque added to the last torque command (zero otherwise).
    load_comp: JointVec,
    dp_c: Vector6<f64>,
    ddp_c: Vector6<f64>,
    window: VecDeque<bool>,
    stats: Stats,
}

impl Robot {
    /// A robot `arm` (speaking its protocol version) around a simulator of its model built
    /// from `sim_config`. `lockstep_timeout` (s, > 0) is how long a lockstep motion waits for a
    /// command.
    pub fn new(
        arm: Arm,
        sim_config: unstuck_sim::SimConfig,
        lockstep: bool,
        lockstep_timeout: f64,
    ) -> Result<Robot, SimError> {
        let model = ArmModel::new(arm).map_err(|e| {
            SimError::Config(unstuck_sim::ConfigError {
                field: "model".into(),
                value: e.to_string(),
                range: format!("the embedded {arm} URDF"),
            })
        })?;
        let limits = *model.limits();
        let sim = Sim::new(model, sim_config)?;
        let dp_c = Vector6::zeros();
        Ok(Robot {
            sim,
            arm,
            protocol: Protocol::of_arm(arm),
            ee: EndEffector::of_arm(arm),
            urdf: crate::robot_model::served_urdf(arm),
            limits,
            lockstep,
            lockstep_timeout_ticks: (lockstep_timeout * 1000.0).ceil().max(1.0) as u64,
            phase: Phase::Idle,
            message_id: 0,
            settled: true,
            rest_count: 0,
            settle_ticks: 0,
            outbox: VecDeque::new(),
            ended_modes: None,
            current_errors: [false; NUM_ERRORS],
            last_motion_errors: [false; NUM_ERRORS],
            settings: Settings::default(),
            dtau_j: JointVec::zeros(),
            recovered: None,
            load_comp: JointVec::zeros(),
            dp_c,
            ddp_c: Vector6::zeros(),
            window: VecDeque::with_capacity(SUCCESS_WINDOW),
            stats: Stats::default(),
        })
    }

    /// The simulator (ground truth for tests).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Which arm it is.
    pub fn arm(&self) -> Arm {
        self.arm
    }

    /// The protocol version it speaks.
    pub fn protocol(&self) -> Protocol {
        self.protocol
    }

    /// Whether it runs on the lockstep clock.
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }

    /// Counters.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// What the Set* commands stored.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Message id of the last state built.
    pub fn message_id(&self) -> u64 {
        self.message_id
    }

    /// The robot mode the next state reports.
    pub fn robot_mode(&self) -> RobotMode {
        self.modes().2
    }

    /// The next reply to write, if any. The server writes at most one per cycle.
    pub fn pop_reply(&mut self) -> Option<Reply> {
        let r = self.outbox.pop_front()?;
        if self.ended_modes.is_some()
            && !self.outbox.iter().any(|x| {
                x.command == Command::Move && is_final_move_status(x.status_in(self.protocol))
            })
        {
            self.ended_modes = None;
        }
        Some(r)
    }

    /// Queues a reply (the server's Connect answers go through the same queue).
    pub fn push_reply(&mut self, reply: Reply) {
        self.outbox.push_back(reply);
    }

    /// Whether a reply is waiting.
    pub fn has_reply(&self) -> bool {
        !self.outbox.is_empty()
    }

    fn reply(&mut self, command: Command, command_id: u32, status: Status) {
        self.outbox
            .push_back(Reply::status(self.protocol, command, command_id, status));
    }

    /// Handles a request other than Connect (the server answers Connect).
    pub fn handle(&mut self, command_id: u32, request: &Request) {
        let moving = matches!(self.phase, Phase::Motion(_));
        let busy = moving || matches!(self.phase, Phase::Recovering { .. });
        let command = request.command();
        match request {
            Request::Connect { version, .. } => {
                // The server answers Connect (it owns the UDP target); this is the same check.
                let status = if *version == self.protocol.version() {
                    wire::connect_status::SUCCESS
                } else {
                    wire::connect_status::INCOMPATIBLE_LIBRARY_VERSION
                };
                self.outbox.push_back(Reply {
                    command,
                    command_id,
                    body: ReplyBody::Connect {
                        status,
                        version: self.protocol.version(),
                    },
                });
            }
            Request::Move(m) => {
                let status = self.start_motion(command_id, m);
                self.reply(command, command_id, status);
            }
            Request::StopMove => {
                let status = match &mut self.phase {
                    Phase::Motion(m) => {
                        if m.stopping.is_none() {
                            tracing::info!("StopMove: stopping the motion");
                            m.stopping = Some(0);
                            self.settled = false;
                            self.settle_ticks = 0;
                        }
                        Status::Success
                    }
                    Phase::Recovering { .. } => Status::CommandNotPossibleRejected,
                    Phase::Idle | Phase::Reflex => Status::Success,
                };
                self.reply(command, command_id, status);
            }
            Request::AutomaticErrorRecovery => match self.phase {
                Phase::Reflex => {
                    tracing::info!("automatic error recovery: waiting for the arm to be at rest");
                    self.phase = Phase::Recovering { command_id };
                }
                Phase::Idle => self.reply(command, command_id, Status::Success),
                Phase::Motion(_) | Phase::Recovering { .. } => {
                    self.reply(command, command_id, Status::CommandNotPossibleRejected)
                }
            },
            Request::GetCartesianLimit { .. } => {
                // No virtual walls: success, inactive.
                self.reply(command, command_id, Status::Success);
            }
            Request::LoadModelLibrary { .. } => {
                // The emulator has no model library to hand out.
                self.reply(command, command_id, Status::Error);
            }
            Request::GetRobotModel => {
                self.outbox.push_back(Reply {
                    command,
                    command_id,
                    body: ReplyBody::RobotModel {
                        status: wire::connect_status::SUCCESS,
                        urdf: self.urdf.clone(),
                    },
                });
            }
            _ => {
                let status = if busy {
                    Status::CommandNotPossibleRejected
                } else {
                    match self.set(request) {
                        Ok(()) => Status::Success,
                        Err(why) => {
                            tracing::warn!("{}: rejected: {why}", command.name());
                            Status::InvalidArgumentRejected
                        }
                    }
                };
                self.reply(command, command_id, status);
            }
        }
    }

    fn set(&mut self, request: &Request) -> Result<(), String> {
        let s = &mut self.settings;
        match request {
            Request::SetCollisionBehavior(c) => {
                // Each lower threshold with its upper one.
                let pairs = [
                    (
                        &c.lower_torque_thresholds_acceleration[..],
                        &c.upper_torque_thresholds_acceleration[..],
                    ),
                    (
                        &c.lower_torque_thresholds_nominal,
                        &c.upper_torque_thresholds_nominal,
                    ),
                    (
                        &c.lower_force_thresholds_acceleration,
                        &c.upper_force_thresholds_acceleration,
                    ),
                    (
                        &c.lower_force_thresholds_nominal,
                        &c.upper_force_thresholds_nominal,
                    ),
                ];
                let all = pairs.iter().flat_map(|(l, u)| l.iter().chain(u.iter()));
                non_negative("thresholds", all)?;
                if pairs
                    .iter()
                    .any(|(l, u)| l.iter().zip(u.iter()).any(|(l, u)| l > u))
                {
                    return Err("a lower threshold above its upper threshold".into());
                }
                s.collision = **c;
            }
            Request::SetJointImpedance { k_theta } => {
                non_negative("K_theta", k_theta.iter())?;
                s.joint_impedance = *k_theta;
            }
            Request::SetCartesianImpedance { k_x } => {
                non_negative("K_x", k_x.iter())?;
                s.cartesian_impedance = *k_x;
            }
            Request::SetFilters { frequencies } => {
                if frequencies.iter().any(|f| !(*f > 0.0 && *f <= 1000.0)) {
                    return Err("filter frequencies must be in (0, 1000] Hz".into());
                }
                s.filters = *frequencies;
            }
            Request::SetGuidingMode {
                guiding_mode,
                nullspace,
            } => s.guiding_mode = (*guiding_mode, *nullspace),
            Request::SetEeToK { ee_t_k } => s.ee_t_k = rigid(ee_t_k)?,
            Request::SetNeToEe { ne_t_ee } => s.ne_t_ee = rigid(ne_t_ee)?,
            Request::SetLoad {
                m_load,
                f_x_cload,
                i_load,
            } => {
                if !(*m_load >= 0.0 && *m_load <= MAX_LOAD) {
                    return Err(format!(
                        "m_load = {m_load} kg is outside [0, {MAX_LOAD}] kg"
                    ));
                }
                if !f_x_cload.iter().chain(i_load.iter()).all(|x| x.is_finite()) {
                    return Err("F_x_Cload and I_load must be finite".into());
                }
                s.m_load = *m_load;
                s.f_x_cload = *f_x_cload;
                s.i_load = *i_load;
            }
            _ => return Err("not a setter".into()),
        }
        Ok(())
    }

    fn start_motion(&mut self, command_id: u32, m: &wire::MoveRequest) -> Status {
        let (Some(ctrl), Some(generator)) = (
            MoveControllerMode::from_u32(m.controller_mode),
            MoveMotionGeneratorMode::from_u32(self.protocol, m.motion_generator_mode),
        ) else {
            tracing::warn!(
                "Move rejected: controller mode {} / motion generator mode {} are not in the protocol",
                m.controller_mode,
                m.motion_generator_mode
            );
            return Status::InvalidArgumentRejected;
        };
        let devs = [m.maximum_path_deviation, m.maximum_goal_pose_deviation];
        if devs
            .iter()
            .any(|d| !(d.translation >= 0.0 && d.rotation >= 0.0 && d.elbow >= 0.0))
        {
            tracing::warn!("Move rejected: a maximum deviation is negative or not finite");
            return Status::InvalidArgumentRejected;
        }
        if m.use_async_motion_generator {
            tracing::warn!("Move rejected: the asynchronous motion generator is not emulated");
            return Status::CommandNotPossibleRejected;
        }
        if generator == MoveMotionGeneratorMode::None
            && ctrl != MoveControllerMode::ExternalController
        {
            tracing::warn!("Move rejected: no motion generator needs the external controller");
            return Status::InvalidArgumentRejected;
        }
        match self.phase {
            Phase::Idle => {}
            _ => {
                tracing::warn!(
                    "Move rejected: the robot is not idle ({:?})",
                    self.robot_mode()
                );
                return Status::CommandNotPossibleRejected;
            }
        }
        let generator = match generator {
            MoveMotionGeneratorMode::JointPosition => Generator::JointPosition,
            MoveMotionGeneratorMode::JointVelocity => Generator::JointVelocity,
            MoveMotionGeneratorMode::None => Generator::None,
            other => {
                tracing::warn!("Move rejected: {other:?} motion generators are not emulated");
                return Status::CommandNotPossibleRejected;
            }
        };
        let controller = match ctrl {
            MoveControllerMode::JointImpedance => Controller::JointImpedance,
            MoveControllerMode::ExternalController => Controller::External,
            MoveControllerMode::CartesianImpedance => {
                tracing::warn!("Move rejected: the Cartesian impedance controller is not emulated");
                return Status::CommandNotPossibleRejected;
            }
        };
        tracing::info!("motion started: {generator:?} with {controller:?}");
        self.stats.motions += 1;
        self.last_motion_errors = [false; NUM_ERRORS];
        self.window.clear();
        self.phase = Phase::Motion(Box::new(Motion {
            command_id,
            generator,
            controller,
            started: false,
            pending: None,
            newest_id: None,
            last_sim: SimCommand::Idle,
            q_c: self.sim.state().q_d,
            misses_in_row: 0,
            idle_ticks: 0,
            pre_states: 0,
            pre_ticks: 0,
            stopping: None,
            min_id: self.message_id + 1,
        }));
        Status::MotionStarted
    }

    /// Whether a motion is running and takes commands (not stopping).
    pub fn takes_commands(&self) -> bool {
        matches!(&self.phase, Phase::Motion(m) if m.stopping.is_none())
    }

    /// A command arrived (realtime: kept for the next cycle; the newest wins).
    pub fn receive_command(&mut self, cmd: RobotCommandMsg) {
        if let Phase::Motion(m) = &mut self.phase {
            if m.stopping.is_none()
                && cmd.message_id >= m.min_id
                && m.newest_id.is_none_or(|id| cmd.message_id > id)
            {
                m.newest_id = Some(cmd.message_id);
                m.pending = Some(cmd);
            }
        }
    }

    /// Realtime: one 1 ms cycle. Applies the command received for the last state (or reuses the
    /// last one and counts a miss), steps the physics once.
    pub fn realtime_tick(&mut self) {
        let mut reflex_comm = false;
        let mut apply = None;
        if let Phase::Motion(m) = &mut self.phase {
            if m.stopping.is_none() {
                let fresh = m.pending.take();
                let hit = fresh.is_some_and(|c| c.message_id == self.message_id);
                if hit {
                    m.misses_in_row = 0;
                } else {
                    m.misses_in_row += 1;
                    self.stats.misses += 1;
                }
                if self.window.len() == SUCCESS_WINDOW {
                    self.window.pop_front();
                }
                self.window.push_back(hit);
                if m.misses_in_row >= MISS_LIMIT {
                    reflex_comm = true;
                } else {
                    apply = Some(fresh);
                }
            }
        }
        if reflex_comm {
            tracing::warn!("{MISS_LIMIT} cycles in a row without a command: communication_constraints_violation");
            self.abort_by(Error::CommunicationConstraintsViolation, true);
            self.step_hold();
        } else if let Some(cmd) = apply {
            match cmd {
                Some(c) => self.apply_command(c),
                None => self.repeat_command(),
            }
        } else {
            self.step_hold();
        }
        self.after_tick();
    }

    /// Lockstep: a command arrived. Steps the physics once if a motion takes it; returns whether
    /// it did (then a state is due at once).
    pub fn lockstep_command(&mut self, cmd: RobotCommandMsg) -> bool {
        let Phase::Motion(m) = &mut self.phase else {
            return false;
        };
        if m.stopping.is_some()
            || cmd.message_id < m.min_id
            || m.newest_id.is_some_and(|id| cmd.message_id <= id)
        {
            return false;
        }
        m.newest_id = Some(cmd.message_id);
        m.idle_ticks = 0;
        if self.window.len() == SUCCESS_WINDOW {
            self.window.pop_front();
        }
        self.window.push_back(true);
        self.apply_command(cmd);
        self.after_tick();
        true
    }

    /// Lockstep: one 1 ms timer tick. Returns whether a state is due now (the robot streams
    /// states while no motion runs; during a motion the commands pace it).
    pub fn lockstep_tick(&mut self) -> bool {
        let timeout = self.lockstep_timeout_ticks;
        let mut timed_out = false;
        let mut due = true;
        if let Phase::Motion(m) = &mut self.phase {
            if m.stopping.is_none() {
                m.idle_ticks += 1;
                if m.idle_ticks >= timeout {
                    timed_out = true;
                } else if m.started {
                    due = false;
                } else {
                    m.pre_ticks += 1;
                    due = match m.pre_states {
                        0 => true,
                        1 => m.pre_ticks >= LOCKSTEP_SECOND_STATE_MS,
                        _ => m.pre_ticks >= LOCKSTEP_RESEND_MS,
                    };
                    if due {
                        m.pre_states += 1;
                        m.pre_ticks = 0;
                    }
                }
            }
        }
        if timed_out {
            tracing::warn!("lockstep: no command for the configured timeout: communication_constraints_violation");
            self.abort_by(Error::CommunicationConstraintsViolation, true);
        }
        if !due {
            return false;
        }
        let moving_on = matches!(&self.phase, Phase::Motion(m) if m.stopping.is_none());
        if !moving_on && !self.settled {
            self.step_hold();
        }
        self.after_tick();
        true
    }

    /// The client's connection closed (or the server stops): a running motion is aborted as
    /// when its commands stop; queued and deferred replies are dropped.
    pub fn client_lost(&mut self) {
        self.outbox.clear();
        self.ended_modes = None;
        self.recovered = None;
        match &self.phase {
            Phase::Motion(m) if m.stopping.is_none() => {
                tracing::warn!("the client left during a motion: communication_constraints_violation, stopping the arm");
                self.abort_by(Error::CommunicationConstraintsViolation, false);
                self.outbox.clear();
                self.ended_modes = None;
            }
            Phase::Motion(_) => {
                self.phase = Phase::Idle;
                self.settled = false;
            }
            Phase::Recovering { .. } => self.phase = Phase::Reflex,
            Phase::Idle | Phase::Reflex => {}
        }
    }

    /// Shutdown: ends a running motion (`kAborted`) and steps the arm until it is at rest
    /// (at most [`MAX_SETTLE_TICKS`]), as fast as it computes.
    pub fn shutdown(&mut self) {
        if let Some(id) = self.recovered.take() {
            self.reply(Command::AutomaticErrorRecovery, id, Status::Success);
        }
        if let Phase::Motion(m) = &self.phase {
            let id = m.command_id;
            self.end_motion(id, Status::Aborted, Phase::Idle);
            self.settled = false;
        }
        if let Phase::Recovering { command_id } = self.phase {
            self.reply(Command::AutomaticErrorRecovery, command_id, Status::Aborted);
            self.phase = Phase::Reflex;
        }
        while !self.settled {
            self.step_hold();
        }
    }

    /// Applies a fresh command and steps once.
    fn apply_command(&mut self, c: RobotCommandMsg) {
        self.stats.commands += 1;
        let comp = self.load_compensation(&self.sim.state().q);
        let Phase::Motion(m) = &mut self.phase else {
            self.step_hold();
            return;
        };
        let first = !m.started;
        m.started = true;
        let q_d = self.sim.state().q_d;
        let generator = m.generator;
        let controller = m.controller;
        let sim_cmd = match controller {
            Controller::External => {
                // The motion generator's part is only checked (none runs with kNone).
                let mg_finite = generator == Generator::None
                    || c.dq_c.iter().chain(c.q_c.iter()).all(|x| x.is_finite());
                if !mg_finite {
                    SimCommand::Torque(JointVec::from_element(f64::NAN))
                } else {
                    // The command excludes gravity: the sim adds its model's g(q), this adds
                    // the gravity of the load SetLoad declared (the robot's model has both).
                    self.load_comp = comp;
                    SimCommand::Torque(JointVec::from(c.tau_J_d) + comp)
                }
            }
            Controller::JointImpedance => match generator {
                Generator::None => SimCommand::Idle,
                Generator::JointVelocity => SimCommand::Velocity(JointVec::from(c.dq_c)),
                Generator::JointPosition => {
                    let q_c = JointVec::from(c.q_c);
                    if let Err(v) = self.limits.check_q(&q_c) {
                        let flag = if first {
                            Error::JointPositionMotionGeneratorStartPoseInvalid
                        } else {
                            Error::JointMotionGeneratorPositionLimitsViolation
                        };
                        tracing::warn!("position command refused: {v}");
                        self.abort_by(flag, true);
                        self.step_hold();
                        return;
                    }
                    if first {
                        // The motion generator starts where the robot holds: q_d.
                        m.q_c = q_d;
                        let jump = (q_c - q_d).abs();
                        if let Some(i) = (0..NJ).find(|&i| jump[i] > self.limits.dq_max[i] * DT) {
                            tracing::warn!(
                                "position motion refused: joint {} starts {} rad away from q_d",
                                i + 1,
                                jump[i]
                            );
                            self.abort_by(
                                Error::JointPositionMotionGeneratorStartPoseInvalid,
                                true,
                            );
                            self.step_hold();
                            return;
                        }
                    }
                    let dq = (q_c - m.q_c) / DT;
                    m.q_c = q_c;
                    SimCommand::Velocity(dq)
                }
            },
        };
        m.last_sim = sim_cmd;
        let finished = match generator {
            Generator::None => c.torque_command_finished,
            _ => c.motion_generation_finished,
        };
        if let (Arm::Fr3, SimCommand::Velocity(dq)) = (self.arm, &sim_cmd) {
            // The FR3's velocity limits depend on the position (libfranka's rate_limiting.h):
            // the robot checks the generator's velocity against them where it commands it.
            let margin = self.sim.config().reflex.tolerance;
            if let Err(v) = self.limits.check_dq_at(&q_d, dq, margin) {
                tracing::warn!("velocity command refused: {v}");
                self.abort_by(Error::JointMotionGeneratorVelocityLimitsViolation, true);
                self.step_hold();
                return;
            }
        }
        self.step_physics(&sim_cmd);
        if !finished || !matches!(self.phase, Phase::Motion(_)) {
            return;
        }
        // The motion generator finished: its velocity drops to zero in the next cycle, which
        // the robot refuses above the acceleration limit.
        let Phase::Motion(m) = &self.phase else {
            return;
        };
        let id = m.command_id;
        if let SimCommand::Velocity(dq) = sim_cmd {
            let tol = 1.0 + self.sim.config().reflex.tolerance;
            if let Some(i) = (0..NJ).find(|&i| dq[i].abs() / DT > self.limits.ddq_max[i] * tol) {
                let v = LimitViolation {
                    joint: i + 1,
                    kind: LimitKind::Acceleration,
                    value: dq[i] / DT,
                    lower: -self.limits.ddq_max[i],
                    upper: self.limits.ddq_max[i],
                };
                tracing::warn!("motion finished while moving: {v}");
                self.abort_by(Error::JointMotionGeneratorVelocityDiscontinuity, true);
                return;
            }
        }
        tracing::info!("motion finished");
        self.end_motion(id, Status::Success, Phase::Idle);
        if controller == Controller::External {
            // A torque motion can end with the arm moving: the robot's controller takes over
            // and holds it, stepped through until it is at rest.
            self.settled = false;
            self.settle_ticks = 0;
        } else {
            // A finished motion ends at rest: lockstep freezes here.
            self.settled = true;
            self.rest_count = REST_TICKS;
        }
    }

    /// The torque that holds the load SetLoad declared against gravity at `q` (its mass at
    /// `F_x_Cload` in the flange frame): −J_Cᵀ m g, J_C the linear Jacobian at its centre of mass.
    /// Zero without a load.
    fn load_compensation(&self, q: &JointVec) -> JointVec {
        let m = self.settings.m_load;
        if m == 0.0 {
            return JointVec::zeros();
        }
        let model = self.sim.panda();
        let o_t_f = model.link_poses(q)[NJ].to_homogeneous();
        let c = self.settings.f_x_cload;
        let o_t_c = o_t_f * Matrix4::new_translation(&Vector3::new(c[0], c[1], c[2]));
        let j = jacobian_at(&model.jacobian(q), &o_t_f, &o_t_c);
        let f = model.gravity_vector() * m;
        let w = Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
        -(j.transpose() * w)
    }

    /// A cycle without a fresh command: the last command again (a position command is
    /// extrapolated with its last velocity).
    fn repeat_command(&mut self) {
        let cmd = match &mut self.phase {
            Phase::Motion(m) => {
                if let (Generator::JointPosition, SimCommand::Velocity(dq)) =
                    (m.generator, m.last_sim)
                {
                    m.q_c += dq * DT;
                }
                m.last_sim
            }
            _ => SimCommand::Idle,
        };
        self.step_physics(&cmd);
    }

    /// A step with the robot holding (no motion, a reflex, a stop).
    fn step_hold(&mut self) {
        self.step_physics(&SimCommand::Idle);
    }

    fn step_physics(&mut self, cmd: &SimCommand) {
        if !matches!(cmd, SimCommand::Torque(_)) {
            self.load_comp = JointVec::zeros();
        }
        let prev_tau = self.sim.state().tau_j;
        let s = *self.sim.step(cmd);
        self.stats.steps += 1;
        self.dtau_j = (s.tau_j - prev_tau) / DT;
        let panda = self.sim.panda();
        let j = panda.jacobian(&s.q_d);
        let o_t_f = panda.link_poses(&s.q_d)[NJ].to_homogeneous();
        let o_t_ee = o_t_f * self.ee.f_t_ne * self.settings.ne_t_ee;
        let dp = twist_at(&j, &o_t_f, &o_t_ee, &s.dq_d);
        self.ddp_c = (dp - self.dp_c) / DT;
        self.dp_c = dp;
        // Rest tracking (true speeds).
        let speed = self.sim.truth().dq.amax();
        if speed < REST_SPEED {
            self.rest_count += 1;
        } else {
            self.rest_count = 0;
        }
        if !self.settled {
            self.settle_ticks += 1;
            if self.rest_count >= REST_TICKS || self.settle_ticks >= MAX_SETTLE_TICKS {
                self.settled = true;
            }
        }
        // The simulator's own reflex aborts a running motion.
        if let (Phase::Motion(_), SimMode::Reflex, Some(e)) = (&self.phase, s.mode, s.error) {
            let flag = flag_of(&e, self.motion_controller());
            tracing::warn!("reflex: {e}");
            self.abort_by(flag, true);
        } else if self.motion_controller() == Some(Controller::External) {
            // Under the external controller nothing generates the motion: the robot's joint
            // velocity reflex watches the measured speed against the arm's bounds at q.
            let margin = self.sim.config().reflex.tolerance;
            if let Err(v) = self.limits.check_dq_at(&s.q, &s.dq, margin) {
                tracing::warn!("joint velocity reflex: {v}");
                self.abort_by(Error::JointVelocityViolation, true);
            }
        }
    }

    fn motion_controller(&self) -> Option<Controller> {
        match &self.phase {
            Phase::Motion(m) => Some(m.controller),
            _ => None,
        }
    }

    /// Ends the running motion with a reflex: `flag` set in current and last-motion errors,
    /// Move reply `kReflexAborted` (if `reply`), the arm stops (holds).
    fn abort_by(&mut self, flag: Error, reply: bool) {
        let Phase::Motion(m) = &self.phase else {
            return;
        };
        let id = m.command_id;
        self.stats.reflexes += 1;
        self.current_errors = [false; NUM_ERRORS];
        self.current_errors[flag as usize] = true;
        self.last_motion_errors = self.current_errors;
        tracing::warn!("motion aborted by reflex: {flag}");
        if reply {
            self.end_motion(id, Status::ReflexAborted, Phase::Reflex);
        } else {
            self.phase = Phase::Reflex;
        }
        self.settled = false;
        self.settle_ticks = 0;
    }

    fn end_motion(&mut self, command_id: u32, status: Status, next: Phase) {
        let (mg, ctrl, _) = self.modes();
        self.ended_modes = Some((mg, ctrl));
        self.reply(Command::Move, command_id, status);
        self.phase = next;
    }

    /// Bookkeeping after each tick: stops in progress, recovery.
    fn after_tick(&mut self) {
        if let Some(id) = self.recovered.take() {
            self.reply(Command::AutomaticErrorRecovery, id, Status::Success);
        }
        match &mut self.phase {
            Phase::Motion(m) => {
                if let Some(t) = m.stopping.as_mut() {
                    *t += 1;
                    if *t >= MIN_STOP_TICKS && self.settled {
                        let id = m.command_id;
                        tracing::info!("motion stopped (StopMove)");
                        self.end_motion(id, Status::Preempted, Phase::Idle);
                    }
                }
            }
            Phase::Recovering { command_id } => {
                if self.settled {
                    let id = *command_id;
                    let cleared = self.sim.recover();
                    tracing::info!(
                        "automatic error recovery done{}",
                        cleared
                            .map(|e| format!(" (cleared {e})"))
                            .unwrap_or_default()
                    );
                    self.current_errors = [false; NUM_ERRORS];
                    self.phase = Phase::Idle;
                    // The reply follows the first state that shows the robot idle (a client
                    // reading the newest state after the reply must not see the recovery).
                    self.recovered = Some(id);
                }
            }
            Phase::Idle | Phase::Reflex => {}
        }
    }

    fn modes(&self) -> (MotionGeneratorMode, ControllerMode, RobotMode) {
        if let Some((mg, c)) = self.ended_modes {
            return (mg, c, RobotMode::Move);
        }
        match &self.phase {
            Phase::Idle => (
                MotionGeneratorMode::Idle,
                ControllerMode::JointImpedance,
                RobotMode::Idle,
            ),
            Phase::Motion(m) => (
                match m.generator {
                    Generator::JointPosition => MotionGeneratorMode::JointPosition,
                    Generator::JointVelocity => MotionGeneratorMode::JointVelocity,
                    Generator::None => MotionGeneratorMode::None,
                },
                match m.controller {
                    Controller::JointImpedance => ControllerMode::JointImpedance,
                    Controller::External => ControllerMode::ExternalController,
                },
                RobotMode::Move,
            ),
            Phase::Reflex => (
                MotionGeneratorMode::Idle,
                ControllerMode::JointImpedance,
                RobotMode::Reflex,
            ),
            Phase::Recovering { .. } => (
                MotionGeneratorMode::Idle,
                ControllerMode::JointImpedance,
                RobotMode::AutomaticErrorRecovery,
            ),
        }
    }

    /// Builds the next state (a new message id) from the simulator's last measurement.
    pub fn state_msg(&mut self) -> RobotStateMsg {
        self.message_id += 1;
        self.stats.states += 1;
        let s = *self.sim.state();
        let panda = self.sim.panda();
        let set = &self.settings;
        let ee = self.ee;
        let f_t_ne = ee.f_t_ne;
        let f_t_ee = f_t_ne * set.ne_t_ee;
        let o_t_f = panda.link_poses(&s.q)[NJ].to_homogeneous();
        let o_t_f_d = panda.link_poses(&s.q_d)[NJ].to_homogeneous();
        let o_t_ee = o_t_f * f_t_ee;
        let o_t_ee_d = o_t_f_d * f_t_ee;
        let o_t_k = o_t_ee * set.ee_t_k;
        let j = panda.jacobian(&s.q);
        let j_d = panda.jacobian(&s.q_d);
        // The robot's estimate is the torque its model does not explain: a load SetLoad
        // declared is part of the model (its weight is not external). libfranka's sign: the
        // torque the robot applies to the environment.
        let tau_ext = -(s.tau_ext_hat + self.load_compensation(&s.q));
        let o_f = wrench_at(&j, &o_t_f, &o_t_k, &tau_ext);
        let r_ok: Matrix3<f64> = o_t_k.fixed_view::<3, 3>(0, 0).into_owned();
        let f_k = r_ok.transpose() * o_f.fixed_rows::<3>(0);
        let m_k = r_ok.transpose() * o_f.fixed_rows::<3>(3);
        let k_f = Vector6::new(f_k.x, f_k.y, f_k.z, m_k.x, m_k.y, m_k.z);
        let dp_d = twist_at(&j_d, &o_t_f_d, &o_t_ee_d, &s.dq_d);
        let c = &set.collision;
        let thresholds = |lower: bool| -> ([f64; 7], [f64; 6]) {
            if lower {
                (
                    c.lower_torque_thresholds_nominal,
                    c.lower_force_thresholds_nominal,
                )
            } else {
                (
                    c.upper_torque_thresholds_nominal,
                    c.upper_force_thresholds_nominal,
                )
            }
        };
        let flags = |lower: bool| {
            let (tj, tc) = thresholds(lower);
            let j: [f64; 7] =
                std::array::from_fn(|i| f64::from(u8::from(tau_ext[i].abs() > tj[i])));
            let k: [f64; 6] = std::array::from_fn(|i| f64::from(u8::from(k_f[i].abs() > tc[i])));
            (j, k)
        };
        let (joint_contact, cartesian_contact) = flags(true);
        let (joint_collision, cartesian_collision) = flags(false);
        let (mg, ctrl, mode) = self.modes();
        let moving = mode == RobotMode::Move;
        let rate = if !moving || self.window.is_empty() {
            0.0
        } else {
            self.window.iter().filter(|h| **h).count() as f64 / self.window.len() as f64
        };
        let elbow = |q: &JointVec| [q[2], if q[3] < 0.0 { -1.0 } else { 1.0 }];
        let g = panda.gravity_vector();
        RobotStateMsg {
            message_id: self.message_id,
            O_T_EE: col_major(&o_t_ee),
            O_T_EE_d: col_major(&o_t_ee_d),
            F_T_EE: col_major(&f_t_ee),
            EE_T_K: col_major(&set.ee_t_k),
            F_T_NE: col_major(&f_t_ne),
            NE_T_EE: col_major(&set.ne_t_ee),
            m_ee: ee.m,
            I_ee: ee.inertia,
            F_x_Cee: ee.com,
            m_load: set.m_load,
            I_load: set.i_load,
            F_x_Cload: set.f_x_cload,
            elbow: elbow(&s.q),
            elbow_d: elbow(&s.q_d),
            tau_J: s.tau_j.into(),
            // In torque control the client's command (without gravity and the declared load).
            tau_J_d: (s.tau_j_d - self.load_comp).into(),
            dtau_J: self.dtau_j.into(),
            q: s.q.into(),
            q_d: s.q_d.into(),
            dq: s.dq.into(),
            dq_d: s.dq_d.into(),
            ddq_d: s.ddq_d.into(),
            joint_contact,
            cartesian_contact,
            joint_collision,
            cartesian_collision,
            tau_ext_hat_filtered: tau_ext.into(),
            O_F_ext_hat_K: o_f.into(),
            K_F_ext_hat_K: k_f.into(),
            O_dP_EE_d: dp_d.into(),
            O_ddP_O: [g.x, g.y, g.z],
            elbow_c: elbow(&s.q_d),
            delbow_c: [s.dq_d[2], 0.0],
            ddelbow_c: [s.ddq_d[2], 0.0],
            O_T_EE_c: col_major(&o_t_ee_d),
            O_dP_EE_c: self.dp_c.into(),
            O_ddP_EE_c: self.ddp_c.into(),
            theta: s.q.into(),
            dtheta: s.dq.into(),
            accelerometer_top: [0.0; 18],
            accelerometer_bottom: [0.0; 18],
            motion_generator_mode: mg as u8,
            controller_mode: ctrl as u8,
            errors: self.current_errors,
            reflex_reason: self.last_motion_errors,
            robot_mode: mode as u8,
            control_command_success_rate: rate,
        }
    }
}

fn is_final_move_status(s: Option<Status>) -> bool {
    s.is_some_and(|s| {
        !matches!(
            s,
            Status::MotionStarted
                | Status::CommandNotPossibleRejected
                | Status::InvalidArgumentRejected
                | Status::StartAtSingularPoseRejected
                | Status::CommandRejectedDueToActivatedSafetyFunctions
        )
    })
}

/// The libfranka flag of a simulator reflex.
fn flag_of(e: &ReflexError, controller: Option<Controller>) -> Error {
    match e {
        ReflexError::JointPositionLimitsViolation(_) => Error::JointPositionLimitsViolation,
        ReflexError::JointMotionGeneratorVelocityLimitsViolation(_) => {
            Error::JointMotionGeneratorVelocityLimitsViolation
        }
        ReflexError::JointMotionGeneratorVelocityDiscontinuity(_) => {
            Error::JointMotionGeneratorVelocityDiscontinuity
        }
        ReflexError::JointMotionGeneratorAccelerationDiscontinuity(_) => {
            Error::JointMotionGeneratorAccelerationDiscontinuity
        }
        ReflexError::TauJRangeViolation(_) => Error::TauJRangeViolation,
        ReflexError::ControllerTorqueDiscontinuity(_) => Error::ControllerTorqueDiscontinuity,
        ReflexError::NonFiniteCommand(_) => match controller {
            Some(Controller::External) => Error::TauJRangeViolation,
            _ => Error::JointMotionGeneratorVelocityLimitsViolation,
        },
    }
}

fn non_negative<'a>(what: &str, mut v: impl Iterator<Item = &'a f64>) -> Result<(), String> {
    if v.all(|x| *x >= 0.0 && x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} must be finite and >= 0"))
    }
}

/// A column-major 4×4 that is a rigid transform (orthonormal rotation, det +1, last row
/// 0 0 0 1, within 1e-6).
fn rigid(a: &[f64; 16]) -> Result<Matrix4<f64>, String> {
    let m = Matrix4::from_column_slice(a);
    if !a.iter().all(|x| x.is_finite()) {
        return Err("transform not finite".into());
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let ortho = (r.transpose() * r - Matrix3::identity()).amax();
    let last = (m.row(3) - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)).amax();
    if ortho > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 || last > 1e-6 {
        return Err(
            "not a rigid transform (column-major, rotation orthonormal, last row 0 0 0 1)".into(),
        );
    }
    Ok(m)
}

fn col_major(m: &Matrix4<f64>) -> [f64; 16] {
    let mut out = [0.0; 16];
    out.copy_from_slice(m.as_slice());
    out
}

/// The model's Jacobian ([ω; v] at the flange) moved to the point of `o_t_p`, reordered to
/// libfranka's [v; ω].
fn jacobian_at(j: &Jacobian, o_t_f: &Matrix4<f64>, o_t_p: &Matrix4<f64>) -> SMatrix<f64, 6, 7> {
    let r: Vector3<f64> = o_t_p.fixed_view::<3, 1>(0, 3) - o_t_f.fixed_view::<3, 1>(0, 3);
    let jw = j.fixed_rows::<3>(0);
    let jv = j.fixed_rows::<3>(3);
    let jv_p = jv - r.cross_matrix() * jw;
    let mut out = SMatrix::<f64, 6, 7>::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&jv_p);
    out.fixed_rows_mut::<3>(3).copy_from(&jw);
    out
}

/// Twist [v; ω] of the point of `o_t_p` for joint velocities `dq`.
fn twist_at(
    j: &Jacobian,
    o_t_f: &Matrix4<f64>,
    o_t_p: &Matrix4<f64>,
    dq: &JointVec,
) -> Vector6<f64> {
    jacobian_at(j, o_t_f, o_t_p) * dq
}

/// The wrench [f; m] at the point of `o_t_p` (base-frame axes) that best explains the joint
/// torques `tau` = Jᵀ F (least squares, SVD pseudo-inverse; zero if that fails).
fn wrench_at(
    j: &Jacobian,
    o_t_f: &Matrix4<f64>,
    o_t_p: &Matrix4<f64>,
    tau: &JointVec,
) -> Vector6<f64> {
    let jt = jacobian_at(j, o_t_f, o_t_p).transpose();
    match jt.pseudo_inverse(1e-9) {
        Ok(p) => p * tau,
        Err(_) => Vector6::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> Robot {
        Robot::new(Arm::Panda, unstuck_sim::SimConfig::default(), true, 10.0).unwrap()
    }

    #[test]
    fn f_t_ee_of_the_hand() {
        let m = f_t_ne();
        assert!((m[(2, 3)] - 0.1034).abs() < 1e-12);
        assert!(rigid(&col_major(&m)).is_ok());
        let mut bad = col_major(&m);
        bad[0] = 2.0;
        assert!(rigid(&bad).is_err());
    }

    #[test]
    fn wrench_round_trip() {
        let r = robot();
        let q = r.sim.state().q;
        let p = r.sim.panda();
        let j = p.jacobian(&q);
        let o_t_f = p.link_poses(&q)[NJ].to_homogeneous();
        let o_t_k = o_t_f * f_t_ne();
        let f = Vector6::new(1.0, -2.0, 3.0, 0.1, 0.2, -0.3);
        let tau = jacobian_at(&j, &o_t_f, &o_t_k).transpose() * f;
        let back = wrench_at(&j, &o_t_f, &o_t_k, &tau);
        assert!((back - f).amax() < 1e-9, "{back} vs {f}");
    }

    #[test]
    fn declared_load_compensation_is_the_gradient_of_its_potential_energy() {
        // −J_Cᵀ m g is ∂V/∂q of V(q) = −m gᵀ p_C(q): central differences of the load's height.
        for arm in [Arm::Panda, Arm::Fr3] {
            let mut r = Robot::new(arm, unstuck_sim::SimConfig::default(), true, 10.0).unwrap();
            let c = [0.02, -0.03, 0.08];
            r.handle(
                1,
                &Request::SetLoad {
                    m_load: 1.5,
                    f_x_cload: c,
                    i_load: [0.0; 9],
                },
            );
            let q = JointVec::from([0.3, -0.6, 0.2, -2.1, 0.4, 1.9, -0.5]);
            let model = r.sim.panda();
            let potential = |q: &JointVec| {
                let p = model.link_poses(q)[NJ] * nalgebra::Point3::new(c[0], c[1], c[2]);
                -1.5 * model.gravity_vector().dot(&p.coords)
            };
            let comp = r.load_compensation(&q);
            let h = 1e-6;
            for i in 0..NJ {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let fd = (potential(&qp) - potential(&qm)) / (2.0 * h);
                assert!(
                    (comp[i] - fd).abs() < 1e-6,
                    "{arm} joint {}: {} vs {fd}",
                    i + 1,
                    comp[i]
                );
            }
            assert!(comp.amax() > 0.1, "{comp}");
        }
    }

    #[test]
    fn idle_state_reports_q0_and_modes() {
        let mut r = robot();
        let s = r.state_msg();
        assert_eq!(s.message_id, 1);
        assert_eq!(s.robot_mode, RobotMode::Idle as u8);
        let q0 = unstuck_sim::SimConfig::default().q0;
        for (q, q0) in s.q.iter().zip(q0) {
            assert!((q - q0).abs() < 1e-4);
        }
        assert_eq!(s.elbow[1], -1.0);
        assert!((s.O_ddP_O[2] + 9.81).abs() < 1e-9);
    }
}
