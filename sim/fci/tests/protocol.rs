//! Every status, with a client written from the headers (raw TCP and UDP).

mod common;

use common::{start, RawClient};
use unstuck_fci::wire::{
    move_status, recovery_status, setter_status, stop_move_status, CollisionBehavior, Command,
    Error, MotionGeneratorMode, Protocol, ReplyBody, Request, RobotCommandMsg, RobotMode,
    RobotStateMsg, Status,
};
use unstuck_fci::Clock;

const JOINT_IMPEDANCE: u32 = 0;
const CARTESIAN_IMPEDANCE: u32 = 1;
const EXTERNAL: u32 = 2;
const JOINT_POSITION: u32 = 0;
const JOINT_VELOCITY: u32 = 1;
const CARTESIAN_POSITION: u32 = 2;

fn mode(s: &RobotStateMsg) -> u8 {
    s.robot_mode
}

/// Starts a joint-velocity motion and waits for the state that shows it.
fn start_velocity_motion(c: &mut RawClient) -> u32 {
    let id = c.send(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_VELOCITY));
    let r = c.reply();
    assert_eq!(
        (r.command, r.command_id, r.status_byte()),
        (Command::Move, id, move_status::MOTION_STARTED)
    );
    c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointVelocity as u8);
    id
}

/// Sends Connect with `version` (states to `c`'s UDP port) and checks the reply: `status` and
/// the version the robot speaks, `robot_version`.
fn assert_connect(c: &mut RawClient, version: u16, status: u8, robot_version: u16) {
    let r = c.request(&Request::Connect {
        version,
        udp_port: c.udp.local_addr().unwrap().port(),
    });
    assert_eq!(
        r.body,
        ReplyBody::Connect {
            status,
            version: robot_version
        }
    );
}

fn velocity(dq: [f64; 7], finished: bool) -> RobotCommandMsg {
    RobotCommandMsg {
        dq_c: dq,
        motion_generation_finished: finished,
        ..Default::default()
    }
}

#[test]
fn connect_checks_the_version() {
    let _server = start(10, Clock::Realtime);
    let mut c = RawClient::open(10);
    assert_connect(&mut c, 4, 1, 5);
    // Not connected: no state comes, and other requests close the connection.
    c.udp
        .set_read_timeout(Some(std::time::Duration::from_millis(100)))
        .unwrap();
    assert!(
        c.udp.recv_from(&mut [0u8; 4096]).is_err(),
        "no state before a successful Connect"
    );
    c.send(&Request::StopMove);
    assert!(c.closed_by_server());
    let mut c = RawClient::open(10);
    assert_connect(&mut c, 5, 0, 5);
    let s = c.state();
    assert_eq!(mode(&s), RobotMode::Idle as u8);
}

