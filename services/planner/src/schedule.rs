//! The shrinking-horizon schedule (eq. 14), the initial-state estimates (ARCHITECTURE
//! §4.5, paper Sec. II-B) and [`Mpc`], which runs both around a [`Planner`].

use nalgebra::Isometry3;
use unstuck_model::{ArmModel, JointVec, NJ};
use unstuck_trajectory::{Plan, HORIZON as H};

use crate::config::{GoalUpdate, InitialStateMode, PlannerConfig};
use crate::planner::{JointState, PlanError, Planner, SolveInfo, MIN_STEP};

/// Times of the replans for one goal: `t_k = t_first + m·metaperiod`, `h = (T_F − t_k)/H`
/// (eq. 14), for every `m` with `T_F − t_k ≥ min_remaining` (at least the first).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Deployment time of the first plan (s).
    pub t_first: f64,
    /// Final time `T_F` (s).
    pub t_f: f64,
    /// Replanning period (s).
    pub metaperiod: f64,
    /// Floor on `T_F − t_k` below which no replan starts (s).
    pub min_remaining: f64,
}

impl Schedule {
    /// The schedule of a goal whose first plan deploys at `t_first`.
    pub fn new(t_first: f64, t_f: f64, cfg: &PlannerConfig) -> Self {
        Schedule {
            t_first,
            t_f,
            metaperiod: cfg.metaperiod,
            min_remaining: cfg.min_remaining,
        }
    }

    /// Deployment time `t_k` of replan `m` (s).
    pub fn deploy_time(&self, m: u32) -> f64 {
        self.t_first + m as f64 * self.metaperiod
    }

    /// MPC step of replan `m`, eq. (14) (s).
    pub fn step(&self, m: u32) -> f64 {
        (self.t_f - self.deploy_time(m)) / H as f64
    }

    /// Number of replans (the first plan included).
    pub fn count(&self) -> u32 {
        let span = self.t_f - self.t_first - self.min_remaining;
        if span.is_finite() && span >= 0.0 {
            (span / self.metaperiod + 1e-9).floor() as u32 + 1
        } else {
            1
        }
    }

    /// Every deployment time, in order.
    pub fn deploy_times(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.count()).map(|m| self.deploy_time(m))
    }
}

/// The initial state of a replan deployed at `t_k` from the plan in force and the joint
/// positions measured at `t_s` (ARCHITECTURE §4.5):
///
/// - [`InitialStateMode::Open`]: the plan in force at `t_k` (eqs. 7, 9 evaluated exactly).
/// - [`InitialStateMode::Closed`]: `q = q_meas(t_s) + [q_plan(t_k) − q_plan(t_s)]`, the
///   measurement carried over the planning delay with the plan in force; `q̇`, `q̈` from the
///   plan in force at `t_k`.
pub fn initial_state(
    mode: InitialStateMode,
    plan: &Plan,
    q_meas: &[f64; NJ],
    t_s: f64,
    t_k: f64,
) -> JointState {
    let at_k = plan.sample(t_k);
    let q = match mode {
        InitialStateMode::Open => at_k.q,
        InitialStateMode::Closed => {
            let at_s = plan.sample(t_s);
            std::array::from_fn(|i| q_meas[i] + (at_k.q[i] - at_s.q[i]))
        }
    };
    JointState {
        q,
        dq: at_k.dq,
        ddq: at_k.ddq,
    }
}

/// One replan that [`Mpc::on_state`] ran.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplanEvent {
    /// Index `m` in the schedule.
    pub index: u32,
    /// Deployment time of the plan (s).
    pub t_k: f64,
    /// The initial state it planned from (the estimate at `t_k`).
    pub x0: JointState,
    /// The goal configuration it planned to: the goal as given, or moved along its
    /// self-motion manifold ([`GoalUpdate::SelfMotion`]).
    pub q_f: [f64; NJ],
    /// The outcome; on `Ok` the new plan is [`Mpc::plan_in_force`], on `Err` the previous plan
    /// stays in force.
    pub result: Result<SolveInfo, PlanError>,
}

