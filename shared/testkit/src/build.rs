//! A builder for every message of `unstuck-msgs`, valid by default (each passes its message's
//! own checks: `validate()`, or the decoding of its codes where it has no `validate()`), with a
//! chainable setter for each thing a test varies:
//!
//! ```
//! use unstuck_msgs::RobotModeCode;
//! use unstuck_testkit::build;
//!
//! let s = build::state(5).q([0.1; 7]).mode(RobotModeCode::Move).build();
//! assert!(s.validate().is_ok());
//! // Anything else, garbage included, through `with`:
//! let bad = build::state(5).with(|m| m.dq[2] = f64::NAN).build();
//! assert!(bad.validate().is_err());
//! ```
//!
//! A setter named after a field sets that field; one that takes an enum ([`Mode`],
//! [`RobotModeCode`], …) stores its code. Where a field follows from another (a state's `time`
//! from its tick, a plan's times from its deployment), the setter keeps both consistent.

use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, ClockMode, CommandKind, CommandMsg, FrictionMsg,
    FrictionStatsMsg, GoalRequest, GoalResponse, GoalStatus, Mode, ModeEvent, ModeReason,
    ModeRequest, Plan, PlanMsg, PlanStatus, PlannerState, PlannerStatus, RobotModeCode, RunReport,
    StateMsg, Text, TrajectoryMsg, MAX_VELOCITY_BINS, NJ, NO_TICK, TICK,
};

/// A configuration inside the Panda's joint limits, the one most tests start from (eq. 22's
/// neighbourhood; joint 4 in [−3.07, −0.07]): the default of the messages that carry a goal or
/// a plan.
pub const HOME: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

/// A message under construction; [`Build::build`] gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Build<M>(M);

impl<M> Build<M> {
    /// Changes the message in any way, a field out of range or an unknown code included (for
    /// tests of what a reader refuses).
    pub fn with(mut self, change: impl FnOnce(&mut M)) -> Self {
        change(&mut self.0);
        self
    }

    /// The message.
    pub fn build(self) -> M {
        self.0
    }
}

/// A builder that starts from `msg` (a message received, or built before), to change a few of
/// its fields.
pub fn from<M>(msg: M) -> Build<M> {
    Build(msg)
}

/// Setters that store their argument in the field of the same name.
macro_rules! fields {
    ($msg:ty { $($field:ident: $ty:ty),* $(,)? }) => {
        impl Build<$msg> {
            $(
                #[doc = concat!("Sets `", stringify!($field), "`.")]
                pub fn $field(mut self, value: $ty) -> Self {
                    self.0.$field = value;
                    self
                }
            )*
        }
    };
}

/// The state at `tick`: every value zero, the robot idle, lockstep, session 0, no command
/// applied yet ([`StateMsg::zeroed`]).
pub fn state(tick: u64) -> Build<StateMsg> {
    Build(StateMsg::zeroed(tick))
}

fields!(StateMsg {
    session: u64,
    q: [f64; NJ],
    dq: [f64; NJ],
    tau_j: [f64; NJ],
    tau_ext_hat: [f64; NJ],
    q_d: [f64; NJ],
    dq_d: [f64; NJ],
    tau_d: [f64; NJ],
    gravity: [f64; NJ],
    missed_in_a_row: u32,
    missed_total: u64,
    applied_command_tick: u64,
});

impl Build<StateMsg> {
    /// Sets the tick and the time that goes with it.
    pub fn tick(mut self, tick: u64) -> Self {
        self.0.tick = tick;
        self.0.time = tick as f64 * TICK;
        self
    }

    /// Sets the robot's mode.
    pub fn mode(mut self, mode: RobotModeCode) -> Self {
        self.0.robot_mode = mode as u32;
        self
    }

    /// Sets the clock mode.
    pub fn clock(mut self, clock: ClockMode) -> Self {
        self.0.clock = clock as u32;
        self
    }
}

/// A solved closed-loop plan for goal 1 deployed at `deploy_tick`, the last one
/// (`next_deploy_tick` = [`NO_TICK`]): holding [`HOME`] from its deployment time.
pub fn plan(deploy_tick: u64) -> Build<PlanMsg> {
    Build(PlanMsg {
        session: 0,
        goal_id: 1,
        deploy_tick,
        next_deploy_tick: NO_TICK,
        status: PlanStatus::Solved as u32,
        closed_loop: 1,
        solve_time_us: 0.0,
        cost: 0.0,
        plan: Plan::hold(HOME, deploy_tick as f64 * TICK),
    })
}

fields!(PlanMsg {
    session: u64,
    goal_id: u64,
    next_deploy_tick: u64,
    solve_time_us: f64,
    cost: f64,
    plan: Plan,
});

