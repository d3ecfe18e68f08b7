//! The guiding hand inside the plant: the wrench the simulator applies equals the hand's
//! spring-damper computed independently from the true state (the model's forward kinematics and
//! Jacobian), and a gravity-compensated arm (torque interface, zero command) follows the hand.

mod common;

use nalgebra::{Vector3, Vector6};
use unstuck_model::JointVec;
use unstuck_sim::{Command, Guide, SimConfig};

fn guide() -> Guide {
    Guide {
        // The grip is taken at the first integrator substep at or after `start`: the first
        // substep of the step from t = 2.0 s, i.e. the state after 2000 ticks.
        start: 1.9999,
        waypoints: vec![[0.0, 0.08, 0.0], [0.03, 0.08, -0.03]],
        durations: vec![0.8, 0.8],
        pauses: Vec::new(),
        stiffness: 400.0,
        damping: 25.0,
        max_force: 15.0,
        ramp: 0.1,
        moment_damping: 0.5,
        max_moment: 1.0,
    }
}

#[test]
fn plant_applies_the_hand_wrench_of_the_true_state() {
    let g = guide();
    let mut cfg = SimConfig {
        guides: vec![g.clone()],
        ..SimConfig::default()
    };
    // The hold settles to rest exactly: no stick-slip creep, no sensor noise in the loop.
    cfg.friction.enabled = false;
    cfg.sensors.q_noise = 0.0;
    cfg.sensors.q_resolution = 0.0;
    cfg.sensors.dq_noise = 0.0;
    let load = cfg.model_load_error;
    let p = common::panda();
    let mut s = common::sim(cfg);
    for _ in 0..2000 {
        s.step(&Command::Idle);
    }
    let grip = p.ee_pose(&s.truth().q).translation.vector;
    let f_load = p.gravity_vector() * load;
    let w_load = Vector6::new(0.0, 0.0, 0.0, f_load[0], f_load[1], f_load[2]);
    let mut worst = 0.0f64;
    let mut largest = 0.0f64;
    for k in 2000..4000 {
        // The arm is pulled around in the torque interface (gravity compensation only).
        s.step(&Command::Torque(JointVec::zeros()));
        let t = (k + 1) as f64 * unstuck_sim::DT;
        let tr = s.truth();
        let j = p.jacobian(&tr.q);
        let twist = j * tr.dq;
        let w = g.wrench(
            t,
            &grip,
            &p.ee_pose(&tr.q).translation.vector,
            &Vector3::new(twist[3], twist[4], twist[5]),
            &Vector3::new(twist[0], twist[1], twist[2]),
        ) + w_load;
        worst = worst.max((tr.wrench - w).abs().max());
        largest = largest.max((w - w_load).abs().max());
        let tau = j.transpose() * tr.wrench;
        assert!(
            (tr.tau_ext - tau).abs().max() < 1e-9,
            "tick {k}: tau_ext is not J^T w"
        );
    }
    assert!(largest > 1.0, "the hand pulled: {largest} N");
    // The grip point is the position at the end of tick 2000 (the arm at rest to 1e-6 rad/s).
    assert!(
        worst < 1e-4,
        "wrench off the independent spring-damper by {worst:.2e}"
    );
    // After the release (t > 3.6 s) nothing but the load.
    assert!((s.truth().wrench - w_load).abs().max() < 1e-12);
}

