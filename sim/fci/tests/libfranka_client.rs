//! The real client, libfranka-rs 0.9, against the emulator.

mod common;

use std::time::Duration;

use franka::exception::FrankaException;
use franka::robot::error::FrankaError;
use franka::robot::robot_state::RobotState;
use franka::{JointVelocities, RealtimeConfig, Robot, MAX_CUTOFF_FREQUENCY};
use unstuck_fci::Clock;

use common::{address, bump_motion, start};

fn velocity_motion(
    robot: &mut Robot,
    duration: f64,
    a: f64,
) -> Result<Vec<RobotState>, FrankaException> {
    let mut states = Vec::new();
    bump_motion(
        robot,
        duration,
        a,
        |w| [0.0, 0.0, w, w, -w, 0.0, w],
        |state| states.push(state.clone()),
    )?;
    Ok(states)
}

fn mode(s: &RobotState) -> String {
    format!("{:?}", s.robot_mode)
}

#[test]
fn lockstep_read_set_move_reflex_recover_move() {
    let server = start(1, Clock::Lockstep);
    let mut robot = Robot::new(&address(1), RealtimeConfig::Ignore, None).expect("connects");
    assert_eq!(robot.server_version(), 5);
    let s = robot.read_once().unwrap();
    let q0 = unstuck_sim::SimConfig::default().q0;
    for (i, (q, q0)) in s.q.iter().zip(q0).enumerate() {
        assert!((q - q0).abs() < 1e-4, "q[{i}] = {q} vs {q0}");
    }
    assert_eq!(mode(&s), "Idle");
    robot
        .set_collision_behavior(
            [30.0; 7], [40.0; 7], [30.0; 7], [40.0; 7], [30.0; 6], [40.0; 6], [30.0; 6], [40.0; 6],
        )
        .unwrap();
    robot
        .set_joint_impedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
        .unwrap();

    let states = velocity_motion(&mut robot, 1.0, 0.3).expect("motion succeeds");
    assert!(states.len() > 900, "{} states", states.len());
    let end = robot.read_once().unwrap();
    assert_eq!(mode(&end), "Idle");
    let moved = (end.q[3] - s.q[3]).abs();
    assert!(
        (moved - 0.15).abs() < 0.01,
        "joint 4 moved {moved} rad, 0.15 expected"
    );
    assert!(
        end.dq.iter().all(|v| v.abs() < 0.02),
        "at rest: {:?}",
        end.dq
    );

    // A velocity jump with the client's rate limiter off: the robot refuses it.
    let err = robot
        .control_joint_velocities(
            |_s: &RobotState, _dt: &Duration| {
                JointVelocities::new([0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
            },
            None,
            Some(false),
            Some(MAX_CUTOFF_FREQUENCY),
        )
        .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, FrankaException::ControlException { .. }),
        "{text}"
    );
    assert!(
        text.contains("JointMotionGeneratorVelocityDiscontinuity"),
        "{text}"
    );
    let s = robot.read_once().unwrap();
    assert_eq!(mode(&s), "Reflex");
    assert!(s
        .last_motion_errors
        .contains(FrankaError::JointMotionGeneratorVelocityDiscontinuity));
    assert!(s
        .current_errors
        .contains(FrankaError::JointMotionGeneratorVelocityDiscontinuity));

    robot.automatic_error_recovery().expect("recovers");
    let s = robot.read_once().unwrap();
    assert_eq!(mode(&s), "Idle");
    assert!(
        s.current_errors.franka_errors.is_empty(),
        "{}",
        s.current_errors
    );
    velocity_motion(&mut robot, 0.5, -0.2).expect("second motion succeeds");
    drop(robot);
    server.stop();
}
