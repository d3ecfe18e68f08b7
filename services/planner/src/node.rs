//! [`PlannerNode`]: the planner process's logic without transport. It takes goal requests, mode
//! events and state samples (as the messages of `unstuck-msgs`), checks every one of them, runs
//! the [`Mpc`] and returns the `plan` and `planner_status` messages to publish. The iceoryx2
//! adapter ([`crate::service`]) only moves messages in and out; its intakes count and log the
//! messages this refuses.

use std::time::Instant;

use unstuck_runtime::RateLimited;

use unstuck_model::{Arm, ArmModel, LimitKind, LimitViolation, Limits, NJ};
use unstuck_msgs::{
    GoalRequest, GoalResponse, GoalStatus, Mode, ModeEvent, MsgError, PlanMsg, PlanStatus,
    PlannerState, PlannerStatus, SessionChange, SessionWatch, StateMsg, Text, TickOrder,
    TrajectoryMsg, NO_TICK, TICK,
};
use unstuck_trajectory::Plan;

use crate::config::{ConfigError, GoalUpdate, InitialStateMode, PlannerConfig};
use crate::planner::{JointState, Planner};
use crate::schedule::{Mpc, ReplanEvent};
use crate::service::{IDLE_PERIOD, RESEND_PERIOD};

/// Mode events that arrived ahead of the state they take effect at.
const MODE_QUEUE: usize = 16;

/// Counts of messages refused (dropped, nothing changed): the service's intakes count states,
/// mode events and references, the node the goals it rejects.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Dropped {
    /// State samples (bad values, stale or repeated tick).
    pub states: u64,
    /// Mode events (bad codes, stale tick, queue full).
    pub modes: u64,
    /// Goals rejected.
    pub goals: u64,
    /// References from the shaper (`trajectory`) that failed their checks.
    pub references: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Goal {
    id: u64,
    q_f: [f64; NJ],
    t_f: f64,
}

/// What one state sample produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output {
    /// A plan to publish (before the status).
    pub plan: Option<PlanMsg>,
    /// A status to publish: in lockstep after every state (the acknowledgement), in realtime on
    /// changes and at replan slots.
    pub status: Option<PlannerStatus>,
}

/// The planner process's logic (see the crate README, "The service").
#[derive(Debug)]
pub struct PlannerNode {
    mpc: Mpc,
    cfg: PlannerConfig,
    /// The arm of the limits it plans in (its status names it).
    arm: Arm,
    lockstep: bool,
    goal: Option<Goal>,
    /// Idle, Pending, Active or Finishing; Suspended is reported from `suspended`.
    phase: PlannerState,
    /// The goal (re)starts from the measured state at the next state sample.
    start_pending: bool,
    suspended: bool,
    latest: Option<StateMsg>,
    /// The bridge session of the states taken.
    session: SessionWatch,
    state_order: TickOrder,
    mode_order: TickOrder,
    modes: [Option<ModeEvent>; MODE_QUEUE],
    /// The plan in force as last published (what a KeptPrevious carries).
    last_plan: Option<Plan>,
    replans: u64,
    failures: u64,
    last_error: Text,
    next_index: u32,
    last_tick: u64,
    status_dirty: bool,
    last_signature: Option<(u32, u64, u64, u64)>,
    /// Goals rejected.
    rejected: u64,
    skipped: u64,
    /// At most one "goal rejected" line a second.
    warn_goal: RateLimited,
    trial: Plan,
    /// The (goal id, T_F) of the last reference a goal was sought in (tried once each).
    reference_tried: Option<(u64, u64)>,
}

fn deploy_tick(t: f64) -> u64 {
    (t / TICK).round().max(0.0) as u64
}

impl PlannerNode {
    /// A node for the Panda's limits. `lockstep` follows `[stack] clock`.
    pub fn new(cfg: PlannerConfig, lockstep: bool) -> Result<Self, ConfigError> {
        Self::for_arm(Arm::Panda, cfg, lockstep)
    }

    /// A node for `arm`'s limits (`[stack] arm`). `lockstep` follows `[stack] clock`.
    pub fn for_arm(arm: Arm, cfg: PlannerConfig, lockstep: bool) -> Result<Self, ConfigError> {
        Self::with_limits(&Limits::for_arm(arm), cfg, lockstep)
    }

    /// A node for given robot limits.
    pub fn with_limits(
        limits: &Limits,
        cfg: PlannerConfig,
        lockstep: bool,
    ) -> Result<Self, ConfigError> {
        if let Err(range) = cfg.validate_with(limits) {
            return Err(ConfigError {
                field: "planner".into(),
                value: f64::NAN,
                range,
            });
        }
        let planner = Planner::new(limits, cfg)?;
        let mut mpc = Mpc::new(planner);
        if cfg.goal_update == GoalUpdate::SelfMotion {
            // The embedded model is validated at build time (unstuck-model's tests); were it
            // unreadable, the goal would simply stay fixed.
            if let Ok(model) = ArmModel::new(limits.arm) {
                mpc = mpc.with_kinematics(model);
            }
        }
        Ok(PlannerNode {
            mpc,
            cfg,
            arm: limits.arm,
            lockstep,
            goal: None,
            phase: PlannerState::Idle,
            start_pending: false,
            suspended: false,
            latest: None,
            session: SessionWatch::new(),
            state_order: TickOrder::new(),
            mode_order: TickOrder::new(),
            modes: [None; MODE_QUEUE],
            last_plan: None,
            replans: 0,
            failures: 0,
            last_error: Text::empty(),
            next_index: 0,
            last_tick: NO_TICK,
            status_dirty: false,
            last_signature: None,
            rejected: 0,
            skipped: 0,
            warn_goal: RateLimited::default(),
            trial: Plan::hold([0.0; NJ], 0.0),
            reference_tried: None,
        })
    }

