//! The robot backend: a Franka arm — an FR3 (FCI protocol version 10) or a Panda (version 5) —
//! or `unstuck-fci`, over the FCI through franka-rs 0.4.
//!
//! The bridge drives the robot's 1 kHz loop itself: franka-rs's `ActiveMotionGenerator`
//! gives the robot's state (`read_once`, which blocks until the robot sends it) and takes the
//! command for the next cycle (`write_once`); nothing calls the bridge back. This module
//! connects (with a timeout), negotiates the protocol version (franka-rs asks for 10 and falls
//! back to 5 when the robot answers that it speaks 5: the version is the arm), configures the
//! robot, maps its state onto [`BackendState`] and runs one joint-velocity motion at a time;
//! `crate::robot_loop` runs the bridge's [`crate::Policy`] around it.
//!
//! franka-rs reports every failure as a typed `FrankaError`; they map onto [`BackendError`]
//! (the link) and [`MotionEnd::Aborted`] (the robot ended the motion: a reflex, a refused
//! start). Its socket reads retry a wait a signal interrupted (`EINTR`), so neither SIGINT nor a
//! stop of the process (SIGSTOP, SIGCONT) breaks the link.
//!
//! Where each field of [`BackendState`] comes from:
//!
//! | field | from |
//! |---|---|
//! | `q`, `dq`, `q_d`, `dq_d`, `ddq_d` | `RobotState` fields of the same names |
//! | `tau_j`, `tau_d` | `tau_J`, `tau_J_d` |
//! | `tau_ext_hat` | **−**`tau_ext_hat_filtered` (the robot reports the torque the joints exert on the environment; the stack uses the torque the environment applies to the joints, as the simulator does) |
//! | `gravity` | the project's own model of the arm, g(q) of its vendored URDF |
//! | `mode`, `error` | `robot_mode` (Move; Reflex or UserStopped → Reflex; otherwise Idle) and `current_errors`; a motion the robot aborted counts as a reflex until the recovery |
//! | `tick` | realtime: the robot's time (`message_id`, ms) since the bridge's first state, so a cycle the bridge missed shows as a gap; lockstep robot: one per state |

use std::sync::mpsc;
use std::time::Duration;

use franka::{
    ActiveMotionGenerator, ActiveTorqueControl, FciVersion, FrankaError, JointVelocities,
    MoveControllerMode, RealtimeConfig, Robot, RobotMode, RobotOptions, RobotState, Torques,
    VersionPolicy,
};
use unstuck_model::{Arm, ArmModel, JointVec, Limits};
use unstuck_msgs::Text;
use unstuck_sim::{velocity_interface_torque, ControllerConfig, DT};

use crate::backend::{BackendCommand, BackendError, BackendMode, BackendState};
use crate::config::{InterfaceSetting, RealtimeSetting, RobotConfig};

/// How a motion ended, or why a step of it failed.
#[derive(Debug)]
pub enum MotionEnd {
    /// The robot aborted it (a reflex) or refused to start it.
    Aborted {
        /// Why, in the robot's words (its error flags named).
        why: String,
        /// The robot stopped the motion itself because commands went missing
        /// (`communication_constraints_violation`).
        communication: bool,
    },
    /// The link to the robot failed.
    Lost(BackendError),
}

/// Maps `RobotState` onto [`BackendState`]: ticks, gravity, the sign of the external torque,
/// the error text (formatted once per reflex, not per tick).
#[derive(Debug)]
pub struct StateMap {
    model: ArmModel,
    lockstep: bool,
    t0_ms: Option<u64>,
    /// The tick of the first state (a session that continues the stack's clock).
    base: u64,
    tick: u64,
    /// A motion the robot aborted: reported as a reflex until the recovery.
    aborted: Option<Text>,
    last: Option<BackendState>,
}

