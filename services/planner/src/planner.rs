//! [`Planner`]: one MPC solve for all 7 joints (eqs. 5–14), 7 independent per-joint QPs (the
//! active-set solver, or Clarabel).

use std::time::Instant;

use unstuck_model::{LimitKind, LimitViolation, Limits, NJ};
use unstuck_trajectory::{Plan, HORIZON as H, KNOTS};

use crate::active_set::ActiveSet;
use crate::config::{ConfigError, PlannerConfig, SolverKind, R_WEIGHT};
use crate::qp::{Enforced, JointBounds, JointOutcome, JointQp, SolverFailure, Structure};

/// Smallest MPC step `h` the planner accepts (s).
pub const MIN_STEP: f64 = 1e-4;

/// Solves of one replan at most while position-dependent velocity bounds widen each joint's
/// position range to the plan's ([`Planner::plan`]).
const MAX_RANGE_PASSES: usize = 4;

/// Position, velocity and acceleration of every joint at one time (the MPC state `x`, eq. 2).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// rad
    pub q: [f64; NJ],
    /// rad/s
    pub dq: [f64; NJ],
    /// rad/s²
    pub ddq: [f64; NJ],
}

impl JointState {
    /// At rest at `q`.
    pub fn at_rest(q: [f64; NJ]) -> Self {
        JointState {
            q,
            ..Default::default()
        }
    }
}

/// The box the planner keeps every 1 ms sample in: the robot's limits with the velocity bound
/// reduced by the null-space margin and the acceleration/jerk bounds scaled (eqs. 12–13).
///
/// On an arm whose velocity bounds depend on the position (the FR3, [`Limits::dq_bounds`]) the
/// velocity bound of a joint is, in addition, the tightest of those bounds over the positions
/// the joint's motion covers, less the same margin ([`PlanningLimits::dq_over`]); the plan check
/// holds every segment to the bounds over the positions of that segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanningLimits {
    /// rad
    pub q_min: [f64; NJ],
    /// rad
    pub q_max: [f64; NJ],
    /// rad/s, symmetric
    pub dq_max: [f64; NJ],
    /// rad/s², symmetric
    pub ddq_max: [f64; NJ],
    /// rad/s³, symmetric
    pub jerk_max: [f64; NJ],
    /// The null-space velocity margin taken off each joint's velocity bound (rad/s).
    pub dq_margin: [f64; NJ],
    /// The robot's own limits (for its position-dependent velocity bounds).
    pub robot: Limits,
}

impl PlanningLimits {
    /// The planning box for `limits` under `cfg`'s margins.
    pub fn new(limits: &Limits, cfg: &PlannerConfig) -> Self {
        PlanningLimits {
            q_min: limits.q_min,
            q_max: limits.q_max,
            dq_max: std::array::from_fn(|i| limits.dq_max[i] - cfg.dq_margin[i]),
            ddq_max: limits.ddq_max.map(|v| v * cfg.ddq_scale),
            jerk_max: limits.jerk_max.map(|v| v * cfg.jerk_scale),
            dq_margin: cfg.dq_margin,
            robot: *limits,
        }
    }

    /// Joint `i`'s robot velocity bounds over positions in `[q_lo, q_hi]`, less the margin,
    /// never wider than the constant box and never excluding 0: `(lower, upper)` (rad/s).
    /// `None` where they are the constant box (always on a Panda).
    fn dq_range_over(&self, i: usize, q_lo: f64, q_hi: f64) -> Option<(f64, f64)> {
        let (lo, hi) = self.robot.dq_bounds_over(i, q_lo, q_hi);
        let v = self.robot.dq_max[i];
        if hi >= v && -lo >= v {
            return None;
        }
        let m = self.dq_margin[i];
        let cap = self.dq_max[i];
        Some(((lo + m).min(0.0).max(-cap), (hi - m).max(0.0).min(cap)))
    }

