//! One solve: limits at every 1 ms, terminal state, agreement with an independent KKT solve,
//! infeasible goals, bad input.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use nalgebra::{DMatrix, DVector};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use unstuck_model::{LimitKind, NJ};
use unstuck_planner::{JointState, PlanError, Planner, PlannerConfig, R_WEIGHT};
use unstuck_trajectory::{Plan, HORIZON, KNOTS};

fn planner(cfg: PlannerConfig) -> Planner {
    Planner::new(&panda(), cfg).expect("planner")
}

fn fresh() -> Plan {
    Plan::hold([0.0; NJ], 0.0)
}

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// A random goal well inside the position limits.
fn random_q(rng: &mut Xoshiro256PlusPlus) -> [f64; NJ] {
    let l = panda();
    std::array::from_fn(|i| {
        let (lo, hi) = (l.q_min[i], l.q_max[i]);
        let c = 0.5 * (lo + hi);
        let w = 0.4 * (hi - lo);
        uniform(rng, c - w, c + w)
    })
}

#[test]
fn random_goals_respect_limits_every_ms_and_meet_the_terminal_state() {
    let mut pl = planner(PlannerConfig::default());
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let mut tight = 0;
    for _ in 0..40 {
        let q0 = random_q(&mut rng);
        let q_f = random_q(&mut rng);
        let t_f = uniform(&mut rng, 1.0, 6.0);
        let mut p = fresh();
        match pl.plan(&rest(q0), &q_f, 0.0, t_f, &mut p) {
            Ok(info) => {
                assert!(info.terminal_error <= 1e-9, "{info:?}");
                assert!(terminal_error(&p, &q_f) <= 1e-9);
                assert_within(&p, pl.limits());
                let w = worst_sampled(&p, pl.limits());
                if w[1] > 0.99 || w[2] > 0.99 {
                    tight += 1;
                }
                // Replan from the middle of the plan (moving initial state).
                let t_k = 0.4 * t_f;
                let s = p.sample(t_k);
                let x = JointState {
                    q: s.q,
                    dq: s.dq,
                    ddq: s.ddq,
                };
                let mut p2 = fresh();
                let info = pl.plan(&x, &q_f, t_k, t_f, &mut p2).expect("replan solves");
                assert!(info.terminal_error <= 1e-9);
                assert_within(&p2, pl.limits());
            }
            Err(PlanError::Infeasible { .. }) => {}
            Err(e) => panic!("unexpected {e}"),
        }
    }
    assert!(
        tight > 0,
        "no case had an active velocity/acceleration bound"
    );
}

/// A tight case: joint 1 moves 4 rad, close to its minimum time; the velocity bound is active
/// and the acceleration at 1 ms samples between knots stays inside too.
#[test]
fn tight_case_stays_inside_between_knots() {
    let mut pl = planner(PlannerConfig::default());
    let mut q0 = Q_HOME;
    let mut q_f = Q_HOME;
    q0[0] = -2.0;
    q_f[0] = 2.0;
    q0[1] = -0.5;
    q_f[1] = 0.4;
    let mut p = fresh();
    pl.plan(&rest(q0), &q_f, 0.0, 2.2, &mut p).expect("solved");
    let w = worst_sampled(&p, pl.limits());
    assert!(w[1] > 0.98, "velocity bound should be nearly active: {w:?}");
    assert_within(&p, pl.limits());
    assert!(terminal_error(&p, &q_f) <= 1e-9);
}

