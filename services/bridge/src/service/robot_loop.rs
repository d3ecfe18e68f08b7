//! The robot backend's loop (`crate::robot`): the bridge reads each state the robot sends
//! (franka-rs's `read_once`, which waits for it), runs its [`Policy`] on it, publishes it, waits
//! for the answer and writes the command for the robot's next cycle (`write_once`). Between
//! motions (at the start, in a reflex) it reads states outside a motion and recovers.
//!
//! One cycle, state k in: `advance` (state k), publish it, wait for command k (realtime: at
//! most `[bridge.robot] command_wait_us` after the state arrived; lockstep robot: until it
//! comes, as in lockstep), `decide`, write it. The first state of a motion is not a tick of its
//! own: it carries the command decided for the state published before the motion started.

use super::*;
use crate::backend::{BackendCommand, BackendError, BackendMode, BackendState};
use crate::bridge::Advance;
use crate::config::InterfaceSetting;
use crate::robot::{MotionEnd, RobotBackend, StateMap, TorqueInterface};
use crate::safe_stop::{SafeStop, MOTION_START_SCALE};
use unstuck_model::{JointVec, Limits};

/// Longer than this between two cycles (the process was stopped, or starved), and the
/// robot's own communication reflex is this bridge's absence: the robot stops after 20 cycles
/// without a command.
const AWAY: Duration = Duration::from_millis(20);
/// The robot's communication reflex that comes this soon after such an absence ended is the
/// absence's: the robot counts 20 missing cycles, and its abort reaches the bridge a few cycles
/// after the bridge is back (when the stop caught it in its wait for a state, that state is
/// already the abort).
const AWAY_RECENT: Duration = Duration::from_millis(100);

/// What a cycle sends the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Reply {
    /// The command for the next cycle.
    Send(BackendCommand),
    /// End the motion, the arm at rest.
    Finish,
}

/// Why the run ends.
#[derive(Debug)]
enum End {
    Finished,
    Shutdown,
    LockstepTimeout,
    Failed(anyhow::Error),
    /// The robot stopped itself while this bridge was away (stopped and continued): connect
    /// again, in a new session.
    Away(String),
}

/// Everything one cycle needs, inside a motion and between motions.
struct Cycle<'a> {
    ipc: &'a Ipc,
    stack: &'a StackSection,
    /// Realtime: how long to wait for a command after a state arrived.
    command_wait: Duration,
    io: Io,
    p: Policy,
    end: Option<End>,
    /// The end was decided: the cycles stop the arm to rest, then finish the motion (a run
    /// never ends with the arm moving).
    winding_down: bool,
    /// The command the robot applies until its next state.
    applied: BackendCommand,
    /// Decided but not yet sent (the first cycle of a motion sends it).
    decided: Option<BackendCommand>,
    /// Cycles prepared (signals are looked at every [`SIGNAL_CHECK_TICKS`]; the ticks
    /// themselves may skip on a robot's clock).
    cycles: u64,
    /// When the last cycle ran (a stop of the process shows as a long gap).
    last_cycle: Instant,
    /// The last gap between two cycles longer than [`AWAY`]: when it ended, and how long.
    away: Option<(Instant, Duration)>,
    /// The torque interface (`[bridge.robot] interface = "torque"`).
    ti: Option<TorqueInterface>,
}

/// The first command of a motion within [`MOTION_START_SCALE`]·q̈_max·Δ of `dq`, the velocity
/// the robot measured as the motion started: its motion generator starts from the measured
/// velocity (zero acceleration) and refuses a first command more than q̈_max·Δ from it, and the
/// command was decided for the state before (after a recovery the arm may still settle: a
/// command at the edge of that window for the state before was refused once in ten 50 ms
/// stalls, joint 1 at −15.8 rad/s² against 15).
fn motion_start(dq: &JointVec, v: &JointVec, limits: &Limits) -> JointVec {
    let mut out = *v;
    for i in 0..out.len() {
        let step = MOTION_START_SCALE * limits.ddq_max[i] * 1e-3;
        out[i] = v[i].clamp(dq[i] - step, dq[i] + step);
    }
    out
}

/// A command in the velocity interface.
fn velocity(c: &BackendCommand) -> JointVec {
    match c {
        BackendCommand::Velocity(v) => *v,
        // Torque commands are refused there; holding is zero velocity.
        BackendCommand::Torque(_) | BackendCommand::Idle => JointVec::zeros(),
    }
}

