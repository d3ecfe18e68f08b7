//! The Panda backend: a Franka Emika Panda (or `unstuck-fci`) over the FCI, through
//! libfranka-rs 0.9 (protocol version 5, Panda system ≥ 4.2.1).
//!
//! The robot drives the loop: libfranka's `control_joint_velocities` calls the bridge's callback
//! with every `RobotState` and sends what it returns. This module connects (with a timeout:
//! libfranka-rs waits forever for a robot that does not answer), configures the robot, maps its
//! state onto [`BackendState`] and runs one motion at a time; [`crate::service`] runs the
//! bridge's [`crate::Policy`] inside the callback.
//!
//! Where each field of [`BackendState`] comes from:
//!
//! | field | from |
//! |---|---|
//! | `q`, `dq`, `q_d`, `dq_d`, `ddq_d` | `RobotState` fields of the same names |
//! | `tau_j`, `tau_d` | `tau_J`, `tau_J_d` |
//! | `tau_ext_hat` | **−**`tau_ext_hat_filtered` (the robot reports the torque the joints exert on the environment; the stack uses the torque the environment applies to the joints, as the simulator does) |
//! | `gravity` | the project's own model, g(q) of the vendored URDF (libfranka's model library is a binary only a real robot serves) |
//! | `mode`, `error` | `robot_mode` (Move; Reflex or UserStopped → Reflex; otherwise Idle) and `current_errors`; a motion libfranka aborted (`ControlException`) counts as a reflex until the recovery |
//! | `tick` | realtime: the robot's time (`message_id`, ms) since the bridge's first state, so a cycle the bridge missed shows as a gap; lockstep robot: one per state |

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{mpsc, Once};
use std::time::Duration;

use franka::{
    Finishable, JointVelocities, RealtimeConfig, Robot, RobotState, MAX_CUTOFF_FREQUENCY,
};
use unstuck_model::{ArmModel, JointVec, Limits};
use unstuck_msgs::Text;

use crate::backend::{BackendError, BackendMode, BackendState};
use crate::config::{PandaConfig, RealtimeSetting};

/// libfranka's `robot_mode` codes (its `RobotMode` enum, `repr(u8)`).
const MODE_MOVE: u8 = 2;
const MODE_REFLEX: u8 = 4;
const MODE_USER_STOPPED: u8 = 5;

/// What the callback wants the robot to do next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// Joint velocities for the next cycle (rad/s).
    Velocity(JointVec),
    /// End the motion (with these velocities: zero, the arm at rest).
    Finish(JointVec),
}

/// How a motion ended.
#[derive(Debug)]
pub enum MotionEnd {
    /// The callback finished it.
    Finished,
    /// The robot aborted it (a reflex, a `ControlException`): the text says why.
    Aborted(String),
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
    /// A motion libfranka aborted: reported as a reflex until the recovery.
    aborted: Option<Text>,
    last: Option<BackendState>,
}

impl StateMap {
    /// A map for a robot that runs its own clock (`lockstep = false`) or waits for every
    /// command (`lockstep = true`: one tick per state).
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

    /// The state last mapped.
    pub fn last(&self) -> Option<&BackendState> {
        self.last.as_ref()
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
        let ms = rs.time.as_millis() as u64;
        let t0 = *self.t0_ms.get_or_insert(ms);
        self.tick = match (self.last.is_some(), self.lockstep) {
            (false, _) => self.base,
            (true, true) => self.tick + 1,
            (true, false) => (self.base + ms.saturating_sub(t0)).max(self.tick + 1),
        };
        let code = rs.robot_mode as u8;
        let mode = if code == MODE_REFLEX || code == MODE_USER_STOPPED || self.aborted.is_some() {
            BackendMode::Reflex
        } else if code == MODE_MOVE {
            BackendMode::Move
        } else {
            BackendMode::Idle
        };
        let error = match (mode, self.last.and_then(|l| l.error)) {
            (BackendMode::Reflex, Some(t)) if self.aborted.is_none() => Some(t),
            (BackendMode::Reflex, _) => Some(match self.aborted {
                Some(t) => t,
                None if code == MODE_USER_STOPPED => {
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

/// A connected Panda.
pub struct PandaRobot {
    robot: Robot,
    config: PandaConfig,
    limits: Limits,
}

impl std::fmt::Debug for PandaRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PandaRobot")
            .field("robot_ip", &self.config.robot_ip)
            .finish_non_exhaustive()
    }
}

/// The text of a panic's payload.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string())
}

/// Whether a libfranka-rs panic is an interrupted wait: it unwraps the `io::Error` of its
/// `poll` calls, and `EINTR` (what Linux returns from a blocking `epoll_wait` after the process
/// was stopped and continued, with or without a handler) prints as `kind: Interrupted`.
fn interrupted(text: &str) -> bool {
    text.contains("kind: Interrupted")
}

thread_local! {
    /// Inside [`guarded`] on this thread: a panic is libfranka-rs's, and the caller turns it
    /// into an error.
    static GUARDED: Cell<bool> = const { Cell::new(false) };
}

/// A panic hook in front of the default one: a panic inside [`guarded`] is logged as one
/// warning with where libfranka-rs panicked (the caller reports what it means and what the
/// bridge does next), not as a panic with a backtrace; every other panic goes to the default
/// hook as before.
fn hook_libfranka_panics() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if GUARDED.with(Cell::get) {
                let at = info
                    .location()
                    .map(|l| format!("{}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                tracing::warn!(at, "libfranka-rs panicked: {}", panic_text(info.payload()));
            } else {
                default(info);
            }
        }));
    });
}