#[test]
fn move_statuses() {
    let _server = start(11, Clock::Lockstep);
    let mut c = RawClient::connect(11);
    // Not emulated / not in the protocol.
    let r = c.request(&RawClient::move_request(
        JOINT_IMPEDANCE,
        CARTESIAN_POSITION,
    ));
    assert_eq!(r.status_byte(), move_status::COMMAND_NOT_POSSIBLE_REJECTED);
    let r = c.request(&RawClient::move_request(
        CARTESIAN_IMPEDANCE,
        JOINT_VELOCITY,
    ));
    assert_eq!(r.status_byte(), move_status::COMMAND_NOT_POSSIBLE_REJECTED);
    let r = c.request(&RawClient::move_request(7, JOINT_VELOCITY));
    assert_eq!(r.status_byte(), move_status::INVALID_ARGUMENT_REJECTED);
    let mut bad = RawClient::move_request(JOINT_IMPEDANCE, JOINT_VELOCITY);
    if let Request::Move(m) = &mut bad {
        m.maximum_path_deviation.translation = f64::NAN;
    }
    assert_eq!(
        c.request(&bad).status_byte(),
        move_status::INVALID_ARGUMENT_REJECTED
    );

    // Started, a second Move rejected, setters rejected while moving, then finished: success.
    let id = start_velocity_motion(&mut c);
    let r = c.request(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_VELOCITY));
    assert_eq!(r.status_byte(), move_status::COMMAND_NOT_POSSIBLE_REJECTED);
    let r = c.request(&Request::SetJointImpedance {
        k_theta: [100.0; 7],
    });
    assert_eq!(
        r.status_byte(),
        setter_status::COMMAND_NOT_POSSIBLE_REJECTED
    );
    let r = c.request(&Request::AutomaticErrorRecovery);
    assert_eq!(
        r.status_byte(),
        recovery_status::COMMAND_NOT_POSSIBLE_REJECTED
    );
    // The requests took time: answer the newest state (as a libfranka client would).
    let before = c.state().message_id;
    for k in 0..200 {
        let w = 0.2 * (std::f64::consts::PI * k as f64 / 200.0).sin().powi(2);
        c.command(velocity([0.0, 0.0, 0.0, w, 0.0, 0.0, 0.0], false));
        let s = c.state();
        assert_eq!(
            s.message_id,
            before + 1 + k,
            "lockstep: one state per command"
        );
        assert_eq!(mode(&s), RobotMode::Move as u8);
        assert!((s.dq_d[3] - w).abs() < 1e-12, "dq_d is the applied command");
    }
    c.command(velocity([0.0; 7], true));
    let r = c.reply();
    assert_eq!(
        (r.command, r.command_id, r.status_byte()),
        (Command::Move, id, move_status::SUCCESS)
    );
    let s = c.state_until(|s| s.robot_mode == RobotMode::Idle as u8);
    assert_eq!(s.motion_generator_mode, MotionGeneratorMode::Idle as u8);
    assert!(s.reflex_reason.iter().all(|b| !b));

    // A velocity jump: kReflexAborted, the flag in errors and reflex_reason.
    let id = start_velocity_motion(&mut c);
    let s = c.command_refused(id, velocity([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], false));
    let flag = Error::JointMotionGeneratorVelocityDiscontinuity as usize;
    assert!(
        s.errors[flag] && s.reflex_reason[flag],
        "{:?}",
        s.error_names()
    );
    // In reflex: Move rejected, setters allowed, StopMove succeeds (nothing to stop).
    let r = c.request(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_VELOCITY));
    assert_eq!(r.status_byte(), move_status::COMMAND_NOT_POSSIBLE_REJECTED);
    assert_eq!(
        c.request(&Request::StopMove).status_byte(),
        stop_move_status::SUCCESS
    );
    let r = c.request(&Request::SetJointImpedance {
        k_theta: [100.0; 7],
    });
    assert_eq!(r.status_byte(), setter_status::SUCCESS);
    // Recovery clears errors, keeps reflex_reason until the next motion.
    assert_eq!(
        c.request(&Request::AutomaticErrorRecovery).status_byte(),
        recovery_status::SUCCESS
    );
    let s = c.state_until(|s| s.robot_mode == RobotMode::Idle as u8);
    assert!(s.errors.iter().all(|b| !b));
    assert!(s.reflex_reason[flag]);
    // Idle: recovery is a no-op success.
    assert_eq!(
        c.request(&Request::AutomaticErrorRecovery).status_byte(),
        recovery_status::SUCCESS
    );

    // StopMove during a motion: success, then the Move ends preempted.
    let id = start_velocity_motion(&mut c);
    for k in 1..=50 {
        c.command(velocity(
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001 * k as f64],
            false,
        ));
        c.state();
    }
    let stop = c.send(&Request::StopMove);
    let r = c.reply();
    assert_eq!(
        (r.command, r.command_id, r.status_byte()),
        (Command::StopMove, stop, stop_move_status::SUCCESS)
    );
    let r = c.reply();
    assert_eq!(
        (r.command, r.command_id, r.status_byte()),
        (Command::Move, id, move_status::PREEMPTED)
    );
    let s = c.state_until(|s| s.robot_mode == RobotMode::Idle as u8);
    assert!(s.errors.iter().all(|b| !b));

    // Position interface: a start far from q_d is refused.
    let id = c.send(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_POSITION));
    assert_eq!(c.reply().status_byte(), move_status::MOTION_STARTED);
    let s = c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointPosition as u8);
    let mut q = s.q_d;
    q[0] += 0.1;
    let s = c.command_refused(
        id,
        RobotCommandMsg {
            q_c: q,
            ..Default::default()
        },
    );
    assert!(s.errors[Error::JointPositionMotionGeneratorStartPoseInvalid as usize]);
    assert_eq!(c.request(&Request::AutomaticErrorRecovery).status_byte(), 0);
}