impl Build<PlanMsg> {
    /// Holds `q` from the deployment time (a [`Plan::hold`]).
    pub fn hold(mut self, q: [f64; NJ]) -> Self {
        self.0.plan = Plan::hold(q, self.0.deploy_tick as f64 * TICK);
        self
    }

    /// Sets the status.
    pub fn status(mut self, status: PlanStatus) -> Self {
        self.0.status = status as u32;
        self
    }

    /// Planned from a measured state (closed loop) or from the plan (open loop).
    pub fn closed_loop(mut self, closed: bool) -> Self {
        self.0.closed_loop = u32::from(closed);
        self
    }
}

/// The reference of `tick` without a plan: zero velocity, no null space
/// ([`TrajectoryMsg::zeroed`]).
pub fn trajectory(tick: u64) -> Build<TrajectoryMsg> {
    Build(TrajectoryMsg::zeroed(tick))
}

fields!(TrajectoryMsg {
    session: u64,
    tick: u64,
    goal_id: u64,
    plan_deploy_tick: u64,
    plan_misses: u64,
    q_mpc: [f64; NJ],
    dq_mpc: [f64; NJ],
    ddq_mpc: [f64; NJ],
    dq_ns: [f64; NJ],
    dq_ref: [f64; NJ],
    ns_unit: [f64; NJ],
    ns_scale: f64,
    jacobian_rank: u32,
    goal_q: [f64; NJ],
    goal_t_f: f64,
});

impl Build<TrajectoryMsg> {
    /// Null-space motion on or off.
    pub fn nullspace_on(mut self, on: bool) -> Self {
        self.0.nullspace_on = u32::from(on);
        self
    }
}

/// A zero joint-velocity command of the trajectory mode for `tick`, session 0, no joint gated
/// ([`CommandMsg::velocity`]).
pub fn command(tick: u64) -> Build<CommandMsg> {
    Build(CommandMsg::velocity(tick, [0.0; NJ]))
}

fields!(CommandMsg {
    session: u64,
    tick: u64,
    gated_joints: u32,
    values: [f64; NJ],
});

impl Build<CommandMsg> {
    /// Joint velocities `dq` (rad/s) through the velocity interface.
    pub fn velocity(mut self, dq: [f64; NJ]) -> Self {
        self.0.kind = CommandKind::Velocity as u32;
        self.0.values = dq;
        self
    }

    /// Joint torques `tau` (Nm, without gravity) through the torque interface.
    pub fn torque(mut self, tau: [f64; NJ]) -> Self {
        self.0.kind = CommandKind::Torque as u32;
        self.0.values = tau;
        self
    }

    /// Sets the supervisor's mode.
    pub fn mode(mut self, mode: Mode) -> Self {
        self.0.mode = mode as u32;
        self
    }
}

/// The first switch, at `tick`, from trajectory to admittance on an external torque (largest
/// |τ_ext| 0).
pub fn mode_event(tick: u64) -> Build<ModeEvent> {
    Build(ModeEvent {
        tick,
        mode: Mode::Admittance as u32,
        previous: Mode::Trajectory as u32,
        reason: ModeReason::ExternalTorque as u32,
        reserved: 0,
        tau_ext_max: 0.0,
        switches: 1,
    })
}

fields!(ModeEvent {
    tau_ext_max: f64,
    switches: u64,
});

impl Build<ModeEvent> {
    /// A switch to `mode` from the other one.
    pub fn to(self, mode: Mode) -> Self {
        let previous = match mode {
            Mode::Trajectory => Mode::Admittance,
            Mode::Admittance => Mode::Trajectory,
        };
        self.mode(mode).previous(previous)
    }

    /// Sets the new mode.
    pub fn mode(mut self, mode: Mode) -> Self {
        self.0.mode = mode as u32;
        self
    }

    /// Sets the previous mode.
    pub fn previous(mut self, mode: Mode) -> Self {
        self.0.previous = mode as u32;
        self
    }

    /// Sets why the mode changed.
    pub fn reason(mut self, reason: ModeReason) -> Self {
        self.0.reason = reason as u32;
        self
    }
}

/// An operator's request (id 1) to switch to `mode`.
pub fn mode_request(mode: Mode) -> Build<ModeRequest> {
    Build(ModeRequest {
        id: 1,
        mode: mode as u32,
        reserved: 0,
    })
}

fields!(ModeRequest { id: u64 });

/// The first bridge event of `kind` at `tick`, without details.
pub fn bridge_event(tick: u64, kind: BridgeEventKind) -> Build<BridgeEvent> {
    Build(BridgeEvent {
        tick,
        kind: kind as u32,
        reserved: 0,
        count: 1,
        detail: Text::empty(),
    })
}

