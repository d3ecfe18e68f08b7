//! Byte sizes from the headers and encode/decode round trips.

use unstuck_fci::wire::*;

/// The robot state's and command's sizes in `p`, as the protocol names them and as encoded.
fn assert_message_sizes(p: Protocol, state: usize, command: usize) {
    assert_eq!(p.robot_state_size(), state);
    assert_eq!(p.robot_command_size(), command);
    assert_eq!(RobotStateMsg::default().encode(p).len(), state);
    assert_eq!(RobotCommandMsg::default().encode(p).len(), command);
}

/// `expected` is (command, request size, fixed reply size), each command numbered by its place.
fn assert_commands(p: Protocol, expected: &[(Command, usize, usize)]) {
    for (i, (c, req, rep)) in expected.iter().enumerate() {
        assert_eq!(c.wire(p), Some(i as u32), "{c:?} is command {i}");
        assert_eq!(c.request_size(p), *req, "{c:?} request");
        assert_eq!(c.reply_size(), *rep, "{c:?} reply");
    }
}

#[test]
fn sizes_are_the_headers() {
    let v5 = Protocol::V5;
    assert_message_sizes(v5, 2373, 370);
    let expected: [(Command, usize, usize); 14] = [
        (Command::Connect, 16, 15),
        (Command::Move, 68, 13),
        (Command::StopMove, 12, 13),
        (Command::GetCartesianLimit, 16, 166),
        (Command::SetCollisionBehavior, 428, 13),
        (Command::SetJointImpedance, 68, 13),
        (Command::SetCartesianImpedance, 60, 13),
        (Command::SetGuidingMode, 19, 13),
        (Command::SetEeToK, 140, 13),
        (Command::SetNeToEe, 140, 13),
        (Command::SetLoad, 116, 13),
        (Command::SetFilters, 52, 13),
        (Command::AutomaticErrorRecovery, 12, 13),
        (Command::LoadModelLibrary, 14, 13),
    ];
    assert_commands(v5, &expected);
    for (c, _, rep) in expected {
        assert_eq!(
            Reply::status(v5, c, 9, Status::Success).encode(v5).len(),
            rep
        );
    }
    assert!(Command::from_wire(v5, 14).is_err());
    assert_eq!(Command::GetRobotModel.wire(v5), None);
}

#[test]
fn version_10_sizes_and_numbers_are_the_headers() {
    let v10 = Protocol::V10;
    assert_message_sizes(v10, 1377, 371);
    // (command, its number, request size, fixed reply size)
    let expected: [(Command, usize, usize); 12] = [
        (Command::Connect, 16, 15),
        // + use_async_motion_generator (1) + maximum_velocity (7 doubles)
        (Command::Move, 125, 13),
        (Command::StopMove, 12, 13),
        (Command::SetCollisionBehavior, 428, 13),
        (Command::SetJointImpedance, 68, 13),
        (Command::SetCartesianImpedance, 60, 13),
        (Command::SetGuidingMode, 19, 13),
        (Command::SetEeToK, 140, 13),
        (Command::SetNeToEe, 140, 13),
        (Command::SetLoad, 116, 13),
        (Command::AutomaticErrorRecovery, 12, 13),
        // the URDF follows the status byte
        (Command::GetRobotModel, 12, 13),
    ];
    assert_commands(v10, &expected);
    for gone in [
        Command::GetCartesianLimit,
        Command::SetFilters,
        Command::LoadModelLibrary,
    ] {
        assert_eq!(gone.wire(v10), None, "{gone:?}");
    }
    assert!(Command::from_wire(v10, 12).is_err());
    // The v10 status values: the safety statuses are inserted.
    let names = |c| statuses(c, v10).to_vec();
    assert_eq!(
        names(Command::Move)[3],
        Status::PreemptedDueToActivatedSafetyFunctions
    );
    assert_eq!(names(Command::Move)[8], Status::ReflexAborted);
    assert_eq!(names(Command::StopMove)[4], Status::ReflexAborted);
    assert_eq!(
        names(Command::AutomaticErrorRecovery)[3],
        Status::ManualErrorRecoveryRequiredRejected
    );
    assert_eq!(names(Command::SetLoad).len(), 4);
    assert_eq!(
        names(Command::GetRobotModel)[1],
        Status::CommandNotPossibleRejected
    );
}