impl Cycle<'_> {
    fn fail(&mut self, e: anyhow::Error) {
        if self.end.is_none() {
            self.end = Some(End::Failed(e));
        }
    }

    /// The state the robot measured after `applied`: state k+1, its events, the report.
    /// `Advance::Recover` when the automatic recovery is due.
    fn observe(&mut self, s: &BackendState) -> Advance {
        let applied = self.applied;
        let r = self.p.advance(&applied, s);
        if r == Advance::Done {
            self.publish();
        }
        r
    }

    fn publish(&mut self) {
        if self.p.clock() == ClockMode::Realtime {
            self.io.published_at = Some(Instant::now());
        }
        if let Err(e) = self.io.after_step(&mut self.p) {
            self.fail(e);
        }
    }

    /// Waits for command k (lockstep: without a deadline; realtime: `command_wait` after the
    /// state arrived) and decides the command, unless the run ends.
    fn prepare(&mut self, entered: Instant) -> BackendCommand {
        self.cycles += 1;
        if self.end.is_none() {
            if self.p.finished() {
                self.end = Some(End::Finished);
            } else if self.cycles.is_multiple_of(SIGNAL_CHECK_TICKS)
                && self.ipc.shutdown_requested()
            {
                self.end = Some(End::Shutdown);
            }
        }
        if self.end.is_none() {
            let waited = match self.p.clock() {
                ClockMode::Lockstep => {
                    lockstep_wait(self.ipc, self.stack, &mut self.io, &mut self.p)
                }
                ClockMode::Realtime => {
                    let until = entered + self.command_wait;
                    realtime_wait(&mut self.io, &mut self.p, until).map(|()| Wait::Go)
                }
            };
            match waited {
                Ok(Wait::Go) => {}
                Ok(Wait::Timeout) => self.end = Some(End::LockstepTimeout),
                Ok(Wait::Shutdown) => self.end = Some(End::Shutdown),
                Err(e) => self.fail(e),
            }
            if self.p.clock() == ClockMode::Realtime && !self.p.first_command_seen() {
                self.io.log_waiting::<CommandMsg>(&self.p);
            }
        }
        self.p.decide()
    }

    /// One cycle of a motion: the robot's state `rs` in, what to send out.
    fn cycle(&mut self, map: &mut StateMap, rs: &franka::RobotState) -> Reply {
        let entered = Instant::now();
        let gap = entered - self.last_cycle;
        if gap >= AWAY {
            self.away = Some((entered, gap));
        }
        self.last_cycle = entered;
        if let Some(c) = self.decided.take() {
            // The first state of a motion: the command decided for the last published state
            // goes out now. The state is not a tick of its own: a robot in lockstep sends the
            // one it held while the motion started.
            // (The velocity interface's motion generator refuses a first command far from the
            // measured velocity; the torque interface starts its segment there.)
            let c = match c {
                BackendCommand::Velocity(v) if self.ti.is_none() => BackendCommand::Velocity(
                    motion_start(&JointVec::from(rs.dq), &v, &self.p.limits()),
                ),
                other => other,
            };
            self.applied = c;
            return Reply::Send(c);
        }
        let mut s = map.map(rs);
        if let Some(ti) = &self.ti {
            ti.overlay(&mut s);
        }
        if !self.winding_down {
            // In a motion the robot is in Move: a recovery is never due here.
            let _ = self.observe(&s);
            let c = self.prepare(entered);
            if self.end.is_none() {
                self.applied = c;
                return Reply::Send(c);
            }
            self.winding_down = true;
        }
        // The run ends: to rest first, from what the robot applied, every cycle anew (closed
        // loop, as the safe stop), then `motion_finished`.
        if s.at_rest() {
            return Reply::Finish;
        }
        let limits = self.p.limits();
        Reply::Send(BackendCommand::Velocity(
            SafeStop::gap_tolerant(&s.dq_d, &s.ddq_d, &limits).next_command(),
        ))
    }
}

/// One motion, from its start to its end: read, cycle, write. `Ok(())`: finished by the
/// bridge.
fn motion(robot: &RobotBackend, map: &mut StateMap, cy: &mut Cycle<'_>) -> Result<(), MotionEnd> {
    let mut m = robot.start_motion()?;
    // Between motions the bridge reads states without cycles: no absence.
    cy.last_cycle = Instant::now();
    if let Some(ti) = &mut cy.ti {
        ti.restart();
    }
    loop {
        let rs = m.read()?;
        let reply = cy.cycle(map, &rs);
        let (q, dq, applied) = (
            JointVec::from(rs.q),
            JointVec::from(rs.dq),
            JointVec::from(rs.tau_J_d),
        );
        let out = |cy: &mut Cycle<'_>, c: &BackendCommand| match &mut cy.ti {
            Some(ti) if m.is_torque() => ti.torque(c, &q, &dq, &applied),
            _ => velocity(c),
        };
        match reply {
            Reply::Send(c) => {
                let o = out(cy, &c);
                m.write(&o, &rs)?
            }
            Reply::Finish => {
                let o = out(cy, &BackendCommand::Idle);
                return m.finish(&o);
            }
        }
    }
}