#[test]
fn position_and_torque_interfaces() {
    let _server = start(12, Clock::Lockstep);
    let mut c = RawClient::connect(12);
    // Joint positions: a smooth move of joint 1 by 0.05 rad.
    let id = c.send(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_POSITION));
    assert_eq!(c.reply().status_byte(), move_status::MOTION_STARTED);
    let s0 = c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointPosition as u8);
    let n = 1000;
    for k in 1..=n {
        let mut q = s0.q_d;
        let t = k as f64 / n as f64;
        q[0] += 0.05 * (1.0 - (std::f64::consts::PI * t).cos()) / 2.0;
        c.command(RobotCommandMsg {
            q_c: q,
            motion_generation_finished: k == n,
            ..Default::default()
        });
        if k < n {
            let s = c.state();
            // The robot integrates from the q measured at the start (noise ~1e-5 rad).
            assert!((s.q_d[0] - q[0]).abs() < 1e-4, "q_d tracks q_c");
        }
    }
    let r = c.reply();
    assert_eq!((r.command_id, r.status_byte()), (id, move_status::SUCCESS));
    let s = c.state_until(|s| s.robot_mode == RobotMode::Idle as u8);
    assert!(
        (s.q[0] - s0.q[0] - 0.05).abs() < 2e-3,
        "moved {}",
        s.q[0] - s0.q[0]
    );

    // External controller: zero torque (gravity compensated) holds; a torque jump is refused.
    let id = c.send(&RawClient::move_request(EXTERNAL, JOINT_VELOCITY));
    assert_eq!(c.reply().status_byte(), move_status::MOTION_STARTED);
    let s = c.state_until(|s| s.controller_mode == 2);
    assert_eq!(
        s.motion_generator_mode,
        MotionGeneratorMode::JointVelocity as u8
    );
    let tau0 = s.tau_J_d;
    for _ in 0..20 {
        c.command(RobotCommandMsg {
            tau_J_d: tau0,
            ..Default::default()
        });
        let s = c.state();
        assert_eq!(s.tau_J_d, tau0, "tau_J_d is the torque command");
    }
    let mut tau = tau0;
    tau[0] += 10.0;
    let s = c.command_refused(
        id,
        RobotCommandMsg {
            tau_J_d: tau,
            ..Default::default()
        },
    );
    assert!(
        s.errors[Error::ControllerTorqueDiscontinuity as usize],
        "{:?}",
        s.error_names()
    );
}

#[test]
fn setters_and_others() {
    let _server = start(13, Clock::Realtime);
    let mut c = RawClient::connect(13);
    let ok = |c: &mut RawClient, r: Request| c.request(&r).status_byte();
    let cb = CollisionBehavior {
        lower_torque_thresholds_acceleration: [20.0; 7],
        upper_torque_thresholds_acceleration: [30.0; 7],
        lower_torque_thresholds_nominal: [20.0; 7],
        upper_torque_thresholds_nominal: [30.0; 7],
        lower_force_thresholds_acceleration: [20.0; 6],
        upper_force_thresholds_acceleration: [30.0; 6],
        lower_force_thresholds_nominal: [20.0; 6],
        upper_force_thresholds_nominal: [30.0; 6],
    };
    assert_eq!(ok(&mut c, Request::SetCollisionBehavior(Box::new(cb))), 0);
    let mut bad = cb;
    bad.lower_torque_thresholds_nominal[2] = 40.0;
    assert_eq!(ok(&mut c, Request::SetCollisionBehavior(Box::new(bad))), 2);
    assert_eq!(
        ok(
            &mut c,
            Request::SetJointImpedance {
                k_theta: [3000.0; 7]
            }
        ),
        0
    );
    assert_eq!(
        ok(&mut c, Request::SetJointImpedance { k_theta: [-1.0; 7] }),
        2
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetCartesianImpedance {
                k_x: [3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0]
            }
        ),
        0
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetCartesianImpedance { k_x: [f64::NAN; 6] }
        ),
        2
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetFilters {
                frequencies: [100.0; 5]
            }
        ),
        0
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetFilters {
                frequencies: [0.0; 5]
            }
        ),
        2
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetGuidingMode {
                guiding_mode: [true; 6],
                nullspace: false
            }
        ),
        0
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetLoad {
                m_load: 0.5,
                f_x_cload: [0.0, 0.0, 0.05],
                i_load: [0.001, 0.0, 0.0, 0.0, 0.001, 0.0, 0.0, 0.0, 0.001]
            }
        ),
        0
    );
    assert_eq!(
        ok(
            &mut c,
            Request::SetLoad {
                m_load: 5.0,
                f_x_cload: [0.0; 3],
                i_load: [0.0; 9]
            }
        ),
        2
    );
    // NE_T_EE: 0.1 m along z; EE_T_K: identity; a non-rigid matrix is refused.
    let mut ne = [0.0; 16];
    for i in 0..4 {
        ne[i * 5] = 1.0;
    }
    ne[14] = 0.1;
    assert_eq!(ok(&mut c, Request::SetNeToEe { ne_t_ee: ne }), 0);
    let mut scaled = ne;
    scaled[0] = 2.0;
    assert_eq!(ok(&mut c, Request::SetEeToK { ee_t_k: scaled }), 2);
    let mut k = [0.0; 16];
    for i in 0..4 {
        k[i * 5] = 1.0;
    }
    assert_eq!(ok(&mut c, Request::SetEeToK { ee_t_k: k }), 0);
    let r = c.request(&Request::GetCartesianLimit { id: 0 });
    assert!(matches!(
        r.body,
        ReplyBody::GetCartesianLimit {
            status: 0,
            object_activation: false,
            ..
        }
    ));
    let r = c.request(&Request::LoadModelLibrary {
        architecture: 0,
        system: 0,
    });
    assert_eq!(r.status_byte(), 1, "no model library: kError");
    // The state shows them: load, frames (F_T_EE = F_T_NE · NE_T_EE).
    let s = c.state();
    let s = c.state_until(|x| x.message_id > s.message_id);
    assert_eq!(s.m_load, 0.5);
    assert_eq!(s.F_x_Cload, [0.0, 0.0, 0.05]);
    assert_eq!(s.NE_T_EE, ne);
    assert!((s.F_T_EE[14] - (0.1034 + 0.1)).abs() < 1e-12);
    assert!((s.F_T_NE[14] - 0.1034).abs() < 1e-12);
    assert_eq!(s.m_ee, 0.73);
    // O_T_EE is the flange pose times F_T_EE: its z axis is the flange's.
    let z_ee = [s.O_T_EE[8], s.O_T_EE[9], s.O_T_EE[10]];
    let n: f64 = z_ee.iter().map(|x| x * x).sum::<f64>();
    assert!((n - 1.0).abs() < 1e-9);
}