fn requests() -> Vec<Request> {
    let f = |k: f64| std::array::from_fn::<f64, 7, _>(|i| k + i as f64);
    vec![
        Request::Connect {
            version: 5,
            udp_port: 40000,
        },
        Request::Move(MoveRequest {
            controller_mode: 2,
            motion_generator_mode: 1,
            maximum_path_deviation: Deviation {
                translation: 1.0,
                rotation: 2.0,
                elbow: 3.0,
            },
            maximum_goal_pose_deviation: Deviation {
                translation: 4.0,
                rotation: 5.0,
                elbow: 6.0,
            },
            use_async_motion_generator: false,
            maximum_velocity: [0.0; 7],
        }),
        Request::StopMove,
        Request::GetCartesianLimit { id: -3 },
        Request::SetCollisionBehavior(Box::new(CollisionBehavior {
            lower_torque_thresholds_acceleration: f(1.0),
            upper_torque_thresholds_acceleration: f(2.0),
            lower_torque_thresholds_nominal: f(3.0),
            upper_torque_thresholds_nominal: f(4.0),
            lower_force_thresholds_acceleration: [5.0; 6],
            upper_force_thresholds_acceleration: [6.0; 6],
            lower_force_thresholds_nominal: [7.0; 6],
            upper_force_thresholds_nominal: [8.0; 6],
        })),
        Request::SetJointImpedance { k_theta: f(100.0) },
        Request::SetCartesianImpedance {
            k_x: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        },
        Request::SetGuidingMode {
            guiding_mode: [true, false, true, false, true, true],
            nullspace: true,
        },
        Request::SetEeToK {
            ee_t_k: std::array::from_fn(|i| i as f64),
        },
        Request::SetNeToEe {
            ne_t_ee: std::array::from_fn(|i| -(i as f64)),
        },
        Request::SetLoad {
            m_load: 0.5,
            f_x_cload: [0.1, 0.2, 0.3],
            i_load: [0.01; 9],
        },
        Request::SetFilters {
            frequencies: [10.0, 20.0, 30.0, 40.0, 50.0],
        },
        Request::AutomaticErrorRecovery,
        Request::LoadModelLibrary {
            architecture: 0,
            system: 0,
        },
        Request::GetRobotModel,
        Request::Move(MoveRequest {
            use_async_motion_generator: true,
            maximum_velocity: f(0.5),
            ..MoveRequest::new(
                2,
                4,
                Deviation {
                    translation: 1.0,
                    rotation: 1.0,
                    elbow: 1.0,
                },
            )
        }),
    ]
}

/// The requests protocol `p` has (with the values it can carry).
fn requests_of(p: Protocol) -> Vec<Request> {
    requests()
        .into_iter()
        .filter(|r| r.command().wire(p).is_some())
        .filter(|r| match r {
            Request::Move(m) => (p == Protocol::V10) == (m.motion_generator_mode == 4),
            _ => true,
        })
        .collect()
}

#[test]
fn requests_round_trip() {
    for p in Protocol::ALL {
        for (i, r) in requests_of(p).into_iter().enumerate() {
            let b = r.encode(p, 100 + i as u32);
            assert_eq!(b.len(), r.command().request_size(p));
            let (h, back) = Request::decode(p, &b).unwrap();
            assert_eq!(back, r, "{p}");
            assert_eq!(h.command_id, 100 + i as u32);
            assert_eq!(h.size as usize, b.len());
            // Truncated or padded: an error, never a panic.
            assert!(Request::decode(p, &b[..b.len() - 1]).is_err());
            let mut long = b.clone();
            long.push(0);
            assert!(Request::decode(p, &long).is_err());
        }
    }
    // Connect's layout: header, version u16, udp_port u16 (little-endian), in either version.
    for (p, v) in [(Protocol::V5, 5), (Protocol::V10, 10)] {
        let b = Request::Connect {
            version: v,
            udp_port: 0x1234,
        }
        .encode(p, 7);
        assert_eq!(
            b,
            [0, 0, 0, 0, 7, 0, 0, 0, 16, 0, 0, 0, v as u8, 0, 0x34, 0x12]
        );
    }
    // v10's Move: the asynchronous generator's flag at 68, its velocities from 69.
    let m = requests().into_iter().last().unwrap();
    let b = m.encode(Protocol::V10, 1);
    assert_eq!(&b[12..16], &2u32.to_le_bytes());
    assert_eq!(&b[16..20], &4u32.to_le_bytes());
    assert_eq!(b[68], 1);
    assert_eq!(&b[69..77], &0.5f64.to_le_bytes());
    assert_eq!(&b[117..125], &6.5f64.to_le_bytes());
    // The same command number means different requests: 3 is GetCartesianLimit in v5 and
    // SetCollisionBehavior (428 bytes) in v10.
    let limit = Request::GetCartesianLimit { id: 1 }.encode(Protocol::V5, 1);
    assert!(Request::decode(Protocol::V10, &limit).is_err());
}