fields!(BridgeEvent { count: u64 });

impl Build<BridgeEvent> {
    /// Sets the details.
    pub fn detail(mut self, detail: &str) -> Self {
        self.0.detail = Text::new(detail);
        self
    }
}

/// An idle Panda planner's status answering state `tick` ([`NO_TICK`]: before the first state):
/// no goal, the process's metaperiod of 100 ticks and delay of 20, no replan slot ahead.
pub fn planner_status(tick: u64) -> Build<PlannerStatus> {
    Build(PlannerStatus {
        tick,
        state: PlannerState::Idle as u32,
        metaperiod_ticks: 100,
        delay_ticks: 20,
        arm: unstuck_msgs::ARM_PANDA,
        goal_id: 0,
        goal_q: [0.0; NJ],
        t_f: 0.0,
        replans: 0,
        failures: 0,
        next_slot_tick: NO_TICK,
        last_error: Text::empty(),
    })
}

fields!(PlannerStatus {
    tick: u64,
    metaperiod_ticks: u32,
    delay_ticks: u32,
    arm: u32,
    goal_id: u64,
    goal_q: [f64; NJ],
    t_f: f64,
    replans: u64,
    failures: u64,
    next_slot_tick: u64,
});

impl Build<PlannerStatus> {
    /// Sets what the planner is doing.
    pub fn state(mut self, state: PlannerState) -> Self {
        self.0.state = state as u32;
        self
    }

    /// Sets the last failure's words.
    pub fn last_error(mut self, error: &str) -> Self {
        self.0.last_error = Text::new(error);
        self
    }
}

/// The bridge's report at `tick` of a run that did nothing yet: every count and statistic zero,
/// not finished ([`RunReport::zeroed`]).
pub fn run_report(tick: u64) -> Build<RunReport> {
    Build(RunReport::zeroed(tick))
}

fields!(RunReport {
    ticks: u64,
    final_q: [f64; NJ],
    max_abs_dq: [f64; NJ],
    limit_violations: u64,
    window_ticks: u64,
    still_ticks: [u64; NJ],
    missed_commands: u64,
    safe_stops: u64,
    reflexes: u64,
    bad_commands: u64,
    rate_limited_commands: u64,
    velocity_ticks: u64,
    torque_ticks: u64,
    latency_p50_us: f64,
    latency_p99_us: f64,
    latency_max_us: f64,
});

impl Build<RunReport> {
    /// The last report of the run, or not.
    pub fn finished(mut self, finished: bool) -> Self {
        self.0.finished = u32::from(finished);
        self
    }
}

/// The friction estimate of `tick`: zero friction at rest.
pub fn friction(tick: u64) -> Build<FrictionMsg> {
    Build(FrictionMsg {
        tick,
        tau_fric: [0.0; NJ],
        dq: [0.0; NJ],
        ddq: [0.0; NJ],
    })
}

fields!(FrictionMsg {
    tau_fric: [f64; NJ],
    dq: [f64; NJ],
    ddq: [f64; NJ],
});

/// The friction statistics of `tick` with one empty velocity bin, [−0.01, 0.01] rad/s.
pub fn friction_stats(tick: u64) -> Build<FrictionStatsMsg> {
    let mut edges = [0.0; MAX_VELOCITY_BINS + 1];
    edges[..2].copy_from_slice(&[-0.01, 0.01]);
    Build(FrictionStatsMsg {
        tick,
        bins: 1,
        reserved: 0,
        edges,
        count: [[0; MAX_VELOCITY_BINS]; NJ],
        mean: [[0.0; MAX_VELOCITY_BINS]; NJ],
        std: [[0.0; MAX_VELOCITY_BINS]; NJ],
    })
}

impl Build<FrictionStatsMsg> {
    /// Bins between `edges` (increasing, 2 to [`MAX_VELOCITY_BINS`] + 1 of them), all empty.
    ///
    /// # Panics
    /// On a count of edges outside that range (a test's mistake).
    pub fn edges(mut self, edges: &[f64]) -> Self {
        assert!(
            (2..=MAX_VELOCITY_BINS + 1).contains(&edges.len()),
            "{} edges: 2 to {} make bins",
            edges.len(),
            MAX_VELOCITY_BINS + 1
        );
        self.0.bins = (edges.len() - 1) as u32;
        self.0.edges = [0.0; MAX_VELOCITY_BINS + 1];
        self.0.edges[..edges.len()].copy_from_slice(edges);
        self.0.count = [[0; MAX_VELOCITY_BINS]; NJ];
        self.0.mean = [[0.0; MAX_VELOCITY_BINS]; NJ];
        self.0.std = [[0.0; MAX_VELOCITY_BINS]; NJ];
        self
    }

