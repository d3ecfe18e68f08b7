//! Torque control as the robot does it, from unmodified external clients: libfranka-rs 0.9 on
//! the Panda (version 5), the headers' raw client on the FR3 (version 10; pylibfranka runs the
//! same on the FR3 in `tests/pylibfranka.rs`). A commanded torque excludes gravity: the robot
//! adds its model's (the arm's, plus a load declared with SetLoad), so a zero command floats;
//! a pulse moves its joint its way; a jump is refused by the robot's reflex.

mod common;

use std::time::Duration;

use franka::exception::FrankaException;
use franka::robot::error::FrankaError;
use franka::robot::robot_state::RobotState;
use franka::{MotionFinished, RealtimeConfig, Robot, Torques};
use unstuck_fci::wire::{Protocol, RobotCommandMsg, RobotStateMsg, Status};
use unstuck_fci::Clock;
use unstuck_model::Arm;

use common::{address, start, start_with, RawClient};

/// The simulated arm's load beyond the robot's model (kg at the flange).
fn true_load() -> f64 {
    unstuck_sim::SimConfig::default().model_load_error
}

/// libfranka-rs torque control for `duration` s with `tau(t)`; the states it saw.
fn torques(
    robot: &mut Robot,
    duration: f64,
    limit_rate: bool,
    tau: impl FnMut(f64) -> [f64; 7],
) -> Result<Vec<RobotState>, FrankaException> {
    let mut states = Vec::new();
    torques_into(robot, duration, limit_rate, tau, &mut states)?;
    Ok(states)
}

/// [`torques`], the states kept in `states` also when the motion fails.
fn torques_into(
    robot: &mut Robot,
    duration: f64,
    limit_rate: bool,
    mut tau: impl FnMut(f64) -> [f64; 7],
    states: &mut Vec<RobotState>,
) -> Result<(), FrankaException> {
    let mut t = 0.0;
    robot.control_torques(
        |s: &RobotState, dt: &Duration| {
            t += dt.as_secs_f64();
            states.push(s.clone());
            let out = Torques::new(tau(t));
            if t >= duration {
                out.motion_finished()
            } else {
                out
            }
        },
        Some(limit_rate),
        Some(franka::MAX_CUTOFF_FREQUENCY),
    )
}