    /// The config.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Goal requests rejected so far.
    pub fn rejected_goals(&self) -> u64 {
        self.rejected
    }

    /// Closed-loop replans that moved the goal along its self-motion manifold, and those that
    /// kept the goal in force because the moved one was refused ([`Mpc::goal_moves`]).
    pub fn goal_moves(&self) -> (u64, u64) {
        self.mpc.goal_moves()
    }

    /// States answered without a replan because a newer one was already queued (realtime,
    /// [`PlannerNode::answer`]).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The latest accepted state sample.
    pub fn latest_state(&self) -> Option<&StateMsg> {
        self.latest.as_ref()
    }

    /// The reported planner state.
    pub fn state(&self) -> PlannerState {
        if self.suspended {
            PlannerState::Suspended
        } else {
            self.phase
        }
    }

    /// The current status, answering state `last_tick` (NO_TICK before the first state).
    pub fn status(&self) -> PlannerStatus {
        let (goal_id, goal_q, t_f) = match &self.goal {
            Some(g) => (g.id, g.q_f, g.t_f),
            None => (0, [0.0; NJ], 0.0),
        };
        PlannerStatus {
            tick: self.last_tick,
            state: self.state() as u32,
            metaperiod_ticks: self.cfg.metaperiod_ticks(),
            delay_ticks: self.cfg.delay_ticks(),
            arm: u32::from(self.arm.fci_version()),
            goal_id,
            goal_q,
            t_f,
            replans: self.replans,
            failures: self.failures,
            next_slot_tick: self.next_slot_tick(),
            last_error: self.last_error,
        }
    }

    /// The status, once, after something changed outside a state sample (a goal accepted).
    pub fn take_status_change(&mut self) -> Option<PlannerStatus> {
        if !self.status_dirty {
            return None;
        }
        self.status_dirty = false;
        let s = self.status();
        self.last_signature = Some(Self::signature(&s));
        Some(s)
    }

    fn signature(s: &PlannerStatus) -> (u32, u64, u64, u64) {
        (s.state, s.goal_id, s.replans, s.failures)
    }

    /// Tick of the state the next replan reads, if one is scheduled.
    fn next_slot_tick(&self) -> u64 {
        if self.suspended || self.start_pending || self.phase != PlannerState::Active {
            return NO_TICK;
        }
        match self.mpc.schedule() {
            Some(s) if self.next_index < s.count() => {
                deploy_tick(s.deploy_time(self.next_index) - self.cfg.delay)
            }
            _ => NO_TICK,
        }
    }

    fn now(&self) -> f64 {
        self.latest.map_or(0.0, |s| s.time)
    }

    fn respond(&mut self, req: &GoalRequest, reason: Option<String>) -> GoalResponse {
        let (status, reason) = match reason {
            None => (GoalStatus::Accepted, Text::empty()),
            Some(r) => {
                self.rejected += 1;
                // Every rejection is answered with its reason and counted; the log gets one a
                // second, so that a client sending garbage in a loop cannot flood it.
                if let Some(n) = self.warn_goal.allow() {
                    tracing::warn!(
                        goal_id = req.id,
                        reason = %r,
                        suppressed = n,
                        dropped = self.rejected,
                        "goal rejected"
                    );
                }
                (GoalStatus::Rejected, Text::new(&r))
            }
        };
        GoalResponse {
            id: req.id,
            status: status as u32,
            reserved: 0,
            now: self.now(),
            reason,
        }
    }

    /// Answers a goal request (protocol, "Goals"). A rejected goal changes nothing; an accepted
    /// one replaces the current goal and starts from the next state sample.
    pub fn on_goal(&mut self, req: &GoalRequest) -> GoalResponse {
        match self.check_goal(req) {
            Err(reason) => self.respond(req, Some(reason)),
            Ok(()) => {
                self.accept_goal(req);
                self.respond(req, None)
            }
        }
    }

    /// Makes a checked goal the goal in force (the same one again changes nothing): it starts
    /// from the next state.
    fn accept_goal(&mut self, req: &GoalRequest) {
        let g = Goal {
            id: req.id,
            q_f: req.q_f,
            t_f: req.t_f,
        };
        if self.goal == Some(g) {
            // The same request again (a client resending): nothing changes.
            return;
        }
        self.goal = Some(g);
        self.mpc.clear();
        self.phase = PlannerState::Pending;
        self.start_pending = true;
        self.replans = 0;
        self.failures = 0;
        self.last_error = Text::empty();
        self.next_index = 0;
        self.status_dirty = true;
        tracing::info!(
            goal_id = g.id,
            q_f = ?g.q_f,
            t_f = g.t_f,
            now = self.now(),
            suspended = self.suspended,
            "goal accepted; the first plan starts from the next state"
        );
    }

    /// A reference from the shaper (`trajectory`). A planner without a goal — one started again
    /// after it died — takes the goal in force from it: the plan the shaper still follows
    /// carries its goal id, final knot (the goal) and T_F. The goal then restarts from the next
    /// state, from the measured state, as after an intervention. Each (goal, T_F) is tried
    /// once; one that can no longer be met (T_F too close) is left alone. Returns whether it
    /// took the goal; a reference that fails its checks is refused (`Err`) and changes nothing.
    pub fn on_reference(&mut self, t: &TrajectoryMsg) -> Result<bool, MsgError> {
        t.validate()?;
        if self.goal.is_some() || self.latest.is_none() || t.goal_id == 0 {
            return Ok(false);
        }
        let key = (t.goal_id, t.goal_t_f.to_bits());
        if self.reference_tried == Some(key) {
            return Ok(false);
        }
        self.reference_tried = Some(key);
        let req = GoalRequest {
            id: t.goal_id,
            q_f: t.goal_q,
            t_f: t.goal_t_f,
        };
        match self.check_goal(&req) {
            Ok(()) => {
                tracing::info!(
                    goal_id = req.id,
                    t_f = req.t_f,
                    "goal in force taken from the shaper's reference (the planner started again)"
                );
                self.accept_goal(&req);
                Ok(true)
            }
            Err(reason) => {
                tracing::info!(
                    goal_id = req.id,
                    %reason,
                    "the shaper's goal in force cannot be taken up again"
                );
                Ok(false)
            }
        }
    }