impl StateMap {
    /// A map for a robot that runs its own clock (`lockstep = false`) or waits for every
    /// command (`lockstep = true`: one tick per state); gravity from `model`.
    pub fn new(model: ArmModel, lockstep: bool) -> Self {
        StateMap {
            model,
            lockstep,
            t0_ms: None,
            base: 0,
            tick: 0,
            aborted: None,
            last: None,
        }
    }

    /// The session starts the stack's clock at `tick` (a bridge started again, or connected
    /// again, continues it): the first state mapped is `tick`, and on a robot's clock every later
    /// one counts the robot's time from there, so a cycle the bridge misses still shows as a gap.
    pub fn continue_at(&mut self, tick: u64) {
        self.base = tick;
        self.tick = self.tick.max(tick);
    }

    /// Marks the motion as aborted by the robot (`why`), until [`StateMap::clear_abort`].
    pub fn abort(&mut self, why: &str) {
        self.aborted = Some(Text::new(why));
    }

    /// After the error recovery.
    pub fn clear_abort(&mut self) {
        self.aborted = None;
    }

    /// The [`BackendState`] of `rs`. Allocation-free except on entering a reflex (its text).
    pub fn map(&mut self, rs: &RobotState) -> BackendState {
        let ms = rs.time.as_millis();
        let t0 = *self.t0_ms.get_or_insert(ms);
        self.tick = match (self.last.is_some(), self.lockstep) {
            (false, _) => self.base,
            (true, true) => self.tick + 1,
            (true, false) => (self.base + ms.saturating_sub(t0)).max(self.tick + 1),
        };
        let held = matches!(rs.robot_mode, RobotMode::Reflex | RobotMode::UserStopped);
        let mode = if held || self.aborted.is_some() {
            BackendMode::Reflex
        } else if rs.robot_mode == RobotMode::Move {
            BackendMode::Move
        } else {
            BackendMode::Idle
        };
        let error = match (mode, self.last.and_then(|l| l.error)) {
            (BackendMode::Reflex, Some(t)) if self.aborted.is_none() => Some(t),
            (BackendMode::Reflex, _) => Some(match self.aborted {
                Some(t) => t,
                None if rs.robot_mode == RobotMode::UserStopped => {
                    Text::new("user stop: the external activation device is pressed")
                }
                None => Text::new(&format!("reflex: {}", rs.current_errors)),
            }),
            _ => None,
        };
        let q = JointVec::from(rs.q);
        let s = BackendState {
            tick: self.tick,
            q,
            dq: JointVec::from(rs.dq),
            tau_j: JointVec::from(rs.tau_J),
            tau_ext_hat: -JointVec::from(rs.tau_ext_hat_filtered),
            q_d: JointVec::from(rs.q_d),
            dq_d: JointVec::from(rs.dq_d),
            ddq_d: JointVec::from(rs.ddq_d),
            tau_d: JointVec::from(rs.tau_J_d),
            gravity: self.model.gravity(&q),
            mode,
            error,
        };
        self.last = Some(s);
        s
    }
}

/// The arm that speaks `v`.
pub fn arm_of(v: FciVersion) -> Arm {
    match v {
        FciVersion::V5 => Arm::Panda,
        FciVersion::V10 => Arm::Fr3,
    }
}

/// A franka-rs error outside a motion, as a [`BackendError`] (`what` failed).
fn franka_error(what: &str, e: FrankaError) -> BackendError {
    match e {
        FrankaError::IncompatibleVersion {
            server_version, ..
        } => BackendError::Connect(format!(
            "{what}: the robot speaks FCI protocol version {server_version}; this bridge (franka-rs 0.4) speaks 5 (Panda) and 10 (FR3)"
        )),
        FrankaError::Realtime(m) => BackendError::Realtime(format!(
            "{what}: {m} (set [bridge.robot] realtime_config = \"ignore\" to run without realtime priority)"
        )),
        other => BackendError::Connection(format!("{what}: {other}")),
    }
}

