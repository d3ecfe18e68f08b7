//! The robot refuses commands beyond its limits (libfranka's reflexes), stops, and waits for
//! `recover()`. Nothing from outside can make it panic.

mod common;

use unstuck_model::{ArmModel, JointVec, LimitKind};
use unstuck_sim::{Command, ReflexError, RobotMode, Sim, SimConfig};

fn sim() -> Sim {
    common::sim(SimConfig::default())
}

/// Accelerates joint `j` at `a` rad/s² up to `v` rad/s, for `ticks` ticks (legal if the jump
/// to `a` from rest, a/DT, is within the jerk limit).
fn ramp_to(s: &mut Sim, j: usize, a: f64, v: f64, ticks: usize) {
    for k in 1..=ticks {
        let mut dq = JointVec::zeros();
        dq[j] = (a * k as f64 * 1e-3).min(v);
        let st = s.step(&Command::Velocity(dq));
        assert!(st.error.is_none(), "{:?}", st.error);
    }
}

/// The robot stops after a reflex: over 0.8–1.0 s after it, no joint moves more than 1 mrad, and
/// commands are ignored meanwhile. (The hold is the fixed-gain joint impedance: in the extended
/// pose of the position-limit test joint 2 is underdamped and takes ~0.7 s to settle.)
fn assert_stops(s: &mut Sim) {
    let mut q_early = JointVec::zeros();
    let mut vmax: f64 = 0.0;
    for k in 0..1000 {
        let st = s.step(&Command::Velocity(JointVec::from_element(1.0)));
        assert_eq!(st.mode, RobotMode::Reflex);
        if k == 800 {
            q_early = s.truth().q;
        }
        if k >= 800 {
            vmax = vmax.max(s.truth().dq.amax());
        }
    }
    let moved = (s.truth().q - q_early).amax();
    eprintln!("after the reflex: moved {moved:.2e} rad, max speed {vmax:.2e} rad/s");
    assert!(
        moved < 1e-3,
        "still moving 0.8 s after the reflex: {moved} rad in 0.2 s"
    );
    assert!(vmax < 1e-2, "still moving at {vmax} rad/s");
}

#[test]
fn velocity_above_limit_is_refused() {
    let mut s = sim();
    let lim = ArmModel::panda().expect("urdf").limits().dq_max;
    // Ramp joint 5 legally to just below its limit (tolerance 1 %), then exceed it.
    ramp_to(&mut s, 4, 5.0, lim[4] * 1.005, 600);
    let mut dq = JointVec::zeros();
    dq[4] = lim[4] * 1.005 + 0.01 * lim[4];
    let st = *s.step(&Command::Velocity(dq));
    match st.error {
        Some(ReflexError::JointMotionGeneratorVelocityLimitsViolation(v)) => {
            assert_eq!(v.joint, 5);
            assert_eq!(v.kind, LimitKind::Velocity);
        }
        e => panic!("expected a velocity limit violation, got {e:?}"),
    }
    assert_eq!(st.mode, RobotMode::Reflex);
    assert!(st
        .error
        .expect("error")
        .to_string()
        .starts_with("joint_motion_generator_velocity_limits_violation: joint 5 dq"));
    assert_stops(&mut s);
    // Recovery: Idle, then a new motion from rest is accepted.
    assert!(s.recover().is_some());
    assert_eq!(s.state().mode, RobotMode::Idle);
    assert!(s.step(&Command::Idle).error.is_none());
    ramp_to(&mut s, 4, 1.0, 0.1, 50);
    assert_eq!(s.state().mode, RobotMode::Move);
}

#[test]
fn velocity_jump_is_an_acceleration_violation() {
    let mut s = sim();
    let mut dq = JointVec::zeros();
    dq[1] = 0.02; // 20 rad/s² in one tick; joint 2's limit is 7.5
    let st = *s.step(&Command::Velocity(dq));
    match st.error {
        Some(ReflexError::JointMotionGeneratorVelocityDiscontinuity(v)) => {
            assert_eq!(v.joint, 2);
            assert_eq!(v.kind, LimitKind::Acceleration);
        }
        e => panic!("got {e:?}"),
    }
}