    fn check_goal(&mut self, req: &GoalRequest) -> Result<(), String> {
        req.validate().map_err(|e| e.to_string())?;
        let lim = *self.mpc.planner().limits();
        for i in 0..NJ {
            let q = req.q_f[i];
            if !(q >= lim.q_min[i] && q <= lim.q_max[i]) {
                let v = LimitViolation {
                    joint: i + 1,
                    kind: LimitKind::Position,
                    value: q,
                    lower: lim.q_min[i],
                    upper: lim.q_max[i],
                };
                return Err(format!("goal.q_f: {v}"));
            }
        }
        let now = self.now();
        let earliest = now + self.cfg.delay + self.cfg.min_remaining;
        if !(req.t_f > earliest) {
            return Err(format!(
                "goal.t_f = {} s must be after now + delay + min_remaining = {now} + {} + {} = \
                 {earliest} s",
                req.t_f, self.cfg.delay, self.cfg.min_remaining
            ));
        }
        // With a state to start from (and no person guiding the arm), the first solve decides.
        if let (Some(s), false) = (self.latest, self.suspended) {
            let x0 = self.measured(&s);
            let t_k = s.time + self.cfg.delay;
            let d = self.cfg.delay;
            let x0 = JointState {
                q: std::array::from_fn(|i| x0.q[i] + x0.dq[i] * d),
                ..x0
            };
            self.mpc
                .planner_mut()
                .plan(&x0, &req.q_f, t_k, req.t_f, &mut self.trial)
                .map_err(|e| format!("goal: {e}"))?;
        }
        Ok(())
    }

    /// The measured state a (re)start plans from: q and q̇ measured (q̇ = 0 when every joint is
    /// slower than `rest_speed`; otherwise clamped into the planning box), q̈ = 0.
    fn measured(&self, s: &StateMsg) -> JointState {
        let at_rest = s.dq.iter().all(|v| v.abs() < self.cfg.rest_speed);
        let lim = self.mpc.planner().limits();
        let dq = if at_rest {
            [0.0; NJ]
        } else {
            std::array::from_fn(|i| {
                let m = lim.dq_max[i] * (1.0 - 1e-6);
                s.dq[i].clamp(-m, m)
            })
        };
        JointState {
            q: s.q,
            dq,
            ddq: [0.0; NJ],
        }
    }

    /// Takes one mode event (drained from `mode`); it applies at the first state sample whose
    /// tick is after the event's. The supervisor publishes the event of tick `k` while this
    /// planner may still be answering state `k` (both follow state `k`), so state `k` is always
    /// answered in the mode before, whichever of the two arrives first: in lockstep the replan
    /// that resumes the goal answers state `k + 1` in every run. A bad or stale one, or one that
    /// finds the queue of events ahead of the state full, is refused (`Err`).
    pub fn on_mode(&mut self, ev: &ModeEvent) -> Result<(), MsgError> {
        ev.validate()?;
        self.mode_order.accept("mode", ev.tick)?;
        let queued = match self.modes.iter_mut().find(|m| m.is_none()) {
            Some(slot) => {
                *slot = Some(*ev);
                Ok(())
            }
            None => Err(MsgError::Invalid {
                msg: "mode",
                field: "tick",
                detail: format!("queue full ({MODE_QUEUE} events ahead of the state)"),
            }),
        };
        // Before any state (or for a tick already seen: it is for the next state), apply now.
        if self.latest.is_none_or(|s| ev.tick <= s.tick) {
            self.apply_modes(self.latest.map_or(u64::MAX, |s| s.tick.saturating_add(1)));
        }
        queued
    }

    /// Applies the queued mode events of the ticks before `before`, oldest first.
    fn apply_modes(&mut self, before: u64) {
        loop {
            // The oldest due event first.
            let next = self
                .modes
                .iter()
                .enumerate()
                .filter_map(|(i, m)| m.filter(|e| e.tick < before).map(|e| (i, e)))
                .min_by_key(|(_, e)| e.tick);
            let Some((i, ev)) = next else { return };
            self.modes[i] = None;
            let admittance = ev.mode == Mode::Admittance as u32;
            if admittance && !self.suspended {
                self.suspended = true;
                self.status_dirty = true;
                tracing::info!(tick = ev.tick, "admittance: replanning suspended");
            } else if !admittance && self.suspended {
                self.suspended = false;
                self.status_dirty = true;
                if self.goal.is_some() && self.phase != PlannerState::Idle {
                    self.start_pending = true;
                    self.phase = PlannerState::Pending;
                }
                tracing::info!(
                    tick = ev.tick,
                    "trajectory mode: replanning from the measured state to the same goal and T_F"
                );
            }
        }
    }

    /// Checks a state sample and makes it the latest, with the mode events of the ticks before
    /// it; a bad one is refused (`Err`) and changes nothing. Then [`PlannerNode::answer`] it.
    pub fn take_state(&mut self, s: &StateMsg) -> Result<(), MsgError> {
        self.accept_state(s)?;
        self.latest = Some(*s);
        self.last_tick = s.tick;
        self.apply_modes(s.tick);
        Ok(())
    }

    /// Handles one state sample: [`PlannerNode::take_state`], then what to publish for it as
    /// for the newest waiting ([`PlannerNode::answer`]). A bad sample is refused (`Err`) and
    /// changes nothing.
    pub fn on_state(&mut self, s: &StateMsg) -> Result<Output, MsgError> {
        self.take_state(s)?;
        Ok(self.answer(s, false))
    }