    /// The symmetric velocity bound (rad/s) of joint `i` for a motion whose positions stay in
    /// `[q_lo, q_hi]`: `dq_max[i]`, or less where the robot's position-dependent bounds are
    /// tighter somewhere in that range (less the margin, at least 0).
    pub fn dq_over(&self, i: usize, q_lo: f64, q_hi: f64) -> f64 {
        match self.dq_range_over(i, q_lo, q_hi) {
            None => self.dq_max[i],
            Some((lo, hi)) => hi.min(-lo),
        }
    }

    /// Whether any joint's velocity bound depends on its position.
    pub fn position_dependent(&self) -> bool {
        (0..NJ).any(|i| {
            self.dq_range_over(i, self.q_min[i], self.q_max[i])
                .is_some()
        })
    }

    /// `[lower, upper]` of joint `i` (0-based) for `kind` (position … jerk).
    pub fn range(&self, kind: LimitKind, i: usize) -> (f64, f64) {
        match kind {
            LimitKind::Position => (self.q_min[i], self.q_max[i]),
            LimitKind::Velocity => (-self.dq_max[i], self.dq_max[i]),
            LimitKind::Acceleration => (-self.ddq_max[i], self.ddq_max[i]),
            _ => (-self.jerk_max[i], self.jerk_max[i]),
        }
    }

    /// Joint `i`'s bounds with velocity bound `dq` (rad/s).
    fn joint_with_dq(&self, i: usize, dq: f64) -> JointBounds {
        JointBounds {
            dq,
            ..self.joint(i)
        }
    }

    fn joint(&self, i: usize) -> JointBounds {
        JointBounds {
            q_min: self.q_min[i],
            q_max: self.q_max[i],
            dq: self.dq_max[i],
            ddq: self.ddq_max[i],
            jerk: self.jerk_max[i],
        }
    }

    fn check_value(&self, kind: LimitKind, i: usize, value: f64) -> Result<(), LimitViolation> {
        let (lower, upper) = self.range(kind, i);
        if value.is_finite() && value >= lower && value <= upper {
            Ok(())
        } else {
            Err(LimitViolation {
                joint: i + 1,
                kind,
                value,
                lower,
                upper,
            })
        }
    }

    /// Checks a state (the initial state of a solve) against the box.
    pub fn check_state(&self, x: &JointState) -> Result<(), LimitViolation> {
        for i in 0..NJ {
            self.check_value(LimitKind::Position, i, x.q[i])?;
            self.check_value(LimitKind::Velocity, i, x.dq[i])?;
            self.check_value(LimitKind::Acceleration, i, x.ddq[i])?;
        }
        Ok(())
    }

    /// Checks that the whole plan, not only its knots, lies in the box: every segment's
    /// Bernstein control points of `q` (degree 4), `q̇` (3), `q̈` (2) and jerk (1) are inside,
    /// so by the convex-hull property is every value in between (every 1 ms sample included).
    /// Reports the first violating control point's value.
    pub fn check_plan(&self, p: &Plan) -> Result<(), LimitViolation> {
        // Fast pass: every control point against its joint's bounds, scaled once per joint
        // (h·q̇_max, h²·q̈_max), no report built; the report (the first violating point) only on
        // failure.
        let h = p.h;
        let inside = (0..NJ).all(|i| {
            let (q_lo, q_hi) = (self.q_min[i], self.q_max[i]);
            let (v, a, jm) = (
                self.dq_max[i] * h,
                self.ddq_max[i] * h * h,
                self.jerk_max[i],
            );
            // `!(x outside)` so that a NaN counts as outside.
            let mut ok = true;
            for j in 0..H {
                let (qc, dc, ac) = control_points(p, i, j);
                for c in qc {
                    ok &= c >= q_lo && c <= q_hi;
                }
                for c in dc {
                    ok &= c.abs() <= v;
                }
                if let Some((lo, hi)) = self.segment_dq_range(&qc, i) {
                    for c in dc {
                        ok &= c >= lo * h && c <= hi * h;
                    }
                }
                for c in ac {
                    ok &= c.abs() <= a;
                }
                ok &= p.jerk[i][j].abs() <= jm;
            }
            ok
        });
        if inside {
            return Ok(());
        }
        self.first_violation(p)
    }

