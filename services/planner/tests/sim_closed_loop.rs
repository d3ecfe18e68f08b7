//! Library-level closed loop against the simulator: the [`Mpc`] replans every metaperiod from the
//! simulated robot's measured joint positions (noise, quantisation, friction with stiction, the
//! imperfect internal joint controller) and the velocity interface is fed the plan's average
//! velocity over each 1 ms step, as the shaper does. The goal is reached at T_F.

mod common;

use common::Follower;
use unstuck_model::{Arm, ArmModel, JointVec, NJ};
use unstuck_planner::{InitialStateMode, Mpc, Planner, PlannerConfig};
use unstuck_sim::{Command, RobotMode, Sim, SimConfig};

const DT: f64 = 1e-3;
const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

/// Runs one goal; returns (joint error at T_F (rad, max over joints), end-effector error (m)).
fn run(mode: InitialStateMode, q_f: [f64; NJ], t_f: f64, seed: u64) -> (f64, f64) {
    run_arm(Arm::Panda, mode, q_f, t_f, seed)
}

/// [`run`] on `arm`'s model, limits and simulator.
fn run_arm(arm: Arm, mode: InitialStateMode, q_f: [f64; NJ], t_f: f64, seed: u64) -> (f64, f64) {
    let panda = ArmModel::new(arm).expect("urdf");
    let cfg = PlannerConfig {
        initial_state: mode,
        ..Default::default()
    };
    let mut mpc = Mpc::new(Planner::new(panda.limits(), cfg).expect("planner"));
    let mut sim = Sim::new(
        panda.clone(),
        SimConfig {
            seed,
            q0: Q0,
            ..SimConfig::default()
        },
    )
    .expect("sim");
    mpc.set_goal(q_f, t_f, 0.0).expect("goal");
    let mut follower = Follower::default();
    let n = (t_f / DT).round() as u64;
    for tick in 0..n {
        let t = tick as f64 * DT;
        let s = *sim.state();
        assert_ne!(
            s.mode,
            RobotMode::Reflex,
            "reflex at t = {t}: {:?}",
            s.error
        );
        let measured = follower.measured(&s);
        if let Some(ev) = mpc.on_state(tick, t, &measured) {
            ev.result.expect("every replan solves");
            if let Some(p) = mpc.plan_in_force() {
                follower.offer(*p);
            }
        }
        sim.step(&Command::Velocity(follower.command(t, DT)));
    }
    let q = sim.truth().q;
    let qf = JointVec::from(q_f);
    let joint_err = (q - qf).amax();
    let ee_err =
        (panda.ee_pose(&q).translation.vector - panda.ee_pose(&qf).translation.vector).norm();
    (joint_err, ee_err)
}

#[test]
fn closed_loop_reaches_the_goal_in_the_simulator() {
    for (arm, goal, tf, seed) in [
        (Arm::Panda, [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6], 5.0, 1),
        (Arm::Panda, [-0.6, 0.2, 0.4, -1.6, -0.5, 2.2, -0.8], 4.0, 2),
        (Arm::Fr3, [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6], 5.0, 1),
        // Joint 1 to 0.1 rad of its end, where its velocity bound is 0.85 rad/s (the whole
        // motion's box): 2.64 rad in 6 s.
        (Arm::Fr3, [2.64, 0.2, 0.4, -1.6, -0.5, 2.2, -0.8], 6.0, 2),
    ] {
        let (joint, ee) = run_arm(arm, InitialStateMode::Closed, goal, tf, seed);
        eprintln!(
            "closed loop, {arm}, goal {goal:?}: {:.3} mm, {joint:.2e} rad",
            ee * 1e3
        );
        // The arm is still moving into q_F through the impedance loop at T_F: a few tenths of
        // a millimetre remain (measured ~0.1–0.4 mm).
        assert!(ee < 1e-3, "end-effector error {:.3} mm at T_F", ee * 1e3);
        assert!(joint < 5e-3, "joint error {joint:.2e} rad at T_F");
    }
}

#[test]
fn open_loop_also_arrives_without_null_space_motion() {
    let (_, ee) = run(
        InitialStateMode::Open,
        [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6],
        5.0,
        1,
    );
    eprintln!("open loop: {:.3} mm", ee * 1e3);
    assert!(ee < 2e-3, "end-effector error {:.3} mm at T_F", ee * 1e3);
}
