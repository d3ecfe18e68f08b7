//! [`Shaper`]: the 1 kHz reference q̇_ref = q̇_MPC + q̇_NS (eqs. 16–19), no transport.

use unstuck_model::{align_sign, ArmModel, JointVec, NullSpace};
use unstuck_msgs::{
    Mode, ModeEvent, MsgError, PlanMsg, PlanStatus, SessionChange, SessionWatch, StateMsg,
    TickOrder, TrajectoryMsg, HORIZON, NJ, NO_TICK, TICK,
};
use unstuck_trajectory::{Plan, KNOTS};

use crate::config::{NullspaceProfile, Qa, ShaperConfig, STILL_JOINT};
use crate::profile::{Outlook, Sustained, TickInput};

/// Plans kept for later deployment ticks. The planner publishes one plan a planning delay ahead
/// of its deployment, so one or two wait at a time; eight leave room for a burst.
pub const PLAN_QUEUE: usize = 8;

/// Counters of what the shaper did, since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShaperStats {
    /// States answered.
    pub ticks: u64,
    /// Plans accepted into the queue.
    pub plans_received: u64,
    /// Plans that became the plan in force.
    pub plans_adopted: u64,
    /// Queued plans superseded by a later one before their deployment tick was reached.
    pub plans_superseded: u64,
    /// Queued plans dropped because the queue was full.
    pub queue_overflows: u64,
    /// Goals whose motion started (first plan deployed).
    pub goals_started: u64,
    /// Direction reversals of the `"sustained"` null-space profile, over all goals.
    pub nullspace_reversals: u64,
}

#[derive(Debug, Clone, Copy)]
struct InForce {
    goal_id: u64,
    deploy_tick: u64,
    plan: Plan,
}

/// The null-space motion of one goal (eq. 18, or the `"sustained"` profile).
#[derive(Debug, Clone, Copy)]
struct GoalMotion {
    goal_id: u64,
    /// Deployment time of the goal's first plan (s).
    t_start: f64,
    /// The sine's period T (s) for `"paper"`; T_F − t_start for `"sustained"`.
    period: f64,
    /// Length of the window (s) from t_start: for `"paper"` the whole periods of the sine that
    /// fit into [t_start, T_F] (one period when T is longer than that), for `"sustained"`
    /// T_F − t_start; ≤ 0 means no null-space window.
    window: f64,
    /// q̇_a of eq. (17).
    qa: JointVec,
    /// The `"sustained"` profile's state.
    sustained: Sustained,
}

/// What the goal's first plan tells about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalStart {
    /// Goal id.
    pub goal_id: u64,
    /// t_start (s).
    pub t_start: f64,
    /// Sine period T (s).
    pub period: f64,
    /// Length of the null-space window (s).
    pub window: f64,
    /// q̇_a in use.
    pub qa: [f64; NJ],
}

/// The shaper (protocol step 2): fed the plans it receives and each state, it answers each
/// state with a [`TrajectoryMsg`].
#[derive(Debug, Clone)]
pub struct Shaper {
    panda: ArmModel,
    config: ShaperConfig,
    period_ticks: u64,
    queue: [Option<PlanMsg>; PLAN_QUEUE],
    plan_order: TickOrder,
    state_order: TickOrder,
    /// Ticks of the mode events accepted.
    mode_order: TickOrder,
    in_force: Option<InForce>,
    /// `next_deploy_tick` of the plan in force.
    expected: Option<u64>,
    /// The due tick already counted as a miss.
    missed: Option<u64>,
    plan_misses: u64,
    goal: Option<GoalMotion>,
    /// The null-space unit vector in force (eq. 17) and whether one was sampled yet.
    ns_unit: JointVec,
    ns_sampled: bool,
    last_sample_tick: Option<u64>,
    rank: u32,
    admittance: bool,
    last_goal_start: Option<GoalStart>,
    stats: ShaperStats,
    /// The session of the states answered ([`StateMsg::session`]).
    session: SessionWatch,
    /// The plan's q̇_MPC ahead, refilled each tick for the `"sustained"` profile (its step 4).
    outlook: Outlook,
}

impl Shaper {
    /// A shaper with a validated config.
    pub fn new(panda: ArmModel, config: ShaperConfig) -> Result<Self, String> {
        config.validate()?;
        Ok(Shaper {
            panda,
            period_ticks: config.nullspace_period_ticks(),
            config,
            queue: [None; PLAN_QUEUE],
            plan_order: TickOrder::new(),
            state_order: TickOrder::new(),
            mode_order: TickOrder::new(),
            in_force: None,
            expected: None,
            missed: None,
            plan_misses: 0,
            goal: None,
            ns_unit: JointVec::zeros(),
            ns_sampled: false,
            last_sample_tick: None,
            rank: 0,
            admittance: false,
            last_goal_start: None,
            stats: ShaperStats::default(),
            session: SessionWatch::new(),
            outlook: Outlook::still(0.0),
        })
    }