/// A franka-rs error inside a motion: the robot ended it ([`MotionEnd::Aborted`]: a reflex, a
/// refused command or start) or the link failed.
fn motion_error(e: FrankaError) -> MotionEnd {
    match e {
        FrankaError::Control(c) => MotionEnd::Aborted {
            communication: c
                .last_motion_errors
                .get("communication_constraints_violation"),
            why: c.message,
        },
        FrankaError::Command(m) => MotionEnd::Aborted {
            why: m,
            communication: false,
        },
        other => MotionEnd::Lost(franka_error("control loop", other)),
    }
}

/// A connected robot.
pub struct RobotBackend {
    robot: Robot,
    config: RobotConfig,
    arm: Arm,
    limits: Limits,
}

impl std::fmt::Debug for RobotBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotBackend")
            .field("robot_ip", &self.config.robot_ip)
            .field("arm", &self.arm)
            .finish_non_exhaustive()
    }
}

impl RobotBackend {
    /// Connects to the robot at `config.robot_ip` (port 1337) within `config.connect_timeout`,
    /// negotiating the protocol version (10, else 5), and sets its collision behaviour and
    /// joint impedance. A refused connection, a robot that does not answer, a protocol version
    /// that is neither: an error that says which.
    ///
    /// franka-rs bounds the TCP connect (1 s) but not the wait for the robot's answer to
    /// `Connect`, so the connection is made on a thread of its own that is left behind when the
    /// robot does not answer in time.
    pub fn connect(config: &RobotConfig) -> Result<RobotBackend, BackendError> {
        let ip = config.robot_ip.clone();
        let rt = match config.realtime_config {
            RealtimeSetting::Enforce => RealtimeConfig::Enforce,
            RealtimeSetting::Ignore => RealtimeConfig::Ignore,
        };
        let options = RobotOptions {
            realtime_config: rt,
            version: VersionPolicy::Auto,
            log_size: 0,
        };
        let at = format!("robot at {}:1337", config.robot_ip);
        let (tx, rx) = mpsc::channel();
        let spawned = std::thread::Builder::new()
            .name("franka-connect".into())
            .spawn(move || {
                // The receiver may be gone (timed out): nothing to do then.
                let _ = tx.send(Robot::with_options(&ip, options));
            });
        if let Err(e) = spawned {
            return Err(BackendError::Connect(format!(
                "cannot start the connection: {e}"
            )));
        }
        let timeout = Duration::from_secs_f64(config.connect_timeout);
        let robot = match rx.recv_timeout(timeout) {
            Ok(Ok(robot)) => robot,
            Ok(Err(FrankaError::Network(m))) => {
                return Err(BackendError::Connect(format!("{at}: {m}")))
            }
            Ok(Err(e)) => {
                return Err(match franka_error(&at, e) {
                    BackendError::Connection(m) => BackendError::Connect(m),
                    other => other,
                })
            }
            Err(_) => {
                return Err(BackendError::Connect(format!(
                    "{at} did not answer within {} s (robot.connect_timeout)",
                    config.connect_timeout
                )))
            }
        };
        let c = config;
        robot
            .set_collision_behavior(
                c.lower_torque_thresholds,
                c.upper_torque_thresholds,
                c.lower_torque_thresholds,
                c.upper_torque_thresholds,
                c.lower_force_thresholds,
                c.upper_force_thresholds,
                c.lower_force_thresholds,
                c.upper_force_thresholds,
            )
            .map_err(|e| franka_error("set_collision_behavior", e))?;
        robot
            .set_joint_impedance(c.joint_impedance)
            .map_err(|e| franka_error("set_joint_impedance", e))?;
        let arm = arm_of(robot.fci_version());
        Ok(RobotBackend {
            robot,
            config: config.clone(),
            arm,
            limits: Limits::for_arm(arm),
        })
    }

    /// The arm the robot is (its protocol version).
    pub fn arm(&self) -> Arm {
        self.arm
    }