    /// What to publish for state `s`, just taken ([`PlannerNode::take_state`]); `newer_waiting`:
    /// another state is already queued behind it. In realtime such a state gets no replan and
    /// no status (counted in [`PlannerNode::skipped`]): the newest one replans, the [`Mpc`]
    /// skipping the slots whose deployment has passed, so a planner that once fell behind
    /// replans from the newest state instead of working through a backlog of stale ones (with a
    /// replan on every tick it would never catch up). Its tick was taken all the same (a bridge
    /// restart at tick 0 is seen) with the mode events due. Lockstep never has a backlog (the
    /// bridge waits for the acknowledgement of every state): there every state is answered.
    /// Otherwise: (re)starts the goal or runs a due replan.
    pub fn answer(&mut self, s: &StateMsg, newer_waiting: bool) -> Output {
        if !self.lockstep && newer_waiting {
            self.skipped += 1;
            return Output::default();
        }
        let mut out = Output::default();
        let mut replanned = false;
        if !self.suspended {
            if self.start_pending {
                self.start_pending = false;
                if let Some(g) = self.goal {
                    replanned = true;
                    out.plan = self.start(s, g);
                }
            } else if self.phase == PlannerState::Active {
                let x = self.measured(s);
                let first = self.mpc.plan_in_force().is_none();
                if let Some(ev) = self.mpc.on_state(s.tick, s.time, &x) {
                    replanned = true;
                    out.plan = self.replanned(s, &ev, first);
                }
            }
            if self.phase == PlannerState::Active && self.mpc.is_done() {
                self.phase = PlannerState::Finishing;
                tracing::info!(tick = s.tick, replans = self.replans, "last replan done");
            }
            if let Some(g) = self.goal {
                if self.phase == PlannerState::Finishing && s.time >= g.t_f - 1e-9 {
                    self.phase = PlannerState::Idle;
                    tracing::info!(goal_id = g.id, tick = s.tick, "T_F reached");
                }
            }
        }

        let status = self.status();
        let sig = Self::signature(&status);
        if self.lockstep || replanned || self.status_dirty || self.last_signature != Some(sig) {
            self.status_dirty = false;
            self.last_signature = Some(sig);
            out.status = Some(status);
        }
        out
    }

    fn accept_state(&mut self, s: &StateMsg) -> Result<(), MsgError> {
        s.validate()?;
        let new_session = self.session.check("state", s.session)? == SessionChange::New;
        let clock_restart = s.tick == 0 && self.state_order.last().is_some_and(|t| t > 0);
        if new_session || clock_restart {
            // A bridge started again (a new session; its clock continues, or starts at 0):
            // nothing planned for the old one applies; the goal restarts from the measured
            // state, as after an intervention.
            tracing::info!(
                last = self.state_order.last(),
                tick = s.tick,
                session = s.session,
                "a new bridge session: restarting the goal from the measured state"
            );
            self.state_order.reset();
            if self.goal.is_some() && self.phase != PlannerState::Idle {
                self.start_pending = true;
                self.phase = PlannerState::Pending;
                self.mpc.clear();
            }
        }
        self.state_order.accept("state", s.tick)?;
        self.session.heard(s.session);
        Ok(())
    }

    /// First plan of a goal (or after an intervention): from the measured state at `s`,
    /// deployed δ later, with a fresh schedule. If T_F is too close, reports it and holds.
    fn start(&mut self, s: &StateMsg, g: Goal) -> Option<PlanMsg> {
        let x = self.measured(s);
        let remaining = g.t_f - (s.time + self.cfg.delay);
        let started = if remaining < self.cfg.min_remaining {
            Err(format!(
                "T_F - t_k = {remaining:.3} s is below min_remaining = {} s",
                self.cfg.min_remaining
            ))
        } else {
            self.mpc
                .set_goal(g.q_f, g.t_f, s.time)
                .map_err(|e| e.to_string())
        };
        if let Err(e) = started {
            self.mpc.clear();
            self.failures += 1;
            self.last_error = Text::new(&format!("cannot (re)start goal {}: {e}; holding", g.id));
            self.phase = PlannerState::Finishing;
            tracing::warn!(goal_id = g.id, tick = s.tick, error = %e, "T_F too close to plan: holding the measured position");
            let mut hold = Plan::hold(s.q, s.time + self.cfg.delay);
            hold.state_tick = s.tick;
            self.last_plan = Some(hold);
            return Some(PlanMsg {
                session: s.session,
                goal_id: g.id,
                deploy_tick: s.tick + self.cfg.delay_ticks() as u64,
                next_deploy_tick: NO_TICK,
                status: PlanStatus::Solved as u32,
                closed_loop: 1,
                solve_time_us: 0.0,
                cost: 0.0,
                plan: hold,
            });
        }
        self.phase = PlannerState::Active;
        self.next_index = 0;
        match self.mpc.on_state(s.tick, s.time, &x) {
            Some(ev) => self.replanned(s, &ev, true),
            None => None,
        }
    }

    /// Turns a replan's outcome into the plan message; `first`: the initial state was the
    /// measured one (no plan in force for this goal yet).
    fn replanned(&mut self, s: &StateMsg, ev: &ReplanEvent, first: bool) -> Option<PlanMsg> {
        let goal_id = self.goal.map_or(0, |g| g.id);
        let sched = self.mpc.schedule()?;
        self.next_index = ev.index + 1;
        let next_deploy_tick = if self.next_index < sched.count() {
            deploy_tick(sched.deploy_time(self.next_index))
        } else {
            NO_TICK
        };
        let closed_loop = first || self.cfg.initial_state == InitialStateMode::Closed;
        let deploy = deploy_tick(ev.t_k);
        match ev.result {
            Ok(info) => {
                let plan = *self.mpc.plan_in_force()?;
                self.replans += 1;
                self.last_plan = Some(plan);
                tracing::debug!(
                    tick = s.tick,
                    index = ev.index,
                    deploy,
                    solve_time_us = info.solve_time_us,
                    "replan"
                );
                Some(PlanMsg {
                    session: s.session,
                    goal_id,
                    deploy_tick: deploy,
                    next_deploy_tick,
                    status: PlanStatus::Solved as u32,
                    closed_loop: closed_loop as u32,
                    solve_time_us: info.solve_time_us,
                    cost: info.cost,
                    plan,
                })
            }
            Err(e) => {
                self.failures += 1;
                self.last_error = Text::new(&format!("replan {} (tick {}): {e}", ev.index, s.tick));
                tracing::warn!(
                    tick = s.tick,
                    index = ev.index,
                    status = e.status(),
                    error = %e,
                    failures = self.failures,
                    "replan failed; the plan in force stays"
                );
                self.kept_previous(s.session, goal_id, deploy, next_deploy_tick, closed_loop)
            }
        }
    }