/// The arm in words: "a Panda", "an FR3".
fn arm_words(arm: unstuck_model::Arm) -> &'static str {
    match arm {
        unstuck_model::Arm::Panda => "a Panda",
        unstuck_model::Arm::Fr3 => "an FR3",
    }
}

/// How one connection to the robot ended.
enum Session {
    /// The run is over.
    Ended(Outcome),
    /// The robot stopped itself while the bridge was away: what the next session carries on
    /// from.
    Away(Box<Carried>),
}

/// What a session the robot ended while the bridge was away leaves to the next one.
struct Carried {
    /// The process's iceoryx2 ports.
    io: Io,
    /// The session's policy (its statistics go on).
    p: Policy,
}

pub(super) fn run(ipc: &Ipc, stack: &StackSection, config: &BridgeConfig) -> Result<Outcome> {
    let rc = &config.robot;
    let clock = match stack.clock {
        ClockSetting::Lockstep if !rc.lockstep_robot => bail!(
            "the robot backend is realtime only (a real robot does not wait for commands): set [stack] clock = \"realtime\", or [bridge.robot] lockstep_robot = true for a robot that waits (unstuck-fci --clock lockstep)"
        ),
        ClockSetting::Lockstep => ClockMode::Lockstep,
        ClockSetting::Realtime => ClockMode::Realtime,
    };
    let mut io = Io::new(ipc)?;
    let mut before = None;
    loop {
        match session(ipc, stack, config, clock, io, before)? {
            Session::Ended(outcome) => return Ok(outcome),
            Session::Away(c) => {
                // Stopped and continued (SIGSTOP, SIGCONT), or starved: the robot stopped the
                // motion on the commands missing meanwhile. What this bridge does when started
                // again, in this process: a new connection, the reflex the missing commands
                // left recovered, a new session; the run's statistics go on.
                let Carried { io: i, p } = *c;
                io = i;
                before = Some(p);
            }
        }
    }
}