    /// The arm's limits (the datasheet's, as the robot checks them).
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The next state outside a motion (blocks until the robot sends one, at most 1 s).
    pub fn read(&self, map: &mut StateMap) -> Result<BackendState, BackendError> {
        Ok(map.map(&self.read_raw()?))
    }

    fn read_raw(&self) -> Result<RobotState, BackendError> {
        self.robot
            .read_once()
            .map_err(|e| franka_error("reading the robot state", e))
    }

    /// The robot's `automatic_error_recovery` when it is in a reflex (a motion the robot
    /// aborted without one needs none), then the state after it.
    pub fn recover(&self, map: &mut StateMap) -> Result<BackendState, BackendError> {
        if self.read_raw()?.robot_mode == RobotMode::Reflex {
            self.robot.automatic_error_recovery().map_err(|e| match e {
                FrankaError::Network(m) => {
                    BackendError::Connection(format!("automatic_error_recovery: {m}"))
                }
                other => BackendError::Recovery(other.to_string()),
            })?;
        }
        map.clear_abort();
        self.read(map)
    }

    /// Starts a motion: the robot's torque control (`"torque"`) or a joint-velocity motion
    /// with its joint impedance controller (`"velocity"`).
    pub fn start_motion(&self) -> Result<Motion<'_>, MotionEnd> {
        let ctl = match self.config.interface {
            InterfaceSetting::Velocity => Active::Velocity(
                self.robot
                    .start_joint_velocity_control(MoveControllerMode::JointImpedance)
                    .map_err(motion_error)?,
            ),
            InterfaceSetting::Torque => {
                Active::Torque(self.robot.start_torque_control().map_err(motion_error)?)
            }
        };
        Ok(Motion {
            ctl,
            shaper: Shaper {
                robot: &self.robot,
                limits: &self.limits,
                limit_rate: self.config.libfranka_limit_rate,
                cutoff: self.config.cutoff_frequency,
                last: None,
            },
        })
    }
}

/// The robot's side of a motion.
enum Active<'a> {
    Velocity(ActiveMotionGenerator<'a, JointVelocities>),
    Torque(ActiveTorqueControl<'a>),
}

/// One motion, driven by the bridge: [`Motion::read`] the robot's state, [`Motion::write`] the
/// command for its next cycle, until [`Motion::finish`] or the robot aborts it. Dropped
/// unfinished, it asks the robot to stop the motion.
pub struct Motion<'a> {
    ctl: Active<'a>,
    shaper: Shaper<'a>,
}

/// libfranka's filter and rate limiter on a velocity motion's commands, when configured.
struct Shaper<'a> {
    robot: &'a Robot,
    limits: &'a Limits,
    /// franka-rs's port of libfranka's rate limiter, after the bridge's own.
    limit_rate: bool,
    /// The low-pass filter's cut-off (Hz); ≥ 1000: off.
    cutoff: f64,
    /// The command last sent (the filter's memory).
    last: Option<[f64; 7]>,
}

impl std::fmt::Debug for Motion<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Motion")
            .field("torque", &self.is_torque())
            .field("limit_rate", &self.shaper.limit_rate)
            .field("cutoff", &self.shaper.cutoff)
            .finish_non_exhaustive()
    }
}

impl Motion<'_> {
    /// The robot's next state (blocks until it comes, at most 1 s).
    pub fn read(&mut self) -> Result<RobotState, MotionEnd> {
        match &mut self.ctl {
            Active::Velocity(c) => c.read_once(),
            Active::Torque(c) => c.read_once(),
        }
        .map(|(rs, _)| rs)
        .map_err(motion_error)
    }

    /// Whether this is the robot's torque control.
    pub fn is_torque(&self) -> bool {
        matches!(self.ctl, Active::Torque(_))
    }
}