    /// The config in use.
    pub fn config(&self) -> &ShaperConfig {
        &self.config
    }

    /// Counters since start.
    pub fn stats(&self) -> ShaperStats {
        self.stats
    }

    /// Deadline misses counted so far.
    pub fn plan_misses(&self) -> u64 {
        self.plan_misses
    }

    /// Plans waiting for their deployment tick.
    pub fn queued(&self) -> usize {
        self.queue.iter().filter(|p| p.is_some()).count()
    }

    /// The goal whose motion started last (for the service's log line), taken once.
    pub fn take_goal_start(&mut self) -> Option<GoalStart> {
        self.last_goal_start.take()
    }

    /// Checks a plan read from shared memory (`validate()`, a non-zero goal id, `t_k` matching
    /// `deploy_tick`, deploy ticks strictly increasing) and queues it for its deployment tick.
    /// A refused plan changes nothing.
    pub fn on_plan(&mut self, msg: &PlanMsg) -> Result<(), MsgError> {
        msg.validate()?;
        if let Some(session) = self.session.current().filter(|&s| s != msg.session) {
            return Err(MsgError::Invalid {
                msg: "plan",
                field: "session",
                detail: format!(
                    "{} is not the session {session} of the states answered (a plan for a \
                     bridge before)",
                    msg.session
                ),
            });
        }
        if msg.goal_id == 0 {
            return Err(MsgError::Invalid {
                msg: "plan",
                field: "goal_id",
                detail: "must be non-zero".into(),
            });
        }
        let t_deploy = msg.deploy_tick as f64 * TICK;
        if !((msg.plan.t_k - t_deploy).abs() <= 0.5 * TICK) {
            return Err(MsgError::Invalid {
                msg: "plan",
                field: "plan.t_k",
                detail: format!(
                    "{} s disagrees with deploy_tick {} ({t_deploy} s)",
                    msg.plan.t_k, msg.deploy_tick
                ),
            });
        }
        self.plan_order.accept("plan", msg.deploy_tick)?;
        let slot = match self.queue.iter().position(Option::is_none) {
            Some(i) => i,
            None => {
                // Full: the oldest deployment goes (the newer plans supersede it anyway).
                self.stats.queue_overflows += 1;
                let mut oldest = 0;
                for (i, p) in self.queue.iter().enumerate() {
                    if let (Some(p), Some(o)) = (p, &self.queue[oldest]) {
                        if p.deploy_tick < o.deploy_tick {
                            oldest = i;
                        }
                    }
                }
                oldest
            }
        };
        self.queue[slot] = Some(*msg);
        self.stats.plans_received += 1;
        Ok(())
    }

    /// A mode event read from shared memory (topic `mode`): `validate()` and a tick newer than
    /// the last event's, then [`Shaper::on_mode`]. A refused event changes nothing.
    pub fn on_mode_event(&mut self, msg: &ModeEvent) -> Result<(), MsgError> {
        let (mode, _, _) = msg.validate()?;
        self.mode_order.accept("mode", msg.tick)?;
        self.on_mode(mode);
        Ok(())
    }

    /// The supervisor's mode. In admittance the planner suspends replanning, so
    /// no plan is due: the expectation is dropped on both edges and no miss is counted in
    /// between; the planner's fresh schedule after the intervention sets a new one.
    pub fn on_mode(&mut self, mode: Mode) {
        let admittance = mode == Mode::Admittance;
        if admittance != self.admittance {
            self.expected = None;
            self.missed = None;
        }
        self.admittance = admittance;
    }

    /// Adopts the latest queued plan whose deployment tick has come.
    fn adopt(&mut self, k: u64) {
        let mut best: Option<(usize, u64)> = None;
        for (i, p) in self.queue.iter().enumerate() {
            if let Some(p) = p {
                if p.deploy_tick <= k && best.is_none_or(|(_, d)| p.deploy_tick > d) {
                    best = Some((i, p.deploy_tick));
                }
            }
        }
        let Some((b, _)) = best else { return };
        let Some(msg) = self.queue[b].take() else {
            return;
        };
        for p in self.queue.iter_mut() {
            if p.is_some_and(|q| q.deploy_tick <= k) {
                *p = None;
                self.stats.plans_superseded += 1;
            }
        }
        let status = msg.status().unwrap_or(PlanStatus::KeptPrevious);
        let keep = status == PlanStatus::KeptPrevious
            && self.in_force.is_some_and(|f| f.goal_id == msg.goal_id);
        if !keep {
            // A solved plan, or a kept one carrying a plan we do not have.
            let deploy_tick = if status == PlanStatus::Solved {
                msg.deploy_tick
            } else {
                (msg.plan.t_k / TICK).round().max(0.0) as u64
            };
            self.in_force = Some(InForce {
                goal_id: msg.goal_id,
                deploy_tick,
                plan: msg.plan,
            });
            self.stats.plans_adopted += 1;
            if self.goal.is_none_or(|g| g.goal_id != msg.goal_id) {
                self.start_goal(&msg);
            }
        }
        self.expected = (msg.next_deploy_tick != NO_TICK).then_some(msg.next_deploy_tick);
    }