#[test]
fn malformed_input_closes_that_connection_only() {
    let _server = start(14, Clock::Realtime);
    // Unknown command.
    let mut c = RawClient::connect(14);
    use std::io::Write;
    c.tcp
        .write_all(&[99, 0, 0, 0, 1, 0, 0, 0, 12, 0, 0, 0])
        .unwrap();
    assert!(c.closed_by_server());
    // Known command, wrong size.
    let mut c = RawClient::connect(14);
    c.tcp
        .write_all(&[2, 0, 0, 0, 1, 0, 0, 0, 200, 0, 0, 0])
        .unwrap();
    assert!(c.closed_by_server());
    // A truncated message, then the client leaves.
    let c = RawClient::open(14);
    let b = Request::Connect {
        version: 5,
        udp_port: 1,
    }
    .encode(Protocol::V5, 1);
    (&c.tcp).write_all(&b[..7]).unwrap();
    drop(c);
    // A port probe.
    drop(std::net::TcpStream::connect(("127.0.1.14", 1337)).unwrap());
    // Garbage UDP to the state socket does no harm either; a real client still works.
    let mut c = RawClient::connect(14);
    c.udp.send(&[1, 2, 3]).unwrap();
    c.udp.send(&[0u8; 370]).unwrap();
    assert_eq!(
        c.request(&Request::SetJointImpedance {
            k_theta: [1000.0; 7]
        })
        .status_byte(),
        0
    );
    let s = c.state();
    assert_eq!(s.robot_mode, RobotMode::Idle as u8);
}