impl Shaper<'_> {
    /// The command `v` for the cycle after `rs`, through libfranka's filter and rate limiter
    /// when configured (as libfranka's own control loop applies them: from the robot's `dq_d`,
    /// `ddq_d`, within the arm's velocity limits at `rs.q`).
    fn shape(&mut self, v: &JointVec, rs: &RobotState) -> Result<[f64; 7], MotionEnd> {
        let mut out: [f64; 7] = (*v).into();
        if self.cutoff < 1000.0 {
            for (i, x) in out.iter_mut().enumerate() {
                let last = self.last.map_or(rs.dq_d[i], |l| l[i]);
                *x = franka::low_pass_filter(1e-3, *x, last, self.cutoff)
                    .map_err(|e| MotionEnd::Lost(franka_error("low-pass filter", e)))?;
            }
        }
        if self.limit_rate {
            let upper = self.robot.upper_joint_velocity_limits(&rs.q);
            let lower = self.robot.lower_joint_velocity_limits(&rs.q);
            out = franka::limit_rate_joint_velocities(
                &upper,
                &lower,
                &self.limits.ddq_max,
                &self.limits.jerk_max,
                &out,
                &rs.dq_d,
                &rs.ddq_d,
            )
            .map_err(|e| MotionEnd::Lost(franka_error("rate limiter", e)))?;
        }
        self.last = Some(out);
        Ok(out)
    }
}

impl Motion<'_> {
    /// Sends `out` for the cycle after `rs`: velocities (rad/s) to a velocity motion, torques
    /// without gravity (Nm) to the torque control.
    pub fn write(&mut self, out: &JointVec, rs: &RobotState) -> Result<(), MotionEnd> {
        match &mut self.ctl {
            Active::Velocity(c) => {
                let v = self.shaper.shape(out, rs)?;
                c.write_once(&JointVelocities::new(v), None)
            }
            Active::Torque(c) => c.write_once(&Torques::new((*out).into())),
        }
        .map_err(motion_error)
    }

    /// Ends the motion with `out` (velocities: zero, the arm at rest; torques: the hold).
    pub fn finish(mut self, out: &JointVec) -> Result<(), MotionEnd> {
        match &mut self.ctl {
            Active::Velocity(c) => {
                let mut v = JointVelocities::new((*out).into());
                v.motion_finished = true;
                c.write_once(&v, None)
            }
            Active::Torque(c) => {
                let mut t = Torques::new((*out).into());
                t.motion_finished = true;
                c.write_once(&t)
            }
        }
        .map_err(motion_error)
    }
}

/// What the robot's velocity interface runs, run by the bridge over the robot's torque
/// control: a motion generator that integrates each velocity command into q_d (a new velocity
/// segment starts from the measured q and q̇, with zero acceleration) and the joint impedance
/// law that tracks it ([`velocity_interface_torque`], the simulator's for the robot's own
/// velocity interface). A torque command passes through; `Idle` holds where it began. Every
/// torque sent stays within τ_max with gravity and within 99 % of the torque-rate limit of the
/// torque the robot last applied (its `tau_J_d`: a cycle it filled with the command before
/// counts), whichever command it came from, so a switch between trajectory and admittance mode
/// never makes the robot refuse one.
#[derive(Debug, Clone)]
pub struct TorqueInterface {
    model: ArmModel,
    gains: ControllerConfig,
    limits: Limits,
    segment: Segment,
    q_d: JointVec,
    dq_d: JointVec,
    ddq_d: JointVec,
    /// The torque last sent (without gravity), once one was.
    tau: Option<JointVec>,
}

/// What the torque interface's last command was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Segment {
    None,
    Velocity,
    Torque,
    Hold,
}

impl TorqueInterface {
    /// For the arm of `model`, with the law's `gains`.
    pub fn new(model: ArmModel, gains: ControllerConfig, limits: Limits) -> Self {
        TorqueInterface {
            model,
            gains,
            limits,
            segment: Segment::None,
            q_d: JointVec::zeros(),
            dq_d: JointVec::zeros(),
            ddq_d: JointVec::zeros(),
            tau: None,
        }
    }