#[test]
fn a_free_arm_follows_the_hand() {
    let g = Guide {
        start: 0.5,
        // The last segment holds the hand still at the goal for a second.
        waypoints: vec![[0.0, 0.08, 0.0], [0.0, 0.08, 0.0]],
        durations: vec![1.5, 1.0],
        ..guide()
    };
    let cfg = SimConfig {
        guides: vec![g.clone()],
        model_load_error: 0.0,
        ..SimConfig::default()
    };
    let p = common::panda();
    let mut s = common::sim(cfg);
    let mut grip = None;
    let mut dq3_signs = (false, false);
    for k in 0..2950 {
        if k == 500 {
            grip = Some(p.ee_pose(&s.truth().q).translation.vector);
        }
        // Admittance-like: the torque interface with zero torque (the robot compensates gravity),
        // plus a little joint damping so the released arm does not coast.
        let dq = s.state().dq;
        let tau = JointVec::from_fn(|i, _| -0.5 * dq[i]);
        s.step(&Command::Torque(tau));
        let v3 = s.truth().dq[2];
        dq3_signs.0 |= v3 > 0.01;
        dq3_signs.1 |= v3 < -0.01;
    }
    let grip = grip.expect("grip");
    let ee = p.ee_pose(&s.truth().q).translation.vector;
    let target = grip + Vector3::new(0.0, 0.08, 0.0);
    let err = (ee - target).norm();
    // Friction (≤ ~0.7 Nm per joint) against a 400 N/m hand: the arm ends within a few mm.
    assert!(
        err < 0.01,
        "end effector {:.1} mm from the hand point",
        1e3 * err
    );
    assert!((ee - grip).norm() > 0.07, "the arm moved with the hand");
    assert!(dq3_signs.0 || dq3_signs.1, "joint 3 moved");
}

#[test]
fn a_pausing_hand_holds_the_arm_at_its_waypoint_then_goes_on() {
    // A hesitation of 0.8 s at the first waypoint: the hand point rests there with the grip on,
    // the free arm comes to it, and the second segment starts after the pause.
    let g = Guide {
        start: 0.5,
        waypoints: vec![[0.0, 0.08, 0.0], [0.0, 0.08, -0.05]],
        durations: vec![1.0, 1.0],
        pauses: vec![0.8, 0.0],
        ..guide()
    };
    assert!((g.duration() - 2.8).abs() < 1e-12);
    let cfg = SimConfig {
        guides: vec![g.clone()],
        model_load_error: 0.0,
        ..SimConfig::default()
    };
    let p = common::panda();
    let mut s = common::sim(cfg);
    let mut grip = None;
    let mut at_pause_end = None;
    let mut pulled_in_pause = 0.0f64;
    for k in 0..3500 {
        if k == 500 {
            grip = Some(p.ee_pose(&s.truth().q).translation.vector);
        }
        let dq = s.state().dq;
        let tau = JointVec::from_fn(|i, _| -0.5 * dq[i]);
        s.step(&Command::Torque(tau));
        let t = (k + 1) as f64 * unstuck_sim::DT;
        if (1.6..2.3).contains(&t) {
            // Mid-pause the grip is full and the plant's wrench is the hand's of the true state.
            assert_eq!(g.grip(t), 1.0, "t {t}");
            let tr = s.truth();
            let twist = p.jacobian(&tr.q) * tr.dq;
            let w = g.wrench(
                t,
                grip.as_ref().expect("grip"),
                &p.ee_pose(&tr.q).translation.vector,
                &Vector3::new(twist[3], twist[4], twist[5]),
                &Vector3::new(twist[0], twist[1], twist[2]),
            );
            assert!((tr.wrench - w).abs().max() < 1e-4, "t {t}");
            pulled_in_pause = pulled_in_pause.max(w.abs().max());
        }
        if k + 1 == 2300 {
            at_pause_end = Some(p.ee_pose(&s.truth().q).translation.vector);
        }
    }
    let grip = grip.expect("grip");
    let mid = at_pause_end.expect("pause end") - grip;
    // At the end of the pause the arm is at waypoint 0 (friction leaves a few mm), not yet
    // on its way down to waypoint 1.
    assert!(
        (mid - Vector3::new(0.0, 0.08, 0.0)).norm() < 0.01,
        "end of the pause: {mid}"
    );
    assert!(pulled_in_pause > 0.0, "the grip is held in the pause");
    let end = p.ee_pose(&s.truth().q).translation.vector - grip;
    assert!(
        (end - Vector3::new(0.0, 0.08, -0.05)).norm() < 0.01,
        "after the second segment: {end}"
    );
}