/// One connection to the robot: connect, read its state, start a session (after `before`'s,
/// the session of the connection before, if any), and run motions until the run ends or the
/// robot stops itself while the bridge is away.
fn session(
    ipc: &Ipc,
    stack: &StackSection,
    config: &BridgeConfig,
    clock: ClockMode,
    mut io: Io,
    before: Option<Policy>,
) -> Result<Session> {
    let rc = &config.robot;
    let robot = RobotBackend::connect(rc)?;
    let arm = robot.arm();
    if arm != stack.arm {
        // The rest of the stack plans, shapes and gates for `[stack] arm`: the model the bridge
        // computes gravity and guards with must be the robot's, and so must theirs.
        bail!(
            "the robot at {} is {} (FCI protocol {}), but [stack] arm = \"{}\": set [stack] arm = \"{arm}\"",
            rc.robot_ip,
            arm_words(arm),
            arm.fci_version(),
            stack.arm
        );
    }
    let model = ArmModel::new(arm).context("robot model")?;
    let mut map = StateMap::new(model.clone(), clock == ClockMode::Lockstep);
    let s0 = robot.read(&mut map)?;
    let mut p = Policy::new(*robot.limits(), &s0, config, clock).on_robot_clock();
    let ti = match rc.interface {
        InterfaceSetting::Torque => Some(TorqueInterface::new(
            model,
            rc.impedance.clone(),
            *robot.limits(),
        )),
        InterfaceSetting::Velocity => {
            p = p.without_torque_interface();
            None
        }
    };
    if rc.gap_tolerant {
        p = p.gap_tolerant_commands();
    }
    let after = before.as_ref().map(Policy::tick);
    if let Some(b) = before {
        p = p.continuing(b);
    }
    io.start_session(&mut p, after)?;
    map.continue_at(p.tick());
    let robot_name = format!(
        "robot backend ({arm} at {}, franka-rs 0.4, FCI protocol {}, {} interface)",
        rc.robot_ip,
        arm.fci_version(),
        match rc.interface {
            InterfaceSetting::Torque => "torque",
            InterfaceSetting::Velocity => "velocity",
        }
    );
    io.start(ipc, config, &mut p, &robot_name)?;
    let mut cy = Cycle {
        ipc,
        stack,
        command_wait: Duration::from_micros(u64::from(rc.command_wait_us)),
        io,
        p,
        end: None,
        winding_down: false,
        applied: BackendCommand::Idle,
        decided: None,
        cycles: 0,
        last_cycle: Instant::now(),
        away: None,
        ti,
    };
    if clock == ClockMode::Realtime {
        cy.io.published_at = Some(Instant::now());
    }
    let mut entered = Instant::now();
    loop {
        // Between motions (at the start; after a reflex, once recovered): the command for the
        // last published state, sent by the next motion's first cycle.
        let c = cy.prepare(entered);
        if cy.end.is_some() {
            break;
        }
        if cy.p.robot().mode == BackendMode::Reflex {
            // In a reflex (found so at the start, or left in it by a refused recovery): no
            // motion can start; the robot holds.
            cy.applied = c;
        } else {
            cy.decided = Some(c);
            cy.applied = BackendCommand::Idle;
            match motion(&robot, &mut map, &mut cy) {
                Ok(()) => break,
                Err(MotionEnd::Lost(e)) => {
                    cy.fail(e.into());
                    break;
                }
                Err(MotionEnd::Aborted { why, communication }) => {
                    if cy.end.is_some() {
                        // Aborted while stopping at the end of the run: nothing to resume.
                        warn!(detail = %why, "the robot aborted the final stop");
                        break;
                    }
                    // This bridge's absence: now (the stop caught it in its wait for the
                    // state that is the abort), or one that ended just before.
                    let now = cy.last_cycle.elapsed();
                    let away = match cy.away {
                        _ if now >= AWAY => Some(now),
                        Some((at, gap)) if at.elapsed() < AWAY_RECENT => Some(gap),
                        _ => None,
                    };
                    if let (Some(away), true) = (away, communication) {
                        // The process was stopped (or starved) and the robot stopped itself on
                        // the commands missing meanwhile: taken up as a restarted bridge would.
                        cy.end = Some(End::Away(format!(
                            "the robot stopped itself while this bridge was away for {} ms",
                            away.as_millis()
                        )));
                        break;
                    }
                    map.abort(&why);
                }
            }
        }
        // The robot holds in a reflex: states go on until the recovery (or the end).
        loop {
            let s = match robot.read(&mut map) {
                Ok(s) => s,
                Err(e) => {
                    cy.fail(e.into());
                    break;
                }
            };
            entered = Instant::now();
            match cy.observe(&s) {
                Advance::Done => {}
                Advance::Recover => match robot.recover(&mut map) {
                    Ok(r) if r.mode == BackendMode::Reflex => {
                        // E.g. the user stop is still pressed: no recovery yet.
                        let why = r.error.unwrap_or_default();
                        cy.p.recovery_failed(&r, &format!("the robot is still held: {why}"));
                        cy.publish();
                    }
                    Ok(r) => {
                        cy.p.recovered(&r);
                        cy.publish();
                        entered = Instant::now();
                        break;
                    }
                    Err(e @ BackendError::Connection(_)) => {
                        cy.fail(e.into());
                        break;
                    }
                    Err(e) => {
                        cy.p.recovery_failed(&s, &e.to_string());
                        cy.publish();
                    }
                },
            }
            if s.mode != BackendMode::Reflex {
                // Recovered from outside (Desk) or never in a reflex.
                break;
            }
            let c = cy.prepare(entered);
            cy.applied = c;
            if cy.end.is_some() {
                break;
            }
        }
        if cy.end.is_some() {
            break;
        }
    }
    let Cycle {
        mut io, mut p, end, ..
    } = cy;
    let outcome = match end {
        Some(End::Finished) | None => finished(&mut io, &mut p)?,
        Some(End::Shutdown) => shutdown(&mut io, &mut p)?,
        Some(End::LockstepTimeout) => Outcome::LockstepTimeout,
        Some(End::Failed(e)) => {
            io.finish(&mut p, None)?;
            return Err(e);
        }
        Some(End::Away(why)) => {
            warn!(
                tick = p.tick(),
                session = p.session(),
                "{why}: connecting again, in a new session"
            );
            let e = p.event(
                BridgeEventKind::Resumed,
                &format!("the link to the robot was interrupted ({why}): connecting again, in a new session"),
            );
            drop(robot);
            io.events.send(&e)?;
            return Ok(Session::Away(Box::new(Carried { io, p })));
        }
    };
    std::thread::sleep(LINGER);
    Ok(Session::Ended(outcome))
}