/// Independent reference: the equality-constrained QP (eqs. 5, 10, 11) built in physical units
/// from impulse responses of the FOH recursion, solved densely as a KKT system.
fn kkt_reference(x0: [f64; 3], q_f: f64, h: f64) -> (Vec<f64>, f64) {
    let respond = |x: [f64; 3], u: &[f64]| -> Plan {
        let mut jerk = [[0.0; KNOTS]; NJ];
        jerk[0][..HORIZON].copy_from_slice(u);
        let mut q0 = [0.0; NJ];
        let mut dq0 = [0.0; NJ];
        let mut ddq0 = [0.0; NJ];
        q0[0] = x[0];
        dq0[0] = x[1];
        ddq0[0] = x[2];
        Plan::from_jerk(0.0, h, &q0, &dq0, &ddq0, &jerk)
    };
    let free = respond(x0, &[0.0; HORIZON]);
    let n = HORIZON;
    // Rows: dq_1..dq_H, ddq_1..ddq_H (cost), terminal q_H, dq_H, ddq_H.
    let mut s_dq = DMatrix::zeros(n, n);
    let mut s_ddq = DMatrix::zeros(n, n);
    let mut e = DMatrix::zeros(3, n);
    for k in 0..n {
        let mut u = [0.0; HORIZON];
        u[k] = 1.0;
        let r = respond([0.0; 3], &u);
        for j in 1..=n {
            s_dq[(j - 1, k)] = r.dq[0][j];
            s_ddq[(j - 1, k)] = r.ddq[0][j];
        }
        e[(0, k)] = r.q[0][n];
        e[(1, k)] = r.dq[0][n];
        e[(2, k)] = r.ddq[0][n];
    }
    let a_dq = DVector::from_fn(n, |j, _| free.dq[0][j + 1]);
    let a_ddq = DVector::from_fn(n, |j, _| free.ddq[0][j + 1]);
    let hess = (s_dq.transpose() * &s_dq
        + s_ddq.transpose() * &s_ddq
        + DMatrix::identity(n, n) * R_WEIGHT)
        * 2.0;
    let grad = (s_dq.transpose() * &a_dq + s_ddq.transpose() * &a_ddq) * 2.0;
    let rhs_eq = DVector::from_vec(vec![q_f - free.q[0][n], -free.dq[0][n], -free.ddq[0][n]]);
    let mut kkt = DMatrix::zeros(n + 3, n + 3);
    kkt.view_mut((0, 0), (n, n)).copy_from(&hess);
    kkt.view_mut((0, n), (n, 3)).copy_from(&e.transpose());
    kkt.view_mut((n, 0), (3, n)).copy_from(&e);
    let mut rhs = DVector::zeros(n + 3);
    rhs.rows_mut(0, n).copy_from(&(-grad));
    rhs.rows_mut(n, 3).copy_from(&rhs_eq);
    let sol = kkt.lu().solve(&rhs).expect("KKT solvable");
    let u: Vec<f64> = sol.rows(0, n).iter().copied().collect();
    let r = respond(x0, &u);
    let cost: f64 = (1..=n)
        .map(|j| r.dq[0][j].powi(2) + r.ddq[0][j].powi(2))
        .sum::<f64>()
        + R_WEIGHT * u.iter().map(|v| v * v).sum::<f64>();
    (u, cost)
}

#[test]
fn agrees_with_dense_kkt_when_no_bound_is_active() {
    let mut pl = planner(PlannerConfig::default());
    let q0 = Q_HOME;
    let q_f = [0.3, -0.6, 0.2, -2.1, -0.25, 1.8, 0.4];
    // Moving initial state, small enough that no bound is active.
    let x0 = JointState {
        q: q0,
        dq: [0.1, -0.05, 0.0, 0.08, 0.0, -0.1, 0.02],
        ddq: [0.2, 0.0, -0.1, 0.0, 0.3, 0.0, 0.0],
    };
    let t_f = 4.0;
    let mut p = fresh();
    let info = pl.plan(&x0, &q_f, 0.0, t_f, &mut p).expect("solved");
    let w = worst_sampled(&p, pl.limits());
    assert!(
        w[1] < 0.5 && w[2] < 0.5 && w[3] < 0.5,
        "a bound is active: {w:?}"
    );
    let h = t_f / HORIZON as f64;
    let mut total = 0.0;
    for i in 0..NJ {
        let (u_ref, cost_ref) = kkt_reference([x0.q[i], x0.dq[i], x0.ddq[i]], q_f[i], h);
        total += cost_ref;
        let scale = u_ref.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for j in 0..HORIZON {
            let d = (p.jerk[i][j] - u_ref[j]).abs();
            assert!(
                d <= 1e-5 * scale,
                "joint {i} knot {j}: {} vs {} ",
                p.jerk[i][j],
                u_ref[j]
            );
        }
    }
    assert!(
        (info.cost - total).abs() <= 1e-7 * total,
        "cost {} vs reference {}",
        info.cost,
        total
    );
}

fn infeasible(
    pl: &mut Planner,
    q0: [f64; NJ],
    q_f: [f64; NJ],
    t_f: f64,
) -> (usize, LimitKind, f64) {
    let mut p = fresh();
    match pl.plan(&rest(q0), &q_f, 0.0, t_f, &mut p) {
        Err(PlanError::Infeasible {
            joint,
            limit,
            available,
            required,
        }) => {
            assert_eq!(available, t_f);
            assert!(required > t_f, "required {required}");
            (joint, limit, required)
        }
        other => panic!("expected infeasible, got {other:?}"),
    }
}

