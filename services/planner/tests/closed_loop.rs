//! Library-level closed loop: the [`Mpc`] replans every metaperiod against a perfect triple
//! integrator driven at 1 kHz by the plan in force's jerk; the goal is reached at T_F.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use unstuck_model::NJ;
use unstuck_planner::{
    initial_state, InitialStateMode, JointState, Mpc, Planner, PlannerConfig, Schedule,
};
use unstuck_trajectory::{Plan, HORIZON};

const DT: f64 = 1e-3;

/// Runs one goal. `drift(t)` is a velocity (rad/s) added to the robot's joints on top of the
/// reference (what null-space motion with a stale Jacobian does). Returns the robot state at
/// T_F and the number of successful replans.
fn run(
    mode: InitialStateMode,
    q_f: [f64; NJ],
    t_f: f64,
    drift: impl Fn(f64) -> [f64; NJ],
) -> (JointState, u32) {
    let cfg = PlannerConfig {
        initial_state: mode,
        ..Default::default()
    };
    let planner = Planner::new(&panda(), cfg).expect("planner");
    let limits = *planner.limits();
    let mut mpc = Mpc::new(planner);
    let mut x = rest(Q_HOME);
    mpc.set_goal(q_f, t_f, 0.0).expect("goal");
    // What the shaper does: the plan in force switches at the new plan's t_k.
    let mut active: Option<Plan> = None;
    let mut pending: Option<Plan> = None;
    let mut solved = 0;
    let n = (t_f / DT).round() as u64;
    for tick in 0..=n {
        let t = tick as f64 * DT;
        if let Some(ev) = mpc.on_state(tick, t, &x) {
            let info = ev.result.expect("every replan solves");
            assert!(info.terminal_error <= 1e-9);
            let p = *mpc.plan_in_force().expect("plan");
            assert_eq!(p.state_tick, tick);
            assert_within(&p, &limits);
            pending = Some(p);
            solved += 1;
        }
        if let Some(p) = pending {
            if t + 1e-9 >= p.t_k {
                active = Some(p);
                pending = None;
            }
        }
        if tick == n {
            break;
        }
        // Perfect triple integrator over [t, t + DT] driven by the reference jerk, which is
        // continuous and piecewise linear: integrate exactly between its breakpoints (the
        // plan's knots inside the tick).
        let d = drift(t);
        let mut cuts = [t; HORIZON + 3];
        let mut nc = 1;
        if let Some(p) = &active {
            for j in 0..=HORIZON {
                let tj = p.knot_time(j);
                if tj > t && tj < t + DT {
                    cuts[nc] = tj;
                    nc += 1;
                }
            }
        }
        cuts[nc] = t + DT;
        nc += 1;
        for w in cuts[..nc].windows(2) {
            let (a, b) = (w[0], w[1]);
            let dt = b - a;
            let (j0, j1) = match &active {
                Some(p) => (p.sample(a).jerk, p.sample(b).jerk),
                None => ([0.0; NJ], [0.0; NJ]),
            };
            for i in 0..NJ {
                let (u, du) = (j0[i], j1[i] - j0[i]);
                x.q[i] += x.dq[i] * dt
                    + x.ddq[i] * dt * dt / 2.0
                    + u * dt.powi(3) / 6.0
                    + du * dt.powi(3) / 24.0
                    + d[i] * dt;
                x.dq[i] += x.ddq[i] * dt + u * dt * dt / 2.0 + du * dt * dt / 6.0;
                x.ddq[i] += u * dt + du * dt / 2.0;
            }
        }
    }
    (x, solved)
}

fn max_err(a: &[f64; NJ], b: &[f64; NJ]) -> f64 {
    (0..NJ).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

#[test]
fn closed_loop_reaches_the_goal_at_t_f() {
    let q_f = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6];
    let t_f = 5.0;
    let (x, solved) = run(InitialStateMode::Closed, q_f, t_f, |_| [0.0; NJ]);
    // t_k = 0.01 + 0.1 m while T_F − t_k ≥ 0.05 s: m = 0 … 49.
    assert_eq!(solved, 50);
    let e = max_err(&x.q, &q_f);
    assert!(e < 1e-7, "final position error {e}");
    assert!(
        x.dq.iter().all(|v| v.abs() < 1e-5),
        "final velocity {:?}",
        x.dq
    );
}

#[test]
fn open_loop_reaches_the_goal_without_disturbance() {
    let q_f = [-0.4, 0.3, 0.5, -1.5, -0.6, 2.2, -0.3];
    let (x, _) = run(InitialStateMode::Open, q_f, 3.0, |_| [0.0; NJ]);
    assert!(max_err(&x.q, &q_f) < 1e-7);
}

/// A drift of 0.02 rad/s on joint 3 for 1 s: the closed loop corrects it at the next replans,
/// the open loop keeps the 0.02 rad offset (paper Sec. II-B, Experiment 2).
#[test]
fn closed_loop_corrects_drift_and_open_loop_does_not() {
    let q_f = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6];
    let drift = |t: f64| {
        let mut d = [0.0; NJ];
        if (1.0..2.0).contains(&t) {
            d[2] = 0.02;
        }
        d
    };
    let (closed, _) = run(InitialStateMode::Closed, q_f, 4.0, drift);
    let (open, _) = run(InitialStateMode::Open, q_f, 4.0, drift);
    let ec = max_err(&closed.q, &q_f);
    let eo = max_err(&open.q, &q_f);
    assert!(ec < 1e-6, "closed loop error {ec}");
    assert!((eo - 0.02).abs() < 1e-3, "open loop error {eo}");
}

#[test]
fn schedule_follows_eq_14() {
    let cfg = PlannerConfig::default();
    let s = Schedule::new(0.01, 5.0, &cfg);
    assert_eq!(s.count(), 50);
    assert!((s.step(0) - 4.99 / HORIZON as f64).abs() < 1e-15);
    let last = s.deploy_times().last().expect("replans");
    assert!((last - 4.91).abs() < 1e-12);
    assert!(5.0 - last >= cfg.min_remaining);
}

#[test]
fn initial_state_estimates() {
    let mut jerk = [[0.0; unstuck_trajectory::KNOTS]; NJ];
    jerk[0][..HORIZON].fill(3.0);
    let p = Plan::from_jerk(0.0, 0.1, &Q_HOME, &[0.2; NJ], &[0.0; NJ], &jerk);
    let (t_s, t_k) = (0.29, 0.3);
    let mut q_meas = p.sample(t_s).q;
    q_meas[0] += 0.01;
    let open = initial_state(InitialStateMode::Open, &p, &q_meas, t_s, t_k);
    let closed = initial_state(InitialStateMode::Closed, &p, &q_meas, t_s, t_k);
    let at_k = p.sample(t_k);
    assert_eq!(open.q, at_k.q);
    assert!((closed.q[0] - (at_k.q[0] + 0.01)).abs() < 1e-12);
    assert_eq!(closed.dq, at_k.dq);
    assert_eq!(closed.ddq, at_k.ddq);
}