    /// The goal's null-space motion starts with its first plan (t_start = its deployment).
    fn start_goal(&mut self, msg: &PlanMsg) {
        let t_start = msg.deploy_tick as f64 * TICK;
        let to_t_f = msg.plan.t_f - t_start;
        let period = match self.config.nullspace_profile {
            NullspaceProfile::Paper => self.config.sine_period.unwrap_or(to_t_f),
            NullspaceProfile::Sustained => to_t_f,
        }
        .max(0.0);
        let window = sine_window(period, to_t_f);
        let qa = match self.config.qa {
            Qa::Values(v) => JointVec::from(v),
            Qa::Auto => {
                let still = JointVec::from_fn(|i, _| {
                    let moved = (msg.plan.q[i][HORIZON] - msg.plan.q[i][0]).abs();
                    if moved < STILL_JOINT {
                        1.0
                    } else {
                        0.0
                    }
                });
                if still.iter().all(|&x| x == 0.0) {
                    JointVec::from_element(1.0)
                } else {
                    still
                }
            }
        };
        self.goal = Some(GoalMotion {
            goal_id: msg.goal_id,
            t_start,
            period,
            window,
            qa,
            sustained: Sustained::default(),
        });
        self.stats.goals_started += 1;
        self.last_goal_start = Some(GoalStart {
            goal_id: msg.goal_id,
            t_start,
            period,
            window,
            qa: qa.into(),
        });
    }

    /// Checks a state read from shared memory without accepting its tick: `validate()` and
    /// newer than the last state answered.
    pub fn check_state(&self, state: &StateMsg) -> Result<(), MsgError> {
        state.validate()?;
        if self.session.check("state", state.session)? == SessionChange::New {
            return Ok(());
        }
        let mut order = self.state_order;
        order.accept("state", state.tick)
    }

    /// A state of another session (a bridge started again): what belongs to the bridge before
    /// goes — the queued plans, the plan in force, the deadline expectation, the goal's
    /// null-space motion (the robot stopped) — and the tick orders start over. Until the
    /// planner's first plan for the new session arrives, the reference holds still.
    fn new_session(&mut self, session: u64, change: SessionChange) {
        if change == SessionChange::New {
            self.queue = [None; PLAN_QUEUE];
            self.plan_order = TickOrder::new();
            self.state_order = TickOrder::new();
            self.in_force = None;
            self.expected = None;
            self.missed = None;
            self.goal = None;
            self.ns_sampled = false;
            self.last_sample_tick = None;
        }
        self.session.heard(session);
    }