    fn kept_previous(
        &self,
        session: u64,
        goal_id: u64,
        deploy_tick: u64,
        next_deploy_tick: u64,
        closed_loop: bool,
    ) -> Option<PlanMsg> {
        let plan = self.last_plan?;
        Some(PlanMsg {
            session,
            goal_id,
            deploy_tick,
            next_deploy_tick,
            status: PlanStatus::KeptPrevious as u32,
            closed_loop: closed_loop as u32,
            solve_time_us: 0.0,
            cost: 0.0,
            plan,
        })
    }
}

/// What the loop does after a pass over its inputs ([`Announce::after_pass`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pass {
    /// The first states arrived: log "state flowing".
    pub first_state: bool,
    /// Send the status again: a subscriber that joined late gets it (iceoryx2 delivers
    /// history on a send), and a bridge started again learns the newest tick this planner saw.
    pub resend: bool,
    /// Log "waiting for state".
    pub log_waiting: bool,
}

/// When the planner announces its status while no states flow, and when it says that it
/// waits. Until states flow, every pass re-announces (a lockstep bridge with `wait_for_planner`
/// waits for exactly this); once states stopped (the bridge died or stalls) for
/// [`RESEND_PERIOD`], every [`RESEND_PERIOD`], so that a bridge started again continues the
/// stack's clock after the status's `tick`. "waiting" at most every [`IDLE_PERIOD`].
#[derive(Debug, Clone, Copy)]
pub struct Announce {
    seen_state: bool,
    last_state: Instant,
    last_idle: Instant,
    last_resend: Instant,
}

impl Announce {
    /// Nothing seen yet, at `now` (the start).
    pub fn new(now: Instant) -> Self {
        Announce {
            seen_state: false,
            last_state: now,
            last_idle: now,
            last_resend: now,
        }
    }