#[test]
fn replies_round_trip() {
    for p in Protocol::ALL {
        let mut replies: Vec<Reply> = p
            .commands()
            .iter()
            .map(|c| Reply::status(p, *c, 3, Status::CommandNotPossibleRejected))
            .collect();
        if p == Protocol::V5 {
            replies.push(Reply {
                command: Command::GetCartesianLimit,
                command_id: 4,
                body: ReplyBody::GetCartesianLimit {
                    status: 0,
                    object_world_size: [1.0, 2.0, 3.0],
                    object_frame: std::array::from_fn(|i| i as f64),
                    object_activation: true,
                },
            });
        } else {
            replies.push(Reply {
                command: Command::GetRobotModel,
                command_id: 5,
                body: ReplyBody::RobotModel {
                    status: 0,
                    urdf: "<robot name=\"fr3\"/>".into(),
                },
            });
        }
        for r in replies {
            let b = r.encode(p);
            assert_eq!(Reply::decode(p, &b).unwrap(), r, "{p}");
        }
    }
    let b = Reply::status(
        Protocol::V5,
        Command::Connect,
        1,
        Status::IncompatibleLibraryVersion,
    )
    .encode(Protocol::V5);
    assert_eq!(b, [0, 0, 0, 0, 1, 0, 0, 0, 15, 0, 0, 0, 1, 5, 0]);
    let b = Reply::status(
        Protocol::V10,
        Command::Connect,
        1,
        Status::IncompatibleLibraryVersion,
    )
    .encode(Protocol::V10);
    assert_eq!(b, [0, 0, 0, 0, 1, 0, 0, 0, 15, 0, 0, 0, 1, 10, 0]);
    // GetRobotModel: size = 13 + the URDF's bytes; status then the text.
    let r = Reply {
        command: Command::GetRobotModel,
        command_id: 2,
        body: ReplyBody::RobotModel {
            status: 0,
            urdf: "abc".into(),
        },
    };
    let b = r.encode(Protocol::V10);
    assert_eq!(
        b,
        [11, 0, 0, 0, 2, 0, 0, 0, 16, 0, 0, 0, 0, b'a', b'b', b'c']
    );
    // A v10 ReflexAborted reads as kReflexAborted only in v10.
    let r = Reply::status(Protocol::V10, Command::Move, 1, Status::ReflexAborted);
    assert_eq!(r.status_byte(), 8);
    assert_eq!(r.status_in(Protocol::V10), Some(Status::ReflexAborted));
    assert_eq!(r.status_in(Protocol::V5), Some(Status::InputErrorAborted));
}

