//! The replan path allocates nothing after construction: a counting global allocator watches
//! `Planner::plan`, `Mpc::on_state` and the infeasibility diagnosis. With the active-set solver
//! (the default) the count must be 0. With Clarabel it must equal the number of `solve()` calls
//! times what one bare `solve()` allocates (measured here on a plain QP): Clarabel 0.11 rebuilds
//! its internal timer maps on every `solve()` (`info.reset` clears the nested `HashMap`s of
//! `Timers`), so that number is not 0; the planner's own code adds nothing.
//! Separate test binary, so the allocator only affects these tests.

use unstuck_model::{Limits, NJ};
use unstuck_planner::{JointState, Mpc, PlanError, Planner, PlannerConfig, SolverKind};
use unstuck_trajectory::Plan;

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

const Q_HOME: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

/// Allocations of one bare Clarabel `solve()` on a tiny QP, after a warm-up solve.
fn clarabel_allocs_per_solve() -> usize {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
    let p = CscMatrix::new(2, 2, vec![0, 1, 3], vec![0, 0, 1], vec![2.0, 0.5, 2.0]);
    let a = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![1.0, 1.0]);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .build()
        .expect("settings");
    let cones = [SupportedConeT::NonnegativeConeT(2)];
    let mut s =
        DefaultSolver::new(&p, &[1.0, -1.0], &a, &[1.0, 1.0], &cones, settings).expect("solver");
    s.solve();
    s.solve();
    let ((), n) = count(|| {
        for _ in 0..10 {
            s.solve();
        }
    });
    assert_eq!(
        n % 10,
        0,
        "bare solve allocates a varying amount: {n} in 10"
    );
    n / 10
}

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = unstuck_bench::allocations();
    let r = f();
    (r, unstuck_bench::allocations() - before)
}

/// What one joint solve of `solver` may allocate.
fn allocs_per_solve(solver: SolverKind) -> usize {
    match solver {
        SolverKind::ActiveSet => 0,
        SolverKind::Clarabel => clarabel_allocs_per_solve(),
    }
}

fn planner(solver: SolverKind) -> Planner {
    let cfg = PlannerConfig {
        solver,
        ..PlannerConfig::default()
    };
    Planner::new(&Limits::panda(), cfg).expect("planner")
}

#[test]
fn active_set_replans_allocate_nothing() {
    replans_allocate_only_inside_the_solver(SolverKind::ActiveSet);
}

#[test]
fn clarabel_replans_allocate_only_inside_clarabel() {
    replans_allocate_only_inside_the_solver(SolverKind::Clarabel);
}

#[test]
fn active_set_session_and_diagnosis_allocate_nothing() {
    session_and_diagnosis_allocate_only_inside_the_solver(SolverKind::ActiveSet);
}

#[test]
fn clarabel_session_and_diagnosis_allocate_only_inside_clarabel() {
    session_and_diagnosis_allocate_only_inside_the_solver(SolverKind::Clarabel);
}

fn replans_allocate_only_inside_the_solver(solver: SolverKind) {
    let mut pl = planner(solver);
    let q_f = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6];
    let mut p = Plan::hold(Q_HOME, 0.0);
    // Warm-up (first solve may touch lazily initialised state).
    pl.plan(&JointState::at_rest(Q_HOME), &q_f, 0.0, 5.0, &mut p)
        .expect("solved");
    let per_solve = allocs_per_solve(solver);
    println!("one {solver} solve allocates {per_solve} times");
    let calls = pl.solver_calls();
    let (ok, n) = count(|| {
        let mut ok = 0;
        for m in 0..40 {
            let t_k = 0.01 + 0.1 * m as f64;
            let s = p.sample(t_k);
            let x = JointState {
                q: s.q,
                dq: s.dq,
                ddq: s.ddq,
            };
            let mut next = p;
            if pl.plan(&x, &q_f, t_k, 5.0, &mut next).is_ok() {
                ok += 1;
                p = next;
            }
        }
        ok
    });
    assert_eq!(ok, 40);
    let solves = (pl.solver_calls() - calls) as usize;
    assert_eq!(solves, 40 * NJ);
    assert_eq!(
        n,
        solves * per_solve,
        "40 replans ({solves} solves) allocated {n} times"
    );
}

fn session_and_diagnosis_allocate_only_inside_the_solver(solver: SolverKind) {
    let per_solve = allocs_per_solve(solver);
    let mut pl = planner(solver);
    // Warm-up: the first solve of each joint also creates Clarabel's timer maps.
    pl.plan(
        &JointState::at_rest(Q_HOME),
        &Q_HOME,
        0.0,
        1.0,
        &mut Plan::hold(Q_HOME, 0.0),
    )
    .expect("solved");
    let mut mpc = Mpc::new(pl);
    let q_f = [-0.4, 0.3, 0.5, -1.5, -0.6, 2.2, -0.3];
    let calls = mpc.planner().solver_calls();
    mpc.set_goal(q_f, 2.0, 0.0).expect("goal");
    let mut x = JointState::at_rest(Q_HOME);
    let (events, n) = count(|| {
        let mut events = 0;
        for tick in 0..=2000u64 {
            let t = tick as f64 * 1e-3;
            if let Some(ev) = mpc.on_state(tick, t, &x) {
                assert!(ev.result.is_ok());
                events += 1;
            }
            if let Some(p) = mpc.plan_in_force() {
                let s = p.sample(t);
                x = JointState {
                    q: s.q,
                    dq: s.dq,
                    ddq: s.ddq,
                };
            }
        }
        events
    });
    assert_eq!(events, 20);
    let solves = (mpc.planner().solver_calls() - calls) as usize;
    assert_eq!(n, solves * per_solve, "the session allocated {n} times");

    // Infeasible goal: the diagnosis re-solves in place.
    let pl = mpc.planner_mut();
    let mut q_f = Q_HOME;
    q_f[0] = 2.5;
    let mut p = Plan::hold(Q_HOME, 0.0);
    let calls = pl.solver_calls();
    let (r, n) = count(|| pl.plan(&JointState::at_rest(Q_HOME), &q_f, 0.0, 1.0, &mut p));
    assert!(matches!(r, Err(PlanError::Infeasible { joint: 1, .. })));
    let solves = (pl.solver_calls() - calls) as usize;
    assert!(solves > 10);
    assert_eq!(n, solves * per_solve, "the diagnosis allocated {n} times");
}