    /// A new motion of the robot's torque control: the next velocity command starts a segment
    /// from the measured state.
    pub fn restart(&mut self) {
        self.segment = Segment::None;
        self.tau = None;
    }

    /// The torque (without gravity) for `command` at the measured `q`, `dq`, the robot having
    /// last applied `applied` (its `tau_J_d`): the command for the robot's next cycle.
    pub fn torque(
        &mut self,
        command: &BackendCommand,
        q: &JointVec,
        dq: &JointVec,
        applied: &JointVec,
    ) -> JointVec {
        let zero = JointVec::zeros();
        let raw = match command {
            BackendCommand::Velocity(dq_c) => {
                let continuing = self.segment == Segment::Velocity;
                let ddq = if continuing {
                    (dq_c - self.dq_d) / DT
                } else {
                    self.q_d = *q;
                    zero
                };
                self.segment = Segment::Velocity;
                self.q_d += dq_c * DT;
                self.dq_d = *dq_c;
                self.ddq_d = ddq;
                velocity_interface_torque(&self.gains, &self.model, q, dq, &self.q_d, dq_c, &ddq)
            }
            BackendCommand::Torque(t) => {
                self.segment = Segment::Torque;
                self.q_d = *q;
                self.dq_d = *dq;
                self.ddq_d = zero;
                *t
            }
            BackendCommand::Idle => {
                if self.segment != Segment::Hold {
                    self.segment = Segment::Hold;
                    self.q_d = *q;
                    self.dq_d = zero;
                    self.ddq_d = zero;
                }
                velocity_interface_torque(&self.gains, &self.model, q, dq, &self.q_d, &zero, &zero)
            }
        };
        let g = self.model.gravity(q);
        let l = &self.limits;
        let out = JointVec::from_fn(|i, _| {
            // The torque rate first, then τ_max with gravity (the robot's range reflex wins).
            let step = 0.99 * l.dtau_max[i] * DT;
            let x = raw[i].clamp(applied[i] - step, applied[i] + step);
            let (lo, hi) = (-l.tau_max[i] - g[i], l.tau_max[i] - g[i]);
            if x > hi {
                hi
            } else if x < lo {
                lo
            } else {
                x
            }
        });
        self.tau = Some(out);
        out
    }