    /// The position-dependent velocity bounds of joint `i` over a segment whose position control
    /// points are `qc` (the segment's positions lie in their hull), `None` where constant.
    fn segment_dq_range(&self, qc: &[f64; 5], i: usize) -> Option<(f64, f64)> {
        let lo = qc.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        let hi = qc.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        if !(lo.is_finite() && hi.is_finite()) {
            return None; // the position check reports it
        }
        self.dq_range_over(i, lo, hi)
    }

    /// The range `[lowest, highest]` of joint `i`'s positions over the whole plan `p`: the hull
    /// of its segments' Bernstein control points (every value in between lies inside it).
    pub fn q_range(&self, p: &Plan, i: usize) -> (f64, f64) {
        (0..H).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), j| {
            let (qc, _, _) = control_points(p, i, j);
            qc.iter().fold((lo, hi), |(l, u), &c| (l.min(c), u.max(c)))
        })
    }

    /// The first control point of `p` outside the box, in [`PlanningLimits::check_plan`]'s
    /// order (joint, segment, kind).
    fn first_violation(&self, p: &Plan) -> Result<(), LimitViolation> {
        let h = p.h;
        for i in 0..NJ {
            for j in 0..H {
                let (qc, dc, ac) = control_points(p, i, j);
                for v in qc {
                    self.check_value(LimitKind::Position, i, v)?;
                }
                for v in dc {
                    self.check_value(LimitKind::Velocity, i, v / h)?;
                }
                if let Some((lower, upper)) = self.segment_dq_range(&qc, i) {
                    for v in dc {
                        let value = v / h;
                        if !(value >= lower && value <= upper) {
                            return Err(LimitViolation {
                                joint: i + 1,
                                kind: LimitKind::Velocity,
                                value,
                                lower,
                                upper,
                            });
                        }
                    }
                }
                for v in ac {
                    self.check_value(LimitKind::Acceleration, i, v / (h * h))?;
                }
                self.check_value(LimitKind::Jerk, i, p.jerk[i][j])?;
            }
        }
        Ok(())
    }
}

/// The Bernstein control points of joint `i`'s segment `j` of `p`: of q (degree 4), of h·q̇ (3)
/// and of h²·q̈ (2), from the power coefficients in s = τ/h ∈ [0, 1].
fn control_points(p: &Plan, i: usize, j: usize) -> ([f64; 5], [f64; 4], [f64; 3]) {
    let h = p.h;
    let (q, dq, ddq) = (p.q[i][j], h * p.dq[i][j], h * h * p.ddq[i][j]);
    let u = h * h * h * p.jerk[i][j];
    let du = h * h * h * p.jerk[i][j + 1] - u;
    (
        bernstein5([q, dq, ddq / 2.0, u / 6.0, du / 24.0]),
        bernstein4([dq, ddq, u / 2.0, du / 6.0]),
        bernstein3([ddq, u, du / 2.0]),
    )
}

fn bernstein5(a: [f64; 5]) -> [f64; 5] {
    [
        a[0],
        a[0] + a[1] / 4.0,
        a[0] + a[1] / 2.0 + a[2] / 6.0,
        a[0] + 3.0 * a[1] / 4.0 + a[2] / 2.0 + a[3] / 4.0,
        a[0] + a[1] + a[2] + a[3] + a[4],
    ]
}

fn bernstein4(a: [f64; 4]) -> [f64; 4] {
    [
        a[0],
        a[0] + a[1] / 3.0,
        a[0] + 2.0 * a[1] / 3.0 + a[2] / 3.0,
        a[0] + a[1] + a[2] + a[3],
    ]
}

