//! The default solver (active set) against the reference (Clarabel) on thousands of replans
//! (issue 10, part 2): the same status, the same optimum, the same plan.
//!
//! Every case is one 7-joint `Planner::plan(x0, q_f, t_k, t_f)` solved by both planners, which see
//! the cases in the same order (so a warm-started solver meets real sequences of neighbouring
//! problems, and unrelated ones between them). Categories, one test each (they run side by side):
//!
//! - `sequence`: random goals (start and goal in the middle 80 % of each joint's range,
//!   `T_F ∈ [0.3, 6] s`), every replan of the shrinking horizon (metaperiod 0.1 s) from the plan in
//!   force, perturbed as a closed loop perturbs it (uniform noise on `q` and `q̇`, kept inside the
//!   planning box);
//! - `bound-active`: the shortest feasible `T_F` found by bisection with Clarabel (to 2e-4), from
//!   rest and from moving states, motions from 3 mrad to several rad (so that jerk, acceleration or
//!   velocity binds); then the whole sequence at `T_min·(1 + ε)`;
//! - `infeasible`: `T_min·(1 − ε)`, a joint running at speed into its position limit (no `T_F`
//!   helps), and input errors (state outside the box, goal outside the limits, too short a horizon,
//!   NaN);
//! - `near-T_F`: replans with 0.05–0.2 s left (`h` 2–8 ms), at irregular times, perturbed;
//! - `recorded`: the replans the [`Mpc`] makes in closed loop against the simulator (sensor noise,
//!   quantisation, friction, the imperfect joint controller, one run with a push), each replan's
//!   inputs recorded and then solved by both.
//!
//! Asserted for every case: the same status (`Ok` vs `Err`; for errors the same [`PlanError`]
//! variant; for `Infeasible` the same joint and limit; input errors the same message); for solved
//! cases the cost (`SolveInfo::cost`) within 1e-6 relative and every jerk knot within 1e-6 of the
//! largest |jerk| of that joint's plan plus an absolute floor [`knot_floor`] — unless the default
//! solver's plan of that joint has the lower cost, i.e. Clarabel is the one short of the optimum
//! ([`ARBITRATE_BY_COST`]; counted and printed). All mismatches are collected, the first ones
//! printed. Each test prints (eprintln) how many cases of which outcome it
//! compared and the worst differences:
//!
//! `cargo test -p unstuck-planner --test solver_agreement -- --nocapture`
#![allow(clippy::needless_range_loop)]

mod common;

use std::fmt::Write as _;

use common::{worst_sampled, Follower};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use unstuck_model::{ArmModel, Limits, NJ};
use unstuck_planner::{
    JointState, Mpc, PlanError, Planner, PlannerConfig, PlanningLimits, Schedule, SolveInfo,
    SolverKind, R_WEIGHT,
};
use unstuck_sim::{Command, Push, RobotMode, Sim, SimConfig};
use unstuck_trajectory::{Plan, HORIZON as H, KNOTS};

/// Cost agreement, relative to the reference cost.
const COST_REL: f64 = 1e-6;
/// Absolute floor of the cost agreement ((rad/s)²): a motion at the planner's resolution floor
/// (σ = 1e-6·h·q̇_max, see [`knot_floor`]) costs ~25·(1e-6·q̇_max)² ≈ 1e-10, so 1e-15 is far below
/// any cost that means a motion, and above the rounding of a zero one.
const COST_FLOOR: f64 = 1e-15;
/// Jerk-knot agreement, relative to the largest |jerk| of the joint's reference plan.
const KNOT_REL: f64 = 1e-6;

/// Absolute floor of the jerk-knot agreement for a joint with velocity bound `dq_max` at step `h`
/// (rad/s³). The planner scales each joint's QP by σ ≥ 1e-6·h·q̇_max (its resolution of "motion
/// still to do"); in those units a jerk of `σ/h³` is O(1). The floor is 1e-6 of that unit at the σ
/// floor, `1e-12·q̇_max/h²`: a difference below it is rounding of a joint that does (almost)
/// nothing, and it moves `q` by at most `floor·(25h)³/6 ≈ 2.6e-9·q̇_max·h`, under 2e-9 rad for
/// the longest step (T_F = 6 s) — a thousandth of the encoder's resolution.
fn knot_floor(h: f64, dq_max: f64) -> f64 {
    1e-12 * dq_max / (h * h)
}