    /// A pass at `now` took states (`got`) or none.
    pub fn after_pass(&mut self, got: bool, now: Instant) -> Pass {
        let mut pass = Pass::default();
        if got {
            self.last_state = now;
            pass.first_state = !std::mem::replace(&mut self.seen_state, true);
            return pass;
        }
        if self.seen_state {
            let due = |t: Instant| now.duration_since(t) >= RESEND_PERIOD;
            if !(due(self.last_state) && due(self.last_resend)) {
                return pass;
            }
            self.last_resend = now;
        }
        pass.resend = true;
        if now.duration_since(self.last_idle) >= IDLE_PERIOD {
            self.last_idle = now;
            pass.log_waiting = true;
        }
        pass
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_msgs::ModeReason;
    use unstuck_testkit::build;

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
    const QF: [f64; NJ] = [0.3, -0.6, 0.0, -2.1, 0.0, 1.8, 0.3];

    fn at(tick: u64, q: [f64; NJ]) -> StateMsg {
        build::state(tick).q(q).build()
    }

    fn goal(id: u64, q_f: [f64; NJ], t_f: f64) -> GoalRequest {
        build::goal_request(id).q_f(q_f).t_f(t_f).build()
    }

    /// An operator's switch at `tick` to `mode` from the other one.
    fn ev(tick: u64, mode: Mode) -> ModeEvent {
        build::mode_event(tick)
            .to(mode)
            .reason(ModeReason::OperatorRequest)
            .build()
    }

    fn reject(n: &mut PlannerNode, g: GoalRequest) -> String {
        let before = n.status();
        let r = n.on_goal(&g);
        assert_eq!(r.goal_status().unwrap(), GoalStatus::Rejected);
        assert_eq!(n.status(), before, "a rejected goal changes nothing");
        r.reason.as_str().to_string()
    }

    #[test]
    fn goals_are_checked_and_rejections_change_nothing() {
        let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
        assert_eq!(n.state(), PlannerState::Idle);
        assert_eq!(
            reject(&mut n, goal(0, QF, 2.0)),
            "goal.id: must be non-zero"
        );
        let mut q = QF;
        q[6] = f64::INFINITY;
        assert_eq!(
            reject(&mut n, goal(1, q, 2.0)),
            "goal.q_f[7]: inf is not a finite number"
        );
        let mut q = QF;
        q[3] = 0.5;
        let e = reject(&mut n, goal(1, q, 2.0));
        assert!(
            e.starts_with("goal.q_f: joint 4 q = 0.5 rad is outside"),
            "{e}"
        );
        let e = reject(&mut n, goal(1, QF, 0.07));
        assert_eq!(
            e,
            "goal.t_f = 0.07 s must be after now + delay + min_remaining = 0 + 0.02 + 0.05 = \
             0.07 s"
        );
        // Accepted before any state: Pending, no plan yet.
        let r = n.on_goal(&goal(5, QF, 2.0));
        assert_eq!(r.goal_status().unwrap(), GoalStatus::Accepted);
        assert_eq!(n.state(), PlannerState::Pending);
        assert_eq!(n.take_status_change().unwrap().goal_id, 5);
        assert!(n.take_status_change().is_none());

        // The first state starts the goal: a plan deployed δ later, from the measured state.
        let out = n.on_state(&at(0, Q0)).unwrap();
        let p = out.plan.expect("first plan");
        assert_eq!((p.deploy_tick, p.next_deploy_tick), (20, 120));
        assert_eq!(p.plan.q.map(|r| r[0]), Q0);
        assert_eq!(out.status.unwrap().tick, 0);
        assert_eq!(n.state(), PlannerState::Active);

        // While running: a goal the first solve finds infeasible names the joint and limit.
        let s = n.on_state(&at(1, Q0)).unwrap();
        assert!(s.plan.is_none());
        let mut far = QF;
        far[0] = 2.5;
        let e = reject(&mut n, goal(6, far, 0.3));
        assert!(
            e.starts_with("goal: infeasible: joint 1 cannot reach"),
            "{e}"
        );
        assert_eq!(n.status().goal_id, 5);
        // Too late relative to the latest state.
        let e = reject(&mut n, goal(6, QF, 0.071));
        assert!(
            e.contains("now + delay + min_remaining = 0.001 + 0.02 + 0.05"),
            "{e}"
        );
        assert_eq!(n.rejected_goals(), 6);
        // The same request again is accepted without a restart; a new one replaces the goal.
        assert_eq!(
            n.on_goal(&goal(5, QF, 2.0)).goal_status().unwrap(),
            GoalStatus::Accepted
        );
        assert_eq!(n.state(), PlannerState::Active);
        n.on_goal(&goal(9, Q0, 3.0));
        assert_eq!(n.state(), PlannerState::Pending);
        let p = n
            .on_state(&at(2, QF))
            .unwrap()
            .plan
            .expect("plan of the new goal");
        assert_eq!((p.goal_id, p.deploy_tick), (9, 22));
    }

    #[test]
    fn a_flood_of_bad_goals_is_answered_and_counted_and_logged_once_a_second() {
        let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
        n.on_state(&at(5, Q0)).unwrap();
        let mut bad = goal(1, QF, 4.0);
        bad.q_f[2] = f64::NAN;
        for _ in 0..1000 {
            assert!(reject(&mut n, bad).contains("goal.q_f[3]: NaN"));
        }
        assert_eq!(n.rejected_goals(), 1000);
        // One warning went out; the limiter holds back the rest of the second.
        assert_eq!(n.warn_goal.allow(), None);
    }

    #[test]
    fn a_flood_of_mode_events_ahead_of_the_state_is_refused_beyond_the_queue() {
        let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
        n.on_state(&at(5, Q0)).unwrap();
        let ev = |tick| {
            build::mode_event(tick)
                .mode(Mode::Trajectory)
                .previous(Mode::Trajectory)
                .reason(ModeReason::OperatorRequest)
                .build()
        };
        let refused: Vec<String> = (0..1000)
            .filter_map(|k| n.on_mode(&ev(100 + k)).err())
            .map(|e| e.to_string())
            .collect();
        assert_eq!(refused.len(), 1000 - MODE_QUEUE);
        assert_eq!(
            refused[0],
            format!("mode.tick: queue full ({MODE_QUEUE} events ahead of the state)")
        );
        // The queued ones apply at their ticks; the refused ones were never queued.
        n.on_state(&at(100 + MODE_QUEUE as u64, Q0)).unwrap();
        assert!(n.modes.iter().all(Option::is_none));
    }

    #[test]
    fn bad_states_and_modes_are_dropped() {
        let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
        n.on_state(&at(5, Q0)).unwrap();
        let before = n.status();
        let mut bad = at(6, Q0);
        bad.dq[1] = f64::NAN;
        assert!(n.on_state(&bad).is_err());
        assert!(n.on_state(&at(5, Q0)).is_err(), "repeated tick");
        assert!(n.on_state(&at(3, Q0)).is_err(), "stale tick");
        assert_eq!(n.status(), before);
        let mut ev = build::mode_event(6).with(|m| m.mode = 9).build();
        assert!(n.on_mode(&ev).is_err());
        ev.mode = Mode::Admittance as u32;
        n.on_mode(&ev).unwrap();
        assert!(n.on_mode(&ev).is_err(), "same tick again");
        // Takes effect after its tick: state 6 is answered in the mode before.
        assert_eq!(n.state(), PlannerState::Idle);
        n.on_state(&at(6, Q0)).unwrap();
        assert_eq!(n.state(), PlannerState::Idle);
        n.on_state(&at(7, Q0)).unwrap();
        assert_eq!(n.state(), PlannerState::Suspended);
    }

    #[test]
    fn a_mode_event_applies_from_the_state_after_its_tick_whether_it_comes_before_or_after_it() {
        // The supervisor publishes the event of tick k while the planner may be answering state
        // k: both orders answer alike. Admittance at a replan slot, back to trajectory at 250.
        let run = |event_first: bool| {
            let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
            n.on_goal(&goal(1, QF, 5.0));
            let mut answers = Vec::new();
            for k in 0..=400 {
                let e = match k {
                    100 => Some(ev(100, Mode::Admittance)),
                    250 => Some(ev(250, Mode::Trajectory)),
                    _ => None,
                };
                if let (true, Some(e)) = (event_first, &e) {
                    n.on_mode(e).unwrap();
                }
                let out = n.on_state(&at(k, Q0)).unwrap();
                answers.push((out.plan.map(|p| (p.deploy_tick, p.plan)), n.state()));
                if let (false, Some(e)) = (event_first, &e) {
                    n.on_mode(e).unwrap();
                }
            }
            answers
        };
        let (early, late) = (run(true), run(false));
        assert_eq!(early, late);
        let deploy = |k: usize| late[k].0.map(|(d, _)| d);
        assert_eq!(
            deploy(100),
            Some(120),
            "the slot at the switch is replanned"
        );
        assert_eq!(late[101].1, PlannerState::Suspended);
        assert_eq!(deploy(250), None);
        assert_eq!(deploy(251), Some(271), "the goal resumes from state 251");
    }

    #[test]
    fn restart_too_close_to_tf_holds_and_reports() {
        let mut n = PlannerNode::new(PlannerConfig::default(), true).unwrap();
        n.on_goal(&goal(1, QF, 0.5));
        n.on_state(&at(0, Q0)).unwrap();
        n.on_mode(&ev(10, Mode::Admittance)).unwrap();
        for k in 1..=460 {
            n.on_state(&at(k, Q0)).unwrap();
        }
        assert_eq!(n.state(), PlannerState::Suspended);
        n.on_mode(&ev(460, Mode::Trajectory)).unwrap();
        let out = n.on_state(&at(461, Q0)).unwrap();
        let p = out.plan.expect("a hold plan");
        assert_eq!(p.next_deploy_tick, NO_TICK);
        assert!(p.plan.dq.iter().flatten().all(|&v| v == 0.0));
        assert_eq!(p.plan.q.map(|r| r[0]), Q0);
        let st = out.status.unwrap();
        assert_eq!(st.failures, 1);
        assert!(
            st.last_error.as_str().contains("holding"),
            "{}",
            st.last_error
        );
        assert_eq!(n.state(), PlannerState::Finishing);
    }

    #[test]
    fn the_status_is_announced_until_states_flow_and_again_once_they_stop() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + std::time::Duration::from_millis(ms);
        let mut a = Announce::new(t0);
        // No state yet: every pass re-announces; "waiting" every IDLE_PERIOD.
        let p = a.after_pass(false, at(20));
        assert!(p.resend && !p.log_waiting && !p.first_state);
        let idle = IDLE_PERIOD.as_millis() as u64;
        assert!(a.after_pass(false, at(idle)).log_waiting);
        assert!(!a.after_pass(false, at(idle + 20)).log_waiting);
        // States flow: the first pass says so, none re-announces.
        assert_eq!(
            a.after_pass(true, at(3000)),
            Pass {
                first_state: true,
                ..Pass::default()
            }
        );
        assert_eq!(a.after_pass(true, at(3001)), Pass::default());
        // States stopped: nothing until RESEND_PERIOD, then every RESEND_PERIOD.
        let resend = RESEND_PERIOD.as_millis() as u64;
        assert_eq!(a.after_pass(false, at(3001 + resend - 1)), Pass::default());
        let p = a.after_pass(false, at(3001 + resend));
        assert!(
            p.resend && !p.log_waiting,
            "{p:?}: waiting was logged at {idle} ms"
        );
        assert!(!a.after_pass(false, at(3001 + resend + 20)).resend);
        assert!(a.after_pass(false, at(3001 + 2 * resend)).resend);
        let p = a.after_pass(false, at(2 * idle + 2 * resend + 100));
        assert!(p.resend && p.log_waiting, "{p:?}");
        // States again: no second "state flowing".
        assert!(!a.after_pass(true, at(5000)).first_state);
    }

