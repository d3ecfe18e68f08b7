//! The bridge's logic without transport: command validation, what to apply each tick (the
//! command, the last one, or the safe stop), the state message, events and the run report.
//! [`crate::service`] moves messages between this and shared memory and owns the waiting.

use unstuck_model::{ArmModel, JointVec, LimitKind, Limits, NJ};
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, ClockMode, CommandKind, CommandMsg, MsgError, PlannerStatus,
    RobotModeCode, RunReport, StateMsg, Text, NO_TICK, TICK,
};

use crate::backend::{Backend, BackendCommand, BackendError, BackendMode, BackendState};
use crate::config::BridgeConfig;
use crate::report::{Applied, RunStats};
use crate::safe_stop::{position_guard, rate_limit, start_limit, SafeStop};

/// Share of jerk_max · 1 ms the accelerations of [`Policy::gap_tolerant_commands`] stay within
/// (rounding margin of the robot's check).
const GAP_TOLERANT_SCALE: f64 = 0.99;

/// Events waiting to be published (more than a tick ever produces).
const EVENT_QUEUE: usize = 8;

/// The bridge: the per-tick [`Policy`] and a backend that steps on demand. It dereferences to
/// its policy.
#[derive(Debug)]
pub struct Bridge<B: Backend> {
    policy: Policy,
    backend: B,
}

/// What [`Policy::advance`] needs done before the state is final.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Advance {
    /// Nothing: the state is published as it is.
    Done,
    /// The automatic error recovery is due: call the robot's recovery, then
    /// [`Policy::recovered`] with the state after it.
    Recover,
}

/// What lockstep waits for before the step from the current state ([`Policy::lockstep_wait`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepWait {
    /// Command k (and, once a planner announced itself, its acknowledgement of k) are in: step.
    Go,
    /// Start-up: the planner the launcher started has not announced itself (waited for without
    /// limit, with `wait_for_planner`).
    Planner,
    /// Start-up: the very first command (waited for without limit).
    FirstCommand,
    /// The answers to state k: the command, or with it in the planner's acknowledgement; at
    /// most `[stack] lockstep_timeout`.
    Answers,
}

/// The stack tick a new session starts at ([`Policy::start_session`]), and the newest tick a
/// planner saw. `seen`: the planner statuses read as the bridge starts; one with a tick means a
/// bridge ran before this one, and the clock continues after that tick (the time without a
/// bridge does not count, as while a bridge is stopped), so goals keep their T_F. `after`: the
/// newest tick this process published in a session before (a link made again): the clock
/// never goes back behind it. Otherwise 0.
pub fn session_tick(seen: &[PlannerStatus], after: Option<u64>) -> (u64, Option<u64>) {
    let planner = seen
        .iter()
        .filter(|st| st.tick != NO_TICK && st.planner_state().is_ok())
        .map(|st| st.tick)
        .max();
    (planner.max(after).map_or(0, |t| t + 1), planner)
}

/// Commands in a row that must pass the rate limiter unchanged to end a hand-over: one makes
/// the robot's velocity the command's, the second its acceleration too, so that from then on
/// the robot sees the commands' own jerk.
const HANDOVER_CLEAN: u32 = 2;

/// Everything the bridge decides per tick, without the robot: which command to apply (the
/// fresh one, the last one, the safe stop, the rate-limited hand-over), the state message, the
/// events and the run report. A backend that steps on demand (the simulator) is driven through
/// [`Bridge`]; a robot whose 1 kHz callback drives the loop (the Panda) calls [`Policy::decide`]
/// and [`Policy::advance`] from inside that callback: both are allocation-free (except when an
/// event's text is formatted), never block and take no lock.
#[derive(Debug)]
pub struct Policy {
    /// The robot's last measured state.
    robot: BackendState,
    clock: ClockMode,
    limits: Limits,
    safe_stop_after: u32,
    resume_after: u32,
    limit_rate: bool,
    max_ticks: u64,
    auto_recover: bool,
    recover_delay_ticks: u64,
    state: StateMsg,
    /// The command accepted for the current tick.
    pending: Option<CommandMsg>,
    /// Last accepted command tick (duplicates and stale ticks are refused).
    last_accepted: Option<u64>,
    /// The last valid command: its values stand in for a missing one (realtime).
    last: Option<CommandMsg>,
    last_applied: Applied,
    first_seen: bool,
    missed_in_a_row: u32,
    missed_total: u64,
    /// Valid commands in a row during a safe stop (it ends at `resume_after`).
    good_in_a_row: u32,
    safe_stop: Option<SafeStop>,
    /// After a safe stop: velocity commands that must still pass the rate limiter unchanged
    /// before they are applied as they are (with `limit_rate = false`).
    handover: u32,
    reflex_at: Option<u64>,
    planner_announced: bool,
    wait_for_planner: bool,
    planner_ack: Option<u64>,
    /// The robot has a torque interface (the simulator); without one (the Panda backend
    /// drives a joint-velocity motion) torque commands are refused.
    torque_interface: bool,
    /// The robot runs its own clock: the safe stop is closed-loop and gap-tolerant.
    robot_clock: bool,
    /// The limits the rate limiter keeps velocity commands within (the robot's, or with
    /// [`Policy::gap_tolerant_commands`] an acceleration no larger than a repeated cycle
    /// tolerates).
    command_limits: Limits,
    /// The command tick [`Policy::decide`] chose (`NO_TICK`: none), for the state it produces.
    applied_tick: u64,
    stats: RunStats,
    /// The robot's model, for what a torque command does to every joint ([`torque_guard`]).
    panda: Option<ArmModel>,
    counts: [u64; 7],
    events: [Option<BridgeEvent>; EVENT_QUEUE],
    /// This bridge's session ([`StateMsg::session`]); 0 until [`Policy::start_session`].
    session: u64,
    /// The robot was found in a reflex left by the bridge before (its commands stopped): it is
    /// recovered once, whatever `auto_recover` says.
    recover_left_over: bool,
}

/// A torque command may leave a joint, one tick later, moving the way it moves faster than
/// this share of q̇_max only to slow it down.
const TORQUE_SPEED_SHARE: f64 = 0.8;