fn bernstein3(a: [f64; 3]) -> [f64; 3] {
    [a[0], a[0] + a[1] / 2.0, a[0] + a[1] + a[2]]
}

/// What a successful solve reports besides the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    /// Value of the cost (eq. 10) at the solution, summed over the joints:
    /// `Σ_{j=1..H} (q̇ⱼ² + q̈ⱼ²) + r Σ_{j=0..H−1} uⱼ²`.
    pub cost: f64,
    /// Wall time of the whole solve (7 QPs, projection, checks), µs.
    pub solve_time_us: f64,
    /// Largest iteration count over the joints (the solver's own: Clarabel's interior-point
    /// iterations, the active-set solver's additions and removals).
    pub iterations: u32,
    /// Largest terminal error `max |x_H − [q_F, 0, 0]|` over the joints.
    pub terminal_error: f64,
}

/// Why there is no new plan. The plan in force stays; the caller decides what to do.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// An input is NaN or infinite.
    #[error("{field} joint {joint} = {value} is not a finite number")]
    NotFinite {
        /// `q0`, `dq0`, `ddq0`, `qf`.
        field: &'static str,
        /// 1-based joint.
        joint: usize,
        /// The value.
        value: f64,
    },
    /// The goal is outside the position limits.
    #[error("goal qf: {0}")]
    Goal(LimitViolation),
    /// The initial state is outside the planning box.
    #[error("initial state: {0}")]
    InitialState(LimitViolation),
    /// `T_F − t_k` is not a usable horizon.
    #[error(
        "remaining time T_F - t_k = {remaining} s must be a number >= {min} s (h >= {MIN_STEP} s)"
    )]
    Horizon {
        /// `T_F − t_k` (s).
        remaining: f64,
        /// Smallest accepted (s).
        min: f64,
    },
    /// No trajectory within the limits reaches the goal at `T_F`.
    #[error(
        "infeasible: joint {joint} cannot reach its goal in {available:.3} s within its {} limit \
         (needs about {required:.3} s)",
        limit_name(*limit)
    )]
    Infeasible {
        /// 1-based joint.
        joint: usize,
        /// The binding limit: the one that alone needs the most time.
        limit: LimitKind,
        /// `T_F − t_k` (s).
        available: f64,
        /// Estimated shortest remaining time with every limit (s, ±1 %); infinite if more time
        /// does not help (e.g. the initial velocity runs into a position limit).
        required: f64,
    },
    /// The solver did not finish (iterations, numerics).
    #[error("solver failure on joint {joint}: {}", reason.as_str())]
    Solver {
        /// 1-based joint.
        joint: usize,
        /// The solver's reason.
        reason: SolverFailure,
    },
    /// The solution broke a limit by more than the solver tolerance (should not happen).
    #[error("solution check failed: {0}")]
    Check(LimitViolation),
}

fn limit_name(k: LimitKind) -> &'static str {
    match k {
        LimitKind::Position => "position",
        LimitKind::Velocity => "velocity",
        LimitKind::Acceleration => "acceleration",
        LimitKind::Jerk => "jerk",
        LimitKind::Torque => "torque",
        LimitKind::TorqueRate => "torque-rate",
    }
}

impl PlanError {
    /// Status word for JSON and logs: `infeasible`, `solver_failure` or `invalid_input`.
    pub fn status(&self) -> &'static str {
        match self {
            PlanError::Infeasible { .. } => "infeasible",
            PlanError::Solver { .. } | PlanError::Check(_) => "solver_failure",
            _ => "invalid_input",
        }
    }
}

/// The QP solver behind a [`Planner`] ([`SolverKind`]).
#[derive(Debug)]
enum Backend {
    ActiveSet(Box<ActiveSet>),
    Clarabel(Vec<JointQp>),
}