/// Whether a jerk-knot difference beyond the tolerance is forgiven when the default solver's plan
/// of that joint has the lower cost (eq. 10) than Clarabel's. Both plans passed the planner's
/// exact limit check and each joint's QP is strongly convex, so the lower-cost plan is the closer
/// to the unique optimum: the difference then measures the reference's shortfall, not an error of
/// the default solver (whose own distance to the optimum is bounded by the reference's). Measured
/// against the first active-set solver (bba720a): 85 joints of ~2 500 cases, all at active
/// velocity/acceleration bounds, knots up to 2.3e-4 of max |jerk| apart, Clarabel's cost higher
/// in every one (by up to 8.7e-8 relative). `false` asserts the knots strictly.
const ARBITRATE_BY_COST: bool = true;

/// Cost (eq. 10) of joint `i` of a plan: `Σ_{j=1..H} q̇ⱼ² + q̈ⱼ² + r Σ_{j<H} uⱼ²`, as
/// `SolveInfo::cost` sums it over the joints.
fn joint_cost(p: &Plan, i: usize) -> f64 {
    p.dq[i][1..].iter().map(|v| v * v).sum::<f64>()
        + p.ddq[i][1..].iter().map(|v| v * v).sum::<f64>()
        + R_WEIGHT * p.jerk[i][..H].iter().map(|v| v * v).sum::<f64>()
}

/// Most mismatches described in the failure message.
const SHOWN: usize = 12;

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Joint positions uniform in the middle 80 % of each joint's range (as `unstuck bench plan` draws them).
fn random_q(rng: &mut Xoshiro256PlusPlus, l: &Limits) -> [f64; NJ] {
    std::array::from_fn(|i| {
        let (lo, hi) = (l.q_min[i], l.q_max[i]);
        let (c, w) = (0.5 * (lo + hi), 0.4 * (hi - lo));
        uniform(rng, c - w, c + w)
    })
}

fn state_at(p: &Plan, t: f64) -> JointState {
    let s = p.sample(t);
    JointState {
        q: s.q,
        dq: s.dq,
        ddq: s.ddq,
    }
}

/// What a closed loop does to the predicted state: uniform noise of `q_amp` on `q` and `dq_amp`
/// on `q̇` (none towards the velocity bound within 1 % of it), clamped into the planning box
/// (`q̈` is the plan's, as in the MPC's closed mode).
fn perturb(
    rng: &mut Xoshiro256PlusPlus,
    x: &JointState,
    lim: &PlanningLimits,
    q_amp: f64,
    dq_amp: f64,
) -> JointState {
    let mut y = *x;
    for i in 0..NJ {
        y.q[i] = (x.q[i] + uniform(rng, -q_amp, q_amp)).clamp(lim.q_min[i], lim.q_max[i]);
        let dq = x.dq[i] + uniform(rng, -dq_amp, dq_amp);
        // Not towards the velocity bound when already near it: a plan on a velocity plateau
        // (or accelerating into one) has no room there, and such a state is infeasible for any
        // T_F (the `runaway` cases of `infeasible_goals_and_bad_input` have those on purpose).
        if !(dq.abs() > x.dq[i].abs() && dq.abs() > 0.99 * lim.dq_max[i]) {
            y.dq[i] = dq.clamp(-lim.dq_max[i], lim.dq_max[i]);
        }
    }
    y
}

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    cases: usize,
    solved: usize,
    infeasible: usize,
    infeasible_unbounded: usize,
    other_errors: usize,
    /// Solved cases whose plan reaches ≥ 99.5 % of a velocity / acceleration / jerk limit.
    active: [usize; 3],
}

/// A planner with `cfg` but `solver`.
fn planner(mut cfg: PlannerConfig, solver: SolverKind) -> Planner {
    cfg.solver = solver;
    Planner::new(&Limits::panda(), cfg).expect("planner")
}