#[derive(Debug, Clone, Copy)]
struct ActiveGoal {
    /// The goal in force (moved by [`GoalUpdate::SelfMotion`]).
    q_f: [f64; NJ],
    /// The end-effector pose of the goal as given, with [`GoalUpdate::SelfMotion`].
    pose: Option<Isometry3<f64>>,
    schedule: Schedule,
    count: u32,
    next: u32,
}

/// Distance the moved goal keeps from the position limits (rad).
pub const MOVED_GOAL_MARGIN: f64 = 0.05;
/// Gauss–Newton steps allowed to put the moved goal back on its pose.
const PROJECTION_STEPS: usize = 6;

/// The shrinking-horizon MPC for one goal at a time: decides when to replan (eq. 14, every
/// metaperiod, state read a planning delay δ before deployment), estimates the initial state
/// and keeps the plan in force. Plain struct, no transport and no clock: feed it every state
/// sample with [`Mpc::on_state`].
#[derive(Debug)]
pub struct Mpc {
    planner: Planner,
    kinematics: Option<Box<ArmModel>>,
    goal: Option<ActiveGoal>,
    plan: Option<Plan>,
    fresh: Plan,
    seq: u64,
    goal_moves: u64,
    goal_holds: u64,
}

impl Mpc {
    /// Wraps a planner; the schedule's timing is the planner config's `metaperiod` and `delay`
    /// (`delay = metaperiod` is accepted: each replan then reads the state its predecessor
    /// deploys at, and with a metaperiod of one 1 ms tick the MPC replans on every state).
    pub fn new(planner: Planner) -> Self {
        Mpc {
            planner,
            kinematics: None,
            goal: None,
            plan: None,
            fresh: Plan::hold([0.0; NJ], 0.0),
            seq: 0,
            goal_moves: 0,
            goal_holds: 0,
        }
    }

    /// Gives the MPC the robot's kinematics, which [`GoalUpdate::SelfMotion`] needs (without
    /// it the goal stays fixed).
    pub fn with_kinematics(mut self, panda: ArmModel) -> Self {
        self.kinematics = Some(Box::new(panda));
        self
    }

    /// Closed-loop replans that moved the goal along its self-motion manifold, and those whose
    /// moved goal was refused (no convergence or too near a limit: the goal in force stayed).
    pub fn goal_moves(&self) -> (u64, u64) {
        (self.goal_moves, self.goal_holds)
    }

    /// The planner.
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// The planner, mutable (e.g. to solve a one-off problem between replans).
    pub fn planner_mut(&mut self) -> &mut Planner {
        &mut self.planner
    }

    /// Accepts a goal `q_f` to be reached at `t_f`, given at `t_now` (the time of the state
    /// sample that [`Mpc::on_state`] will get next, or of the current one). The first plan is
    /// computed from that sample and deployed at `t_now + δ`, from the measured state. Calling
    /// it again (e.g. after a human intervention, same goal and `T_F`) drops the plan in force
    /// and restarts from the measured state.
    pub fn set_goal(&mut self, q_f: [f64; NJ], t_f: f64, t_now: f64) -> Result<(), PlanError> {
        let cfg = *self.planner.config();
        let t_first = t_now + cfg.delay;
        let remaining = t_f - t_first;
        let min = H as f64 * MIN_STEP;
        if !(remaining.is_finite() && remaining >= min) {
            return Err(PlanError::Horizon { remaining, min });
        }
        for (i, &q) in q_f.iter().enumerate() {
            let (lo, hi) = (
                self.planner.limits().q_min[i],
                self.planner.limits().q_max[i],
            );
            if !(q.is_finite() && q >= lo && q <= hi) {
                return Err(PlanError::Goal(unstuck_model::LimitViolation {
                    joint: i + 1,
                    kind: unstuck_model::LimitKind::Position,
                    value: q,
                    lower: lo,
                    upper: hi,
                }));
            }
        }
        let schedule = Schedule::new(t_first, t_f, &cfg);
        let pose = match (cfg.goal_update, cfg.initial_state, &self.kinematics) {
            (GoalUpdate::SelfMotion, InitialStateMode::Closed, Some(k)) => {
                Some(k.ee_pose(&JointVec::from(q_f)))
            }
            _ => None,
        };
        self.goal = Some(ActiveGoal {
            q_f,
            pose,
            schedule,
            count: schedule.count(),
            next: 0,
        });
        self.plan = None;
        Ok(())
    }