impl Backend {
    /// Solves joint `i`; `warm`: a replan (the active-set solver starts from and keeps its
    /// active set), not a diagnosis solve.
    #[allow(clippy::too_many_arguments)]
    fn solve(
        &mut self,
        st: &Structure,
        i: usize,
        x: [f64; 3],
        q_f: f64,
        h: f64,
        bd: &JointBounds,
        en: Enforced,
        warm: bool,
        jerk: &mut [f64],
    ) -> JointOutcome {
        match self {
            Backend::ActiveSet(s) => s.solve(st, i, x, q_f, h, R_WEIGHT, bd, en, warm, jerk),
            Backend::Clarabel(qps) => qps[i].solve(st, x, q_f, h, R_WEIGHT, bd, en, jerk),
        }
    }
}

/// The MPC planner: the 7 per-joint QPs, built once; every [`Planner::plan`] updates them in
/// place. No transport, no clock: the caller gives `t_k` and `T_F`.
#[derive(Debug)]
pub struct Planner {
    cfg: PlannerConfig,
    limits: PlanningLimits,
    /// Each joint's velocity bound in the solve under way ([`PlanningLimits::dq_over`]).
    dq_box: [f64; NJ],
    st: Structure,
    backend: Backend,
    scratch: Plan,
}

impl Planner {
    /// Builds the 7 QPs (allocates; do it once).
    pub fn new(limits: &Limits, cfg: PlannerConfig) -> Result<Planner, ConfigError> {
        cfg.check(limits)?;
        let st = Structure::new();
        let backend = match cfg.solver {
            SolverKind::ActiveSet => {
                Backend::ActiveSet(Box::new(ActiveSet::new(&st, cfg.max_iter)))
            }
            SolverKind::Clarabel => Backend::Clarabel(
                (0..NJ)
                    .map(|_| JointQp::new(&st, cfg.max_iter))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| ConfigError {
                        field: "solver".into(),
                        value: f64::NAN,
                        range: e,
                    })?,
            ),
        };
        let limits = PlanningLimits::new(limits, &cfg);
        Ok(Planner {
            cfg,
            dq_box: limits.dq_max,
            limits,
            st,
            backend,
            scratch: Plan::hold([0.0; NJ], 0.0),
        })
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The box every plan stays in.
    pub fn limits(&self) -> &PlanningLimits {
        &self.limits
    }

    /// Joint QP solves made so far, over all joints (diagnosis re-solves included).
    pub fn solver_calls(&self) -> u64 {
        match &self.backend {
            Backend::ActiveSet(s) => s.calls,
            Backend::Clarabel(qps) => qps.iter().map(|q| q.calls).sum(),
        }
    }

    /// The solver in use.
    pub fn solver(&self) -> SolverKind {
        self.cfg.solver
    }

    /// Size of each joint QP: (variables, equality rows, inequality rows).
    pub fn qp_size(&self) -> (usize, usize, usize) {
        self.st.size()
    }