    /// `s` as the torque interface makes it: the motion generator's `q_d`, `dq_d`, `ddq_d`
    /// (in a torque segment the measured q and q̇, as the robot reports them under torque
    /// control) and the torque sent as `tau_d`.
    pub fn overlay(&self, s: &mut BackendState) {
        if self.segment == Segment::None {
            return;
        }
        s.q_d = self.q_d;
        s.dq_d = self.dq_d;
        s.ddq_d = self.ddq_d;
        if let Some(t) = self.tau {
            s.tau_d = t;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(ms: u64, q: [f64; 7], tau_ext: [f64; 7]) -> RobotState {
        RobotState {
            time: franka::Duration::from_millis(ms),
            q,
            tau_ext_hat_filtered: tau_ext,
            ..RobotState::default()
        }
    }

    #[test]
    fn the_torque_interface_tracks_velocity_by_the_impedance_law_and_keeps_the_torque_rate() {
        let model = ArmModel::panda().expect("model");
        let limits = *model.limits();
        let gains = ControllerConfig::default();
        let mut ti = TorqueInterface::new(model.clone(), gains.clone(), limits);
        ti.restart();
        let q = JointVec::from([0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.3]);
        let dq = JointVec::from_element(0.01);
        let zero = JointVec::zeros();
        // A velocity segment starts at the measured q with zero acceleration:
        // τ = K·(q̇_c·Δ) + D·(q̇_c − q̇), by hand.
        let v1 = JointVec::from_element(0.02);
        let t1 = ti.torque(&BackendCommand::Velocity(v1), &q, &dq, &zero);
        for i in 0..7 {
            let hand = gains.stiffness[i] * (0.02 * 1e-3) + gains.damping[i] * (0.02 - 0.01);
            assert!(
                (t1[i] - hand).abs() < 1e-12,
                "joint {}: {} vs {hand}",
                i + 1,
                t1[i]
            );
        }
        let mut s = BackendState {
            tick: 1,
            q,
            dq,
            tau_j: zero,
            tau_ext_hat: zero,
            q_d: zero,
            dq_d: zero,
            ddq_d: zero,
            tau_d: zero,
            gravity: zero,
            mode: BackendMode::Move,
            error: None,
        };
        ti.overlay(&mut s);
        assert_eq!(s.q_d, q + v1 * 1e-3);
        assert_eq!(s.dq_d, v1);
        assert_eq!(s.ddq_d, zero);
        assert_eq!(s.tau_d, t1, "tau_d is the torque sent");
        // Continuing: the acceleration (q̇_c2 − q̇_c1)/Δ and its feed-forward s·M(q)·q̈.
        let v2 = JointVec::from_element(0.021);
        let t2 = ti.torque(&BackendCommand::Velocity(v2), &q, &dq, &t1);
        let ddq = (v2 - v1) / 1e-3;
        let ff = model.mass_matrix(&q) * ddq * gains.feedforward_scale;
        let q_d = q + v1 * 1e-3 + v2 * 1e-3;
        for i in 0..7 {
            let hand =
                gains.stiffness[i] * (q_d[i] - q[i]) + gains.damping[i] * (v2[i] - dq[i]) + ff[i];
            let step = 0.99 * limits.dtau_max[i] * 1e-3;
            let hand = hand.clamp(t1[i] - step, t1[i] + step);
            assert!(
                (t2[i] - hand).abs() < 1e-9,
                "joint {}: {} vs {hand}",
                i + 1,
                t2[i]
            );
        }
        // A torque command passes through, within the torque rate of what the robot applied
        // (0.99 Nm from it at 1000 Nm/s) and within τ_max with gravity.
        let far = JointVec::from_element(30.0);
        let t3 = ti.torque(&BackendCommand::Torque(far), &q, &dq, &t2);
        for i in 0..7 {
            let step = 0.99 * limits.dtau_max[i] * 1e-3;
            assert!((t3[i] - (t2[i] + step)).abs() < 1e-12, "joint {}", i + 1);
        }
        let near = t3 + JointVec::from_element(0.1);
        assert_eq!(ti.torque(&BackendCommand::Torque(near), &q, &dq, &t3), near);
        let g = model.gravity(&q);
        let huge = JointVec::from_fn(|i, _| limits.tau_max[i] * 2.0);
        let near_max = JointVec::from_fn(|i, _| limits.tau_max[i] - g[i] - 0.5);
        let at_max = ti.torque(&BackendCommand::Torque(huge), &q, &dq, &near_max);
        for i in 0..7 {
            assert!(
                (at_max[i] + g[i] - limits.tau_max[i]).abs() < 1e-9,
                "joint {}",
                i + 1
            );
        }
        // After a torque segment the next velocity command starts a new one from the measured
        // state (no acceleration from the last velocity command).
        let t4 = ti.torque(&BackendCommand::Velocity(v1), &q, &dq, &t1);
        assert_eq!(t4, t1);
        // Idle holds where it began: K·(q_hold − q) − D·q̇.
        let hold = ti.torque(&BackendCommand::Idle, &q, &dq, &zero);
        let q2 = q + JointVec::from_element(1e-4);
        let t5 = ti.torque(&BackendCommand::Idle, &q2, &zero, &hold);
        for i in 0..7 {
            assert!((hold[i] + gains.damping[i] * 0.01).abs() < 1e-12);
            assert!((t5[i] + gains.stiffness[i] * 1e-4).abs() < 1e-9);
        }
    }

    #[test]
    fn the_protocol_version_is_the_arm() {
        assert_eq!(arm_of(FciVersion::V5), Arm::Panda);
        assert_eq!(arm_of(FciVersion::V10), Arm::Fr3);
        for v in [FciVersion::V5, FciVersion::V10] {
            assert_eq!(
                Arm::from_fci_version(match v {
                    FciVersion::V5 => 5,
                    FciVersion::V10 => 10,
                }),
                Some(arm_of(v))
            );
        }
    }

    #[test]
    fn errors_map_to_the_link_or_to_the_motion() {
        let e = franka_error(
            "robot at x:1337",
            FrankaError::IncompatibleVersion {
                server_version: 4,
                library_version: 5,
            },
        );
        assert!(
            matches!(&e, BackendError::Connect(m) if m.contains("speaks FCI protocol version 4")),
            "{e}"
        );
        assert!(matches!(
            motion_error(FrankaError::Control(franka::ControlException::new(
                "motion aborted by reflex! [\"joint_velocity_violation\"]"
            ))),
            MotionEnd::Aborted { why, communication: false } if why.contains("joint_velocity_violation")
        ));
        assert!(matches!(
            motion_error(FrankaError::Network("libfranka: UDP receive: Timeout".into())),
            MotionEnd::Lost(BackendError::Connection(m)) if m.contains("Timeout")
        ));
    }

    #[test]
    fn the_map_flips_the_external_torque_computes_gravity_and_counts_ticks() {
        let model = ArmModel::panda().expect("model");
        let q = [0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.3];
        let g = model.gravity(&JointVec::from(q));
        let tau = [1.0, -2.0, 0.5, 0.0, 0.25, -0.125, 3.0];
        let mut rt = StateMap::new(model.clone(), false);
        let s = rt.map(&state(5000, q, tau));
        assert_eq!(s.tick, 0);
        assert_eq!(s.tau_ext_hat, -JointVec::from(tau));
        assert_eq!(
            s.gravity, g,
            "gravity from the project's model at the measured q"
        );
        // franka-rs's default robot_mode (Other) is not a motion.
        assert_eq!(s.mode, BackendMode::Idle);
        assert!(s.error.is_none());
        // Realtime: the robot's time; a state the bridge did not see is a gap.
        assert_eq!(rt.map(&state(5001, q, tau)).tick, 1);
        assert_eq!(rt.map(&state(5004, q, tau)).tick, 4);
        // Never backwards, even if the robot's clock were.
        assert_eq!(rt.map(&state(5002, q, tau)).tick, 5);
        // A session that continues the stack's clock at 2000 (the first state was mapped
        // before it knew): the robot's time counts from there.
        let mut cont = StateMap::new(model.clone(), false);
        assert_eq!(cont.map(&state(9000, q, tau)).tick, 0);
        cont.continue_at(2000);
        assert_eq!(cont.map(&state(9001, q, tau)).tick, 2001);
        assert_eq!(cont.map(&state(9005, q, tau)).tick, 2005, "a gap is a gap");
        // A robot in lockstep: one tick per state, whatever its clock says.
        let mut ls = StateMap::new(model, true);
        for (i, ms) in [7u64, 9, 30, 31].into_iter().enumerate() {
            assert_eq!(ls.map(&state(ms, q, tau)).tick, i as u64);
        }
        // A motion the robot aborted is a reflex with its text until the recovery.
        ls.abort("motion aborted by reflex! [\"joint_velocity_violation\"]");
        let s = ls.map(&state(32, q, tau));
        assert_eq!(s.mode, BackendMode::Reflex);
        assert!(s
            .error
            .expect("text")
            .as_str()
            .contains("joint_velocity_violation"));
        ls.clear_abort();
        assert_eq!(ls.map(&state(33, q, tau)).mode, BackendMode::Idle);
        // A reflex the robot reports names its errors.
        let mut rs = state(34, q, tau);
        rs.robot_mode = RobotMode::Reflex;
        let s = ls.map(&rs);
        assert_eq!(s.mode, BackendMode::Reflex);
        assert!(s.error.expect("text").as_str().starts_with("reflex: ["));
    }
}
