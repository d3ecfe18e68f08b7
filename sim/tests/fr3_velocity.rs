//! A simulated FR3 refuses a joint velocity beyond its position-dependent bound (libfranka's
//! `rate_limiting.h`), though inside the constant q̇_max; a Panda in the same place does not.

use unstuck_model::{Arm, ArmModel, JointVec, LimitKind};
use unstuck_sim::{Command, ReflexError, RobotMode, Sim, SimConfig};

/// Joint 1 at 2.70 rad, 0.044 rad short of the FR3's end: it may rise at
/// −0.30 + √(12 (2.7501 − 2.70)) = 0.4754 rad/s only.
const Q0: [f64; 7] = [2.70, 0.0, 0.0, -1.6, 0.0, 1.8, 0.0];

fn sim(arm: Arm) -> Sim {
    let config = SimConfig {
        q0: Q0,
        ..SimConfig::default()
    };
    Sim::new(ArmModel::new(arm).expect("model"), config).expect("sim")
}

/// Ramps joint 1 to `v` rad/s at 5 rad/s² (within both arms' acceleration and jerk limits);
/// the reflex, if any.
fn ramp(s: &mut Sim, v: f64) -> Option<ReflexError> {
    for k in 1..=200 {
        let mut dq = JointVec::zeros();
        dq[0] = (5.0 * k as f64 * 1e-3).min(v);
        let st = s.step(&Command::Velocity(dq));
        if st.mode == RobotMode::Reflex {
            return st.error;
        }
    }
    None
}

#[test]
fn fr3_refuses_speed_towards_a_near_end() {
    let mut s = sim(Arm::Fr3);
    match ramp(&mut s, 0.6) {
        Some(ReflexError::JointMotionGeneratorVelocityLimitsViolation(v)) => {
            assert_eq!((v.joint, v.kind), (1, LimitKind::Velocity));
            // The bound at the commanded position, below 0.4754 (the position has risen).
            assert!(v.upper < 0.4754 && v.upper > 0.3, "{v:?}");
        }
        other => panic!("{other:?}"),
    }
    // Within the bound (0.15 rad/s, the joint 0.03 rad higher after 0.2 s): no reflex.
    assert_eq!(ramp(&mut sim(Arm::Fr3), 0.15), None);
    // Away from the end the same speed is fine (joint 1 falling, 5.45 rad from the lower end).
    let mut s = sim(Arm::Fr3);
    for k in 1..=200 {
        let mut dq = JointVec::zeros();
        dq[0] = -(5.0 * k as f64 * 1e-3).min(0.6);
        assert_eq!(s.step(&Command::Velocity(dq)).error, None);
    }
}

#[test]
fn a_panda_has_no_such_bound() {
    let mut s = sim(Arm::Panda);
    assert_eq!(ramp(&mut s, 0.6), None);
}
