//! The FR3's position-dependent velocity bounds in the plan: every 1 ms sample of a motion
//! towards the end of a joint's range is inside the bounds libfranka enforces at that sample's
//! position (`Limits::dq_bounds`, less the null-space margin), where the constant q̇_max box
//! alone would let the joint arrive too fast.

mod common;

use unstuck_model::{Arm, JointVec, LimitKind, Limits, NJ};
use unstuck_planner::{JointState, PlanError, Planner, PlannerConfig};
use unstuck_trajectory::Plan;

/// The largest excess over the robot's bounds at the sampled position, less `margin`, over every
/// 1 ms sample and joint (≤ 0: inside), and the fastest joint-1 speed.
fn worst_over_bounds(p: &Plan, l: &Limits, margin: f64) -> (f64, f64) {
    let (mut worst, mut fastest) = (f64::NEG_INFINITY, 0.0_f64);
    let mut t = p.t_k;
    while t <= p.end_time() {
        let s = p.sample(t);
        let (lo, hi) = l.dq_bounds(&JointVec::from(s.q));
        for i in 0..NJ {
            let (lo, hi) = ((lo[i] + margin).min(0.0), (hi[i] - margin).max(0.0));
            worst = worst.max(s.dq[i] - hi).max(lo - s.dq[i]);
        }
        fastest = fastest.max(s.dq[0].abs());
        t += 1e-3;
    }
    (worst, fastest)
}

#[test]
fn a_motion_to_the_end_of_a_joint_keeps_to_the_bounds_there() {
    let fr3 = Limits::for_arm(Arm::Fr3);
    let q0 = [1.0, 0.0, 0.0, -1.6, 0.0, 1.8, 0.0];
    let mut qf = q0;
    qf[0] = 2.70; // 0.044 rad short of joint 1's end: libfranka allows 0.48 rad/s up there
    for alpha in [0.0, 0.1] {
        let cfg = PlannerConfig::with_nullspace_alpha(alpha);
        let mut planner = Planner::new(&fr3, cfg).expect("planner");
        let mut plan = Plan::hold(q0, 0.0);
        planner
            .plan(&JointState::at_rest(q0), &qf, 0.0, 6.0, &mut plan)
            .expect("feasible");
        let (worst, fastest) = worst_over_bounds(&plan, &fr3, alpha);
        assert!(worst <= 1e-9, "alpha {alpha}: {worst} rad/s over the bound");
        // Over [1.0, 2.7] joint 1 may run at 0.475 − α rad/s only.
        let bound = fr3.dq_bounds_joint(0, 2.70).1 - alpha;
        assert!(fastest <= bound + 1e-9, "{fastest} vs {bound}");
        common::assert_within(&plan, planner.limits());
        // In 1.2 s the constant box of the same numbers allows the motion, and it arrives
        // faster than the robot allows near the end; with the bounds it is refused, naming
        // joint 1's velocity.
        let mut constant = fr3;
        constant.arm = Arm::Panda; // the Panda's constant bounds, the FR3's numbers
        let mut free = Planner::new(&constant, cfg).expect("planner");
        let mut fast = Plan::hold(q0, 0.0);
        free.plan(&JointState::at_rest(q0), &qf, 0.0, 1.2, &mut fast)
            .expect("feasible in the constant box");
        let over = worst_over_bounds(&fast, &fr3, alpha).0;
        assert!(over > 0.1, "the bounds did not bind: {over}");
        match planner.plan(&JointState::at_rest(q0), &qf, 0.0, 1.2, &mut plan) {
            Err(PlanError::Infeasible { joint, limit, .. }) => {
                assert_eq!((joint, limit), (1, LimitKind::Velocity));
            }
            other => panic!("{other:?}"),
        }
        common::assert_within(&plan, planner.limits());
    }
}

#[test]
fn panda_plans_are_the_constant_box_ones() {
    // A Panda's bounds do not depend on q: one pass, the constant box, and its plans are inside
    // the (constant) bounds at every sample.
    let panda = Limits::panda();
    let q0 = common::Q_HOME;
    let qf = [0.5, -0.3, 0.4, -1.8, 0.3, 2.0, 0.5];
    let mut planner = Planner::new(&panda, PlannerConfig::default()).expect("planner");
    assert!(!planner.limits().position_dependent());
    let mut plan = Plan::hold(q0, 0.0);
    planner
        .plan(&JointState::at_rest(q0), &qf, 0.0, 3.0, &mut plan)
        .expect("feasible");
    assert!(worst_over_bounds(&plan, &panda, 0.0).0 <= 0.0);
}

#[test]
fn a_joint_already_faster_than_its_bound_is_named() {
    let fr3 = Limits::for_arm(Arm::Fr3);
    let mut planner = Planner::new(&fr3, PlannerConfig::default()).expect("planner");
    // Joint 1 at 2.6 rising at 1.0 rad/s towards 2.7, where 0.475 rad/s is the most allowed.
    let x0 = JointState {
        q: [2.6, 0.0, 0.0, -1.6, 0.0, 1.8, 0.0],
        dq: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ddq: [0.0; NJ],
    };
    let mut qf = x0.q;
    qf[0] = 2.7;
    let mut plan = Plan::hold(x0.q, 0.0);
    match planner.plan(&x0, &qf, 0.0, 3.0, &mut plan) {
        Err(PlanError::InitialState(v)) => {
            assert_eq!((v.joint, v.kind), (1, LimitKind::Velocity));
            assert!(
                (v.upper - fr3.dq_bounds_joint(0, 2.7).1).abs() < 1e-12,
                "{v:?}"
            );
        }
        other => panic!("{other:?}"),
    }
}