/// Both planners, the comparison and its record.
struct Compare {
    name: &'static str,
    default: Planner,
    reference: Planner,
    plan_d: Plan,
    plan_r: Plan,
    counts: Vec<(&'static str, Counts)>,
    /// Worst |Δcost| / |cost| and where.
    worst_cost: (f64, String),
    /// Worst max_j |Δu_j| / max_j |u_j| (per joint) and where.
    worst_knot: (f64, String),
    /// Worst share of the knot tolerance used (≤ 1 passes).
    worst_knot_tol: f64,
    /// Worst relative difference of `Infeasible::required` (reported, not asserted: it is a ±1 %
    /// estimate).
    worst_required: f64,
    mismatches: usize,
    /// Joints whose knots differ by more than the tolerance while the default solver's plan
    /// has the lower cost (see [`ARBITRATE_BY_COST`]), and the worst of those differences
    /// relative to the joint's max |jerk|.
    reference_worse: usize,
    worst_reference: f64,
    report: String,
    count_active: bool,
}

impl Compare {
    fn new(name: &'static str, cfg: PlannerConfig) -> Compare {
        Compare {
            name,
            default: planner(cfg, SolverKind::default()),
            reference: planner(cfg, SolverKind::Clarabel),
            plan_d: Plan::hold([0.0; NJ], 0.0),
            plan_r: Plan::hold([0.0; NJ], 0.0),
            counts: Vec::new(),
            worst_cost: (0.0, String::new()),
            worst_knot: (0.0, String::new()),
            worst_knot_tol: 0.0,
            worst_required: 0.0,
            mismatches: 0,
            reference_worse: 0,
            worst_reference: 0.0,
            report: String::new(),
            count_active: false,
        }
    }

    fn limits(&self) -> PlanningLimits {
        *self.reference.limits()
    }

    fn counts(&mut self, cat: &'static str) -> &mut Counts {
        let k = match self.counts.iter().position(|(c, _)| *c == cat) {
            Some(k) => k,
            None => {
                self.counts.push((cat, Counts::default()));
                self.counts.len() - 1
            }
        };
        &mut self.counts[k].1
    }

    fn mismatch(&mut self, what: String) {
        self.mismatches += 1;
        if self.mismatches <= SHOWN {
            let _ = writeln!(self.report, "  {what}");
        }
    }

    /// One case through both planners; returns the default solver's outcome (its plan is
    /// `self.plan_d` on `Ok`).
    fn case(
        &mut self,
        cat: &'static str,
        x0: &JointState,
        q_f: &[f64; NJ],
        t_k: f64,
        t_f: f64,
    ) -> Result<SolveInfo, PlanError> {
        let rd = self.default.plan(x0, q_f, t_k, t_f, &mut self.plan_d);
        let rr = self.reference.plan(x0, q_f, t_k, t_f, &mut self.plan_r);
        let here = format!(
            "[{cat}] x0 = {x0:?}, q_f = {q_f:?}, t_k = {t_k:?}, t_f = {t_f:?} (T_F − t_k = {:.4} s)",
            t_f - t_k
        );
        self.judge(cat, &here, &rd, &rr);
        rd
    }