    /// Sets bin `bin` of joint `joint` (both from 0): its samples, mean and σ of τ̂_fric (Nm).
    pub fn bin(mut self, joint: usize, bin: usize, count: u64, mean: f64, std: f64) -> Self {
        self.0.count[joint][bin] = count;
        self.0.mean[joint][bin] = mean;
        self.0.std[joint][bin] = std;
        self
    }
}

/// Goal `id`: reach [`HOME`] at rest at stack time 5 s.
pub fn goal_request(id: u64) -> Build<GoalRequest> {
    Build(GoalRequest {
        id,
        q_f: HOME,
        t_f: 5.0,
    })
}

fields!(GoalRequest {
    id: u64,
    q_f: [f64; NJ],
    t_f: f64,
});

/// The planner's acceptance of goal `id` before its first state (`now` 0).
pub fn goal_response(id: u64) -> Build<GoalResponse> {
    Build(GoalResponse {
        id,
        status: GoalStatus::Accepted as u32,
        reserved: 0,
        now: 0.0,
        reason: Text::empty(),
    })
}

fields!(GoalResponse { now: f64 });

impl Build<GoalResponse> {
    /// Rejected, for `reason`.
    pub fn rejected(mut self, reason: &str) -> Self {
        self.0.status = GoalStatus::Rejected as u32;
        self.0.reason = Text::new(reason);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_passes_its_checks() {
        state(3).build().validate().expect("state");
        plan(10).build().validate().expect("plan");
        trajectory(3).build().validate().expect("trajectory");
        command(3).build().validate().expect("command");
        mode_event(3).build().validate().expect("mode");
        mode_request(Mode::Admittance)
            .build()
            .validate()
            .expect("mode_request");
        goal_request(1).build().validate().expect("goal");
        // No `validate()`: their codes decode.
        let e = bridge_event(3, BridgeEventKind::Finished).build();
        assert_eq!(e.event_kind(), Ok(BridgeEventKind::Finished));
        assert_eq!(
            planner_status(NO_TICK).build().planner_state(),
            Ok(PlannerState::Idle)
        );
        assert_eq!(
            goal_response(1).build().goal_status(),
            Ok(GoalStatus::Accepted)
        );
        // Friction statistics are judged by the friction crate's `validate_stats` (its tests
        // run it on this default); here their shape.
        let s = friction_stats(3).build();
        assert_eq!(s.bins, 1);
        assert!(s.edges[1] > s.edges[0]);
        let (f, r) = (friction(3).build(), run_report(3).build());
        assert!(f
            .tau_fric
            .iter()
            .chain(&f.dq)
            .chain(&f.ddq)
            .all(|x| *x == 0.0));
        assert_eq!((r.tick, r.finished), (3, 0));
    }

    #[test]
    fn setters_keep_the_messages_valid_and_consistent() {
        let s = state(1)
            .tick(250)
            .q(HOME)
            .dq([0.1; NJ])
            .mode(RobotModeCode::Move)
            .clock(ClockMode::Realtime)
            .build();
        s.validate().expect("state");
        assert_eq!((s.tick, s.time), (250, 0.25));
        assert_eq!(s.mode(), Ok(RobotModeCode::Move));
        let p = plan(100).hold([0.1; NJ]).next_deploy_tick(200).build();
        p.validate().expect("plan");
        assert_eq!((p.plan.t_k, p.plan.q[6][3]), (0.1, 0.1));
        let c = command(4).torque([1.0; NJ]).mode(Mode::Admittance).build();
        c.validate().expect("command");
        assert_eq!(c.command_kind(), Ok(CommandKind::Torque));
        let (mode, previous, _) = mode_event(5)
            .to(Mode::Trajectory)
            .build()
            .validate()
            .expect("mode");
        assert_eq!((mode, previous), (Mode::Trajectory, Mode::Admittance));
        let m = friction_stats(2)
            .edges(&[-0.1, -0.01, 0.01, 0.1])
            .bin(2, 1, 10, 0.5, 0.01)
            .build();
        assert_eq!((m.bins, m.edges[3], m.count[2][1]), (3, 0.1, 10));
        let r = goal_response(9).rejected("t_f is in the past").build();
        assert_eq!(r.goal_status(), Ok(GoalStatus::Rejected));
        assert_eq!(r.reason.as_str(), "t_f is in the past");
        let bad = state(1).with(|m| m.robot_mode = 9).build();
        assert!(bad.validate().is_err());
    }
}