/// Runs a libfranka call, turning its panics (it has a few on unexpected replies, and it
/// unwraps an interrupted `poll`) into errors: [`BackendError::Interrupted`] for an interrupted
/// wait, [`BackendError::Connection`] otherwise. Nothing of the process is left behind by the
/// panic: it unwinds through libfranka-rs's own frames only (the bridge's callback returned
/// before libfranka waits), the panic count is this thread's and `catch_unwind` resets it, and
/// the caller drops the [`Robot`] whose state the panic cut short.
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, BackendError> {
    hook_libfranka_panics();
    let outer = GUARDED.with(|g| g.replace(true));
    let r = catch_unwind(AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(outer));
    r.map_err(|p| {
        let text = panic_text(&*p);
        if interrupted(&text) {
            // The panic's own text and place are in the log (the hook above).
            BackendError::Interrupted(format!(
                "EINTR in libfranka-rs's {what}, which panicked on it"
            ))
        } else {
            BackendError::Connection(format!("libfranka-rs failed in {what}: {text}"))
        }
    })
}

fn connect_error(what: &str, e: franka::exception::FrankaException) -> BackendError {
    match franka_error(what, e) {
        BackendError::Connection(m) => BackendError::Connect(m),
        other => other,
    }
}

fn franka_error(what: &str, e: franka::exception::FrankaException) -> BackendError {
    use franka::exception::FrankaException as F;
    match e {
        F::IncompatibleLibraryVersionError {
            server_version,
            library_version,
        } => BackendError::Connection(format!(
            "{what}: the robot speaks FCI protocol version {server_version}, this bridge (libfranka-rs 0.9) needs version {library_version} (Panda system >= 4.2.1)"
        )),
        other => BackendError::Connection(format!("{what}: {other}")),
    }
}

impl PandaRobot {
    /// Connects to the robot at `config.robot_ip` (port 1337) within `config.connect_timeout`,
    /// sets its collision behaviour and joint impedance. A refused connection, a robot that does
    /// not answer, a wrong protocol version: an error that says which.
    pub fn connect(config: &PandaConfig) -> Result<PandaRobot, BackendError> {
        let ip = config.robot_ip.clone();
        let rt = match config.realtime_config {
            RealtimeSetting::Enforce => RealtimeConfig::Enforce,
            RealtimeSetting::Ignore => RealtimeConfig::Ignore,
        };
        let (tx, rx) = mpsc::channel();
        let spawned = std::thread::Builder::new()
            .name("franka-connect".into())
            .spawn(move || {
                let r = guarded("connecting", || Robot::new(&ip, rt, 1));
                // The receiver may be gone (timed out): nothing to do then.
                let _ = tx.send(r);
            });
        if let Err(e) = spawned {
            return Err(BackendError::Connect(format!(
                "cannot start the connection: {e}"
            )));
        }
        let at = format!("robot at {}:1337", config.robot_ip);
        let timeout = Duration::from_secs_f64(config.connect_timeout);
        let mut robot = match rx.recv_timeout(timeout) {
            Ok(Ok(Ok(robot))) => robot,
            Ok(Ok(Err(e))) => return Err(connect_error(&at, e)),
            Ok(Err(BackendError::Interrupted(m))) => {
                return Err(BackendError::Interrupted(format!("{at}: {m}")))
            }
            Ok(Err(panic)) => {
                let panic = match panic {
                    BackendError::Connection(m) => m,
                    other => other.to_string(),
                };
                return Err(BackendError::Connect(format!(
                    "{at}: cannot connect ({panic}); is robot_ip an address of this network?"
                )));
            }
            Err(_) => {
                return Err(BackendError::Connect(format!(
                    "{at} did not answer within {} s (panda.connect_timeout)",
                    config.connect_timeout
                )))
            }
        };
        let c = config;
        guarded("set_collision_behavior", || {
            robot.set_collision_behavior(
                c.lower_torque_thresholds,
                c.upper_torque_thresholds,
                c.lower_torque_thresholds,
                c.upper_torque_thresholds,
                c.lower_force_thresholds,
                c.upper_force_thresholds,
                c.lower_force_thresholds,
                c.upper_force_thresholds,
            )
        })?
        .map_err(|e| franka_error("set_collision_behavior", e))?;
        guarded("set_joint_impedance", || {
            robot.set_joint_impedance(c.joint_impedance)
        })?
        .map_err(|e| franka_error("set_joint_impedance", e))?;
        Ok(PandaRobot {
            robot,
            config: config.clone(),
            limits: Limits::panda(),
        })
    }