    /// Compares two outcomes (and, when both solved, `plan_d` with `plan_r`); `here` describes
    /// the case.
    fn judge(
        &mut self,
        cat: &'static str,
        here: &str,
        rd: &Result<SolveInfo, PlanError>,
        rr: &Result<SolveInfo, PlanError>,
    ) {
        let here = || here.to_string();
        {
            let c = self.counts(cat);
            c.cases += 1;
            match &rr {
                Ok(_) => c.solved += 1,
                Err(PlanError::Infeasible { required, .. }) => {
                    c.infeasible += 1;
                    if !required.is_finite() {
                        c.infeasible_unbounded += 1;
                    }
                }
                Err(_) => c.other_errors += 1,
            }
        }
        match (rd, rr) {
            (Ok(a), Ok(b)) => {
                let d = (a.cost - b.cost).abs();
                let rel = d / b.cost.abs().max(COST_FLOOR);
                if rel > self.worst_cost.0 {
                    self.worst_cost = (rel, here());
                }
                if d > COST_REL * b.cost.abs() + COST_FLOOR {
                    self.mismatch(format!(
                        "cost {} vs {} (relative {rel:.2e}) {}",
                        a.cost,
                        b.cost,
                        here()
                    ));
                }
                let (pd, pr) = (self.plan_d, self.plan_r);
                if (pd.t_k, pd.h, pd.t_f) != (pr.t_k, pr.h, pr.t_f) {
                    self.mismatch(format!(
                        "times (t_k, h, t_f) {:?} vs {:?} {}",
                        (pd.t_k, pd.h, pd.t_f),
                        (pr.t_k, pr.h, pr.t_f),
                        here()
                    ));
                }
                let lim = self.limits();
                for i in 0..NJ {
                    let scale = pr.jerk[i].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                    let diff = (0..KNOTS)
                        .map(|j| (pd.jerk[i][j] - pr.jerk[i][j]).abs())
                        .fold(0.0_f64, f64::max);
                    let tol = KNOT_REL * scale + knot_floor(pr.h, lim.dq_max[i]);
                    self.worst_knot_tol = self.worst_knot_tol.max(diff / tol);
                    let rel = if scale > 0.0 { diff / scale } else { 0.0 };
                    if rel > self.worst_knot.0 {
                        self.worst_knot = (rel, format!("joint {} of {}", i + 1, here()));
                    }
                    if !(diff <= tol) {
                        // Both plans passed the planner's exact limit check and the joint's QP is
                        // strongly convex (r > 0): the plan with the lower cost of that joint is
                        // the closer to the unique optimum (|u − u*|² ≤ 2 (J(u) − J*)/μ).
                        let (ja, jr) = (joint_cost(&pd, i), joint_cost(&pr, i));
                        let rel_cost = (ja - jr) / jr.abs().max(COST_FLOOR);
                        if ARBITRATE_BY_COST && ja < jr {
                            self.reference_worse += 1;
                            self.worst_reference = self.worst_reference.max(diff / scale);
                        } else {
                            self.mismatch(format!(
                                "jerk knots of joint {}: max |Δu| = {diff:.3e} rad/s³ > {tol:.3e} \
                                 (max |u| {scale:.3e}; joint cost {d} − clarabel = {rel_cost:.3e} \
                                 relative) {}",
                                i + 1,
                                here(),
                                d = SolverKind::default(),
                            ));
                        }
                    }
                }
                if self.count_active {
                    let w = worst_sampled(&pr, &lim);
                    let c = self.counts(cat);
                    for k in 0..3 {
                        if w[k + 1] >= 0.995 {
                            c.active[k] += 1;
                        }
                    }
                }
            }
            (Err(a), Err(b)) => {
                let same = match (a, b) {
                    (
                        PlanError::Infeasible {
                            joint: ja,
                            limit: la,
                            required: qa,
                            ..
                        },
                        PlanError::Infeasible {
                            joint: jb,
                            limit: lb,
                            required: qb,
                            ..
                        },
                    ) => {
                        if qa.is_finite() && qb.is_finite() {
                            self.worst_required =
                                self.worst_required.max((qa - qb).abs() / qb.abs());
                        } else if qa.is_finite() != qb.is_finite() {
                            self.worst_required = f64::INFINITY;
                        }
                        ja == jb && la == lb
                    }
                    // The reasons are the solvers' own.
                    (PlanError::Solver { .. }, PlanError::Solver { .. })
                    | (PlanError::Check(_), PlanError::Check(_)) => true,
                    // Input errors are found before any solver runs: the same message.
                    _ => a.to_string() == b.to_string(),
                };
                if !same {
                    self.mismatch(format!("errors differ: {a} vs {b} {}", here()));
                }
            }
            (a, b) => {
                let show = |r: &Result<SolveInfo, PlanError>| match r {
                    Ok(i) => format!("solved (cost {})", i.cost),
                    Err(e) => e.to_string(),
                };
                self.mismatch(format!(
                    "status differs: {} vs {} {}",
                    show(a),
                    show(b),
                    here()
                ));
            }
        }
    }