    /// Forgets the goal and the plan.
    pub fn clear(&mut self) {
        self.goal = None;
        self.plan = None;
    }

    /// The latest plan (deployed at its `t_k`), if any.
    pub fn plan_in_force(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// The schedule of the current goal.
    pub fn schedule(&self) -> Option<Schedule> {
        self.goal.map(|g| g.schedule)
    }

    /// True when every replan of the goal has been run (the last plan then runs out).
    pub fn is_done(&self) -> bool {
        self.goal.is_none_or(|g| g.next >= g.count)
    }

    /// Feeds one state sample (tick, time, measured state). When a replan is due, i.e. `t` has
    /// reached `t_k − δ` for the next scheduled `t_k`, runs it and returns what happened.
    /// Replans whose `t_k` has already passed (samples missed; with δ > 0 also `t_k = t`) are
    /// skipped. Allocation-free.
    pub fn on_state(&mut self, tick: u64, t: f64, measured: &JointState) -> Option<ReplanEvent> {
        const EPS: f64 = 1e-9;
        let delay = self.planner.config().delay;
        let mode = self.planner.config().initial_state;
        let g = self.goal.as_mut()?;
        // A slot is past when its deployment is not after this sample (with δ > 0: a plan
        // deployed at the time of the state it reads is late by its solve time, and with a
        // replan on every tick the MPC would then stay one slot behind for good), or, with
        // δ = 0, when it is before it.
        let past = if delay > 0.0 { t + EPS } else { t - EPS };
        while g.next < g.count && g.schedule.deploy_time(g.next) <= past {
            g.next += 1;
        }
        if g.next >= g.count {
            return None;
        }
        let index = g.next;
        let t_k = g.schedule.deploy_time(index);
        if t + EPS < t_k - delay {
            return None;
        }
        g.next += 1;
        let x0 = match &self.plan {
            Some(p) => {
                let x0 = initial_state(mode, p, &measured.q, t, t_k);
                if let (Some(pose), Some(k)) = (&g.pose, &self.kinematics) {
                    // The deviation from the plan in force, carried to the goal that plan
                    // ends at, put back on the goal's pose: the null-space part of it stays.
                    let at_k = p.sample(t_k).q;
                    let shifted = JointVec::from_fn(|i, _| p.q[i][H] + (x0.q[i] - at_k[i]));
                    match k.project_to_pose(pose, &shifted, PROJECTION_STEPS, MOVED_GOAL_MARGIN) {
                        Some(q) => {
                            g.q_f = q.into();
                            self.goal_moves += 1;
                        }
                        None => self.goal_holds += 1,
                    }
                }
                x0
            }
            // First plan: the measured state, carried to t_k with zero jerk (eq. 7, u = 0).
            None => {
                let d = t_k - t;
                JointState {
                    q: std::array::from_fn(|i| {
                        measured.q[i] + measured.dq[i] * d + measured.ddq[i] * d * d / 2.0
                    }),
                    dq: std::array::from_fn(|i| measured.dq[i] + measured.ddq[i] * d),
                    ddq: measured.ddq,
                }
            }
        };
        let result = self
            .planner
            .plan(&x0, &g.q_f, t_k, g.schedule.t_f, &mut self.fresh);
        if result.is_ok() {
            self.seq += 1;
            self.fresh.seq = self.seq;
            self.fresh.state_tick = tick;
            self.plan = Some(self.fresh);
        }
        Some(ReplanEvent {
            index,
            t_k,
            x0,
            q_f: g.q_f,
            result,
        })
    }
}