    /// The Panda's limits (the datasheet's, as the robot checks them).
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The next state (blocks until the robot sends one, at most 1 s).
    pub fn read(&mut self, map: &mut StateMap) -> Result<BackendState, BackendError> {
        Ok(map.map(&self.read_raw()?))
    }

    /// libfranka's `read_once`, its panics and errors as [`BackendError`].
    fn read_raw(&mut self) -> Result<RobotState, BackendError> {
        guarded("read_once", || self.robot.read_once())?
            .map_err(|e| franka_error("reading the robot state", e))
    }

    /// libfranka's `automatic_error_recovery` when the robot is in a reflex (a motion
    /// libfranka aborted without one needs none), then the state after it.
    pub fn recover(&mut self, map: &mut StateMap) -> Result<BackendState, BackendError> {
        if self.read_raw()?.robot_mode as u8 == MODE_REFLEX {
            guarded("automatic_error_recovery", || {
                self.robot.automatic_error_recovery()
            })?
            .map_err(|e| BackendError::Recovery(format!("{e}")))?;
        }
        map.clear_abort();
        self.read(map)
    }

    /// One joint-velocity motion with the joint impedance controller: `callback` gets every
    /// state (and the map, to map it when it counts as a tick) and returns the next command,
    /// until it returns [`Reply::Finish`] or the robot aborts the motion.
    pub fn control(
        &mut self,
        map: &mut StateMap,
        mut callback: impl FnMut(&mut StateMap, &RobotState) -> Reply,
    ) -> MotionEnd {
        let cutoff = if self.config.cutoff_frequency >= 1000.0 {
            MAX_CUTOFF_FREQUENCY
        } else {
            self.config.cutoff_frequency
        };
        let limit_rate = self.config.libfranka_limit_rate;
        let robot = &mut self.robot;
        let r = guarded("control_joint_velocities", || {
            robot.control_joint_velocities(
                |rs: &RobotState, _dt: &Duration| match callback(map, rs) {
                    Reply::Velocity(v) => JointVelocities::new(v.into()),
                    Reply::Finish(v) => {
                        let mut out = JointVelocities::new(v.into());
                        out.set_motion_finished(true);
                        out
                    }
                },
                franka::ControllerMode::JointImpedance,
                limit_rate,
                cutoff,
            )
        });
        use franka::exception::FrankaException as F;
        match r {
            Ok(Ok(())) => MotionEnd::Finished,
            Ok(Err(F::ControlException { error, .. })) => MotionEnd::Aborted(error),
            // The robot refused to start the motion (e.g. it is in a reflex).
            Ok(Err(F::CommandException { message })) => MotionEnd::Aborted(message),
            Ok(Err(F::RealTimeException { message })) => MotionEnd::Lost(BackendError::Realtime(
                format!("{message} (set [bridge.panda] realtime_config = \"ignore\" to run without realtime priority)"),
            )),
            Ok(Err(e)) => MotionEnd::Lost(franka_error("control loop", e)),
            Err(e) => MotionEnd::Lost(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(ms: u64, q: [f64; 7], tau_ext: [f64; 7]) -> RobotState {
        RobotState {
            time: Duration::from_millis(ms),
            q,
            tau_ext_hat_filtered: tau_ext,
            ..RobotState::default()
        }
    }

    #[test]
    fn an_interrupted_wait_that_libfranka_unwraps_is_an_interruption_and_other_panics_are_not() {
        // What libfranka-rs's `poll(..).unwrap()` does with EINTR after SIGSTOP, SIGCONT.
        let poll = |errno| {
            move || {
                let r: std::io::Result<()> =
                    std::hint::black_box(Err(std::io::Error::from_raw_os_error(errno)));
                r.unwrap()
            }
        };
        let eintr = poll(4);
        match guarded("control_joint_velocities", eintr) {
            Err(BackendError::Interrupted(m)) => {
                assert!(m.contains("control_joint_velocities"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        let refused = poll(111);
        assert!(matches!(
            guarded("read_once", refused),
            Err(BackendError::Connection(_))
        ));
        // The thread is left as it was: a panic outside `guarded` is not taken for libfranka's.
        assert!(!GUARDED.with(Cell::get));
        assert_eq!(guarded("nothing", || 7).expect("no panic"), 7);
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
        // libfranka's default robot_mode (Other) is not a motion.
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
        // A motion libfranka aborted is a reflex with its text until the recovery.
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
    }
}