#[test]
fn state_and_command_round_trip() {
    let mut s = RobotStateMsg {
        message_id: 77,
        robot_mode: 4,
        motion_generator_mode: 2,
        controller_mode: 3,
        ..Default::default()
    };
    s.O_T_EE = std::array::from_fn(|i| i as f64 * 0.5);
    s.q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
    s.theta = [-1.0; 7];
    s.errors[Error::CommunicationConstraintsViolation as usize] = true;
    s.reflex_reason[Error::BaseAccelerationInvalidReading as usize] = true;
    s.control_command_success_rate = 0.95;
    let v5 = Protocol::V5;
    let b = s.encode(v5);
    assert_eq!(RobotStateMsg::decode(v5, &b).unwrap(), s);
    assert_eq!(s.error_names(), ["communication_constraints_violation"]);
    assert_eq!(
        s.reflex_reason_names(),
        ["base_acceleration_invalid_reading"]
    );
    // The flags' offsets.
    assert_eq!(b[2280], 2);
    assert_eq!(b[2281], 3);
    assert_eq!(b[2282 + 25], 1);
    assert_eq!(b[2323 + 40], 1);
    assert_eq!(b[2364], 4);
    assert_eq!(&b[2365..], &0.95f64.to_le_bytes());
    assert!(RobotStateMsg::decode(v5, &b[..2372]).is_err());

    // Version 10: floats, the accelerometers before the modes.
    let v10 = Protocol::V10;
    s.accelerometer_top = std::array::from_fn(|i| i as f64);
    let b = s.encode(v10);
    assert_eq!(b.len(), 1377);
    // Every value here is exact in f32 except 0.1 … 0.7 and 0.95: those come back rounded.
    let back = RobotStateMsg::decode(v10, &b).unwrap();
    assert_eq!(back.O_T_EE, s.O_T_EE);
    assert_eq!(back.accelerometer_top, s.accelerometer_top);
    for (a, b) in back.q.iter().zip(s.q) {
        assert_eq!(*a, f64::from(b as f32));
    }
    assert_eq!(&b[8..12], &0.0f32.to_le_bytes());
    assert_eq!(&b[12..16], &0.5f32.to_le_bytes());
    let q_at = 8 + 4 * (6 * 16 + 1 + 9 + 3 + 1 + 9 + 3 + 2 + 2 + 3 * 7);
    assert_eq!(q_at, 596);
    assert_eq!(&b[q_at + 4..q_at + 8], &0.2f32.to_le_bytes());
    assert_eq!(&b[1144 + 4..1144 + 8], &1.0f32.to_le_bytes()); // accelerometer_top[1]
    assert_eq!((b[1288], b[1289]), (2, 3));
    assert_eq!(b[1290 + 25], 1);
    assert_eq!(b[1331 + 40], 1);
    assert_eq!(b[1372], 4);
    assert_eq!(&b[1373..], &0.95f32.to_le_bytes());
    assert!(RobotStateMsg::decode(v10, &b[..1376]).is_err());
    assert!(RobotStateMsg::decode(v10, &s.encode(v5)).is_err());

    let c = RobotCommandMsg {
        message_id: 5,
        q_c: [1.0; 7],
        dq_c: [0.5; 7],
        O_T_EE_c: [2.0; 16],
        O_dP_EE_c: [3.0; 6],
        elbow_c: [4.0, -1.0],
        valid_elbow: true,
        motion_generation_finished: true,
        tau_J_d: [-2.0; 7],
        torque_command_finished: false,
    };
    let b = c.encode(v5);
    assert_eq!(RobotCommandMsg::decode(v5, &b).unwrap(), c);
    assert_eq!((b[312], b[313]), (1, 1));
    assert_eq!(&b[314..322], &(-2.0f64).to_le_bytes());
    assert_eq!(&b[64..72], &0.5f64.to_le_bytes());
    assert!(RobotCommandMsg::decode(v5, &b[..369]).is_err());
    let c = RobotCommandMsg {
        torque_command_finished: true,
        ..c
    };
    let b = c.encode(v10);
    assert_eq!(b.len(), 371);
    assert_eq!(b[370], 1);
    assert_eq!(RobotCommandMsg::decode(v10, &b).unwrap(), c);
}

#[test]
fn error_names_are_the_headers() {
    assert_eq!(ERROR_NAMES.len(), 41);
    assert_eq!(
        Error::JointPositionLimitsViolation.name(),
        "joint_position_limits_violation"
    );
    assert_eq!(Error::CommunicationConstraintsViolation as usize, 25);
    assert_eq!(
        Error::CommunicationConstraintsViolation.name(),
        "communication_constraints_violation"
    );
    assert_eq!(Error::TauJRangeViolation.name(), "tau_J_range_violation");
    assert_eq!(Error::BaseAccelerationInvalidReading as usize, 40);
}