#[test]
fn acceleration_jump_is_a_jerk_violation() {
    let mut s = sim();
    // 5 rad/s² on joint 2 is legal, but switching it on within one tick after a 0 command is a
    // jerk of 5000 rad/s³ > 3750 · 1.01.
    let mut dq = JointVec::zeros();
    assert!(s.step(&Command::Velocity(dq)).error.is_none());
    dq[1] = 0.005;
    let st = *s.step(&Command::Velocity(dq));
    match st.error {
        Some(ReflexError::JointMotionGeneratorAccelerationDiscontinuity(v)) => {
            assert_eq!(v.joint, 2);
            assert_eq!(v.kind, LimitKind::Jerk);
        }
        e => panic!("got {e:?}"),
    }
}

#[test]
fn torque_limits_and_rate_are_checked() {
    let mut s = sim();
    let mut tau = JointVec::zeros();
    tau[5] = 20.0; // joint 6: τ_max 12 Nm
    match s.step(&Command::Torque(tau)).error {
        Some(ReflexError::TauJRangeViolation(v)) => assert_eq!(v.joint, 6),
        e => panic!("got {e:?}"),
    }
    s.recover();
    s.step(&Command::Idle);
    assert!(s.step(&Command::Torque(JointVec::zeros())).error.is_none());
    tau = JointVec::zeros();
    tau[2] = 1.5; // 1500 Nm/s > 1000
    match s.step(&Command::Torque(tau)).error {
        Some(ReflexError::ControllerTorqueDiscontinuity(v)) => {
            assert_eq!(v.joint, 3);
            assert_eq!(v.kind, LimitKind::TorqueRate);
        }
        e => panic!("got {e:?}"),
    }
}

#[test]
fn non_finite_commands_are_refused_not_panicked() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for make in [
            Command::Velocity as fn(JointVec) -> Command,
            Command::Torque,
        ] {
            let mut s = sim();
            let mut v = JointVec::zeros();
            v[3] = bad;
            let st = *s.step(&make(v));
            match st.error {
                Some(ReflexError::NonFiniteCommand(e)) => assert_eq!(e.joint, 4),
                e => panic!("got {e:?}"),
            }
            assert_stops(&mut s);
            assert!(s.truth().q.iter().all(|x| x.is_finite()));
        }
    }
}

#[test]
fn leaving_the_position_range_is_a_reflex() {
    // Joint 4 starts at −2.36 rad, upper limit −0.0698: drive it up at 1 rad/s.
    let mut s = sim();
    let mut hit = None;
    for k in 1..4000 {
        let mut dq = JointVec::zeros();
        dq[3] = (k as f64 * 1e-3 * 2.0).min(1.0);
        let st = *s.step(&Command::Velocity(dq));
        if let Some(e) = st.error {
            hit = Some(e);
            break;
        }
    }
    match hit {
        Some(ReflexError::JointPositionLimitsViolation(v)) => {
            assert_eq!(v.joint, 4);
            assert!(v.value > -0.0698 && v.value < -0.0698 + 0.01, "{}", v.value);
        }
        e => panic!("got {e:?}"),
    }
    assert_stops(&mut s);
    // After recovery, moving back into the range is allowed, further out is not.
    s.recover();
    let mut dq = JointVec::zeros();
    dq[3] = -0.001;
    assert!(s.step(&Command::Velocity(dq)).error.is_none());
    s.step(&Command::Idle);
    let q4 = s.state().q[3];
    dq[3] = 0.001;
    let st = *s.step(&Command::Velocity(dq));
    assert_eq!(q4 > -0.0698, st.error.is_some());
}