/// Refuses a torque command (without gravity) that, by the velocity it gives every joint one
/// tick later (q̇ + M(q)⁻¹ (τ + τ̂_ext) Δ: the robot compensates gravity, the external torque it
/// senses acts too, and a torque on one joint moves the others), would drive a joint faster
/// than [`TORQUE_SPEED_SHARE`] of q̇_max or than [`Limits::torque_speed_bound`] allows towards
/// the limit ahead — unless the command accelerates that joint that way no harder than the
/// torque the robot applies now (`tau_d`) does, M(q)⁻¹(τ − τ_d) judged for the joint: a brake
/// that builds up at the torque rate limit starts from the push (or the velocity controller's
/// torque) it takes over, and refusing it would leave that push. The supervisor's gate brakes
/// far earlier (its admittance speed and acceleration envelope); this is for torque commands
/// from elsewhere (a second publisher racing it). Without a model (`panda`) each joint is
/// judged by its own torque.
fn torque_guard(
    robot: &BackendState,
    tau: &JointVec,
    limits: &Limits,
    panda: Option<&ArmModel>,
) -> Result<(), MsgError> {
    let m_inv = panda.and_then(|p| p.mass_matrix(&robot.q).try_inverse());
    let (accel, change) = match m_inv {
        Some(m_inv) => (
            m_inv * (tau + robot.tau_ext_hat),
            m_inv * (tau - robot.tau_d),
        ),
        None => (JointVec::zeros(), tau - robot.tau_d),
    };
    for i in 0..NJ {
        let v = robot.dq[i];
        let next = v + accel[i] * TICK;
        // Slowing down (or at rest and staying so) is always allowed.
        if next == 0.0 || (next * v > 0.0 && next.abs() < v.abs()) {
            continue;
        }
        let (room, speed, harder) = if next > 0.0 {
            (limits.q_max[i] - robot.q[i], next, change[i] > 0.0)
        } else {
            (robot.q[i] - limits.q_min[i], -next, change[i] < 0.0)
        };
        let max = (TORQUE_SPEED_SHARE * limits.dq_max[i]).min(limits.torque_speed_bound(i, room));
        if speed > max && harder {
            return Err(MsgError::Invalid {
                msg: "command",
                field: "values (torque)",
                detail: format!(
                    "joint {} would move at {next:.3} rad/s (now {v:.3}) towards its limit \
                     {room:.3} rad away, faster than the {max:.3} rad/s that leaves room to stop \
                     and harder than the torque applied now",
                    i + 1
                ),
            });
        }
    }
    Ok(())
}