    /// Answers state `k` with trajectory `k` (protocol step 2): adopts the plan due, counts a
    /// missing one, evaluates the plan over the step k → k+1, adds null-space motion. A refused
    /// state changes nothing.
    ///
    /// q̇_MPC is the plan's *average* velocity over the step, (q_plan(t_{k+1}) − q_plan(t_k))/1 ms:
    /// the robot integrates the velocity command into its desired position (q_d += q̇·1 ms), so
    /// this makes q_d follow the plan's exact positions at every tick; q_mpc = q_plan(t_{k+1}) and
    /// ddq_mpc = q̈_plan(t_{k+1}). With no plan: zero velocity (hold), q_mpc = the measured q.
    pub fn step(&mut self, state: &StateMsg) -> Result<TrajectoryMsg, MsgError> {
        state.validate()?;
        let change = self.session.check("state", state.session)?;
        let mut order = self.state_order;
        if change == SessionChange::New {
            order = TickOrder::new();
        }
        order.accept("state", state.tick)?;
        self.new_session(state.session, change);
        self.state_order = order;
        let k = state.tick;
        let t0 = k as f64 * TICK;
        let t1 = (k + 1) as f64 * TICK;
        self.adopt(k);
        if let Some(e) = self.expected {
            if e <= k && !self.admittance && self.missed != Some(e) && self.queued() == 0 {
                self.plan_misses += 1;
                self.missed = Some(e);
            }
        }
        self.stats.ticks += 1;

        let q = JointVec::from(state.q);
        let mut out = TrajectoryMsg {
            session: state.session,
            tick: k,
            goal_id: 0,
            plan_deploy_tick: NO_TICK,
            plan_misses: self.plan_misses,
            q_mpc: state.q,
            dq_mpc: [0.0; NJ],
            ddq_mpc: [0.0; NJ],
            dq_ns: [0.0; NJ],
            dq_ref: [0.0; NJ],
            ns_unit: self.ns_unit.into(),
            ns_scale: 0.0,
            jacobian_rank: self.rank,
            nullspace_on: 0,
            goal_q: state.q,
            goal_t_f: 0.0,
        };
        let mut jerk = [0.0; NJ];
        if let Some(f) = &self.in_force {
            out.goal_id = f.goal_id;
            out.plan_deploy_tick = f.deploy_tick;
            out.goal_q = std::array::from_fn(|i| f.plan.q[i][KNOTS - 1]);
            out.goal_t_f = f.plan.t_f;
            for (i, jerk_i) in jerk.iter_mut().enumerate() {
                let a = f.plan.sample_joint(i, t0);
                let b = f.plan.sample_joint(i, t1);
                out.q_mpc[i] = b.q;
                out.dq_mpc[i] = (b.q - a.q) / TICK;
                out.ddq_mpc[i] = b.ddq;
                *jerk_i = b.jerk;
            }
        }
        if let Some(scale) =
            self.nullspace_scale(k, &q, &state.dq, &out.dq_mpc, &out.ddq_mpc, &jerk)
        {
            out.ns_unit = self.ns_unit.into();
            out.jacobian_rank = self.rank;
            out.ns_scale = scale;
            out.nullspace_on = 1;
            for i in 0..NJ {
                out.dq_ns[i] = scale * self.ns_unit[i];
            }
        }
        for i in 0..NJ {
            out.dq_ref[i] = out.dq_mpc[i] + out.dq_ns[i];
        }
        Ok(out)
    }

    /// Inside the goal's window (t = t_k): samples the null-space vector (when due) and returns
    /// the scale of tick `k` — α sin(2π(t − t_start)/T) (eq. 18) for `"paper"`, the
    /// [`Sustained`] profile's step for `"sustained"` — and `None` outside the window or when
    /// null-space motion is off.
    fn nullspace_scale(
        &mut self,
        k: u64,
        q: &JointVec,
        measured: &[f64; NJ],
        dq: &[f64; NJ],
        ddq: &[f64; NJ],
        jerk: &[f64; NJ],
    ) -> Option<f64> {
        if !self.config.nullspace {
            return None;
        }
        let g = self.goal.as_ref()?;
        let s = k as f64 * TICK - g.t_start;
        // Half a tick of slack so that rounding of tick times does not drop the end points.
        if !(g.window > 0.0 && g.period > 0.0 && s >= -0.5 * TICK && s <= g.window + 0.5 * TICK) {
            return None;
        }
        let s = s.clamp(0.0, g.window);
        self.sample_nullspace(k, q);
        let limits = *self.panda.limits();
        let settings = self.config.sustained();
        let alpha = self.config.alpha;
        let profile = self.config.nullspace_profile;
        let unit = self.ns_unit;
        let remaining = self.goal.as_ref()?.window - s;
        if profile == NullspaceProfile::Sustained {
            // The plan's velocity ahead, to T_F (the shrinking horizon reaches it, §4.1); after
            // the plan's last knot it holds its terminal knot (zero velocity).
            let t = k as f64 * TICK;
            match &self.in_force {
                Some(f) => self.outlook.fill(remaining, |dt| {
                    std::array::from_fn(|i| f.plan.sample_joint(i, t + dt).dq)
                }),
                None => self.outlook = Outlook::still(remaining),
            }
        }
        let outlook = &self.outlook;
        let g = self.goal.as_mut()?;
        Some(match profile {
            NullspaceProfile::Paper => alpha * (std::f64::consts::TAU * s / g.period).sin(),
            NullspaceProfile::Sustained => {
                let before = g.sustained.reversals();
                let input = TickInput {
                    unit: &unit,
                    q,
                    dq,
                    measured,
                    ddq,
                    jerk,
                    remaining,
                    outlook,
                };
                let scale = g.sustained.step(&settings, &limits, &input);
                self.stats.nullspace_reversals += g.sustained.reversals() - before;
                scale
            }
        })
    }

    /// Resamples q̇_nsu = N q̇_a/‖N q̇_a‖ (eq. 17) at the measured q every `nullspace_period`,
    /// sign kept continuous with the previous sample; held in between.
    fn sample_nullspace(&mut self, k: u64, q: &JointVec) {
        let due = self
            .last_sample_tick
            .is_none_or(|last| k < last || k - last >= self.period_ticks);
        if !due {
            return;
        }
        let Some(g) = &self.goal else { return };
        let ns = NullSpace::of(&self.panda.jacobian(q));
        let mut v = ns.unit_vector(&g.qa);
        if self.ns_sampled {
            align_sign(&mut v, &self.ns_unit);
        }
        if v.iter().all(|x| x.is_finite()) {
            self.ns_unit = v;
            self.ns_sampled = true;
        }
        self.rank = ns.rank as u32;
        self.last_sample_tick = Some(k);
    }
}