    /// One MPC solve (eqs. 5–14): from `x0` at the deployment time `t_k` to `[q_f, 0, 0]` at
    /// `t_f`, with `h = (t_f − t_k)/H` (eq. 14). On success writes the plan into `out` (its `seq`
    /// and `state_tick` are left for the caller); on error `out` is untouched. Never panics,
    /// does not allocate.
    pub fn plan(
        &mut self,
        x0: &JointState,
        q_f: &[f64; NJ],
        t_k: f64,
        t_f: f64,
        out: &mut Plan,
    ) -> Result<SolveInfo, PlanError> {
        let start = Instant::now();
        for (field, v) in [
            ("q0", &x0.q),
            ("dq0", &x0.dq),
            ("ddq0", &x0.ddq),
            ("qf", q_f),
        ] {
            if let Some((i, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(PlanError::NotFinite {
                    field,
                    joint: i + 1,
                    value,
                });
            }
        }
        let remaining = t_f - t_k;
        let min = H as f64 * MIN_STEP;
        if !(remaining.is_finite() && remaining >= min) {
            return Err(PlanError::Horizon { remaining, min });
        }
        for (i, &q) in q_f.iter().enumerate() {
            self.limits
                .check_value(LimitKind::Position, i, q)
                .map_err(PlanError::Goal)?;
        }
        self.limits
            .check_state(x0)
            .map_err(PlanError::InitialState)?;
        let h = remaining / H as f64;

        // Position-dependent velocity bounds (FR3): each joint's box is the tightest bound over
        // the positions its motion covers. Start from [q0, q_F], solve, and while a joint's plan
        // leaves the range its box was made for, widen the range to the plan's and solve again;
        // the plan check below holds every segment to its own bounds in any case.
        let mut range: [(f64, f64); NJ] =
            std::array::from_fn(|i| (x0.q[i].min(q_f[i]), x0.q[i].max(q_f[i])));
        let dependent = self.limits.position_dependent();
        let mut iterations = 0;
        let mut jerk = [[0.0; KNOTS]; NJ];
        for _ in 0..if dependent { MAX_RANGE_PASSES } else { 1 } {
            self.dq_box = std::array::from_fn(|i| self.limits.dq_over(i, range[i].0, range[i].1));
            // A joint already faster than its box (measured from a robot that rode the bound
            // while it narrowed) has no plan inside it: said as for the constant box.
            if let Some(i) = (0..NJ).find(|&i| x0.dq[i].abs() > self.dq_box[i]) {
                return Err(PlanError::InitialState(LimitViolation {
                    joint: i + 1,
                    kind: LimitKind::Velocity,
                    value: x0.dq[i],
                    lower: -self.dq_box[i],
                    upper: self.dq_box[i],
                }));
            }
            iterations = self.solve_joints(x0, q_f, h, remaining, &mut jerk)?;
            if !dependent {
                break;
            }
            let p = &mut self.scratch;
            p.t_k = t_k;
            p.h = h;
            p.jerk = jerk;
            p.integrate(&x0.q, &x0.dq, &x0.ddq);
            let mut inside = true;
            for (i, r) in range.iter_mut().enumerate() {
                let (lo, hi) = self.limits.q_range(p, i);
                if lo < r.0 || hi > r.1 {
                    inside = false;
                    *r = (lo.min(r.0), hi.max(r.1));
                }
            }
            if inside {
                break;
            }
        }
        let p = &mut self.scratch;
        p.t_k = t_k;
        p.h = h;
        p.t_f = t_k + H as f64 * h;
        p.jerk = jerk;
        p.integrate(&x0.q, &x0.dq, &x0.ddq);
        self.limits.check_plan(p).map_err(PlanError::Check)?;
        self.finish(q_f, start, iterations, out)
    }

    /// Solves every joint's QP with the velocity bounds of `dq_box`; the largest iteration
    /// count.
    fn solve_joints(
        &mut self,
        x0: &JointState,
        q_f: &[f64; NJ],
        h: f64,
        remaining: f64,
        jerk: &mut [[f64; KNOTS]; NJ],
    ) -> Result<u32, PlanError> {
        let mut iterations = 0;
        for i in 0..NJ {
            let xi = [x0.q[i], x0.dq[i], x0.ddq[i]];
            let bd = self.limits.joint_with_dq(i, self.dq_box[i]);
            match self.backend.solve(
                &self.st,
                i,
                xi,
                q_f[i],
                h,
                &bd,
                Enforced::ALL,
                true,
                &mut jerk[i][..H],
            ) {
                JointOutcome::Solved { iterations: it } => iterations = iterations.max(it),
                JointOutcome::Infeasible => {
                    return Err(self.diagnose(i, xi, q_f[i], remaining));
                }
                JointOutcome::Failed(reason) => {
                    return Err(PlanError::Solver {
                        joint: i + 1,
                        reason,
                    })
                }
            }
        }
        Ok(iterations)
    }

    /// The solved plan in `scratch` to `out`, with its cost and terminal error.
    fn finish(
        &mut self,
        q_f: &[f64; NJ],
        start: Instant,
        iterations: u32,
        out: &mut Plan,
    ) -> Result<SolveInfo, PlanError> {
        let p = &self.scratch;
        let mut cost = 0.0;
        let mut terminal_error: f64 = 0.0;
        for (i, qf) in q_f.iter().enumerate() {
            cost += p.dq[i][1..].iter().map(|v| v * v).sum::<f64>();
            cost += p.ddq[i][1..].iter().map(|v| v * v).sum::<f64>();
            cost += R_WEIGHT * p.jerk[i][..H].iter().map(|v| v * v).sum::<f64>();
            terminal_error = terminal_error
                .max((p.q[i][H] - qf).abs())
                .max(p.dq[i][H].abs())
                .max(p.ddq[i][H].abs());
        }
        out.t_k = p.t_k;
        out.h = p.h;
        out.t_f = p.t_f;
        out.q = p.q;
        out.dq = p.dq;
        out.ddq = p.ddq;
        out.jerk = p.jerk;
        Ok(SolveInfo {
            cost,
            solve_time_us: start.elapsed().as_secs_f64() * 1e6,
            iterations,
            terminal_error,
        })
    }

    /// Is joint `i` feasible in `duration` with the `enforced` limits?
    fn feasible(&mut self, i: usize, x: [f64; 3], q_f: f64, duration: f64, en: Enforced) -> bool {
        let bd = self.limits.joint_with_dq(i, self.dq_box[i]);
        let mut jerk = [0.0; H];
        matches!(
            self.backend.solve(
                &self.st,
                i,
                x,
                q_f,
                duration / H as f64,
                &bd,
                en,
                false,
                &mut jerk
            ),
            JointOutcome::Solved { .. }
        )
    }

    /// Shortest duration (±1 %) in `[available, 100 s]` for which joint `i` is feasible with
    /// the `enforced` limits; `available` itself if already feasible, infinity if never.
    fn min_duration(
        &mut self,
        i: usize,
        x: [f64; 3],
        q_f: f64,
        available: f64,
        en: Enforced,
    ) -> f64 {
        if self.feasible(i, x, q_f, available, en) {
            return available;
        }
        let mut hi = 100.0_f64.max(2.0 * available);
        if !self.feasible(i, x, q_f, hi, en) {
            return f64::INFINITY;
        }
        let mut lo = available;
        while hi / lo > 1.01 {
            let mid = (lo * hi).sqrt();
            if self.feasible(i, x, q_f, mid, en) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        hi
    }

    /// Names the limit that makes `T_F` too short for joint `i`: each limit alone is given the
    /// shortest duration it allows; the binding one needs the most. Re-solves the same QP
    /// (bounds relaxed in place, finite), so it costs ~50 extra solves of one joint.
    fn diagnose(&mut self, i: usize, x: [f64; 3], q_f: f64, available: f64) -> PlanError {
        let required = self.min_duration(i, x, q_f, available, Enforced::ALL);
        const KINDS: [LimitKind; 4] = [
            LimitKind::Position,
            LimitKind::Velocity,
            LimitKind::Acceleration,
            LimitKind::Jerk,
        ];
        let mut limit = None;
        let mut worst = available;
        for kind in KINDS {
            let t = self.min_duration(i, x, q_f, available, Enforced::only(kind));
            if t > worst {
                worst = t;
                limit = Some(kind);
            }
        }
        // No limit is binding alone: a combination is. Name the first (highest derivative
        // first) whose relaxation alone makes the goal feasible.
        let limit = limit.unwrap_or_else(|| {
            KINDS
                .into_iter()
                .rev()
                .find(|&k| self.feasible(i, x, q_f, available, Enforced::all_but(k)))
                .unwrap_or(LimitKind::Velocity)
        });
        PlanError::Infeasible {
            joint: i + 1,
            limit,
            available,
            required,
        }
    }
}