/// Per joint drift (rad) and the end effector's displacement (mm) from the first to the last
/// state.
fn drift(first: (&[f64; 7], &[f64; 16]), last: (&[f64; 7], &[f64; 16])) -> ([f64; 7], f64) {
    let dq = std::array::from_fn(|i| last.0[i] - first.0[i]);
    let d = (12..15)
        .map(|k| (last.1[k] - first.1[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    (dq, d * 1000.0)
}

fn show(what: &str, (dq, mm): ([f64; 7], f64)) {
    let joints: Vec<String> = dq.iter().map(|d| format!("{d:+.5}")).collect();
    eprintln!(
        "{what}: drift over 2 s (rad) [{}], end effector {mm:.2} mm",
        joints.join(", ")
    );
}

#[test]
fn panda_zero_torque_floats_with_the_load_declared_and_falls_by_the_model_error_without() {
    let _server = start(50, Clock::Lockstep);
    let mut robot = Robot::new(&address(50), RealtimeConfig::Ignore, None).expect("connects");
    // At rest the robot's estimate shows the load its model lacks: −J_vᵀ m g at the flange,
    // mostly on joint 4 (libfranka's sign: the torque the robot exerts on it).
    let s = robot.read_once().unwrap();
    assert!(
        (s.tau_ext_hat_filtered[3] - 0.93).abs() < 0.1,
        "{:?}",
        s.tau_ext_hat_filtered
    );
    robot.set_load(true_load(), [0.0; 3], [0.0; 9]).unwrap();
    let s = robot.read_once().unwrap();
    assert!(
        s.tau_ext_hat_filtered.iter().all(|t| t.abs() < 0.1),
        "declared, the load is no longer external: {:?}",
        s.tau_ext_hat_filtered
    );
    let states = torques(&mut robot, 2.0, true, |_| [0.0; 7]).expect("2 s of zero torque");
    let (a, b) = (&states[0], states.last().unwrap());
    let d = drift((&a.q, &a.O_T_EE), (&b.q, &b.O_T_EE));
    show("panda, load declared", d);
    assert!(d.0.iter().all(|x| x.abs() < 2e-3), "{:?}", d.0);
    assert!(d.1 < 2.0, "{} mm", d.1);
    // The command is what the state reports as tau_J_d (gravity is the robot's business).
    assert!(states[5..]
        .iter()
        .all(|s| s.tau_J_d.iter().all(|t| t.abs() < 1e-9)));

    // Undeclared, the load's 0.93 Nm on joint 4 exceeds its friction: the joint falls (q4
    // decreasing) until the robot's position-limit reflex stops it, or for the whole 2 s.
    robot.set_load(0.0, [0.0; 3], [0.0; 9]).unwrap();
    let mut seen = Vec::new();
    let mut fall = Vec::new();
    let result = torques_into(&mut robot, 2.0, true, |_| [0.0; 7], &mut fall);
    let end = robot.read_once().unwrap();
    seen.push(end.q[3] - b.q[3]);
    let at = |k: usize| fall.get(k).map(|s| s.dq[3]).unwrap_or(f64::NAN);
    eprintln!(
        "panda, load undeclared: {} ms of motion, dq4 {:.3} rad/s at 1.3 s",
        fall.len(),
        at(1300)
    );
    match result {
        Ok(_) => {}
        Err(e) => {
            let text = e.to_string();
            assert!(text.contains("JointPositionLimitsViolation"), "{text}");
            robot.automatic_error_recovery().unwrap();
        }
    }
    assert!(seen[0] < -0.3, "joint 4 fell {} rad", seen[0]);
    eprintln!("panda, load undeclared: joint 4 fell {:.3} rad", seen[0]);
}

/// Reads states until the arm is at rest (every speed below 0.01 rad/s; at most 5000 states).
fn at_rest(robot: &mut Robot) {
    for _ in 0..5000 {
        if robot.read_once().unwrap().dq.iter().all(|v| v.abs() < 0.01) {
            return;
        }
    }
    panic!("the arm did not come to rest");
}

#[test]
fn panda_torque_pulses_move_their_joints_their_way_and_a_jump_is_refused() {
    let _server = start(51, Clock::Lockstep);
    let mut robot = Robot::new(&address(51), RealtimeConfig::Ignore, None).expect("connects");
    robot.set_load(true_load(), [0.0; 3], [0.0; 9]).unwrap();
    // ±1.5 Nm on joints 1 and 7 for 0.3 s, ramped over 20 ms (75 Nm/s).
    for (joint, sign) in [(0, 1.0), (0, -1.0), (6, -1.0), (6, 1.0)] {
        let amplitude = if joint == 6 { 0.5 } else { 1.5 };
        let states = torques(&mut robot, 0.35, true, |t| {
            let mut tau = [0.0; 7];
            tau[joint] = sign * amplitude * (t / 0.02).min(1.0).min(((0.32 - t) / 0.02).max(0.0));
            tau
        })
        .expect("a pulse");
        let moved: [f64; 7] = std::array::from_fn(|i| states.last().unwrap().q[i] - states[0].q[i]);
        assert!(
            moved[joint] * sign > 0.01,
            "joint {} moved {moved:?}",
            joint + 1
        );
        let others = (0..7)
            .filter(|i| *i != joint)
            .map(|i| moved[i].abs())
            .fold(0.0, f64::max);
        assert!(others < moved[joint].abs(), "{moved:?}");
        // The pulse leaves the joint coasting: the robot holds it once the motion ends.
        at_rest(&mut robot);
    }
    // A 5 Nm step in one cycle (5000 Nm/s) with libfranka's rate limiter off: the robot's
    // reflex, its flag in the state.
    let err = torques(&mut robot, 0.1, false, |t| {
        [
            0.0,
            0.0,
            0.0,
            if t > 0.01 { 5.0 } else { 0.0 },
            0.0,
            0.0,
            0.0,
        ]
    })
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("ControllerTorqueDiscontinuity"), "{text}");
    let s = robot.read_once().unwrap();
    assert_eq!(format!("{:?}", s.robot_mode), "Reflex");
    assert!(s
        .last_motion_errors
        .contains(FrankaError::ControllerTorqueDiscontinuity));
    assert!(s
        .current_errors
        .contains(FrankaError::ControllerTorqueDiscontinuity));
    robot.automatic_error_recovery().unwrap();
    // A first command above joint 2's torque limit (87 Nm, gravity added): tau_J_range.
    let err = torques(&mut robot, 0.1, false, |_| {
        [0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    })
    .unwrap_err();
    assert!(err.to_string().contains("TauJRangeViolation"), "{err}");
    robot.automatic_error_recovery().unwrap();
    // 4 Nm on the light joint 7, reached within the rate limit: it spins up until the robot's
    // joint velocity reflex stops it (2.61 rad/s on the Panda).
    let err = torques(&mut robot, 2.0, true, |t| {
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (t * 500.0).min(4.0)]
    })
    .unwrap_err();
    assert!(err.to_string().contains("JointVelocityViolation"), "{err}");
    let s = robot.read_once().unwrap();
    assert!(s
        .last_motion_errors
        .contains(FrankaError::JointVelocityViolation));
    robot.automatic_error_recovery().unwrap();
}

/// Zero torque for 2 s on the FR3 through the raw version-10 client; the states from the first
/// command to the last.
fn fr3_zero_torque(c: &mut RawClient) -> (RobotStateMsg, RobotStateMsg) {
    let id = c.send(&RawClient::move_request(2, 4));
    assert_eq!(c.reply().status_in(c.p), Some(Status::MotionStarted));
    let first = c.state_until(|s| s.controller_mode == 2);
    let mut last = first;
    for _ in 0..2000 {
        c.command(RobotCommandMsg::default());
        last = c.state();
        if last.robot_mode != 2 {
            break;
        }
    }
    c.command(RobotCommandMsg {
        torque_command_finished: true,
        ..RobotCommandMsg::default()
    });
    let r = c.reply();
    assert_eq!(r.command_id, id);
    (first, last)
}

#[test]
fn fr3_zero_torque_floats_with_the_load_declared() {
    let _server = start_with(52, Clock::Lockstep, |c| c.arm = Arm::Fr3);
    let mut c = RawClient::connect_as(52, Protocol::V10);
    let load = unstuck_fci::wire::Request::SetLoad {
        m_load: true_load(),
        f_x_cload: [0.0; 3],
        i_load: [0.0; 9],
    };
    assert_eq!(c.request(&load).status_byte(), 0);
    let (a, b) = fr3_zero_torque(&mut c);
    assert_eq!(b.robot_mode, 2, "no reflex: {:?}", b.error_names());
    let d = drift((&a.q, &a.O_T_EE), (&b.q, &b.O_T_EE));
    show("fr3, load declared", d);
    assert!(d.0.iter().all(|x| x.abs() < 2e-3), "{:?}", d.0);
    assert!(d.1 < 2.0, "{} mm", d.1);
    c.state_until(|s| s.robot_mode == 1);

    let none = unstuck_fci::wire::Request::SetLoad {
        m_load: 0.0,
        f_x_cload: [0.0; 3],
        i_load: [0.0; 9],
    };
    assert_eq!(c.request(&none).status_byte(), 0);
    let (a, b) = fr3_zero_torque(&mut c);
    let d = drift((&a.q, &a.O_T_EE), (&b.q, &b.O_T_EE));
    show("fr3, load undeclared", d);
    assert!(
        d.0[3] < -0.05,
        "joint 4 falls with the undeclared load: {:?}",
        d.0
    );
}

#[test]
fn panda_zero_torque_without_an_unmodelled_load_stays_put() {
    let _server = start_with(53, Clock::Lockstep, |c| c.sim.model_load_error = 0.0);
    let mut robot = Robot::new(&address(53), RealtimeConfig::Ignore, None).expect("connects");
    let states = torques(&mut robot, 2.0, true, |_| [0.0; 7]).expect("2 s of zero torque");
    let (a, b) = (&states[0], states.last().unwrap());
    let d = drift((&a.q, &a.O_T_EE), (&b.q, &b.O_T_EE));
    show("panda, no model error", d);
    assert!(d.0.iter().all(|x| x.abs() < 1e-3), "{:?}", d.0);
}