    fn every_tick() -> PlannerConfig {
        PlannerConfig {
            metaperiod: 0.001,
            delay: 0.001,
            ..PlannerConfig::default()
        }
    }

    /// The state at tick `k` on the plan: q and q̇ of `p` at `k` ms.
    fn on_plan(k: u64, p: &Plan) -> StateMsg {
        let x = p.sample(k as f64 * TICK);
        build::state(k).q(x.q).dq(x.dq).build()
    }

    #[test]
    fn one_tick_metaperiod_replans_on_every_state_and_hands_over_without_a_gap() {
        let mut n = PlannerNode::new(every_tick(), true).unwrap();
        let t_f = 0.4;
        assert_eq!(
            n.on_goal(&goal(1, QF, t_f)).goal_status().unwrap(),
            GoalStatus::Accepted
        );
        let mut plan = Plan::hold(Q0, 0.0);
        let mut last_deploy = None;
        let mut replans = 0;
        for k in 0..500 {
            let out = n.on_state(&on_plan(k, &plan)).expect("state accepted");
            let status = out.status.expect("lockstep: every state acknowledged");
            assert_eq!(status.tick, k);
            assert_eq!((status.metaperiod_ticks, status.delay_ticks), (1, 1));
            if let Some(p) = out.plan {
                // Each replan answers the state it read and deploys one tick later, the next
                // one tick after that: the plan in force changes every tick, no tick without.
                assert_eq!(p.status().unwrap(), PlanStatus::Solved, "tick {k}");
                assert_eq!(p.deploy_tick, k + 1);
                assert_eq!(p.plan.state_tick, k);
                assert_eq!(p.closed_loop, 1);
                if let Some(d) = last_deploy {
                    assert_eq!(p.deploy_tick, d + 1, "tick {k}: no gap");
                }
                assert!(p.next_deploy_tick == k + 2 || p.next_deploy_tick == NO_TICK);
                last_deploy = Some(p.deploy_tick);
                plan = p.plan;
                replans += 1;
                assert_eq!(status.replans, replans);
            }
        }
        let st = n.status();
        assert_eq!(st.failures, 0, "{}", st.last_error);
        // A replan on every state from tick 0 while T_F − t_k ≥ min_remaining: t_k from
        // 1 ms to 350 ms.
        assert_eq!(replans, 350);
        assert_eq!(last_deploy, Some(350));
        assert_eq!(n.state(), PlannerState::Idle, "T_F reached");
        let end = plan.sample(t_f);
        for (i, (q, qf)) in end.q.iter().zip(QF).enumerate() {
            assert!((q - qf).abs() < 1e-9, "joint {}", i + 1);
        }
    }

