//! Faults: a client that stalls (realtime), a client killed mid-motion, and determinism
//! (lockstep).

mod common;

use std::time::Duration;

use common::{address, bump_motion, joint_velocity_motion, start, RawClient};
use franka::robot::error::FrankaError;
use franka::robot::robot_state::RobotState;
use franka::{RealtimeConfig, Robot};
use unstuck_fci::wire::{move_status, Error, MotionGeneratorMode, RobotCommandMsg, RobotMode};
use unstuck_fci::Clock;

fn motion(
    robot: &mut Robot,
    duration: f64,
    a: f64,
    record: impl FnMut(&RobotState),
) -> franka::FrankaResult<()> {
    bump_motion(robot, duration, a, |w| [w, 0.0, -w, 0.0, w, 0.0, w], record)
}

#[test]
fn realtime_a_stalled_callback_is_a_communication_violation() {
    let _server = start(20, Clock::Realtime);
    let mut robot = Robot::new(&address(20), RealtimeConfig::Ignore, None).unwrap();
    let mut n = 0;
    let err = joint_velocity_motion(&mut robot, |_s, _dt| {
        n += 1;
        if n % 50 == 0 {
            std::thread::sleep(Duration::from_millis(60));
        }
        // Bounded: a robot that never complains ends the motion (and fails below).
        ([0.0; 7], n > 2000)
    })
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("CommunicationConstraintsViolation"), "{text}");
    let s = robot.read_once().unwrap();
    assert!(s
        .last_motion_errors
        .contains(FrankaError::CommunicationConstraintsViolation));
    assert_eq!(format!("{:?}", s.robot_mode), "Reflex");
    robot.automatic_error_recovery().unwrap();
    assert_eq!(
        format!("{:?}", robot.read_once().unwrap().robot_mode),
        "Idle"
    );
}

/// A raw client starts a motion, moves, and vanishes; a libfranka-rs client then connects,
/// recovers and completes a motion.
fn killed_client_then_a_new_one(n: u8, clock: Clock) {
    let server = start(n, clock);
    {
        let mut c = RawClient::connect(n);
        let id = c.send(&RawClient::move_request(0, 1));
        assert_eq!(c.reply().status_byte(), move_status::MOTION_STARTED, "{id}");
        c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointVelocity as u8);
        for k in 1..=300 {
            let w = (0.002 * k as f64).min(0.3);
            c.command(RobotCommandMsg {
                dq_c: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, w],
                ..Default::default()
            });
            let s = c.state();
            assert_eq!(s.robot_mode, RobotMode::Move as u8);
        }
        // Dropped here: TCP closed, no more commands, mid-motion at 0.3 rad/s on joint 7.
    }
    std::thread::sleep(Duration::from_millis(50));
    let mut robot =
        Robot::new(&address(n), RealtimeConfig::Ignore, None).expect("a new client connects");
    let s = robot.read_once().unwrap();
    assert_eq!(format!("{:?}", s.robot_mode), "Reflex");
    assert!(s
        .current_errors
        .contains(FrankaError::CommunicationConstraintsViolation));
    robot.automatic_error_recovery().expect("recovers");
    let s = robot.read_once().unwrap();
    assert_eq!(format!("{:?}", s.robot_mode), "Idle");
    assert!(
        s.dq.iter().all(|v| v.abs() < 0.02),
        "the arm stopped: {:?}",
        s.dq
    );
    motion(&mut robot, 0.5, 0.2, |_| {}).expect("the new client moves");
    drop(robot);
    assert!(server.stats().reflexes >= 1);
    let _ = Error::CommunicationConstraintsViolation;
}

#[test]
fn lockstep_killed_client_then_a_new_one() {
    killed_client_then_a_new_one(21, Clock::Lockstep);
}

#[test]
fn realtime_killed_client_then_a_new_one() {
    // The raw client answers each state at once; a loaded machine can still make it miss 20
    // cycles (a communication violation before the kill), which this test tolerates: what it
    // checks is the stop, the reflex and the next client.
    let server = start(22, Clock::Realtime);
    {
        let mut c = RawClient::connect(22);
        c.send(&RawClient::move_request(0, 1));
        assert_eq!(c.reply().status_byte(), move_status::MOTION_STARTED);
        let a =
            c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointVelocity as u8);
        // Velocity from the robot's time (message ids), as libfranka clients compute it.
        let mut s = a;
        for _ in 1..=200 {
            let w = (0.002 * (s.message_id - a.message_id) as f64).min(0.3);
            c.command(RobotCommandMsg {
                dq_c: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, w],
                ..Default::default()
            });
            s = c.state();
            if s.robot_mode != RobotMode::Move as u8 {
                break;
            }
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    let mut robot = Robot::new(&address(22), RealtimeConfig::Ignore, None).unwrap();
    let s = robot.read_once().unwrap();
    assert_eq!(format!("{:?}", s.robot_mode), "Reflex");
    assert!(
        s.current_errors
            .contains(FrankaError::CommunicationConstraintsViolation),
        "{}",
        s.current_errors
    );
    robot.automatic_error_recovery().unwrap();
    assert_eq!(
        format!("{:?}", robot.read_once().unwrap().robot_mode),
        "Idle"
    );
    drop(robot);
    drop(server);
}

#[test]
fn lockstep_two_runs_are_bit_identical() {
    let run = |n: u8| -> Vec<[u64; 21]> {
        let server = start(n, Clock::Lockstep);
        let mut robot = Robot::new(&address(n), RealtimeConfig::Ignore, None).unwrap();
        // Idle time before the motion differs from run to run; the physics must not.
        std::thread::sleep(Duration::from_millis(if n == 23 { 30 } else { 120 }));
        let mut states = Vec::new();
        motion(&mut robot, 0.8, 0.4, |s| {
            let mut row = [0u64; 21];
            for i in 0..7 {
                row[i] = s.q[i].to_bits();
                row[7 + i] = s.dq[i].to_bits();
                row[14 + i] = s.tau_J[i].to_bits();
            }
            states.push(row);
        })
        .unwrap();
        drop(robot);
        server.stop();
        states
    };
    let a = run(23);
    let b = run(24);
    assert!(a.len() > 700);
    assert_eq!(a.len(), b.len());
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "state {k} differs");
    }
    // And the motion moved the arm (not a frozen robot).
    assert_ne!(a[0][0], a[a.len() - 1][0]);
}