#[test]
fn an_fr3_speaks_version_10_and_refuses_version_5() {
    use std::io::Write;
    let _server = common::start_with(15, Clock::Lockstep, |c| {
        c.arm = unstuck_model::Arm::Fr3;
        // No unmodelled load: a zero torque leaves the arm where it is.
        c.sim.model_load_error = 0.0;
    });
    // A version-5 client learns the robot's version.
    let mut c = RawClient::open(15);
    assert_connect(&mut c, 5, 1, 10);
    drop(c);
    let mut c = RawClient::connect_as(15, Protocol::V10);
    let s = c.state();
    assert_eq!(mode(&s), RobotMode::Idle as u8);
    // The FR3 has no hand: flange = nominal end effector, no end-effector mass.
    assert_eq!(s.m_ee, 0.0);
    assert_eq!(s.F_T_NE[14], 0.0);
    // GetRobotModel: the FR3's URDF with libfranka's position-based velocity limits.
    let r = c.request(&Request::GetRobotModel);
    let ReplyBody::RobotModel { status: 0, urdf } = &r.body else {
        panic!("{r:?}");
    };
    assert!(urdf.contains("fr3_joint7") && urdf.contains("position_based_velocity_limits"));
    // Version 5's SetFilters number (11) is GetRobotModel here; 12 is nothing.
    c.tcp
        .write_all(&[12, 0, 0, 0, 9, 0, 0, 0, 12, 0, 0, 0])
        .unwrap();
    assert!(c.closed_by_server());

    // Torque control without a motion generator (v10's kNone).
    let mut c = RawClient::connect_as(15, Protocol::V10);
    let id = c.send(&RawClient::move_request(EXTERNAL, 4));
    let r = c.reply();
    assert_eq!(
        (r.command_id, r.status_in(c.p)),
        (id, Some(Status::MotionStarted))
    );
    let s = c.state_until(|s| s.controller_mode == 2);
    assert_eq!(s.motion_generator_mode, MotionGeneratorMode::None as u8);
    let q0 = s.q;
    for _ in 0..50 {
        c.command(RobotCommandMsg::default());
        c.state();
    }
    c.command(RobotCommandMsg {
        torque_command_finished: true,
        ..RobotCommandMsg::default()
    });
    let r = c.reply();
    assert_eq!(
        (r.command_id, r.status_in(c.p)),
        (id, Some(Status::Success))
    );
    let s = c.state_until(|s| s.robot_mode == RobotMode::Idle as u8);
    // 50 ms of zero torque with the model's own gravity compensated: the arm floats.
    for (a, b) in s.q.iter().zip(q0) {
        assert!((a - b).abs() < 1e-3, "{:?} vs {q0:?}", s.q);
    }
    // A torque jump of 5 Nm in one cycle (5000 Nm/s): the robot's reflex, v10's status byte 8.
    let id = c.send(&RawClient::move_request(EXTERNAL, 4));
    assert_eq!(c.reply().status_in(c.p), Some(Status::MotionStarted));
    c.state_until(|s| s.controller_mode == 2);
    c.command(RobotCommandMsg::default());
    c.state();
    let r = c.command_refused(
        id,
        RobotCommandMsg {
            tau_J_d: [0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
            ..RobotCommandMsg::default()
        },
    );
    assert_eq!(r.error_names(), ["controller_torque_discontinuity"]);
    let id = c.send(&Request::AutomaticErrorRecovery);
    let r = c.reply();
    assert_eq!(
        (r.command_id, r.status_in(c.p)),
        (id, Some(Status::Success))
    );
}

#[test]
fn a_panda_refuses_version_10() {
    let _server = start(16, Clock::Lockstep);
    let mut c = RawClient::open(16);
    c.p = Protocol::V10;
    assert_connect(&mut c, 10, 1, 5);
}

#[test]
fn the_fr3_refuses_a_velocity_beyond_its_position_dependent_limit() {
    // Joint 4 near its lower end (−3.0421): towards it the FR3 allows only
    // −0.30 + √(8 (q₄ + 3.0481)) rad/s, about 0.79 rad/s at q₄ = −2.9 and less further on.
    let _server = common::start_with(17, Clock::Lockstep, |c| {
        c.arm = unstuck_model::Arm::Fr3;
        c.sim.q0 = [0.0, -0.79, 0.0, -2.9, 0.0, 1.57, 0.0];
    });
    let mut c = RawClient::connect_as(17, Protocol::V10);
    let id = c.send(&RawClient::move_request(JOINT_IMPEDANCE, JOINT_VELOCITY));
    assert_eq!(c.reply().status_in(c.p), Some(Status::MotionStarted));
    c.state_until(|s| s.motion_generator_mode == MotionGeneratorMode::JointVelocity as u8);
    // Speed up at 4 rad/s² towards the end, up to 1 rad/s (under the constant 2.62 rad/s).
    let mut refused_at = None;
    for k in 1..=1000 {
        let v = -(f64::from(k) * 0.004).min(1.0);
        c.command(RobotCommandMsg {
            dq_c: [0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0],
            ..RobotCommandMsg::default()
        });
        let s = c.state();
        if s.robot_mode == RobotMode::Reflex as u8 {
            refused_at = Some((v, s));
            break;
        }
    }
    let (v, s) = refused_at.expect("the robot refuses before the end");
    assert!(v > -1.0, "refused below the constant limit: {v}");
    let bound = -0.30 + (8.0 * (s.q[3] + 3.0481)).sqrt();
    assert!(
        -v > bound * 0.95,
        "at q4 = {} the bound is {bound}, v = {v}",
        s.q[3]
    );
    assert_eq!(
        s.error_names(),
        ["joint_motion_generator_velocity_limits_violation"]
    );
    let r = c.reply();
    assert_eq!(
        (r.command_id, r.status_in(c.p)),
        (id, Some(Status::ReflexAborted))
    );
}