    /// Prints the summary and fails on any mismatch.
    fn finish(self) {
        let d = SolverKind::default();
        let mut total = Counts::default();
        let mut lines = String::new();
        for (cat, c) in &self.counts {
            total.cases += c.cases;
            let _ = write!(
                lines,
                "\n  {cat:<14} {:>5} cases: {:>5} solved, {:>4} infeasible ({} with no T_F long \
                 enough), {} other errors",
                c.cases, c.solved, c.infeasible, c.infeasible_unbounded, c.other_errors
            );
            if self.count_active {
                let _ = write!(
                    lines,
                    "; ≥ 99.5 % of the limit: velocity {}, acceleration {}, jerk {}",
                    c.active[0], c.active[1], c.active[2]
                );
            }
        }
        eprintln!(
            "solver agreement [{}]: {d} vs clarabel, {} cases{lines}\n  worst cost difference \
             {:.2e} relative; worst jerk-knot difference {:.2e} of the joint's max |jerk| ({:.2e} \
             of the tolerance); worst Infeasible.required difference {:.2e} (not asserted); {} \
             mismatches\n  {} joints where the knots differ by more than the tolerance but {d}'s plan \
             has the lower cost (clarabel short of the optimum; worst {:.2e} of max |jerk|)\n  \
             worst knots at: {}",
            self.name,
            total.cases,
            self.worst_cost.0,
            self.worst_knot.0,
            self.worst_knot_tol,
            self.worst_required,
            self.mismatches,
            self.reference_worse,
            self.worst_reference,
            if self.worst_knot.1.is_empty() {
                "-"
            } else {
                &self.worst_knot.1
            },
        );
        assert!(total.cases > 0, "nothing compared");
        assert!(
            self.mismatches == 0,
            "[{}] {} of {} cases disagree ({d} vs clarabel); the first ones:\n{}",
            self.name,
            self.mismatches,
            total.cases,
            self.report
        );
    }
}

/// A goal: from `x_start`, first plan deployed at `t_first`, to `q_f` at `t_f`.
struct Goal {
    x_start: JointState,
    q_f: [f64; NJ],
    t_first: f64,
    t_f: f64,
}

/// Every replan of the shrinking horizon of `goal` through both solvers, from the default
/// solver's plan in force (a failed replan keeps it), perturbed by `noise` = (q, q̇) amplitudes;
/// the first replan in category `cats[0]`, the others in `cats[1]`. Returns false if the first
/// replan failed.
fn sequence(
    cmp: &mut Compare,
    cats: [&'static str; 2],
    rng: &mut Xoshiro256PlusPlus,
    goal: &Goal,
    noise: (f64, f64),
) -> bool {
    let cfg = *cmp.reference.config();
    let Goal {
        x_start,
        q_f,
        t_first,
        t_f,
    } = goal;
    let (q_f, t_f) = (q_f, *t_f);
    let sched = Schedule::new(*t_first, t_f, &cfg);
    let lim = cmp.limits();
    let mut in_force: Option<Plan> = None;
    for t_k in sched.deploy_times() {
        let x = match &in_force {
            None => *x_start,
            Some(p) => perturb(rng, &state_at(p, t_k), &lim, noise.0, noise.1),
        };
        let r = cmp.case(cats[usize::from(in_force.is_some())], &x, q_f, t_k, t_f);
        match r {
            Ok(_) => in_force = Some(cmp.plan_d),
            Err(_) if in_force.is_none() => return false,
            Err(_) => {}
        }
    }
    true
}

#[test]
fn random_goals_along_perturbed_shrinking_horizons() {
    let mut cmp = Compare::new("sequence", PlannerConfig::default());
    let l = Limits::panda();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(10);
    let cfg = *cmp.reference.config();
    let mut goals = 0;
    while goals < 36 {
        let q0 = random_q(&mut rng, &l);
        let q_f = random_q(&mut rng, &l);
        let t_f = uniform(&mut rng, 0.3, 6.0);
        let x = JointState::at_rest(q0);
        // An infeasible first replan is compared too (category `first`), then the goal is
        // drawn again.
        let goal = Goal {
            x_start: x,
            q_f,
            t_first: cfg.delay,
            t_f,
        };
        if sequence(
            &mut cmp,
            ["first", "sequence"],
            &mut rng,
            &goal,
            (1e-4, 1e-3),
        ) {
            goals += 1;
        }
    }
    cmp.finish();
}

/// Shortest remaining time (±2e-4 relative) in which the reference solver plans from `x0` to
/// `q_f`, found from its own infeasibility diagnosis (±1 %) and then by bisection; `None` if
/// the goal is already feasible in `floor` or no time helps.
fn shortest(c: &mut Planner, x0: &JointState, q_f: &[f64; NJ], floor: f64) -> Option<f64> {
    let mut out = Plan::hold([0.0; NJ], 0.0);
    let mut feasible = |rem: f64| match c.plan(x0, q_f, 0.0, rem, &mut out) {
        Ok(_) => Ok(()),
        Err(PlanError::Infeasible { required, .. }) => Err(required),
        Err(e) => panic!("bisection: {e}"),
    };
    let required = match feasible(floor) {
        Ok(()) => return None,
        Err(r) if !r.is_finite() => return None,
        Err(r) => r,
    };
    // `required` is feasible for the joint diagnosed (within 1 %); the others may need more.
    let lo_bound = required / 1.0101;
    let mut hi = required;
    for _ in 0..20 {
        match feasible(hi) {
            Ok(()) => break,
            Err(r) if r.is_finite() && r > hi => hi = r,
            Err(_) => hi *= 1.01,
        }
    }
    feasible(hi).ok()?;
    let mut lo = lo_bound.max(floor);
    while hi / lo > 1.0002 {
        let mid = (lo * hi).sqrt();
        if feasible(mid).is_ok() {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

#[test]
fn bound_active_and_just_infeasible_horizons() {
    let mut cmp = Compare::new("bound-active", PlannerConfig::default());
    cmp.count_active = true;
    let l = Limits::panda();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let mut found = 0;
    let mut tries = 0;
    while found < 24 && tries < 200 {
        tries += 1;
        // Motions from a few mrad (jerk and acceleration bind) to several rad (velocity binds).
        let q0 = random_q(&mut rng, &l);
        let far = random_q(&mut rng, &l);
        let s = 10f64.powf(uniform(&mut rng, -2.5, 0.0));
        let q_f: [f64; NJ] = std::array::from_fn(|i| q0[i] + s * (far[i] - q0[i]));
        // Half from rest, half from a moving state (the middle of a relaxed plan to elsewhere).
        let x0 = if found % 2 == 0 {
            JointState::at_rest(q0)
        } else {
            let other = random_q(&mut rng, &l);
            let mut p = Plan::hold(q0, 0.0);
            if cmp
                .reference
                .plan(&JointState::at_rest(q0), &other, 0.0, 6.0, &mut p)
                .is_err()
            {
                continue;
            }
            state_at(&p, uniform(&mut rng, 0.5, 3.0))
        };
        let Some(t_min) = shortest(&mut cmp.reference, &x0, &q_f, 0.05) else {
            continue;
        };
        found += 1;
        for eps in [2e-3, 2e-2] {
            let t_f = t_min * (1.0 + eps);
            // The whole shrinking horizon, perfect tracking: the tail of a tight plan stays tight.
            let goal = Goal {
                x_start: x0,
                q_f,
                t_first: 0.0,
                t_f,
            };
            sequence(
                &mut cmp,
                ["tight first", "tight sequence"],
                &mut rng,
                &goal,
                (0.0, 0.0),
            );
        }
        for eps in [0.03, 0.3] {
            let _ = cmp.case("just infeasible", &x0, &q_f, 0.0, t_min * (1.0 - eps));
        }
    }
    assert!(found >= 20, "only {found} bound-active goals found");
    cmp.finish();
}

#[test]
fn infeasible_goals_and_bad_input() {
    let mut cmp = Compare::new("infeasible", PlannerConfig::default());
    let l = Limits::panda();
    let lim = cmp.limits();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    // Too short a T_F for a random goal (most are infeasible; the feasible ones are compared too).
    for _ in 0..30 {
        let q0 = random_q(&mut rng, &l);
        let q_f = random_q(&mut rng, &l);
        let t_f = uniform(&mut rng, 0.06, 0.6);
        let _ = cmp.case("short T_F", &JointState::at_rest(q0), &q_f, 0.0, t_f);
    }
    // A joint running at speed into its position limit: no T_F is long enough.
    for k in 0..24 {
        let i = k % NJ;
        let mut x = JointState::at_rest(random_q(&mut rng, &l));
        let up = k % 2 == 0;
        let d = uniform(&mut rng, 1e-3, 0.03);
        let v = uniform(&mut rng, 0.5, 0.95) * lim.dq_max[i];
        x.q[i] = if up {
            lim.q_max[i] - d
        } else {
            lim.q_min[i] + d
        };
        x.dq[i] = if up { v } else { -v };
        let q_f = random_q(&mut rng, &l);
        let t_f = uniform(&mut rng, 0.5, 6.0);
        let _ = cmp.case("runaway", &x, &q_f, 0.0, t_f);
    }
    // Input errors: found before any solver runs, the same on both sides.
    let q0 = common::Q_HOME;
    let rest = JointState::at_rest(q0);
    let mut fast = rest;
    fast.dq[2] = 1.01 * lim.dq_max[2];
    let mut out_q = rest;
    out_q.q[3] = lim.q_max[3] + 0.01;
    let mut nan = rest;
    nan.ddq[5] = f64::NAN;
    let mut goal_out = q0;
    goal_out[0] = lim.q_min[0] - 0.1;
    for (x, q_f, t_f) in [
        (fast, q0, 2.0),
        (out_q, q0, 2.0),
        (nan, q0, 2.0),
        (rest, goal_out, 2.0),
        (rest, q0, 1e-3),
        (rest, q0, f64::INFINITY),
    ] {
        let _ = cmp.case("bad input", &x, &q_f, 0.0, t_f);
    }
    cmp.finish();
}

#[test]
fn near_the_final_time() {
    let mut cmp = Compare::new("near-T_F", PlannerConfig::default());
    let l = Limits::panda();
    let lim = cmp.limits();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
    let mut goals = 0;
    while goals < 40 {
        let q0 = random_q(&mut rng, &l);
        let q_f = random_q(&mut rng, &l);
        let t_f = uniform(&mut rng, 0.5, 6.0);
        if cmp
            .case("first", &JointState::at_rest(q0), &q_f, 0.0, t_f)
            .is_err()
        {
            continue;
        }
        goals += 1;
        let mut in_force = cmp.plan_d;
        // A shrinking sequence at irregular times with 0.2 s down to 0.05 s left.
        let mut rem: Vec<f64> = (0..8).map(|_| uniform(&mut rng, 0.05, 0.2)).collect();
        rem.sort_by(|a, b| b.total_cmp(a));
        for r in rem {
            let t_k = t_f - r;
            let x = perturb(&mut rng, &state_at(&in_force, t_k), &lim, 2e-5, 2e-4);
            if cmp.case("near T_F", &x, &q_f, t_k, t_f).is_ok() {
                in_force = cmp.plan_d;
            }
        }
        // Already at the goal, a little time left: nothing to do (σ at its floor).
        let _ = cmp.case(
            "at the goal",
            &JointState::at_rest(q_f),
            &q_f,
            t_f - 0.06,
            t_f,
        );
    }
    cmp.finish();
}

/// One recorded replan: the inputs the MPC gave its planner, and the plan it got.
struct Recorded {
    x0: JointState,
    t_k: f64,
    jerk: Option<[[f64; KNOTS]; NJ]>,
}

/// Runs the MPC (default solver) against the simulator in closed loop, as
/// `tests/sim_closed_loop.rs` does, and records every replan's inputs.
fn record(
    cfg: PlannerConfig,
    q0: [f64; NJ],
    q_f: [f64; NJ],
    t_f: f64,
    seed: u64,
    pushes: Vec<Push>,
) -> Vec<Recorded> {
    const DT: f64 = 1e-3;
    let panda = ArmModel::panda().expect("urdf");
    let mut mpc = Mpc::new(Planner::new(panda.limits(), cfg).expect("planner"));
    let mut sim = Sim::new(
        panda.clone(),
        SimConfig {
            seed,
            q0,
            pushes,
            ..SimConfig::default()
        },
    )
    .expect("sim");
    mpc.set_goal(q_f, t_f, 0.0).expect("goal");
    let mut rec = Vec::new();
    let mut follower = Follower::default();
    for tick in 0..(t_f / DT).round() as u64 {
        let t = tick as f64 * DT;
        let s = *sim.state();
        if s.mode == RobotMode::Reflex {
            break;
        }
        let measured = follower.measured(&s);
        if let Some(ev) = mpc.on_state(tick, t, &measured) {
            let jerk = match ev.result {
                Ok(_) => {
                    let p = *mpc.plan_in_force().expect("plan");
                    follower.offer(p);
                    Some(p.jerk)
                }
                Err(_) => None,
            };
            rec.push(Recorded {
                x0: ev.x0,
                t_k: ev.t_k,
                jerk,
            });
        }
        sim.step(&Command::Velocity(follower.command(t, DT)));
    }
    rec
}

#[test]
fn recorded_closed_loop_replans() {
    let home = common::Q_HOME;
    let push = Push {
        start: 1.5,
        duration: 0.6,
        ramp: 0.15,
        force: [12.0, -8.0, 0.0],
        moment: [0.0; 3],
    };
    let dense = PlannerConfig {
        metaperiod: 0.02,
        delay: 0.01,
        ..PlannerConfig::default()
    };
    // (config, goal, T_F, simulator seed, pushes)
    type Run = (PlannerConfig, [f64; NJ], f64, u64, Vec<Push>);
    let runs: [Run; 5] = [
        (
            PlannerConfig::default(),
            [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6],
            5.0,
            1,
            vec![],
        ),
        (
            PlannerConfig::default(),
            [-0.6, 0.2, 0.4, -1.6, -0.5, 2.2, -0.8],
            4.0,
            2,
            vec![],
        ),
        (
            PlannerConfig::default(),
            [0.3, -0.5, 0.2, -2.2, 0.2, 1.7, 0.3],
            1.0,
            3,
            vec![],
        ),
        (
            PlannerConfig::default(),
            [-0.4, -0.3, -0.3, -1.9, 0.4, 2.0, 0.5],
            4.0,
            4,
            vec![push],
        ),
        (
            dense,
            [0.2, 0.1, -0.2, -1.8, -0.3, 1.8, -0.4],
            3.0,
            5,
            vec![],
        ),
    ];
    let mut total = 0;
    let mut replay_worst: f64 = 0.0;
    for (k, (cfg, q_f, t_f, seed, pushes)) in runs.into_iter().enumerate() {
        let rec = record(cfg, home, q_f, t_f, seed, pushes);
        assert!(rec.len() > 5, "run {k}: {} replans", rec.len());
        total += rec.len();
        let mut cmp = Compare::new(
            [
                "recorded 1",
                "recorded 2",
                "recorded 3",
                "recorded push",
                "recorded 20 ms",
            ][k],
            cfg,
        );
        for r in &rec {
            let out = cmp.case("recorded", &r.x0, &q_f, r.t_k, t_f);
            // The recording is right: the default solver replays the MPC's own plans.
            match (out, r.jerk) {
                (Ok(_), Some(j)) => {
                    for i in 0..NJ {
                        let scale = j[i].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                        let diff = (0..KNOTS)
                            .map(|m| (cmp.plan_d.jerk[i][m] - j[i][m]).abs())
                            .fold(0.0_f64, f64::max);
                        let tol = KNOT_REL * scale + knot_floor(cmp.plan_d.h, 2.175);
                        replay_worst = replay_worst.max(diff / tol);
                        assert!(
                            diff <= tol,
                            "replay of run {k} at t_k = {}: joint {}",
                            r.t_k,
                            i + 1
                        );
                    }
                }
                (Err(_), None) => {}
                (o, j) => panic!(
                    "replay of run {k} at t_k = {}: {:?} but the MPC had a plan: {}",
                    r.t_k,
                    o.err(),
                    j.is_some()
                ),
            }
        }
        cmp.finish();
    }
    eprintln!(
        "recorded: {total} replans from 5 closed-loop runs against the simulator; the replay \
         reproduces the MPC's plans to {replay_worst:.2e} of the knot tolerance"
    );
}

/// The comparison itself finds a difference: a jerk knot or the cost off by more than the
/// tolerance, another status, another binding limit.
#[test]
fn the_comparison_catches_differences() {
    let mut cmp = Compare::new("self-check", PlannerConfig::default());
    let q_f = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6];
    let x0 = JointState::at_rest(common::Q_HOME);
    let info = cmp.case("same", &x0, &q_f, 0.0, 5.0).expect("solves");
    assert_eq!(cmp.mismatches, 0);
    let ok = Ok(info);
    // The largest knot of joint 1 off by 1e-5 of itself, away from zero (a higher cost).
    let (pd, pr) = (cmp.plan_d, cmp.plan_r);
    let scale = pr.jerk[0].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let k = (0..KNOTS)
        .find(|&k| pr.jerk[0][k].abs() == scale)
        .expect("largest knot");
    let u = pr.jerk[0][k];
    cmp.plan_d.jerk[0][k] += 1e-5 * scale * u.signum();
    cmp.judge("knot", "knot", &ok, &ok);
    assert_eq!(cmp.mismatches, 1);
    // The same difference towards a lower cost: the reference is the one short of the optimum.
    cmp.plan_d.jerk[0][k] = u - 1e-5 * scale * u.signum();
    cmp.judge("knot", "knot", &ok, &ok);
    assert_eq!(
        (cmp.mismatches, cmp.reference_worse),
        (
            usize::from(!ARBITRATE_BY_COST) + 1,
            usize::from(ARBITRATE_BY_COST)
        )
    );
    let m = cmp.mismatches;
    cmp.plan_d = pd;
    cmp.judge("same", "same", &ok, &ok);
    assert_eq!(cmp.mismatches, m);
    let mut dearer = info;
    dearer.cost *= 1.0 + 1e-5;
    cmp.judge("cost", "cost", &Ok(dearer), &ok);
    assert_eq!(cmp.mismatches, m + 1);
    let inf = |joint, limit| {
        Err(PlanError::Infeasible {
            joint,
            limit,
            available: 1.0,
            required: 2.0,
        })
    };
    use unstuck_model::LimitKind::{Acceleration, Velocity};
    cmp.judge("status", "status", &inf(1, Velocity), &ok);
    assert_eq!(cmp.mismatches, m + 2);
    cmp.judge("limit", "limit", &inf(1, Velocity), &inf(1, Acceleration));
    assert_eq!(cmp.mismatches, m + 3);
    cmp.judge("joint", "joint", &inf(1, Velocity), &inf(2, Velocity));
    assert_eq!(cmp.mismatches, m + 4);
    cmp.judge(
        "same error",
        "same error",
        &inf(4, Velocity),
        &inf(4, Velocity),
    );
    assert_eq!(cmp.mismatches, m + 4);
    assert_eq!(pr.jerk, cmp.plan_r.jerk);
}