#[test]
fn infeasible_goals_name_joint_and_limit() {
    let mut pl = planner(PlannerConfig::default());
    // Joint 1: 2.5 rad in 1 s needs > 2.5/2.175 s at the velocity limit.
    let mut q_f = Q_HOME;
    q_f[0] = 2.5;
    let (joint, limit, required) = infeasible(&mut pl, Q_HOME, q_f, 1.0);
    assert_eq!((joint, limit), (1, LimitKind::Velocity));
    assert!(required > 2.5 / 2.175);
    // The estimated time is enough.
    let mut p = fresh();
    pl.plan(&rest(Q_HOME), &q_f, 0.0, required, &mut p)
        .expect("feasible at the reported time");

    // Joint 2: 0.3 rad in 0.3 s: acceleration-bound (2·sqrt(0.3/7.5) = 0.4 s at rest-to-rest).
    let mut q_f = Q_HOME;
    q_f[1] += 0.3;
    let (joint, limit, _) = infeasible(&mut pl, Q_HOME, q_f, 0.3);
    assert_eq!((joint, limit), (2, LimitKind::Acceleration));

    // Joint 4: 1e-4 rad in 6 ms: jerk-bound.
    let mut q_f = Q_HOME;
    q_f[3] += 1e-4;
    let (joint, limit, _) = infeasible(&mut pl, Q_HOME, q_f, 0.006);
    assert_eq!((joint, limit), (4, LimitKind::Jerk));

    // Message names joint and limit.
    let mut q_f = Q_HOME;
    q_f[0] = 2.5;
    let e = pl
        .plan(&rest(Q_HOME), &q_f, 0.0, 1.0, &mut fresh())
        .expect_err("infeasible");
    let msg = e.to_string();
    assert!(msg.contains("joint 1") && msg.contains("velocity"), "{msg}");
    assert_eq!(e.status(), "infeasible");
}

#[test]
fn position_limit_is_named_when_more_time_does_not_help() {
    let mut pl = planner(PlannerConfig::default());
    // Joint 4 at 0.05 rad from its upper limit, moving towards it at 1.5 rad/s: it cannot stop.
    let mut x = rest(Q_HOME);
    x.q[3] = -0.0698 - 0.05;
    x.dq[3] = 1.5;
    let q_f = Q_HOME;
    match pl.plan(&x, &q_f, 0.0, 3.0, &mut fresh()) {
        Err(PlanError::Infeasible {
            joint,
            limit,
            required,
            ..
        }) => {
            assert_eq!(joint, 4);
            assert_eq!(limit, LimitKind::Position);
            assert!(required.is_infinite());
        }
        other => panic!("expected infeasible, got {other:?}"),
    }
}

#[test]
fn velocity_margin_reduces_the_bound() {
    let alpha = 0.5;
    let mut pl = planner(PlannerConfig::with_nullspace_alpha(alpha));
    let mut q0 = Q_HOME;
    let mut q_f = Q_HOME;
    q0[0] = -2.0;
    q_f[0] = 2.0;
    // Feasible without the margin (see tight_case…), not with it: 4 rad at 1.675 rad/s > 2.2 s.
    match pl.plan(&rest(q0), &q_f, 0.0, 2.2, &mut fresh()) {
        Err(PlanError::Infeasible {
            joint: 1, limit, ..
        }) => {
            assert_eq!(limit, LimitKind::Velocity)
        }
        other => panic!("expected infeasible, got {other:?}"),
    }
    let mut p = fresh();
    pl.plan(&rest(q0), &q_f, 0.0, 3.5, &mut p).expect("solved");
    let peak = (0..=3500)
        .map(|k| p.sample(k as f64 * 1e-3).dq[0].abs())
        .fold(0.0, f64::max);
    assert!(peak <= 2.175 - alpha, "peak {peak}");
    assert!(peak > 2.175 - alpha - 0.2, "peak {peak}");
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut pl = planner(PlannerConfig::default());
    let mut p = fresh();
    let before = p;
    let mut x = rest(Q_HOME);
    x.q[2] = f64::NAN;
    let e = pl.plan(&x, &Q_HOME, 0.0, 2.0, &mut p).expect_err("NaN");
    assert!(
        matches!(
            e,
            PlanError::NotFinite {
                field: "q0",
                joint: 3,
                ..
            }
        ),
        "{e}"
    );
    let mut q_f = Q_HOME;
    q_f[3] = 0.5;
    let e = pl
        .plan(&rest(Q_HOME), &q_f, 0.0, 2.0, &mut p)
        .expect_err("goal");
    assert!(matches!(e, PlanError::Goal(v) if v.joint == 4), "{e}");
    let e = pl
        .plan(&rest(Q_HOME), &Q_HOME, 2.0, 2.0, &mut p)
        .expect_err("horizon");
    assert!(matches!(e, PlanError::Horizon { .. }), "{e}");
    let mut x = rest(Q_HOME);
    x.dq[6] = 3.0;
    let e = pl.plan(&x, &Q_HOME, 0.0, 2.0, &mut p).expect_err("initial");
    assert!(
        matches!(e, PlanError::InitialState(v) if v.joint == 7),
        "{e}"
    );
    assert_eq!(p, before, "the output plan must be untouched on error");
    assert_eq!(e.status(), "invalid_input");
}

#[test]
fn config_is_validated() {
    let cfg = PlannerConfig {
        ddq_scale: 1.5,
        ..Default::default()
    };
    let e = Planner::new(&panda(), cfg).expect_err("bad scale");
    assert_eq!(e.field, "ddq_scale");
    let cfg = PlannerConfig::with_nullspace_alpha(3.0);
    let e = Planner::new(&panda(), cfg).expect_err("margin above the limit");
    assert_eq!(e.field, "dq_margin[0]");
}