    #[test]
    fn a_realtime_backlog_replans_from_the_newest_state_only() {
        let mut n = PlannerNode::new(every_tick(), false).unwrap();
        n.on_goal(&goal(1, QF, 1.0));
        let first = n.on_state(&at(0, Q0)).unwrap().plan.expect("first plan");
        assert_eq!(first.deploy_tick, 1);
        // The planner fell behind: states 1..=4 are queued; 1..=3, each with a newer one
        // behind it, are taken but not answered.
        for k in 1..=3 {
            n.take_state(&on_plan(k, &first.plan)).unwrap();
            assert_eq!(n.answer(&on_plan(k, &first.plan), true), Output::default());
        }
        assert_eq!(n.skipped(), 3);
        n.take_state(&on_plan(4, &first.plan)).unwrap();
        let out = n.answer(&on_plan(4, &first.plan), false);
        let p = out.plan.expect("one replan, from the newest state");
        assert_eq!((p.deploy_tick, p.plan.state_tick), (5, 4));
        assert_eq!(n.status().replans, 2);
        // A state with a newer one behind it is checked like any other.
        assert!(
            n.take_state(&on_plan(4, &first.plan)).is_err(),
            "repeated tick"
        );
        // A bridge restart (tick 0) seen in a skipped state restarts the goal.
        n.take_state(&at(0, Q0)).unwrap();
        assert_eq!(n.answer(&at(0, Q0), true), Output::default());
        assert_eq!(n.state(), PlannerState::Pending);
        let p = n.on_state(&at(1, Q0)).unwrap().plan.expect("restart plan");
        assert_eq!((p.deploy_tick, p.plan.state_tick), (2, 1));
    }

    #[test]
    fn realtime_status_only_on_changes_and_slots() {
        let mut n = PlannerNode::new(PlannerConfig::default(), false).unwrap();
        assert!(
            n.on_state(&at(0, Q0)).unwrap().status.is_some(),
            "first state"
        );
        assert!(n.on_state(&at(1, Q0)).unwrap().status.is_none());
        n.on_goal(&goal(1, QF, 2.0));
        assert!(n.take_status_change().is_some());
        let out = n.on_state(&at(2, Q0)).unwrap();
        assert!(out.plan.is_some() && out.status.is_some());
        let mut published = 0;
        for k in 3..=400 {
            if n.on_state(&at(k, Q0)).unwrap().status.is_some() {
                published += 1;
            }
        }
        // Slots at 102, 202, 302.
        assert_eq!(published, 3);
    }

    /// The shaper's reference while it follows plan `goal_id` to `q_f` at `t_f`.
    fn reference(tick: u64, goal_id: u64, q_f: [f64; NJ], t_f: f64) -> TrajectoryMsg {
        build::trajectory(tick)
            .goal_id(goal_id)
            .q_mpc(Q0)
            .jacobian_rank(6)
            .goal_q(q_f)
            .goal_t_f(t_f)
            .build()
    }

    #[test]
    fn a_restarted_planner_takes_the_goal_in_force_from_the_shaper() {
        // Started again at 1.5 s of a motion to QF at T_F = 4 s.
        let mut n = PlannerNode::new(PlannerConfig::default(), false).unwrap();
        assert!(
            !n.on_reference(&reference(1499, 7, QF, 4.0)).unwrap(),
            "no state yet: no time"
        );
        let mut s = at(1500, Q0);
        s.time = 1.5;
        n.on_state(&s).unwrap();
        assert!(
            !n.on_reference(&reference(1500, 0, QF, 4.0)).unwrap(),
            "no plan in force"
        );
        assert!(n.on_reference(&reference(1500, 7, QF, 4.0)).unwrap());
        assert_eq!(n.state(), PlannerState::Pending);
        assert_eq!(
            (n.status().goal_id, n.status().goal_q, n.status().t_f),
            (7, QF, 4.0)
        );
        // The next state starts it from the measured state: a plan for goal 7 ending at T_F.
        let mut s = at(1501, Q0);
        s.time = 1.501;
        let out = n.on_state(&s).unwrap();
        let plan = out.plan.expect("the goal restarts at once");
        assert_eq!(plan.goal_id, 7);
        assert!((plan.plan.t_f - 4.0).abs() < 1e-9);
        for (q, qf) in plan.plan.q.iter().zip(QF) {
            assert!((q[unstuck_msgs::KNOTS - 1] - qf).abs() < 1e-9);
        }
        // With a goal in force, references change nothing.
        assert!(!n.on_reference(&reference(1501, 8, Q0, 5.0)).unwrap());
        assert_eq!(n.status().goal_id, 7);

        // Too close to T_F: left alone, and tried only once.
        let mut n = PlannerNode::new(PlannerConfig::default(), false).unwrap();
        let mut s = at(3990, Q0);
        s.time = 3.99;
        n.on_state(&s).unwrap();
        assert!(!n.on_reference(&reference(3990, 7, QF, 4.0)).unwrap());
        assert!(!n.on_reference(&reference(3991, 7, QF, 4.0)).unwrap());
        assert_eq!(n.state(), PlannerState::Idle);
        assert_eq!(
            n.rejected_goals(),
            0,
            "not a client's goal: nothing refused"
        );
    }

    #[test]
    fn bad_references_are_counted_and_change_nothing() {
        let mut n = PlannerNode::new(PlannerConfig::default(), false).unwrap();
        let mut s = at(1500, Q0);
        s.time = 1.5;
        n.on_state(&s).unwrap();
        let mut bad = reference(1500, 7, QF, 4.0);
        bad.goal_q[2] = f64::NAN;
        assert!(n.on_reference(&bad).is_err());
        bad.goal_q[2] = 0.0;
        bad.dq_ref[0] = 1e6;
        assert!(n.on_reference(&bad).is_err());
        assert_eq!(n.state(), PlannerState::Idle);
        // With a goal in force a bad one is refused too (it is read all the same).
        assert!(n.on_reference(&reference(1500, 7, QF, 4.0)).unwrap());
        assert!(n.on_reference(&bad).is_err());
    }
}