/// The null-space window of a goal (s) for a sine of period `period` over a motion of `motion`
/// s (T_F − t_start): the whole periods that fit into the motion, so that the sine runs the
/// whole motion and its first and last commands are 0 (eq. 18); a sine longer than the motion
/// runs one period. Half a tick of slack absorbs the rounding of tick times.
fn sine_window(period: f64, motion: f64) -> f64 {
    if period <= 0.0 || motion <= 0.0 {
        return 0.0;
    }
    let whole = ((motion + 0.5 * TICK) / period).floor();
    period * whole.max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_msgs::KNOTS;
    use unstuck_testkit::build;

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    fn panda() -> ArmModel {
        ArmModel::panda().expect("model")
    }

    fn shaper(config: ShaperConfig) -> Shaper {
        Shaper::new(panda(), config).expect("valid config")
    }

    fn paper() -> ShaperConfig {
        ShaperConfig {
            nullspace_profile: NullspaceProfile::Paper,
            ..ShaperConfig::default()
        }
    }

    fn ns_off() -> ShaperConfig {
        ShaperConfig {
            nullspace: false,
            ..ShaperConfig::default()
        }
    }

    fn state(k: u64, q: &[f64; NJ]) -> StateMsg {
        build::state(k).q(*q).build()
    }

    /// A smooth plan from `q0` with a fixed jerk pattern, deployed at `deploy`, h = 40 ms.
    fn moving_plan(goal: u64, deploy: u64, next: u64, q0: &[f64; NJ], jerk_scale: f64) -> PlanMsg {
        let mut jerk = [[0.0; KNOTS]; NJ];
        for (i, row) in jerk.iter_mut().enumerate() {
            for (j, u) in row.iter_mut().enumerate().take(HORIZON) {
                *u = jerk_scale * (i as f64 + 1.0) * ((j as f64) * 0.4).sin();
            }
        }
        let plan = Plan::from_jerk(
            deploy as f64 * TICK,
            0.04,
            q0,
            &[0.0; NJ],
            &[0.0; NJ],
            &jerk,
        );
        msg(goal, deploy, next, plan)
    }

    fn msg(goal: u64, deploy: u64, next: u64, plan: Plan) -> PlanMsg {
        build::plan(deploy)
            .goal_id(goal)
            .next_deploy_tick(next)
            .solve_time_us(1.0)
            .plan(plan)
            .build()
    }

    #[test]
    fn no_plan_holds_still() {
        let mut s = shaper(ShaperConfig::default());
        let t = s.step(&state(3, &Q0)).expect("valid");
        assert_eq!(t.tick, 3);
        assert_eq!(t.goal_id, 0);
        assert_eq!(t.plan_deploy_tick, NO_TICK);
        assert_eq!(t.dq_ref, [0.0; NJ]);
        assert_eq!(t.q_mpc, Q0);
        assert_eq!(t.nullspace_on, 0);
        assert!(t.validate().is_ok());
    }

    #[test]
    fn reference_is_the_plan_average_velocity_without_nullspace() {
        let mut s = shaper(ns_off());
        let p = moving_plan(1, 0, NO_TICK, &Q0, 2.0);
        s.on_plan(&p).expect("valid plan");
        let mut q_d = JointVec::from(Q0);
        for k in 0..1200u64 {
            let t = s.step(&state(k, &q_d.into())).expect("valid");
            let a = p.plan.sample((k as f64) * TICK);
            let b = p.plan.sample((k + 1) as f64 * TICK);
            for i in 0..NJ {
                let avg = (b.q[i] - a.q[i]) / TICK;
                assert!((t.dq_ref[i] - avg).abs() < 1e-9, "tick {k} joint {i}");
                assert_eq!(t.dq_ns[i], 0.0);
                assert_eq!(t.q_mpc[i], b.q[i]);
            }
            // The robot's integration q_d += q̇·1 ms then lands on the plan's positions.
            q_d += JointVec::from(t.dq_ref) * TICK;
            let exact = JointVec::from(b.q);
            assert!((q_d - exact).amax() < 1e-9, "tick {k}");
        }
    }

    #[test]
    fn nullspace_velocity_has_no_end_effector_twist_at_the_sample() {
        for profile in [NullspaceProfile::Paper, NullspaceProfile::Sustained] {
            twist_free(profile);
        }
    }

    fn twist_free(profile: NullspaceProfile) {
        let p = panda();
        let mut s = shaper(ShaperConfig {
            alpha: 1.0,
            nullspace_profile: profile,
            ..ShaperConfig::default()
        });
        // Zero jerk: a plan that holds Q0 until T_F = 0.96 s.
        s.on_plan(&moving_plan(1, 0, NO_TICK, &Q0, 0.0))
            .expect("valid");
        let mut q = JointVec::from(Q0);
        let mut seen = 0;
        for k in 0..200u64 {
            let t = s.step(&state(k, &q.into())).expect("valid");
            assert_eq!(t.jacobian_rank, 6);
            let dq_ns = JointVec::from(t.dq_ns);
            // Independent: the twist of q̇_NS through the model's Jacobian at the same q.
            let twist = p.jacobian(&q) * dq_ns;
            assert!(twist.norm() < 1e-12 * dq_ns.norm().max(1.0), "tick {k}");
            let unit = JointVec::from(t.ns_unit);
            assert!((unit.norm() - 1.0).abs() < 1e-12);
            if dq_ns.norm() > 0.0 {
                seen += 1;
            }
            q += dq_ns * TICK;
        }
        assert!(seen > 150, "{profile:?}: {seen}");
    }

    #[test]
    fn sine_window_is_zero_at_both_ends() {
        // sine_period default: T_F − t_start of the goal's first plan.
        let mut s = shaper(paper());
        let p = moving_plan(4, 100, NO_TICK, &Q0, 1.0); // h = 40 ms: T_F = 0.1 + 1.0 s
        s.on_plan(&p).expect("valid");
        let mut scale_at = |k: u64| s.step(&state(k, &Q0)).expect("valid").ns_scale;
        assert_eq!(scale_at(99), 0.0);
        assert_eq!(scale_at(100), 0.0);
        assert!((scale_at(350) - 0.5).abs() < 1e-9); // a quarter period: α
        assert!(scale_at(1099).abs() < 0.5 * 2.0 * std::f64::consts::PI * 1e-3 * 1.01);
        assert!(scale_at(1100).abs() < 1e-9);
        assert_eq!(scale_at(1101), 0.0);
    }

    /// A sine shorter than the motion (the paper's Experiment 1: 1 Hz over 10 s) runs for the
    /// whole periods that fit into [t_start, T_F], not one period only, and is 0 at both ends.
    #[test]
    fn a_short_sine_runs_the_whole_motion() {
        let mut s = shaper(ShaperConfig {
            sine_period: Some(0.25),
            ..paper()
        });
        // Deployed at 0.1 s, T_F = 1.1 s: four periods of 0.25 s.
        s.on_plan(&moving_plan(4, 100, NO_TICK, &Q0, 0.0))
            .expect("valid");
        let mut scale_at = |k: u64| s.step(&state(k, &Q0)).expect("valid").ns_scale;
        assert_eq!(scale_at(99), 0.0);
        assert_eq!(scale_at(100), 0.0);
        assert!((scale_at(162) - 0.5 * (std::f64::consts::TAU * 0.062 / 0.25).sin()).abs() < 1e-9);
        // The fourth period: past one sine period the motion goes on.
        let v = scale_at(912);
        assert!((v - 0.5).abs() < 1e-3, "a quarter into the 4th period: {v}");
        let v = scale_at(1037);
        assert!((v + 0.5).abs() < 1e-3, "three quarters into it: {v}");
        assert!(scale_at(1100).abs() < 1e-9);
        assert_eq!(scale_at(1101), 0.0);
        let g = s.take_goal_start().expect("started");
        assert!((g.window - 1.0).abs() < 1e-12 && (g.period - 0.25).abs() < 1e-12);
        // A motion that is not a whole number of periods: the window ends at the last whole one.
        assert!((sine_window(0.3, 1.0) - 0.9).abs() < 1e-12);
        assert!((sine_window(1.0, 9.98) - 9.0).abs() < 1e-12);
        assert!((sine_window(1.0, 9.9996) - 10.0).abs() < 1e-12);
        assert!(
            (sine_window(5.0, 2.0) - 5.0).abs() < 1e-12,
            "one period at least"
        );
        assert_eq!(sine_window(1.0, 0.0), 0.0);
    }

    #[test]
    fn sign_stays_continuous() {
        // A path through many configurations: consecutive samples never point against each
        // other, although the unsigned null-space basis may flip.
        let mut s = shaper(ShaperConfig {
            qa: Qa::Values([1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0]),
            sine_period: Some(100.0),
            ..ShaperConfig::default()
        });
        s.on_plan(&msg(1, 0, NO_TICK, Plan::hold(Q0, 0.0)))
            .expect("valid");
        let mut prev: Option<JointVec> = None;
        for k in 0..400u64 {
            let x = k as f64 * 0.01;
            let q = [
                1.2 * x.sin(),
                -0.5 + 0.4 * x.cos(),
                0.8 * (0.7 * x).sin(),
                -2.0 + 0.5 * x.sin(),
                1.5 * (1.3 * x).cos(),
                1.5 + 0.3 * x.sin(),
                x,
            ];
            let t = s.step(&state(k, &q)).expect("valid");
            let u = JointVec::from(t.ns_unit);
            if let Some(p) = prev {
                assert!(u.dot(&p) > 0.9, "tick {k}: {}", u.dot(&p));
            }
            prev = Some(u);
        }
    }

    #[test]
    fn plans_switch_at_their_deploy_tick() {
        let mut s = shaper(ns_off());
        let a = moving_plan(1, 10, 110, &Q0, 1.0);
        s.on_plan(&a).expect("valid");
        let t = s.step(&state(9, &Q0)).expect("valid");
        assert_eq!((t.goal_id, t.plan_deploy_tick), (0, NO_TICK));
        assert_eq!(
            (t.goal_q, t.goal_t_f),
            (Q0, 0.0),
            "no plan: the measured q, no T_F"
        );
        let t = s.step(&state(10, &Q0)).expect("valid");
        assert_eq!((t.goal_id, t.plan_deploy_tick), (1, 10));
        // The goal in force, for a planner started again: the plan's final knot and T_F.
        assert_eq!(t.goal_t_f, a.plan.t_f);
        for i in 0..NJ {
            assert_eq!(t.goal_q[i], a.plan.q[i][KNOTS - 1]);
        }
        // The next plan arrives early and waits in the queue.
        let q_b: [f64; NJ] = a.plan.sample(0.11).q;
        let b = moving_plan(1, 110, 210, &q_b, -1.0);
        s.on_plan(&b).expect("valid");
        assert_eq!(s.queued(), 1);
        for k in 11..110 {
            let t = s.step(&state(k, &Q0)).expect("valid");
            assert_eq!(t.plan_deploy_tick, 10, "tick {k}");
        }
        let t = s.step(&state(110, &Q0)).expect("valid");
        assert_eq!(t.plan_deploy_tick, 110);
        let avg = (b.plan.sample(0.111).q[2] - b.plan.sample(0.110).q[2]) / TICK;
        assert!((t.dq_ref[2] - avg).abs() < 1e-9);
        assert_eq!(t.plan_misses, 0);
        assert_eq!(s.queued(), 0);

        // A kept-previous message keeps the plan in force and moves the expectation on.
        let mut kept = b;
        kept.deploy_tick = 210;
        kept.next_deploy_tick = 310;
        kept.plan.t_k = 0.21;
        kept.plan.t_f = 0.21 + HORIZON as f64 * kept.plan.h;
        kept.status = PlanStatus::KeptPrevious as u32;
        s.on_plan(&kept).expect("valid");
        for k in 111..=300 {
            let t = s.step(&state(k, &Q0)).expect("valid");
            assert_eq!(t.plan_deploy_tick, 110, "tick {k}");
            assert_eq!(t.plan_misses, 0, "tick {k}");
        }
    }

    #[test]
    fn a_missed_plan_is_counted_once_and_adopted_late() {
        let mut s = shaper(ns_off());
        s.on_plan(&moving_plan(1, 0, 100, &Q0, 1.0)).expect("valid");
        for k in 0..100 {
            assert_eq!(s.step(&state(k, &Q0)).expect("valid").plan_misses, 0);
        }
        for k in 100..150 {
            let t = s.step(&state(k, &Q0)).expect("valid");
            assert_eq!(t.plan_misses, 1, "tick {k}");
            assert_eq!(t.plan_deploy_tick, 0, "the previous plan stays");
        }
        s.on_plan(&moving_plan(1, 100, 200, &Q0, 1.0))
            .expect("late but valid");
        let t = s.step(&state(150, &Q0)).expect("valid");
        assert_eq!((t.plan_deploy_tick, t.plan_misses), (100, 1));
        for k in 151..200 {
            assert_eq!(s.step(&state(k, &Q0)).expect("valid").plan_misses, 1);
        }
        assert_eq!(s.step(&state(200, &Q0)).expect("valid").plan_misses, 2);
    }

    #[test]
    fn no_miss_while_the_planner_is_suspended() {
        let mut s = shaper(ns_off());
        s.on_plan(&moving_plan(1, 0, 100, &Q0, 1.0)).expect("valid");
        s.step(&state(0, &Q0)).expect("valid");
        s.on_mode(Mode::Admittance);
        for k in 1..300 {
            assert_eq!(s.step(&state(k, &Q0)).expect("valid").plan_misses, 0);
        }
        s.on_mode(Mode::Trajectory);
        for k in 300..400 {
            assert_eq!(s.step(&state(k, &Q0)).expect("valid").plan_misses, 0);
        }
    }

    #[test]
    fn mode_events_must_be_valid_and_in_tick_order() {
        let mut s = shaper(ns_off());
        let event = |tick, mode| ModeEvent {
            tick,
            mode,
            previous: if mode == 1 { 0 } else { 1 },
            reason: 0,
            reserved: 0,
            tau_ext_max: 3.0,
            switches: 1,
        };
        s.on_plan(&moving_plan(1, 0, 100, &Q0, 1.0)).expect("valid");
        s.step(&state(0, &Q0)).expect("valid");
        s.on_mode_event(&event(5, 1)).expect("admittance");
        assert!(s.on_mode_event(&event(5, 0)).is_err(), "not newer");
        assert!(s.on_mode_event(&event(6, 7)).is_err(), "no such mode");
        // Still in admittance: no plan is due, so no miss is counted.
        for k in 1..300 {
            assert_eq!(s.step(&state(k, &Q0)).expect("valid").plan_misses, 0);
        }
    }

    #[test]
    fn bad_input_is_refused_and_changes_nothing() {
        let mut s = shaper(ns_off());
        let good = moving_plan(1, 10, 110, &Q0, 1.0);
        let mut nan = good;
        nan.plan.q[3][5] = f64::NAN;
        assert!(s.on_plan(&nan).is_err());
        let mut zero = good;
        zero.goal_id = 0;
        assert!(s
            .on_plan(&zero)
            .unwrap_err()
            .to_string()
            .contains("goal_id"));
        let mut wrong_time = good;
        wrong_time.deploy_tick = 50;
        wrong_time.next_deploy_tick = 150;
        assert!(s
            .on_plan(&wrong_time)
            .unwrap_err()
            .to_string()
            .contains("t_k"));
        assert_eq!(s.queued(), 0);
        s.on_plan(&good).expect("valid");
        assert!(s.on_plan(&good).is_err(), "a repeated deploy tick is stale");

        let mut bad = state(5, &Q0);
        bad.q[0] = f64::INFINITY;
        assert!(s.check_state(&bad).is_err());
        assert!(s.step(&bad).is_err());
        s.step(&state(5, &Q0)).expect("valid");
        assert!(s.step(&state(5, &Q0)).is_err(), "repeated tick");
        assert!(s.step(&state(4, &Q0)).is_err(), "old tick");
        assert_eq!(s.stats().ticks, 1);
    }

    #[test]
    fn auto_qa_picks_the_still_joints() {
        let mut s = shaper(ShaperConfig::default());
        let mut p = moving_plan(7, 0, NO_TICK, &Q0, 0.0);
        // Joint 3 and 7 stay, the others move 0.3 rad.
        for i in [0, 1, 3, 4, 5] {
            p.plan.q[i][HORIZON] += 0.3;
        }
        s.on_plan(&p).expect("valid");
        s.step(&state(0, &Q0)).expect("valid");
        let g = s.take_goal_start().expect("goal started");
        assert_eq!(g.qa, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        assert!((g.period - 1.0).abs() < 1e-12);
        assert!(s.take_goal_start().is_none());
    }

    /// The paper's Experiment 1 (Fig. 3), kinematically: null-space motion only (a plan that
    /// holds q0), α = 3, a 1 Hz sine, the robot integrating q += q̇_ref·1 ms exactly. Holding the
    /// null-space vector for 10 ms lets the end effector drift more than sampling it every 1 ms;
    /// the drift is measured with forward kinematics, independently of the shaper.
    #[test]
    fn slower_nullspace_sampling_drifts_the_end_effector() {
        let p = panda();
        let drift = |period: f64| {
            let mut s = shaper(ShaperConfig {
                alpha: 3.0,
                nullspace_period: period,
                sine_period: Some(1.0),
                qa: Qa::Values([1.0; NJ]),
                ..paper()
            });
            s.on_plan(&msg(1, 0, NO_TICK, Plan::hold(Q0, 0.0)))
                .expect("valid");
            let mut q = JointVec::from(Q0);
            let x0 = p.ee_pose(&q).translation.vector;
            let mut worst: f64 = 0.0;
            for k in 0..1000u64 {
                let t = s.step(&state(k, &q.into())).expect("valid");
                q += JointVec::from(t.dq_ref) * TICK;
                worst = worst.max((p.ee_pose(&q).translation.vector - x0).norm());
            }
            worst
        };
        let fast = drift(0.001);
        let slow = drift(0.010);
        eprintln!(
            "end-effector drift over 1 s: 1 ms {:.3} mm, 10 ms {:.3} mm",
            fast * 1e3,
            slow * 1e3
        );
        assert!(slow > 3.0 * fast, "1 ms {fast} m, 10 ms {slow} m");
        assert!(fast < 2e-3, "1 ms sampling drifts {fast} m");
    }
}