impl<B: Backend> Bridge<B> {
    /// A bridge at tick 0 on `backend`, in `clock` mode.
    pub fn new(backend: B, config: &BridgeConfig, clock: ClockMode) -> Self {
        let policy = Policy::new(*backend.limits(), backend.state(), config, clock);
        Bridge { policy, backend }
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Steps the robot from state k to k+1 ([`Policy::decide`], the backend's step,
    /// [`Policy::advance`], and the recovery when it is due).
    pub fn step(&mut self) -> Result<(), BackendError> {
        let cmd = self.policy.decide();
        let ns = *self.backend.step(&cmd)?;
        if self.policy.advance(&cmd, &ns) == Advance::Recover {
            self.backend.recover()?;
            let s = *self.backend.state();
            self.policy.recovered(&s);
        }
        Ok(())
    }
}

impl<B: Backend> std::ops::Deref for Bridge<B> {
    type Target = Policy;
    fn deref(&self) -> &Policy {
        &self.policy
    }
}

impl<B: Backend> std::ops::DerefMut for Bridge<B> {
    fn deref_mut(&mut self) -> &mut Policy {
        &mut self.policy
    }
}

impl Policy {
    /// The policy at tick 0: `s0` is the robot's state at start, `limits` its limits.
    pub fn new(limits: Limits, s0: &BackendState, config: &BridgeConfig, clock: ClockMode) -> Self {
        let mut b = Policy {
            robot: *s0,
            clock,
            limits,
            safe_stop_after: config.safe_stop_after,
            resume_after: config.resume_after,
            limit_rate: config.limit_rate,
            max_ticks: config.max_ticks,
            auto_recover: config.auto_recover,
            recover_delay_ticks: config.recover_delay_ticks(),
            state: StateMsg::zeroed(0),
            pending: None,
            last_accepted: None,
            last: None,
            last_applied: Applied::Idle,
            first_seen: false,
            missed_in_a_row: 0,
            missed_total: 0,
            good_in_a_row: 0,
            safe_stop: None,
            handover: 0,
            reflex_at: None,
            planner_announced: false,
            wait_for_planner: config.wait_for_planner,
            planner_ack: None,
            applied_tick: NO_TICK,
            torque_interface: true,
            robot_clock: false,
            command_limits: limits,
            stats: RunStats::new(limits, config.exposure_window),
            panda: ArmModel::new(limits.arm).ok(),
            counts: [0; 7],
            events: [None; EVENT_QUEUE],
            session: 0,
            recover_left_over: false,
        };
        b.state = b.state_msg(s0, 0, NO_TICK);
        b.stats.on_state(&b.state);
        if s0.mode == BackendMode::Reflex {
            // A robot that outlived its last bridge may be held in a reflex (e.g. the commands
            // stopped): reported, and recovered like one that happens in this run.
            b.reflex_at = Some(0);
            let what = s0.error.unwrap_or_default();
            b.recover_left_over = what
                .as_str()
                .contains("communication_constraints_violation");
            b.push_event(
                BridgeEventKind::Reflex,
                &if b.recover_left_over {
                    format!(
                        "the robot is in a reflex at the start, left by the bridge before (its \
                     commands stopped): recovering it: {what}"
                    )
                } else {
                    format!("the robot is in a reflex at the start and holds: {what}")
                },
            );
        }
        b
    }

    /// Starts this bridge's session `session` at stack tick `tick`, before the first step: a
    /// bridge started again continues the stack's clock, and everything stamped with another
    /// session (commands of the bridge before) is refused.
    pub fn start_session(&mut self, session: u64, tick: u64) {
        self.session = session;
        self.state = self.state_msg(&self.robot, tick, NO_TICK);
        self.stats.on_state(&self.state);
        if self.reflex_at.is_some() {
            self.reflex_at = Some(tick);
            for e in self.events.iter_mut().flatten() {
                e.tick = tick;
            }
        }
    }

    /// For a new session of the same bridge process (its link to the robot was interrupted and
    /// made again: `crate::service`'s Panda loop), before [`Policy::start_session`]: the run's
    /// statistics, event counts and missed commands go on from `before`'s, so that the run
    /// report covers the whole run; a reflex the robot is found in that `before` never saw
    /// counts as one.
    pub fn continuing(mut self, mut before: Policy) -> Self {
        if self.reflex_at.is_some() && before.robot.mode != BackendMode::Reflex {
            before.stats.on_reflex();
        }
        for e in self.events.iter_mut().flatten() {
            e.count += before.counts[e.kind as usize];
        }
        for (c, b) in self.counts.iter_mut().zip(before.counts) {
            *c += b;
        }
        self.stats = before.stats;
        self.missed_total = before.missed_total;
        self
    }

    /// This bridge's session.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// The current tick k (the state last produced).
    pub fn tick(&self) -> u64 {
        self.state.tick
    }

    /// State k, to publish.
    pub fn state(&self) -> &StateMsg {
        &self.state
    }

    /// For a robot without a torque interface: torque commands are refused as bad input (the
    /// stack's admittance mode then ends in a safe stop).
    pub fn without_torque_interface(mut self) -> Self {
        self.torque_interface = false;
        self
    }

    /// For a robot that runs its own clock and repeats the last command in a cycle the bridge
    /// misses (the Panda): the safe stop follows the robot's reported `dq_d`, `ddq_d` every tick
    /// and keeps its deceleration within what a repeated cycle tolerates
    /// ([`SafeStop::gap_tolerant`]).
    pub fn on_robot_clock(mut self) -> Self {
        self.robot_clock = true;
        self
    }

    /// For a robot that repeats its last command in a cycle the bridge misses (its acceleration
    /// drops to zero for that cycle, and the jerk check follows): the rate limiter keeps every
    /// velocity command's acceleration within 0.99 · jerk_max · 1 ms (7.4 rad/s² on joint 1,
    /// 3.7 on joint 2), so a late command never makes the robot's jerk check refuse one. The
    /// commands it changes are counted (`rate_limited_commands`).
    pub fn gap_tolerant_commands(mut self) -> Self {
        for i in 0..NJ {
            let a = GAP_TOLERANT_SCALE * self.limits.jerk_max[i] * TICK;
            self.command_limits.ddq_max[i] = self.limits.ddq_max[i].min(a);
        }
        self
    }

    /// The clock mode.
    pub fn clock(&self) -> ClockMode {
        self.clock
    }

    /// The robot's limits.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// The robot's last measured state.
    pub fn robot(&self) -> &BackendState {
        &self.robot
    }

    /// Whether `max_ticks` is reached.
    pub fn finished(&self) -> bool {
        self.max_ticks > 0 && self.state.tick >= self.max_ticks
    }

    /// Whether a valid command for the current tick is in.
    pub fn has_command(&self) -> bool {
        self.pending.is_some()
    }

    /// Whether any valid command has been accepted since start.
    pub fn first_command_seen(&self) -> bool {
        self.first_seen || self.pending.is_some()
    }

    /// The run statistics.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    /// Records a state→command latency (µs, realtime).
    pub fn record_latency(&mut self, us: f64) {
        self.stats.latency.record(us);
    }

    /// The run report as it stands.
    pub fn report(&self, finished: bool) -> RunReport {
        self.stats.report(finished)
    }

    /// Offers a command read from shared memory. It is accepted only if it is valid
    /// ([`CommandMsg::validate`]), answers the current state (its tick is k: older ticks are
    /// stale, newer ones impossible, a second one for k a duplicate) and its values are within
    /// the robot's range (|q̇ᵢ| ≤ q̇_max; |τᵢ + gᵢ(q)| ≤ τ_max at the current q). A refused
    /// command is counted and changes nothing: it is as if it had not been sent.
    ///
    /// In realtime a valid command that arrives after the bridge has stepped past its tick is
    /// late, not bad: the step already counted it as a missed command; it is dropped without a
    /// `BadInput` event.
    pub fn offer_command(&mut self, c: &CommandMsg) -> Result<(), MsgError> {
        let late = self.clock == ClockMode::Realtime
            && c.tick < self.state.tick
            && self.last_accepted.is_none_or(|last| c.tick > last)
            && c.validate().is_ok();
        if late {
            return Ok(());
        }
        let r = self.check_command(c);
        match r {
            Ok(()) => {
                self.pending = Some(*c);
                self.last_accepted = Some(c.tick);
            }
            Err(_) => {
                self.stats.on_bad_command();
                // A torque the guard refused leaves the robot repeating the torque before,
                // which the gate no longer stands behind (it was braking): stop now, in the
                // velocity interface, rather than after the missing commands.
                if self.safe_stop.is_none() && self.unsafe_torque(c) {
                    let bs = self.robot;
                    self.start_safe_stop(
                        &bs,
                        &format!(
                            "torque command {} refused as unsafe (above): decelerating every joint to rest within the q̈ and jerk limits, then holding",
                            c.tick
                        ),
                    );
                }
            }
        }
        r
    }

    /// Command `c` is a torque command for this session and tick that only the torque guard
    /// refuses.
    fn unsafe_torque(&self, c: &CommandMsg) -> bool {
        c.command_kind() == Ok(CommandKind::Torque)
            && self.torque_interface
            && c.session == self.session
            && c.tick == self.state.tick
            && torque_guard(
                &self.robot,
                &JointVec::from(c.values),
                &self.limits,
                self.panda.as_ref(),
            )
            .is_err()
    }

    fn check_command(&self, c: &CommandMsg) -> Result<(), MsgError> {
        c.validate()?;
        if c.session != self.session {
            return Err(MsgError::Invalid {
                msg: "command",
                field: "session",
                detail: format!(
                    "{} is not this bridge's session {} (a command for a bridge before)",
                    c.session, self.session
                ),
            });
        }
        let k = self.state.tick;
        let invalid = |detail: String| MsgError::Invalid {
            msg: "command",
            field: "tick",
            detail,
        };
        if c.tick > k {
            return Err(invalid(format!(
                "tick {} is ahead of the bridge's state {k}",
                c.tick
            )));
        }
        if let Some(last) = self.last_accepted {
            if c.tick <= last {
                return Err(invalid(format!(
                    "tick {} is not newer than the last accepted command tick {last}",
                    c.tick
                )));
            }
        }
        if c.tick < k {
            return Err(invalid(format!(
                "tick {} is stale: the bridge is at state {k}",
                c.tick
            )));
        }
        let v = JointVec::from(c.values);
        let (kind, checked, field) = match c.command_kind()? {
            CommandKind::Velocity => (LimitKind::Velocity, v, "values (velocity)"),
            CommandKind::Torque if !self.torque_interface => {
                return Err(MsgError::Invalid {
                    msg: "command",
                    field: "kind",
                    detail: "torque commands need a torque interface; this robot backend drives a joint-velocity motion only".to_string(),
                })
            }
            CommandKind::Torque => {
                torque_guard(&self.robot, &v, &self.limits, self.panda.as_ref())?;
                (
                    LimitKind::Torque,
                    v + self.robot.gravity,
                    "values + gravity (torque)",
                )
            }
        };
        // A velocity within the bounds at the robot's position (narrower near an FR3's ends).
        let within = match kind {
            LimitKind::Velocity => self.limits.check_dq_at(&self.robot.q, &checked, 0.0),
            _ => self.limits.check(kind, &checked, 0.0),
        };
        within.map_err(|e| {
            let j = e.joint;
            MsgError::OutOfRange {
                msg: "command",
                field: format!("{field}[{j}]"),
                value: e.value,
                lower: e.lower,
                upper: e.upper,
            }
        })
    }

    /// Offers a planner status. Any valid one announces a planner (from then on lockstep waits
    /// for its acknowledgements); its tick (unless [`NO_TICK`]) acknowledges that state.
    pub fn offer_planner_status(&mut self, s: &PlannerStatus) -> Result<(), MsgError> {
        s.planner_state()?;
        let k = self.state.tick;
        if s.tick != NO_TICK && s.tick > k {
            return Err(MsgError::Invalid {
                msg: "planner_status",
                field: "tick",
                detail: format!("tick {} is ahead of the bridge's state {k}", s.tick),
            });
        }
        self.planner_announced = true;
        if s.tick != NO_TICK {
            self.planner_ack = Some(self.planner_ack.map_or(s.tick, |a| a.max(s.tick)));
        }
        Ok(())
    }

    /// Whether lockstep waits for a planner's announcement before the first step.
    pub fn wait_for_planner(&self) -> bool {
        self.wait_for_planner
    }

    /// What lockstep waits for now (protocol step 4). Nothing here depends on wall time; the
    /// service bounds the [`LockstepWait::Answers`] wait.
    pub fn lockstep_wait(&self) -> LockstepWait {
        let planner_known = !self.wait_for_planner || self.planner_announced;
        if self.has_command() && self.planner_ready() && planner_known {
            LockstepWait::Go
        } else if !planner_known {
            LockstepWait::Planner
        } else if !self.first_seen {
            LockstepWait::FirstCommand
        } else {
            LockstepWait::Answers
        }
    }

    /// Who did not answer the current state within `timeout` s in lockstep: the planner when
    /// the command is in, otherwise the supervisor, with `last_refusal`, why its last command
    /// was refused, if one was.
    pub fn unanswered(&self, timeout: f64, last_refusal: Option<&str>) -> String {
        let who = match (self.has_command(), last_refusal) {
            (true, _) => "planner (planner_status)".to_string(),
            (false, Some(r)) => format!("supervisor (command); last command refused: {r}"),
            (false, None) => "supervisor (command)".to_string(),
        };
        format!(
            "{who} did not answer state {} within {timeout} s",
            self.state.tick
        )
    }

    /// Whether a planner has announced itself.
    pub fn planner_announced(&self) -> bool {
        self.planner_announced
    }

    /// Lockstep: whether the planner (if any) has acknowledged the current state.
    pub fn planner_ready(&self) -> bool {
        !self.planner_announced || self.planner_ack.is_some_and(|a| a >= self.state.tick)
    }

    /// Builds an event of `kind` (counting it) for the current tick.
    pub fn event(&mut self, kind: BridgeEventKind, detail: &str) -> BridgeEvent {
        let c = &mut self.counts[kind as usize];
        *c += 1;
        BridgeEvent {
            tick: self.state.tick,
            kind: kind as u32,
            reserved: 0,
            count: *c,
            detail: Text::new(detail),
        }
    }

    fn push_event(&mut self, kind: BridgeEventKind, detail: &str) {
        let e = self.event(kind, detail);
        if let Some(slot) = self.events.iter_mut().find(|s| s.is_none()) {
            *slot = Some(e);
        }
    }

    /// The next event the last step produced (SafeStop, Resumed, Reflex), oldest first.
    pub fn pop_event(&mut self) -> Option<BridgeEvent> {
        let e = self.events[0].take();
        self.events.rotate_left(1);
        e
    }

    /// A command's values; a velocity command's through the [`position_guard`], so that no
    /// command drives a joint into its position limit, whoever sent it (the supervisor's gate
    /// brakes earlier: its commands pass unchanged). Whether the guard changed them.
    fn guard(&self, c: &CommandMsg) -> (JointVec, bool) {
        let values = JointVec::from(c.values);
        match c.command_kind() {
            Ok(CommandKind::Velocity) => {
                position_guard(&self.robot.q, &self.robot.q_d, &values, &self.limits)
            }
            _ => (values, false),
        }
    }

    /// The command for the step from state k to k+1: the accepted command for k if there is
    /// one; otherwise (realtime) the last command — counting a miss, and after
    /// `safe_stop_after` misses in a row starting a safe stop; during a safe stop its profile.
    /// Call it once per tick, then [`Policy::advance`] with the state the robot measured after
    /// applying it. Allocation-free except when an event is produced; never blocks.
    pub fn decide(&mut self) -> BackendCommand {
        let bs = self.robot;
        let k = self.state.tick;
        let fresh = self.pending.take();
        let mut applied_tick = NO_TICK;
        let mut cmd = BackendCommand::Idle;
        if let Some(c) = fresh {
            self.first_seen = true;
            if self.safe_stop.is_some() {
                self.good_in_a_row = self.good_in_a_row.saturating_add(1);
                if self.good_in_a_row >= self.resume_after {
                    self.safe_stop = None;
                    self.handover = HANDOVER_CLEAN;
                    let (missed, good) = (self.missed_in_a_row, self.good_in_a_row);
                    self.push_event(
                        BridgeEventKind::Resumed,
                        &format!(
                            "commands are back at tick {k} ({good} in a row after {missed} missing in a row): applying them again, rate-limited from the stop's velocity"
                        ),
                    );
                }
            }
            if self.safe_stop.is_none() {
                self.missed_in_a_row = 0;
                self.good_in_a_row = 0;
            }
            self.last = Some(c);
            applied_tick = c.tick;
            let (values, guarded) = self.guard(&c);
            if guarded && self.safe_stop.is_none() {
                self.stats.on_rate_limited();
            }
            cmd = match c.command_kind() {
                // After a safe stop the stop's velocity profile may still be decelerating:
                // the hand-over is rate-limited until the robot's velocity *and* acceleration
                // are the commands' own, whatever `limit_rate` says. So is a command the
                // position guard changed: it brakes as hard as the robot takes, no harder.
                Ok(CommandKind::Velocity)
                    if self.last_applied == Applied::Velocity
                        && (self.limit_rate || self.handover > 0 || guarded) =>
                {
                    let (v, changed) =
                        rate_limit(&bs.dq_d, &bs.ddq_d, &values, &self.command_limits);
                    if changed {
                        if self.safe_stop.is_none() && !guarded {
                            self.stats.on_rate_limited();
                        }
                        self.handover = HANDOVER_CLEAN;
                    } else {
                        self.handover = self.handover.saturating_sub(1);
                    }
                    BackendCommand::Velocity(v)
                }
                // A motion after the torque interface starts from the measured velocity.
                Ok(CommandKind::Velocity) if self.last_applied == Applied::Torque => {
                    self.handover = 0;
                    let (v, changed) = start_limit(&bs.dq, &values, &self.limits);
                    if changed && !guarded && self.safe_stop.is_none() {
                        self.stats.on_rate_limited();
                    }
                    BackendCommand::Velocity(v)
                }
                Ok(CommandKind::Velocity) => {
                    self.handover = 0;
                    BackendCommand::Velocity(values)
                }
                Ok(CommandKind::Torque) => {
                    self.handover = 0;
                    BackendCommand::Torque(values)
                }
                // Unreachable: offer_command validated the kind. Hold.
                Err(_) => BackendCommand::Idle,
            };
        } else {
            self.good_in_a_row = 0;
            if self.first_seen && self.clock == ClockMode::Realtime {
                self.missed_in_a_row = self.missed_in_a_row.saturating_add(1);
                self.missed_total += 1;
                self.stats.on_missed();
                if self.missed_in_a_row == self.safe_stop_after && self.safe_stop.is_none() {
                    let last = self.last.map_or(NO_TICK, |c| c.tick);
                    let n = self.missed_in_a_row;
                    self.start_safe_stop(
                        &bs,
                        &format!(
                            "no command for {n} ticks in a row (last applied: tick {last}): decelerating every joint to rest within the q̈ and jerk limits, then holding"
                        ),
                    );
                }
            }
            if let Some(c) = self.last {
                applied_tick = c.tick;
                let (values, _) = self.guard(&c);
                cmd = match (c.command_kind(), self.last_applied) {
                    // The last command, reached within the jerk limit: identical to it when the
                    // last step had no acceleration.
                    (Ok(CommandKind::Velocity), Applied::Velocity) => BackendCommand::Velocity(
                        rate_limit(&bs.dq_d, &bs.ddq_d, &values, &self.command_limits).0,
                    ),
                    (Ok(CommandKind::Velocity), _) => BackendCommand::Velocity(values),
                    (Ok(CommandKind::Torque), _) => BackendCommand::Torque(values),
                    (Err(_), _) => BackendCommand::Idle,
                };
            }
        }
        if let Some(stop) = &mut self.safe_stop {
            if self.robot_clock && self.last_applied == Applied::Velocity {
                *stop = SafeStop::gap_tolerant(&bs.dq_d, &bs.ddq_d, &self.limits);
            }
            cmd = BackendCommand::Velocity(stop.next_command());
            applied_tick = NO_TICK;
        }
        self.applied_tick = applied_tick;
        cmd
    }

    /// After the robot applied `cmd` (the one [`Policy::decide`] returned) and measured `ns`:
    /// state k+1 (or later: a robot that drives its own clock may have gone on for ticks
    /// without this bridge; each such tick is a missed command), the step's events and the run
    /// report. [`Advance::Recover`] when the automatic error recovery is due: the caller calls
    /// the robot's recovery and then [`Policy::recovered`]. Allocation-free except when an
    /// event is produced; never blocks.
    pub fn advance(&mut self, cmd: &BackendCommand, ns: &BackendState) -> Advance {
        let bs = self.robot;
        let k = self.state.tick;
        self.last_applied = match cmd {
            BackendCommand::Velocity(_) => Applied::Velocity,
            BackendCommand::Torque(_) => Applied::Torque,
            BackendCommand::Idle => Applied::Idle,
        };
        self.stats.on_step(self.last_applied);
        let k1 = (k + 1).max(ns.tick);
        if self.first_seen && self.clock == ClockMode::Realtime {
            // Ticks the robot ran on its own (it repeated the last command), as the Panda does
            // when a command misses its cycle.
            for _ in k + 1..k1 {
                self.missed_total += 1;
                self.stats.on_missed();
            }
        }
        self.robot = *ns;
        if ns.mode == BackendMode::Reflex && bs.mode != BackendMode::Reflex {
            self.stats.on_reflex();
            self.reflex_at = Some(k1);
            let what = ns.error.unwrap_or_default();
            self.state.tick = k1; // the event's tick
            self.push_event(
                BridgeEventKind::Reflex,
                &format!("the robot refused a command and holds: {what}"),
            );
        }
        if let (true, Some(at)) = (self.auto_recover || self.recover_left_over, self.reflex_at) {
            let delay = if self.auto_recover {
                self.recover_delay_ticks
            } else {
                0
            };
            if ns.mode == BackendMode::Reflex && k1 - at >= delay {
                self.recover_left_over = false;
                self.state.tick = k1;
                return Advance::Recover;
            }
        }
        self.publish(ns, k1);
        Advance::Done
    }

    /// After [`Advance::Recover`]: the robot's state after its error recovery (holding, idle)
    /// becomes state k+1, with a `Resumed` event.
    pub fn recovered(&mut self, s: &BackendState) {
        let k1 = self.state.tick;
        if let Some(at) = self.reflex_at.take() {
            self.last = None;
            self.last_applied = Applied::Idle;
            self.push_event(
                BridgeEventKind::Resumed,
                &format!("automatic error recovery after the reflex at tick {at}: holding, commands are applied again"),
            );
        }
        self.robot = *s;
        self.publish(s, k1);
    }

    /// After [`Advance::Recover`] when the robot refused to recover (`why`): state k+1 is `s`,
    /// still in the reflex, with a `Reflex` event; the recovery is tried again after
    /// `recover_delay`.
    pub fn recovery_failed(&mut self, s: &BackendState, why: &str) {
        let k1 = self.state.tick;
        self.reflex_at = Some(k1);
        self.push_event(
            BridgeEventKind::Reflex,
            &format!("automatic error recovery failed, holding and trying again after recover_delay: {why}"),
        );
        self.robot = *s;
        self.publish(s, k1);
    }

    fn publish(&mut self, ns: &BackendState, k1: u64) {
        if ns.mode != BackendMode::Reflex {
            self.reflex_at = None;
        }
        self.state = self.state_msg(ns, k1, self.applied_tick);
        self.stats.on_state(&self.state);
    }

    /// Starts the safe stop; `why` is its event's text.
    fn start_safe_stop(&mut self, bs: &BackendState, why: &str) {
        // From what the robot applied: in the velocity interface its last command and
        // acceleration; otherwise (torque, idle) a new velocity motion from the measured
        // velocity, which the robot starts at zero acceleration.
        let (v, a) = if self.last_applied == Applied::Velocity {
            (bs.dq_d, bs.ddq_d)
        } else {
            (bs.dq, JointVec::zeros())
        };
        self.safe_stop = Some(if self.robot_clock {
            SafeStop::gap_tolerant(&v, &a, &self.limits)
        } else {
            SafeStop::new(&v, &a, &self.limits)
        });
        self.stats.on_safe_stop();
        self.push_event(BridgeEventKind::SafeStop, why);
    }

    /// The robot's reading as a state message ([`BackendState::state_msg`]) with this bridge's
    /// clock, session, counts and safe stop on it.
    fn state_msg(&self, s: &BackendState, tick: u64, applied: u64) -> StateMsg {
        let m = s.state_msg(tick);
        let robot_mode = if self.safe_stop.is_some() && s.mode != BackendMode::Reflex {
            RobotModeCode::SafeStop as u32
        } else {
            m.robot_mode
        };
        StateMsg {
            clock: self.clock as u32,
            session: self.session,
            robot_mode,
            missed_in_a_row: self.missed_in_a_row,
            missed_total: self.missed_total,
            applied_command_tick: applied,
            ..m
        }
    }

    /// Whether a safe stop is in force (decelerating or holding).
    pub fn in_safe_stop(&self) -> bool {
        self.safe_stop.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::SimBackend;
    use unstuck_model::ArmModel;
    use unstuck_msgs::PlannerState;
    use unstuck_sim::{Sim, SimConfig};

    fn bridge(clock: ClockMode, config: BridgeConfig) -> Bridge<SimBackend> {
        let sim = Sim::new(ArmModel::panda().expect("model"), config.sim.clone()).expect("sim");
        Bridge::new(SimBackend::new(sim), &config, clock)
    }

    fn velocity(tick: u64, v: f64) -> CommandMsg {
        CommandMsg::velocity(tick, [v; NJ])
    }

    #[test]
    fn a_torque_that_would_push_a_joint_past_its_limits_is_refused() {
        let b = bridge(ClockMode::Lockstep, BridgeConfig::default());
        let l = b.limits();
        let mut robot = *b.robot();
        let panda = ArmModel::panda().expect("model");
        let model = Some(&panda);
        let push = |j: usize, t: f64| JointVec::from_fn(|i, _| if i == j { t } else { 0.0 });
        assert!(
            torque_guard(&robot, &push(3, 30.0), &l, model).is_ok(),
            "far from any limit"
        );
        // Joint 4 5 cm below its upper limit and at rest: pushed up, refused; down, taken.
        robot.q[3] = l.q_max[3] - 0.05;
        let e = torque_guard(&robot, &push(3, 30.0), &l, model)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("command.values (torque): joint 4 would move at"),
            "{e}"
        );
        assert!(torque_guard(&robot, &push(3, -30.0), &l, model).is_ok());
        // Fast towards the lower limit, far from it: pushed faster, refused; braked, taken.
        robot.q[3] = -1.5;
        robot.dq[3] = -0.9 * l.dq_max[3];
        assert!(torque_guard(&robot, &push(3, -1.0), &l, model).is_err());
        assert!(torque_guard(&robot, &push(3, 1.0), &l, model).is_ok());
        // That fast without torque while the robot applies none either (coasting on what the
        // others did to it): no worse than now, taken; while the robot brakes: refused.
        assert!(torque_guard(&robot, &JointVec::zeros(), &l, model).is_ok());
        robot.tau_d = push(3, 1.0);
        assert!(torque_guard(&robot, &JointVec::zeros(), &l, model).is_err());
        // Easing off a push at the torque rate limit is how a brake starts: taken, though the
        // joint still speeds up a little.
        robot.q[3] = l.q_max[3] - 0.2;
        robot.dq[3] = 0.9;
        robot.tau_d = push(3, 10.0);
        assert!(torque_guard(&robot, &push(3, 9.0), &l, model).is_ok());
        assert!(torque_guard(&robot, &push(3, 11.0), &l, model).is_err());
    }

    #[test]
    fn a_torque_the_guard_refuses_stops_the_robot_at_once() {
        // Joint 4 5 cm below its upper limit: a torque that pushes it up is refused, and the
        // robot is not left with the torque before (lockstep: no missing commands would ever
        // stop it) but stopped safely right away.
        let l = Limits::panda();
        let mut config = BridgeConfig::default();
        config.sim.q0[3] = l.q_max[3] - 0.05;
        let mut b = bridge(ClockMode::Lockstep, config);
        let mut torque = CommandMsg::velocity(0, [0.0; NJ]);
        torque.kind = CommandKind::Torque as u32;
        torque.values[3] = 30.0;
        let e = b.offer_command(&torque).unwrap_err().to_string();
        assert!(e.contains("joint 4 would move at"), "{e}");
        b.step().expect("step");
        assert_eq!(b.state().robot_mode, RobotModeCode::SafeStop as u32);
        let e = b.pop_event().expect("safe stop event");
        assert_eq!(e.event_kind(), Ok(BridgeEventKind::SafeStop));
        assert!(
            e.detail
                .as_str()
                .contains("torque command 0 refused as unsafe"),
            "{}",
            e.detail.as_str()
        );
        // Garbage (another session) stops nothing.
        let mut b = bridge(ClockMode::Lockstep, BridgeConfig::default());
        let mut other = torque;
        other.session = b.state().session + 1;
        assert!(b.offer_command(&other).is_err());
        b.step().expect("step");
        assert_ne!(b.state().robot_mode, RobotModeCode::SafeStop as u32);
    }

    #[test]
    fn bad_commands_are_dropped_counted_and_change_nothing() {
        let mut b = bridge(ClockMode::Lockstep, BridgeConfig::default());
        let good = velocity(0, 0.001);
        let before = *b.state();
        let mut nan = good;
        nan.values[2] = f64::NAN;
        let e = b.offer_command(&nan).unwrap_err().to_string();
        assert_eq!(e, "command.values[3]: NaN is not a finite number");
        let mut kind = good;
        kind.kind = 9;
        assert_eq!(
            b.offer_command(&kind).unwrap_err().to_string(),
            "command.kind: unknown code 9"
        );
        let e = b.offer_command(&velocity(3, 0.0)).unwrap_err().to_string();
        assert!(e.contains("ahead of the bridge's state 0"), "{e}");
        let e = b.offer_command(&velocity(0, 2.5)).unwrap_err().to_string();
        assert!(
            e.starts_with("command.values (velocity)[1]: 2.5 is outside"),
            "{e}"
        );
        let mut torque = good;
        torque.kind = CommandKind::Torque as u32;
        torque.values = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 50.0];
        let e = b.offer_command(&torque).unwrap_err().to_string();
        assert!(e.contains("values + gravity (torque)[7]"), "{e}");
        assert!(!b.has_command());
        assert_eq!(b.stats().bad_commands(), 5);
        assert_eq!(*b.state(), before);

        assert!(b.offer_command(&good).is_ok());
        let e = b.offer_command(&good).unwrap_err().to_string();
        assert!(
            e.contains("not newer than the last accepted command tick 0"),
            "{e}"
        );
        b.step().expect("step");
        assert_eq!(b.tick(), 1);
        assert_eq!(b.state().applied_command_tick, 0);
        assert_eq!(b.state().dq_d, [0.001; NJ]);
        // Stale: the answer to state 0 arriving at state 1.
        let e = b.offer_command(&good).unwrap_err().to_string();
        assert!(e.contains("not newer"), "{e}");
        let mut late = velocity(0, 0.001);
        late.tick = 0;
        assert!(b.offer_command(&late).is_err());
        assert_eq!(b.stats().bad_commands(), 8);
        assert_eq!(b.report(false).bad_commands, 8);
        assert!(b.state().validate().is_ok());
    }

    #[test]
    fn a_late_command_in_realtime_is_a_miss_not_bad_input() {
        let mut b = bridge(ClockMode::Realtime, BridgeConfig::default());
        b.step().expect("step");
        b.step().expect("step");
        // The answer to state 1 arrives at state 2: the step already went without it.
        assert!(b.offer_command(&velocity(1, 0.0)).is_ok());
        assert!(!b.has_command(), "a late command is not applied");
        assert_eq!(b.stats().bad_commands(), 0);
        // A NaN is still bad input, late or not.
        let mut bad = velocity(1, 0.0);
        bad.values[0] = f64::NAN;
        assert!(b.offer_command(&bad).is_err());
        assert_eq!(b.stats().bad_commands(), 1);
    }

    /// A pending planner's status answering `tick`.
    fn planner_status(tick: u64) -> PlannerStatus {
        unstuck_testkit::build::planner_status(tick)
            .state(PlannerState::Pending)
            .build()
    }

    #[test]
    fn planner_acknowledgements() {
        let mut b = bridge(ClockMode::Lockstep, BridgeConfig::default());
        assert!(b.planner_ready());
        let mut s = planner_status(NO_TICK);
        b.offer_planner_status(&s).expect("announce");
        assert!(b.planner_announced() && !b.planner_ready());
        s.tick = 0;
        b.offer_planner_status(&s).expect("ack");
        assert!(b.planner_ready());
        s.tick = 5;
        assert!(b.offer_planner_status(&s).is_err());
        s.tick = 0;
        s.state = 42;
        assert!(b.offer_planner_status(&s).is_err());
        b.offer_command(&velocity(0, 0.0)).expect("cmd");
        b.step().expect("step");
        assert!(!b.planner_ready());
    }

    fn run_realtime_pattern(config: BridgeConfig) -> (Vec<StateMsg>, Vec<BridgeEvent>) {
        // Answers with a gentle ramp to 0.2 rad/s for ticks < 200, nothing for 200..600, then
        // from the applied velocity again (what the supervisor's gate does) until 800.
        let mut b = bridge(ClockMode::Realtime, config);
        let mut states = vec![*b.state()];
        let mut events = Vec::new();
        for _ in 0..800 {
            let k = b.tick();
            if !(200..600).contains(&k) {
                let s = b.state();
                let target = if k < 200 { 0.2 } else { -0.1 };
                let v = s.dq_d[0] + (target - s.dq_d[0]).clamp(-2e-3, 2e-3);
                b.offer_command(&velocity(k, v)).expect("valid");
            }
            b.step().expect("step");
            states.push(*b.state());
            while let Some(e) = b.pop_event() {
                events.push(e);
            }
        }
        (states, events)
    }

    #[test]
    fn realtime_misses_lead_to_a_safe_stop_and_commands_resume() {
        let (states, events) = run_realtime_pattern(BridgeConfig::default());
        let kinds: Vec<_> = events
            .iter()
            .map(|e| (e.event_kind().expect("kind"), e.tick))
            .collect();
        // Command 200 is the first missing one; the 20th missing is 219.
        assert_eq!(
            kinds,
            vec![
                (BridgeEventKind::SafeStop, 219),
                // The 10th command in a row (`resume_after`).
                (BridgeEventKind::Resumed, 609)
            ]
        );
        // Until the stop, the last command is repeated: constant velocity.
        assert_eq!(states[210].dq_d, states[199 + 1].dq_d);
        assert_eq!(states[219].missed_in_a_row, 19);
        assert_eq!(states[220].missed_in_a_row, 20);
        assert_eq!(states[220].robot_mode, RobotModeCode::SafeStop as u32);
        assert_eq!(states[220].applied_command_tick, NO_TICK);
        // At rest well before commands come back, holding with zero velocity.
        assert_eq!(states[400].dq_d, [0.0; NJ]);
        assert_eq!(states[609].robot_mode, RobotModeCode::SafeStop as u32);
        assert_eq!(
            states[609].dq_d, [0.0; NJ],
            "the stop holds until the resume"
        );
        assert_eq!(states[610].robot_mode, RobotModeCode::Move as u32);
        assert_eq!(states[610].missed_in_a_row, 0);
        assert_eq!(states[610].applied_command_tick, 609);
        assert!(states
            .iter()
            .all(|s| s.robot_mode != RobotModeCode::Reflex as u32));
        assert!(states.iter().all(|s| s.validate().is_ok()));
        let r = {
            let mut b = bridge(ClockMode::Realtime, BridgeConfig::default());
            b.step().expect("step");
            b.report(false)
        };
        assert_eq!(r.missed_commands, 0, "no misses before the first command");
        assert_eq!(r.ticks, 1);
    }

    #[test]
    fn a_stop_in_the_middle_of_an_acceleration_needs_no_reflex() {
        // The supervisor accelerates at 7 rad/s² on every joint when the commands stop; the
        // repeated command takes the acceleration back within the jerk limit, then the stop.
        let mut b = bridge(ClockMode::Realtime, BridgeConfig::default());
        for _ in 0..60 {
            let k = b.tick();
            // Acceleration 0, 2, 4, 6, 7 rad/s² (jerk ≤ 2000 rad/s³; joint 2 allows 7.5).
            let a = (2.0 * k as f64).min(7.0);
            let v = b.state().dq_d[0] + a * 1e-3;
            b.offer_command(&velocity(k, v)).expect("valid");
            b.step().expect("step");
        }
        for _ in 0..400 {
            b.step().expect("step");
        }
        let mut kinds = Vec::new();
        while let Some(e) = b.pop_event() {
            kinds.push(e.event_kind().expect("kind"));
        }
        assert_eq!(
            kinds,
            vec![BridgeEventKind::SafeStop],
            "{:?}",
            b.backend().sim().state().error
        );
        assert_eq!(b.state().dq_d, [0.0; NJ]);
        assert_eq!(b.report(false).reflexes, 0);
        assert!(b.backend().sim().truth().dq.amax() < 5e-3);
    }

    #[test]
    fn lockstep_runs_are_bit_identical() {
        let config = BridgeConfig {
            sim: SimConfig {
                seed: 5,
                ..SimConfig::default()
            },
            ..BridgeConfig::default()
        };
        let run = || {
            let mut b = bridge(ClockMode::Lockstep, config.clone());
            let mut out = Vec::new();
            for k in 0..300u64 {
                let t = k as f64 * 1e-3;
                let v = 0.1 * (1.0 - (2.0 * std::f64::consts::PI * t / 0.3).cos());
                b.offer_command(&velocity(k, v)).expect("valid");
                b.step().expect("step");
                out.push(*b.state());
            }
            (out, b.report(true))
        };
        let (a, ra) = run();
        let (c, rc) = run();
        assert_eq!(a, c);
        assert_eq!(ra, rc);
        assert_eq!(ra.velocity_ticks, 300);
        assert_eq!(ra.missed_commands, 0);
    }

    /// Realtime, commands that follow a fast sine of their own (they never look at what the
    /// robot applied) and come in bursts between gaps: `(gap, burst)` ticks, repeated.
    fn run_bursts(config: BridgeConfig, pattern: &[(u64, u64)]) -> (RunReport, Vec<BridgeEvent>) {
        let mut b = bridge(ClockMode::Realtime, config);
        let mut events = Vec::new();
        let mut k_on = 0;
        // The motion starts at rest at tick 0 (sin 0 = 0): the pattern starts after one burst.
        let start = [(0, 50)];
        for &(gap, burst) in start.iter().chain(pattern.iter().cycle().take(40)) {
            for _ in 0..gap {
                b.step().expect("step");
            }
            k_on += gap;
            for _ in 0..burst {
                let k = b.tick();
                let t = k as f64 * 1e-3;
                // 0.6 sin³(ωt) rad/s at 1.5 Hz: starts at rest with zero acceleration, 6.5 rad/s²
                // peak (within q̈_max on every joint), jerk ≤ 130 rad/s³.
                let v = 0.6 * (std::f64::consts::TAU * 1.5 * t).sin().powi(3);
                b.offer_command(&velocity(k, v)).expect("valid");
                b.step().expect("step");
            }
            k_on += burst;
            while let Some(e) = b.pop_event() {
                events.push(e);
            }
        }
        assert_eq!(b.tick(), k_on);
        (b.report(false), events)
    }

    #[test]
    fn flapping_commands_never_make_the_robot_refuse_one() {
        // An overloaded stack: gaps long enough for a safe stop, bursts shorter and longer
        // than `resume_after`. Each resume starts from wherever the stop's profile is (often
        // still decelerating), and the commands are far from it.
        let long_gaps = [(25, 3), (21, 12), (30, 40), (20, 9), (22, 11), (40, 200)];
        for limit_rate in [true, false] {
            let config = BridgeConfig {
                limit_rate,
                ..BridgeConfig::default()
            };
            let (r, events) = run_bursts(config, &long_gaps);
            assert_eq!(r.reflexes, 0, "limit_rate = {limit_rate}: {events:?}");
            let resumed = events
                .iter()
                .filter(|e| e.event_kind() == Ok(BridgeEventKind::Resumed))
                .count() as u64;
            // Bursts of 3 and 9 do not resume; the others do, once per cycle.
            assert!(
                resumed > 0 && resumed < r.safe_stops,
                "{resumed} of {}",
                r.safe_stops
            );
        }
        // Short gaps too (no safe stop, the last command repeated): only the rate limiter
        // saves these, as on the real robot with libfranka's `limit_rate`.
        let short_gaps = [(5, 7), (1, 1), (19, 30), (3, 2)];
        let (r, events) = run_bursts(BridgeConfig::default(), &short_gaps);
        assert_eq!(r.reflexes, 0, "{events:?}");
        assert_eq!(r.safe_stops, 0);
        assert!(r.rate_limited_commands > 0);
        let off = BridgeConfig {
            limit_rate: false,
            ..BridgeConfig::default()
        };
        let (r, _) = run_bursts(off, &short_gaps);
        assert!(
            r.reflexes > 0,
            "without the limiter the robot refuses the jump"
        );
    }

    /// A robot on its own clock (the Panda): the bridge accelerates joint 1 at 7 rad/s², the
    /// commands stop, and during the safe stop the robot fills every third cycle itself by
    /// repeating its last command (its acceleration drops to zero for that cycle) before it
    /// applies the bridge's command one cycle late. Returns the robot's reflexes.
    fn stop_with_gaps(robot_clock: bool) -> u64 {
        let config = BridgeConfig::default();
        let sim = Sim::new(ArmModel::panda().expect("model"), config.sim.clone()).expect("sim");
        let mut robot = SimBackend::new(sim);
        let mut p = Policy::new(*robot.limits(), robot.state(), &config, ClockMode::Realtime);
        if robot_clock {
            p = p.on_robot_clock();
        }
        let mut last = BackendCommand::Idle;
        for k in 0..400u64 {
            if k < 100 {
                let a = (0.5 * k as f64).min(7.0);
                let v = p.state().dq_d[0] + a * 1e-3;
                p.offer_command(&velocity(k, v)).expect("valid");
            }
            let cmd = p.decide();
            if p.in_safe_stop() && k % 3 == 0 {
                // The bridge's command misses this cycle: the robot repeats its last one.
                robot.step(&last).expect("step");
            }
            let ns = *robot.step(&cmd).expect("step");
            last = cmd;
            if p.advance(&cmd, &ns) == Advance::Recover {
                unreachable!("auto_recover is off");
            }
        }
        assert!(p.in_safe_stop(), "the commands stopped");
        p.report(false).reflexes
    }

    #[test]
    fn a_safe_stop_on_the_robots_clock_survives_cycles_the_robot_fills_itself() {
        assert_eq!(stop_with_gaps(true), 0);
        // The open-loop profile of the simulator backend does not: a repeated cycle and then
        // its next step jump the acceleration by twice the jerk limit.
        assert!(stop_with_gaps(false) > 0);
    }

    #[test]
    fn a_reflex_is_reported_held_and_optionally_recovered() {
        let config = BridgeConfig {
            limit_rate: false,
            auto_recover: true,
            recover_delay: 0.05,
            ..BridgeConfig::default()
        };
        let mut b = bridge(ClockMode::Lockstep, config);
        b.offer_command(&velocity(0, 0.0)).expect("valid");
        b.step().expect("step");
        // Within q̇_max, but a jump far above q̈_max: the robot refuses it.
        b.offer_command(&velocity(1, 1.0)).expect("valid");
        b.step().expect("step");
        assert_eq!(b.state().robot_mode, RobotModeCode::Reflex as u32);
        let e = b.pop_event().expect("reflex event");
        assert_eq!(e.event_kind(), Ok(BridgeEventKind::Reflex));
        assert_eq!(e.tick, 2);
        assert!(
            e.detail.as_str().contains("velocity_discontinuity"),
            "{}",
            e.detail
        );
        for k in 2..52 {
            b.offer_command(&velocity(k, 0.0)).expect("valid");
            b.step().expect("step");
        }
        let e = b.pop_event().expect("recovery");
        assert_eq!(e.event_kind(), Ok(BridgeEventKind::Resumed));
        assert_eq!(e.tick, 52);
        assert_eq!(b.state().robot_mode, RobotModeCode::Idle as u32);
        b.offer_command(&velocity(52, 0.0)).expect("valid");
        b.step().expect("step");
        assert_eq!(b.state().robot_mode, RobotModeCode::Move as u32);
        assert_eq!(b.report(false).reflexes, 1);
    }

    #[test]
    fn a_session_continues_after_the_newest_tick_the_planner_saw_or_this_bridge_published() {
        assert_eq!(session_tick(&[], None), (0, None), "nobody ran before");
        let mut bad = planner_status(900);
        bad.state = 42;
        let seen = [
            planner_status(NO_TICK),
            planner_status(120),
            planner_status(80),
            bad,
        ];
        assert_eq!(
            session_tick(&seen, None),
            (121, Some(120)),
            "a bad status or one without a tick tells nothing"
        );
        assert_eq!(session_tick(&seen, Some(300)), (301, Some(120)));
        assert_eq!(session_tick(&seen[..1], Some(7)), (8, None));
    }

    #[test]
    fn lockstep_waits_for_the_planner_then_the_first_command_then_each_answer() {
        let config = BridgeConfig {
            wait_for_planner: true,
            ..BridgeConfig::default()
        };
        let mut b = bridge(ClockMode::Lockstep, config);
        assert_eq!(b.lockstep_wait(), LockstepWait::Planner);
        b.offer_command(&velocity(0, 0.0)).expect("cmd");
        assert_eq!(b.lockstep_wait(), LockstepWait::Planner, "a command alone");
        b.offer_planner_status(&planner_status(NO_TICK))
            .expect("announce");
        assert_eq!(
            b.lockstep_wait(),
            LockstepWait::FirstCommand,
            "until the first command is applied, the wait has no limit"
        );
        assert_eq!(
            b.unanswered(5.0, Some("ignored")),
            "planner (planner_status) did not answer state 0 within 5 s"
        );
        b.offer_planner_status(&planner_status(0)).expect("ack");
        assert_eq!(b.lockstep_wait(), LockstepWait::Go);
        b.step().expect("step");
        b.offer_planner_status(&planner_status(1)).expect("ack");
        assert_eq!(b.lockstep_wait(), LockstepWait::Answers, "command 1");
        assert_eq!(
            b.unanswered(5.0, None),
            "supervisor (command) did not answer state 1 within 5 s"
        );
        assert_eq!(
            b.unanswered(0.5, Some("command.tick: stale")),
            "supervisor (command); last command refused: command.tick: stale did not answer \
             state 1 within 0.5 s"
        );
        // Without a planner to wait for, the first command is waited for first.
        let b = bridge(ClockMode::Lockstep, BridgeConfig::default());
        assert_eq!(b.lockstep_wait(), LockstepWait::FirstCommand);
    }
}
