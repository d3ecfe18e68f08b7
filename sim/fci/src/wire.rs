//! The FCI wire format, written from the Apache-2.0 libfranka-common headers
//! (`research_interface/robot/service_types.h`, `rbk_types.h`, `error.h`, `service_traits.h`):
//! protocol **version 5** (the Panda, libfranka 0.9; commit b482ee0) and **version 10** (the
//! FR3, libfranka 0.18–0.21; commit d96c221, the one libfranka 0.18.0–0.20.x pins).
//!
//! One codec serves both: what differs between the versions is data, looked up from a
//! [`Protocol`]: the command numbering ([`Protocol::commands`]), the Move request's size, the
//! status values of each reply ([`statuses`]), the robot state's float width and its
//! accelerometer fields ([`robot_state_layout`]), the command's `torque_command_finished` byte.
//!
//! Every structure is `#pragma pack(1)` in the headers and sent as its memory image on a
//! little-endian machine: integers and floats little-endian, `bool` one byte (0 or 1), enums
//! their underlying type (`Command`, `Move::ControllerMode`, `Move::MotionGeneratorMode`: u32;
//! every `Status` and the `rbk_types` modes: u8). Nothing here panics on any input: decoding
//! returns a [`WireError`].

use std::fmt;

use unstuck_model::Arm;

/// TCP command port (`kCommandPort`, the same in every version).
pub const COMMAND_PORT: u16 = 1337;
/// Size of [`CommandHeader`] on the wire.
pub const HEADER_SIZE: usize = 12;
/// Number of error flags (`research_interface::robot::Error`, the same 41 in both versions).
pub const NUM_ERRORS: usize = 41;

/// A protocol version the emulator speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Protocol {
    /// Version 5: the Panda (system ≤ 4.2.x), libfranka 0.9.
    V5,
    /// Version 10: the FR3, libfranka 0.18–0.21.
    V10,
}

impl Protocol {
    /// Both versions.
    pub const ALL: [Protocol; 2] = [Protocol::V5, Protocol::V10];

    /// `kVersion`.
    pub fn version(self) -> u16 {
        match self {
            Protocol::V5 => 5,
            Protocol::V10 => 10,
        }
    }

    /// The version `arm`'s controller speaks.
    pub fn of_arm(arm: Arm) -> Protocol {
        match arm {
            Arm::Panda => Protocol::V5,
            Arm::Fr3 => Protocol::V10,
        }
    }

    /// Every command of this version, at the index of its wire number (`enum class Command`).
    pub fn commands(self) -> &'static [Command] {
        use Command as C;
        match self {
            Protocol::V5 => &[
                C::Connect,
                C::Move,
                C::StopMove,
                C::GetCartesianLimit,
                C::SetCollisionBehavior,
                C::SetJointImpedance,
                C::SetCartesianImpedance,
                C::SetGuidingMode,
                C::SetEeToK,
                C::SetNeToEe,
                C::SetLoad,
                C::SetFilters,
                C::AutomaticErrorRecovery,
                C::LoadModelLibrary,
            ],
            Protocol::V10 => &[
                C::Connect,
                C::Move,
                C::StopMove,
                C::SetCollisionBehavior,
                C::SetJointImpedance,
                C::SetCartesianImpedance,
                C::SetGuidingMode,
                C::SetEeToK,
                C::SetNeToEe,
                C::SetLoad,
                C::AutomaticErrorRecovery,
                C::GetRobotModel,
            ],
        }
    }

    /// Bytes of one float of the robot state: `double` in version 5, `float` in version 10.
    pub fn state_float_size(self) -> usize {
        match self {
            Protocol::V5 => 8,
            Protocol::V10 => 4,
        }
    }

    /// Size of [`RobotStateMsg`] on the wire: 2373 (v5), 1377 (v10); the end of the last field
    /// of [`robot_state_layout`] (tested), without building the layout for every message.
    pub fn robot_state_size(self) -> usize {
        match self {
            Protocol::V5 => 2373,
            Protocol::V10 => 1377,
        }
    }

    /// Size of [`RobotCommandMsg`] on the wire: 370 (v5), 371 (v10, `torque_command_finished`).
    pub fn robot_command_size(self) -> usize {
        match self {
            Protocol::V5 => 370,
            Protocol::V10 => 371,
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FCI protocol version {}", self.version())
    }
}

/// Why bytes could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Fewer or more bytes than the message has.
    #[error("{what}: {got} bytes, expected {expected}")]
    Size {
        /// Which message.
        what: &'static str,
        /// Bytes given.
        got: usize,
        /// Bytes the message has.
        expected: usize,
    },
    /// A command number the protocol does not have.
    #[error("unknown command {0}")]
    UnknownCommand(u32),
    /// An enum field with a value outside its enum.
    #[error("{field}: invalid value {value}")]
    InvalidEnum {
        /// Which field.
        field: &'static str,
        /// The raw value.
        value: u32,
    },
}

/// A request type (`research_interface::robot::Command`), in either version. Its wire number
/// depends on the version: [`Command::wire`], [`Command::from_wire`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `kConnect`
    Connect,
    /// `kMove`
    Move,
    /// `kStopMove`
    StopMove,
    /// `kGetCartesianLimit` (version 5 only)
    GetCartesianLimit,
    /// `kSetCollisionBehavior`
    SetCollisionBehavior,
    /// `kSetJointImpedance`
    SetJointImpedance,
    /// `kSetCartesianImpedance`
    SetCartesianImpedance,
    /// `kSetGuidingMode`
    SetGuidingMode,
    /// `kSetEEToK`
    SetEeToK,
    /// `kSetNEToEE`
    SetNeToEe,
    /// `kSetLoad`
    SetLoad,
    /// `kSetFilters` (version 5 only)
    SetFilters,
    /// `kAutomaticErrorRecovery`
    AutomaticErrorRecovery,
    /// `kLoadModelLibrary` (version 5 only)
    LoadModelLibrary,
    /// `kGetRobotModel` (version 10 only): the robot's URDF.
    GetRobotModel,
}

impl Command {
    /// The command with wire number `v` in protocol `p`.
    pub fn from_wire(p: Protocol, v: u32) -> Result<Command, WireError> {
        p.commands()
            .get(v as usize)
            .copied()
            .ok_or(WireError::UnknownCommand(v))
    }

    /// Its wire number in protocol `p` (`None`: `p` does not have it).
    pub fn wire(self, p: Protocol) -> Option<u32> {
        p.commands()
            .iter()
            .position(|c| *c == self)
            .map(|i| i as u32)
    }

    /// Total request size on the wire, header included (the header's `size` field).
    pub fn request_size(self, p: Protocol) -> usize {
        HEADER_SIZE
            + match self {
                Command::Connect => 4,
                // v10: `use_async_motion_generator` (bool) and `maximum_velocity` (7 double).
                Command::Move => {
                    4 + 4
                        + 24
                        + 24
                        + match p {
                            Protocol::V5 => 0,
                            Protocol::V10 => 1 + 7 * 8,
                        }
                }
                Command::StopMove | Command::AutomaticErrorRecovery | Command::GetRobotModel => 0,
                Command::GetCartesianLimit => 4,
                Command::SetCollisionBehavior => 4 * 7 * 8 + 4 * 6 * 8,
                Command::SetJointImpedance => 7 * 8,
                Command::SetCartesianImpedance => 6 * 8,
                Command::SetGuidingMode => 6 + 1,
                Command::SetEeToK | Command::SetNeToEe => 16 * 8,
                Command::SetLoad => 8 + 3 * 8 + 9 * 8,
                Command::SetFilters => 5 * 8,
                Command::LoadModelLibrary => 2,
            }
    }

    /// Total reply size on the wire, header included. `GetRobotModel`'s reply is this size
    /// plus the URDF's bytes; `LoadModelLibrary`'s plus the library's on success (the
    /// emulator has none, see [`ReplyBody`]).
    pub fn reply_size(self) -> usize {
        HEADER_SIZE
            + match self {
                Command::Connect => 1 + 2,
                Command::GetCartesianLimit => 1 + 3 * 8 + 16 * 8 + 1,
                _ => 1,
            }
    }

    /// Name as in `service_traits.h`.
    pub fn name(self) -> &'static str {
        match self {
            Command::Connect => "Connect",
            Command::Move => "Move",
            Command::StopMove => "Stop Move",
            Command::GetCartesianLimit => "Get Cartesian Limit",
            Command::SetCollisionBehavior => "Set Collision Behavior",
            Command::SetJointImpedance => "Set Joint Impedance",
            Command::SetCartesianImpedance => "Set Cartesian Impedance",
            Command::SetGuidingMode => "Set Guiding Mode",
            Command::SetEeToK => "Set EE to K",
            Command::SetNeToEe => "Set NE to EE",
            Command::SetLoad => "Set Load",
            Command::SetFilters => "Set Filters",
            Command::AutomaticErrorRecovery => "Automatic Error Recovery",
            Command::LoadModelLibrary => "Load Model Library",
            Command::GetRobotModel => "Get Robot Model",
        }
    }
}

/// `CommandHeader`: `command` (u32), `command_id` (u32), `size` (u32, the whole message).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandHeader {
    /// Raw command number.
    pub command: u32,
    /// Chosen by the client; the reply echoes it.
    pub command_id: u32,
    /// Size of the whole message, header included.
    pub size: u32,
}

impl CommandHeader {
    /// Decodes the first 12 bytes.
    pub fn decode(b: &[u8]) -> Result<CommandHeader, WireError> {
        let mut r = Reader::new(b, "CommandHeader", HEADER_SIZE, Protocol::V5)?;
        Ok(CommandHeader {
            command: r.u32(),
            command_id: r.u32(),
            size: r.u32(),
        })
    }

    fn write(&self, w: &mut Vec<u8>) {
        w.extend_from_slice(&self.command.to_le_bytes());
        w.extend_from_slice(&self.command_id.to_le_bytes());
        w.extend_from_slice(&self.size.to_le_bytes());
    }
}

/// `Move::ControllerMode` (u32 in the Move request).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveControllerMode {
    /// `kJointImpedance`
    JointImpedance = 0,
    /// `kCartesianImpedance`
    CartesianImpedance = 1,
    /// `kExternalController`
    ExternalController = 2,
}

impl MoveControllerMode {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::JointImpedance),
            1 => Some(Self::CartesianImpedance),
            2 => Some(Self::ExternalController),
            _ => None,
        }
    }
}

/// `Move::MotionGeneratorMode` (u32 in the Move request).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveMotionGeneratorMode {
    /// `kJointPosition`
    JointPosition = 0,
    /// `kJointVelocity`
    JointVelocity = 1,
    /// `kCartesianPosition`
    CartesianPosition = 2,
    /// `kCartesianVelocity`
    CartesianVelocity = 3,
    /// `kNone` (version 10): no motion generator, the external controller alone.
    None = 4,
}

impl MoveMotionGeneratorMode {
    /// From the wire value in protocol `p`.
    pub fn from_u32(p: Protocol, v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::JointPosition),
            1 => Some(Self::JointVelocity),
            2 => Some(Self::CartesianPosition),
            3 => Some(Self::CartesianVelocity),
            4 if p == Protocol::V10 => Some(Self::None),
            _ => None,
        }
    }
}

/// `Move::Deviation`: translation (m), rotation (rad), elbow (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    /// m
    pub translation: f64,
    /// rad
    pub rotation: f64,
    /// rad
    pub elbow: f64,
}

/// `Move::Request`. The modes are kept raw: a value outside the enums is a well-formed message
/// the robot answers with `kInvalidArgumentRejected`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveRequest {
    /// Raw `Move::ControllerMode`.
    pub controller_mode: u32,
    /// Raw `Move::MotionGeneratorMode`.
    pub motion_generator_mode: u32,
    /// `maximum_path_deviation`
    pub maximum_path_deviation: Deviation,
    /// `maximum_goal_pose_deviation`
    pub maximum_goal_pose_deviation: Deviation,
    /// `use_async_motion_generator` (version 10; false in version 5).
    pub use_async_motion_generator: bool,
    /// `maximum_velocity` (rad/s) of the asynchronous motion generator (version 10; zeros in
    /// version 5).
    pub maximum_velocity: [f64; 7],
}

impl MoveRequest {
    /// A request for these raw modes with the given deviations, no asynchronous generator.
    pub fn new(controller_mode: u32, motion_generator_mode: u32, deviation: Deviation) -> Self {
        MoveRequest {
            controller_mode,
            motion_generator_mode,
            maximum_path_deviation: deviation,
            maximum_goal_pose_deviation: deviation,
            use_async_motion_generator: false,
            maximum_velocity: [0.0; 7],
        }
    }
}

/// `SetCollisionBehavior::Request` (Nm for joints, N / Nm for (x, y, z, R, P, Y)).
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub struct CollisionBehavior {
    pub lower_torque_thresholds_acceleration: [f64; 7],
    pub upper_torque_thresholds_acceleration: [f64; 7],
    pub lower_torque_thresholds_nominal: [f64; 7],
    pub upper_torque_thresholds_nominal: [f64; 7],
    pub lower_force_thresholds_acceleration: [f64; 6],
    pub upper_force_thresholds_acceleration: [f64; 6],
    pub lower_force_thresholds_nominal: [f64; 6],
    pub upper_force_thresholds_nominal: [f64; 6],
}

/// A request (the payload after the header).
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)]
pub enum Request {
    Connect {
        version: u16,
        udp_port: u16,
    },
    Move(MoveRequest),
    StopMove,
    GetCartesianLimit {
        id: i32,
    },
    SetCollisionBehavior(Box<CollisionBehavior>),
    SetJointImpedance {
        k_theta: [f64; 7],
    },
    SetCartesianImpedance {
        k_x: [f64; 6],
    },
    SetGuidingMode {
        guiding_mode: [bool; 6],
        nullspace: bool,
    },
    SetEeToK {
        ee_t_k: [f64; 16],
    },
    SetNeToEe {
        ne_t_ee: [f64; 16],
    },
    SetLoad {
        m_load: f64,
        f_x_cload: [f64; 3],
        i_load: [f64; 9],
    },
    SetFilters {
        frequencies: [f64; 5],
    },
    AutomaticErrorRecovery,
    LoadModelLibrary {
        architecture: u8,
        system: u8,
    },
    GetRobotModel,
}

impl Request {
    /// Which command this is.
    pub fn command(&self) -> Command {
        match self {
            Request::Connect { .. } => Command::Connect,
            Request::Move(_) => Command::Move,
            Request::StopMove => Command::StopMove,
            Request::GetCartesianLimit { .. } => Command::GetCartesianLimit,
            Request::SetCollisionBehavior(_) => Command::SetCollisionBehavior,
            Request::SetJointImpedance { .. } => Command::SetJointImpedance,
            Request::SetCartesianImpedance { .. } => Command::SetCartesianImpedance,
            Request::SetGuidingMode { .. } => Command::SetGuidingMode,
            Request::SetEeToK { .. } => Command::SetEeToK,
            Request::SetNeToEe { .. } => Command::SetNeToEe,
            Request::SetLoad { .. } => Command::SetLoad,
            Request::SetFilters { .. } => Command::SetFilters,
            Request::AutomaticErrorRecovery => Command::AutomaticErrorRecovery,
            Request::LoadModelLibrary { .. } => Command::LoadModelLibrary,
            Request::GetRobotModel => Command::GetRobotModel,
        }
    }

    /// Decodes a whole request message (header and payload) of protocol `p`. The header's
    /// `size` must be the command's request size and `bytes` exactly that long.
    pub fn decode(p: Protocol, bytes: &[u8]) -> Result<(CommandHeader, Request), WireError> {
        let header = CommandHeader::decode(bytes.get(..HEADER_SIZE).unwrap_or(bytes))?;
        let command = Command::from_wire(p, header.command)?;
        let expected = command.request_size(p);
        if header.size as usize != expected {
            return Err(WireError::Size {
                what: command.name(),
                got: header.size as usize,
                expected,
            });
        }
        let mut r = Reader::new(bytes, command.name(), expected, p)?;
        r.skip(HEADER_SIZE);
        let request = match command {
            Command::Connect => Request::Connect {
                version: r.u16(),
                udp_port: r.u16(),
            },
            Command::Move => Request::Move(MoveRequest {
                controller_mode: r.u32(),
                motion_generator_mode: r.u32(),
                maximum_path_deviation: r.deviation(),
                maximum_goal_pose_deviation: r.deviation(),
                use_async_motion_generator: p == Protocol::V10 && r.bool(),
                maximum_velocity: if p == Protocol::V10 {
                    r.f64s()
                } else {
                    [0.0; 7]
                },
            }),
            Command::StopMove => Request::StopMove,
            Command::GetCartesianLimit => Request::GetCartesianLimit { id: r.u32() as i32 },
            Command::SetCollisionBehavior => {
                Request::SetCollisionBehavior(Box::new(CollisionBehavior {
                    lower_torque_thresholds_acceleration: r.f64s(),
                    upper_torque_thresholds_acceleration: r.f64s(),
                    lower_torque_thresholds_nominal: r.f64s(),
                    upper_torque_thresholds_nominal: r.f64s(),
                    lower_force_thresholds_acceleration: r.f64s(),
                    upper_force_thresholds_acceleration: r.f64s(),
                    lower_force_thresholds_nominal: r.f64s(),
                    upper_force_thresholds_nominal: r.f64s(),
                }))
            }
            Command::SetJointImpedance => Request::SetJointImpedance { k_theta: r.f64s() },
            Command::SetCartesianImpedance => Request::SetCartesianImpedance { k_x: r.f64s() },
            Command::SetGuidingMode => Request::SetGuidingMode {
                guiding_mode: r.bools(),
                nullspace: r.bool(),
            },
            Command::SetEeToK => Request::SetEeToK { ee_t_k: r.f64s() },
            Command::SetNeToEe => Request::SetNeToEe { ne_t_ee: r.f64s() },
            Command::SetLoad => Request::SetLoad {
                m_load: r.f64(),
                f_x_cload: r.f64s(),
                i_load: r.f64s(),
            },
            Command::SetFilters => Request::SetFilters {
                frequencies: r.f64s(),
            },
            Command::AutomaticErrorRecovery => Request::AutomaticErrorRecovery,
            Command::LoadModelLibrary => Request::LoadModelLibrary {
                architecture: r.u8(),
                system: r.u8(),
            },
            Command::GetRobotModel => Request::GetRobotModel,
        };
        Ok((header, request))
    }

    /// Encodes the request with its header in protocol `p` (what a client sends). A command
    /// `p` does not have is sent with number `u32::MAX` (a robot refuses it as unknown).
    pub fn encode(&self, p: Protocol, command_id: u32) -> Vec<u8> {
        let command = self.command();
        let mut w = Vec::with_capacity(command.request_size(p));
        CommandHeader {
            command: command.wire(p).unwrap_or(u32::MAX),
            command_id,
            size: command.request_size(p) as u32,
        }
        .write(&mut w);
        match self {
            Request::Connect { version, udp_port } => {
                w.extend_from_slice(&version.to_le_bytes());
                w.extend_from_slice(&udp_port.to_le_bytes());
            }
            Request::Move(m) => {
                w.extend_from_slice(&m.controller_mode.to_le_bytes());
                w.extend_from_slice(&m.motion_generator_mode.to_le_bytes());
                for d in [&m.maximum_path_deviation, &m.maximum_goal_pose_deviation] {
                    put_f64s(&mut w, &[d.translation, d.rotation, d.elbow]);
                }
                if p == Protocol::V10 {
                    w.push(u8::from(m.use_async_motion_generator));
                    put_f64s(&mut w, &m.maximum_velocity);
                }
            }
            Request::StopMove | Request::AutomaticErrorRecovery | Request::GetRobotModel => {}
            Request::GetCartesianLimit { id } => w.extend_from_slice(&id.to_le_bytes()),
            Request::SetCollisionBehavior(c) => {
                put_f64s(&mut w, &c.lower_torque_thresholds_acceleration);
                put_f64s(&mut w, &c.upper_torque_thresholds_acceleration);
                put_f64s(&mut w, &c.lower_torque_thresholds_nominal);
                put_f64s(&mut w, &c.upper_torque_thresholds_nominal);
                put_f64s(&mut w, &c.lower_force_thresholds_acceleration);
                put_f64s(&mut w, &c.upper_force_thresholds_acceleration);
                put_f64s(&mut w, &c.lower_force_thresholds_nominal);
                put_f64s(&mut w, &c.upper_force_thresholds_nominal);
            }
            Request::SetJointImpedance { k_theta } => put_f64s(&mut w, k_theta),
            Request::SetCartesianImpedance { k_x } => put_f64s(&mut w, k_x),
            Request::SetGuidingMode {
                guiding_mode,
                nullspace,
            } => {
                w.extend(guiding_mode.iter().map(|&b| u8::from(b)));
                w.push(u8::from(*nullspace));
            }
            Request::SetEeToK { ee_t_k } => put_f64s(&mut w, ee_t_k),
            Request::SetNeToEe { ne_t_ee } => put_f64s(&mut w, ne_t_ee),
            Request::SetLoad {
                m_load,
                f_x_cload,
                i_load,
            } => {
                put_f64s(&mut w, &[*m_load]);
                put_f64s(&mut w, f_x_cload);
                put_f64s(&mut w, i_load);
            }
            Request::SetFilters { frequencies } => put_f64s(&mut w, frequencies),
            Request::LoadModelLibrary {
                architecture,
                system,
            } => {
                w.push(*architecture);
                w.push(*system);
            }
        }
        w
    }
}

/// A reply status, by its name in the headers. Its byte depends on the command and the version
/// ([`statuses`]): version 10 inserts the safety-function statuses, which shifts the ones after
/// them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum Status {
    Success,
    IncompatibleLibraryVersion,
    MotionStarted,
    Preempted,
    PreemptedDueToActivatedSafetyFunctions,
    CommandRejectedDueToActivatedSafetyFunctions,
    CommandNotPossibleRejected,
    StartAtSingularPoseRejected,
    InvalidArgumentRejected,
    ManualErrorRecoveryRequiredRejected,
    ReflexAborted,
    EmergencyAborted,
    InputErrorAborted,
    Aborted,
    /// `LoadModelLibrary::kError`
    Error,
}

/// The statuses of `command`'s reply in protocol `p`, at the index of their byte (the
/// `enum class Status` of each command in `service_types.h`).
pub fn statuses(command: Command, p: Protocol) -> &'static [Status] {
    use Status as S;
    match (command, p) {
        (Command::Connect, _) => &[S::Success, S::IncompatibleLibraryVersion],
        (Command::Move, Protocol::V5) => &[
            S::Success,
            S::MotionStarted,
            S::Preempted,
            S::CommandNotPossibleRejected,
            S::StartAtSingularPoseRejected,
            S::InvalidArgumentRejected,
            S::ReflexAborted,
            S::EmergencyAborted,
            S::InputErrorAborted,
            S::Aborted,
        ],
        (Command::Move, Protocol::V10) => &[
            S::Success,
            S::MotionStarted,
            S::Preempted,
            S::PreemptedDueToActivatedSafetyFunctions,
            S::CommandRejectedDueToActivatedSafetyFunctions,
            S::CommandNotPossibleRejected,
            S::StartAtSingularPoseRejected,
            S::InvalidArgumentRejected,
            S::ReflexAborted,
            S::EmergencyAborted,
            S::InputErrorAborted,
            S::Aborted,
        ],
        (Command::StopMove, Protocol::V5) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::EmergencyAborted,
            S::ReflexAborted,
            S::Aborted,
        ],
        (Command::StopMove, Protocol::V10) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::CommandRejectedDueToActivatedSafetyFunctions,
            S::EmergencyAborted,
            S::ReflexAborted,
            S::Aborted,
        ],
        (Command::AutomaticErrorRecovery, Protocol::V5) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::ManualErrorRecoveryRequiredRejected,
            S::ReflexAborted,
            S::EmergencyAborted,
            S::Aborted,
        ],
        (Command::AutomaticErrorRecovery, Protocol::V10) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::CommandRejectedDueToActivatedSafetyFunctions,
            S::ManualErrorRecoveryRequiredRejected,
            S::ReflexAborted,
            S::EmergencyAborted,
            S::Aborted,
        ],
        (Command::LoadModelLibrary, _) => &[S::Success, S::Error],
        // `CommandBase::Status`.
        (Command::GetRobotModel, _) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::CommandRejectedDueToActivatedSafetyFunctions,
        ],
        // `GetterSetterCommandBase::Status`: every Set* and GetCartesianLimit.
        (_, Protocol::V5) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::InvalidArgumentRejected,
        ],
        (_, Protocol::V10) => &[
            S::Success,
            S::CommandNotPossibleRejected,
            S::InvalidArgumentRejected,
            S::CommandRejectedDueToActivatedSafetyFunctions,
        ],
    }
}

impl Status {
    /// Its byte in `command`'s reply in protocol `p` (`None`: that reply has no such status).
    pub fn code(self, command: Command, p: Protocol) -> Option<u8> {
        statuses(command, p)
            .iter()
            .position(|s| *s == self)
            .map(|i| i as u8)
    }

    /// The status of byte `b` in `command`'s reply in protocol `p`.
    pub fn from_code(command: Command, p: Protocol, b: u8) -> Option<Status> {
        statuses(command, p).get(usize::from(b)).copied()
    }
}

/// `Connect::Status` (the same in every version: a client of any version must read it).
pub mod connect_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kIncompatibleLibraryVersion`
    pub const INCOMPATIBLE_LIBRARY_VERSION: u8 = 1;
}

/// `Move::Status` bytes of version 5 (the [`statuses`] table, spelled out for clients).
pub mod move_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kMotionStarted`
    pub const MOTION_STARTED: u8 = 1;
    /// `kPreempted`
    pub const PREEMPTED: u8 = 2;
    /// `kCommandNotPossibleRejected`
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 3;
    /// `kStartAtSingularPoseRejected`
    pub const START_AT_SINGULAR_POSE_REJECTED: u8 = 4;
    /// `kInvalidArgumentRejected`
    pub const INVALID_ARGUMENT_REJECTED: u8 = 5;
    /// `kReflexAborted`
    pub const REFLEX_ABORTED: u8 = 6;
    /// `kEmergencyAborted`
    pub const EMERGENCY_ABORTED: u8 = 7;
    /// `kInputErrorAborted`
    pub const INPUT_ERROR_ABORTED: u8 = 8;
    /// `kAborted`
    pub const ABORTED: u8 = 9;
}

/// `StopMove::Status` bytes of version 5.
pub mod stop_move_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kCommandNotPossibleRejected`
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 1;
    /// `kEmergencyAborted`
    pub const EMERGENCY_ABORTED: u8 = 2;
    /// `kReflexAborted`
    pub const REFLEX_ABORTED: u8 = 3;
    /// `kAborted`
    pub const ABORTED: u8 = 4;
}

/// `GetterSetterCommandBase::Status` bytes (every Set* command and GetCartesianLimit; version
/// 10 appends `kCommandRejectedDueToActivatedSafetyFunctions` = 3).
pub mod setter_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kCommandNotPossibleRejected`
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 1;
    /// `kInvalidArgumentRejected`
    pub const INVALID_ARGUMENT_REJECTED: u8 = 2;
}

/// `AutomaticErrorRecovery::Status` bytes of version 5.
pub mod recovery_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kCommandNotPossibleRejected`
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 1;
    /// `kManualErrorRecoveryRequiredRejected`
    pub const MANUAL_ERROR_RECOVERY_REQUIRED_REJECTED: u8 = 2;
    /// `kReflexAborted`
    pub const REFLEX_ABORTED: u8 = 3;
    /// `kEmergencyAborted`
    pub const EMERGENCY_ABORTED: u8 = 4;
    /// `kAborted`
    pub const ABORTED: u8 = 5;
}

/// `LoadModelLibrary::Status` (version 5)
pub mod load_model_status {
    /// `kSuccess`
    pub const SUCCESS: u8 = 0;
    /// `kError`
    pub const ERROR: u8 = 1;
}

/// The payload of a reply.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplyBody {
    /// `Connect::Response`: status and the server's version.
    Connect {
        /// `Connect::Status`
        status: u8,
        /// The version the robot speaks.
        version: u16,
    },
    /// `GetCartesianLimit::Response` (version 5).
    GetCartesianLimit {
        /// `GetterSetterCommandBase::Status`
        status: u8,
        /// `object_world_size` (m)
        object_world_size: [f64; 3],
        /// `object_frame`, column-major
        object_frame: [f64; 16],
        /// `object_activation`
        object_activation: bool,
    },
    /// `GetRobotModel::Response` (version 10): the status byte, then the URDF's bytes to the
    /// end of the message (the header's `size` counts them).
    RobotModel {
        /// `CommandBase::Status`
        status: u8,
        /// The robot's URDF (empty unless the status is `kSuccess`).
        urdf: String,
    },
    /// Every other reply: `ResponseBase`, the status byte alone.
    Status(u8),
}

/// A reply: header (the request's command and command id, the reply's size) and payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// Which command it answers.
    pub command: Command,
    /// The request's command id.
    pub command_id: u32,
    /// Payload.
    pub body: ReplyBody,
}

impl Reply {
    /// A reply of `status` to `command` in protocol `p` (Connect: with `p`'s version; a status
    /// that `command`'s reply does not have in `p` is sent as `kCommandNotPossibleRejected`'s
    /// byte, 1 in every reply that has it).
    pub fn status(p: Protocol, command: Command, command_id: u32, status: Status) -> Reply {
        let status = status.code(command, p).unwrap_or(1);
        let body = match command {
            Command::Connect => ReplyBody::Connect {
                status,
                version: p.version(),
            },
            Command::GetCartesianLimit => ReplyBody::GetCartesianLimit {
                status,
                object_world_size: [0.0; 3],
                object_frame: [0.0; 16],
                object_activation: false,
            },
            Command::GetRobotModel => ReplyBody::RobotModel {
                status,
                urdf: String::new(),
            },
            _ => ReplyBody::Status(status),
        };
        Reply {
            command,
            command_id,
            body,
        }
    }

    /// The status byte.
    pub fn status_byte(&self) -> u8 {
        match self.body {
            ReplyBody::Connect { status, .. }
            | ReplyBody::GetCartesianLimit { status, .. }
            | ReplyBody::RobotModel { status, .. }
            | ReplyBody::Status(status) => status,
        }
    }

    /// The status by name, read in protocol `p`.
    pub fn status_in(&self, p: Protocol) -> Option<Status> {
        Status::from_code(self.command, p, self.status_byte())
    }

    /// Encodes header and payload in protocol `p`.
    pub fn encode(&self, p: Protocol) -> Vec<u8> {
        let size = match &self.body {
            ReplyBody::RobotModel { urdf, .. } => self.command.reply_size() + urdf.len(),
            _ => self.command.reply_size(),
        };
        let mut w = Vec::with_capacity(size);
        CommandHeader {
            command: self.command.wire(p).unwrap_or(u32::MAX),
            command_id: self.command_id,
            size: size as u32,
        }
        .write(&mut w);
        match &self.body {
            ReplyBody::Connect { status, version } => {
                w.push(*status);
                w.extend_from_slice(&version.to_le_bytes());
            }
            ReplyBody::GetCartesianLimit {
                status,
                object_world_size,
                object_frame,
                object_activation,
            } => {
                w.push(*status);
                put_f64s(&mut w, object_world_size);
                put_f64s(&mut w, object_frame);
                w.push(u8::from(*object_activation));
            }
            ReplyBody::RobotModel { status, urdf } => {
                w.push(*status);
                w.extend_from_slice(urdf.as_bytes());
            }
            ReplyBody::Status(s) => w.push(*s),
        }
        w
    }

    /// Decodes a whole reply message of protocol `p` (what a client reads).
    pub fn decode(p: Protocol, bytes: &[u8]) -> Result<Reply, WireError> {
        let header = CommandHeader::decode(bytes.get(..HEADER_SIZE).unwrap_or(bytes))?;
        let command = Command::from_wire(p, header.command)?;
        let fixed = command.reply_size();
        let expected = match command {
            // The URDF's length is the header's size minus the fixed part.
            Command::GetRobotModel => (header.size as usize).max(fixed),
            _ => fixed,
        };
        if header.size as usize != expected {
            return Err(WireError::Size {
                what: "reply",
                got: header.size as usize,
                expected,
            });
        }
        let mut r = Reader::new(bytes, "reply", expected, p)?;
        r.skip(HEADER_SIZE);
        let body = match command {
            Command::Connect => ReplyBody::Connect {
                status: r.u8(),
                version: r.u16(),
            },
            Command::GetCartesianLimit => ReplyBody::GetCartesianLimit {
                status: r.u8(),
                object_world_size: r.f64s(),
                object_frame: r.f64s(),
                object_activation: r.bool(),
            },
            Command::GetRobotModel => ReplyBody::RobotModel {
                status: r.u8(),
                urdf: String::from_utf8_lossy(bytes.get(fixed..).unwrap_or_default()).into_owned(),
            },
            _ => ReplyBody::Status(r.u8()),
        };
        Ok(Reply {
            command,
            command_id: header.command_id,
            body,
        })
    }
}

/// `rbk_types.h` `MotionGeneratorMode` (u8 in the robot state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum MotionGeneratorMode {
    Idle = 0,
    JointPosition = 1,
    JointVelocity = 2,
    CartesianPosition = 3,
    CartesianVelocity = 4,
    /// Version 10: the external controller runs without a motion generator.
    None = 5,
}

/// `rbk_types.h` `ControllerMode` (u8 in the robot state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum ControllerMode {
    JointImpedance = 0,
    CartesianImpedance = 1,
    ExternalController = 2,
    Other = 3,
}

/// `rbk_types.h` `RobotMode` (u8 in the robot state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum RobotMode {
    Other = 0,
    Idle = 1,
    Move = 2,
    Guiding = 3,
    Reflex = 4,
    UserStopped = 5,
    AutomaticErrorRecovery = 6,
}

/// `research_interface::robot::Error`, the index of each flag in `errors` / `reflex_reason`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Error {
    JointPositionLimitsViolation = 0,
    CartesianPositionLimitsViolation,
    SelfcollisionAvoidanceViolation,
    JointVelocityViolation,
    CartesianVelocityViolation,
    ForceControlSafetyViolation,
    JointReflex,
    CartesianReflex,
    MaxGoalPoseDeviationViolation,
    MaxPathPoseDeviationViolation,
    CartesianVelocityProfileSafetyViolation,
    JointPositionMotionGeneratorStartPoseInvalid,
    JointMotionGeneratorPositionLimitsViolation,
    JointMotionGeneratorVelocityLimitsViolation,
    JointMotionGeneratorVelocityDiscontinuity,
    JointMotionGeneratorAccelerationDiscontinuity,
    CartesianPositionMotionGeneratorStartPoseInvalid,
    CartesianMotionGeneratorElbowLimitViolation,
    CartesianMotionGeneratorVelocityLimitsViolation,
    CartesianMotionGeneratorVelocityDiscontinuity,
    CartesianMotionGeneratorAccelerationDiscontinuity,
    CartesianMotionGeneratorElbowSignInconsistent,
    CartesianMotionGeneratorStartElbowInvalid,
    ForceControllerDesiredForceToleranceViolation,
    StartElbowSignInconsistent,
    CommunicationConstraintsViolation,
    PowerLimitViolation,
    CartesianMotionGeneratorJointPositionLimitsViolation,
    CartesianMotionGeneratorJointVelocityLimitsViolation,
    CartesianMotionGeneratorJointVelocityDiscontinuity,
    CartesianMotionGeneratorJointAccelerationDiscontinuity,
    CartesianPositionMotionGeneratorInvalidFrame,
    ControllerTorqueDiscontinuity,
    JointP2PInsufficientTorqueForPlanning,
    TauJRangeViolation,
    InstabilityDetection,
    JointMoveInWrongDirection,
    CartesianSplineViolation,
    JointViaPlanLimitViolation,
    BaseAccelerationInitializationTimeout,
    BaseAccelerationInvalidReading,
}

/// The flag names of `getErrorName`, by index.
pub const ERROR_NAMES: [&str; NUM_ERRORS] = [
    "joint_position_limits_violation",
    "cartesian_position_limits_violation",
    "self_collision_avoidance_violation",
    "joint_velocity_violation",
    "cartesian_velocity_violation",
    "force_control_safety_violation",
    "joint_reflex",
    "cartesian_reflex",
    "max_goal_pose_deviation_violation",
    "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation",
    "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation",
    "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid",
    "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation",
    "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity",
    "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid",
    "force_controller_desired_force_tolerance_violation",
    "start_elbow_sign_inconsistent",
    "communication_constraints_violation",
    "power_limit_violation",
    "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame_flag",
    "controller_torque_discontinuity",
    "joint_p2p_insufficient_torque_for_planning",
    "tau_J_range_violation",
    "instability_detected",
    "joint_move_in_wrong_direction",
    "cartesian_spline_motion_generator_violation",
    "joint_via_motion_generator_planning_joint_limit_violation",
    "base_acceleration_initialization_timeout",
    "base_acceleration_invalid_reading",
];

impl Error {
    /// Its flag name.
    pub fn name(self) -> &'static str {
        ERROR_NAMES[self as usize]
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// `rbk_types.h` `RobotState`, field by field (names of the header; transforms column-major).
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case, missing_docs)]
pub struct RobotStateMsg {
    pub message_id: u64,
    pub O_T_EE: [f64; 16],
    pub O_T_EE_d: [f64; 16],
    pub F_T_EE: [f64; 16],
    pub EE_T_K: [f64; 16],
    pub F_T_NE: [f64; 16],
    pub NE_T_EE: [f64; 16],
    pub m_ee: f64,
    pub I_ee: [f64; 9],
    pub F_x_Cee: [f64; 3],
    pub m_load: f64,
    pub I_load: [f64; 9],
    pub F_x_Cload: [f64; 3],
    pub elbow: [f64; 2],
    pub elbow_d: [f64; 2],
    pub tau_J: [f64; 7],
    pub tau_J_d: [f64; 7],
    pub dtau_J: [f64; 7],
    pub q: [f64; 7],
    pub q_d: [f64; 7],
    pub dq: [f64; 7],
    pub dq_d: [f64; 7],
    pub ddq_d: [f64; 7],
    pub joint_contact: [f64; 7],
    pub cartesian_contact: [f64; 6],
    pub joint_collision: [f64; 7],
    pub cartesian_collision: [f64; 6],
    pub tau_ext_hat_filtered: [f64; 7],
    pub O_F_ext_hat_K: [f64; 6],
    pub K_F_ext_hat_K: [f64; 6],
    pub O_dP_EE_d: [f64; 6],
    pub O_ddP_O: [f64; 3],
    pub elbow_c: [f64; 2],
    pub delbow_c: [f64; 2],
    pub ddelbow_c: [f64; 2],
    pub O_T_EE_c: [f64; 16],
    pub O_dP_EE_c: [f64; 6],
    pub O_ddP_EE_c: [f64; 6],
    pub theta: [f64; 7],
    pub dtheta: [f64; 7],
    /// Version 10: the six top accelerometers (joints 1–6), (x, y, z) each, m/s².
    pub accelerometer_top: [f64; 18],
    /// Version 10: the six bottom accelerometers.
    pub accelerometer_bottom: [f64; 18],
    /// Raw `MotionGeneratorMode`.
    pub motion_generator_mode: u8,
    /// Raw `ControllerMode`.
    pub controller_mode: u8,
    /// `errors` (libfranka's `current_errors`).
    pub errors: [bool; NUM_ERRORS],
    /// `reflex_reason` (libfranka's `last_motion_errors`).
    pub reflex_reason: [bool; NUM_ERRORS],
    /// Raw `RobotMode`.
    pub robot_mode: u8,
    pub control_command_success_rate: f64,
}

impl Default for RobotStateMsg {
    fn default() -> Self {
        RobotStateMsg {
            message_id: 0,
            O_T_EE: [0.0; 16],
            O_T_EE_d: [0.0; 16],
            F_T_EE: [0.0; 16],
            EE_T_K: [0.0; 16],
            F_T_NE: [0.0; 16],
            NE_T_EE: [0.0; 16],
            m_ee: 0.0,
            I_ee: [0.0; 9],
            F_x_Cee: [0.0; 3],
            m_load: 0.0,
            I_load: [0.0; 9],
            F_x_Cload: [0.0; 3],
            elbow: [0.0; 2],
            elbow_d: [0.0; 2],
            tau_J: [0.0; 7],
            tau_J_d: [0.0; 7],
            dtau_J: [0.0; 7],
            q: [0.0; 7],
            q_d: [0.0; 7],
            dq: [0.0; 7],
            dq_d: [0.0; 7],
            ddq_d: [0.0; 7],
            joint_contact: [0.0; 7],
            cartesian_contact: [0.0; 6],
            joint_collision: [0.0; 7],
            cartesian_collision: [0.0; 6],
            tau_ext_hat_filtered: [0.0; 7],
            O_F_ext_hat_K: [0.0; 6],
            K_F_ext_hat_K: [0.0; 6],
            O_dP_EE_d: [0.0; 6],
            O_ddP_O: [0.0; 3],
            elbow_c: [0.0; 2],
            delbow_c: [0.0; 2],
            ddelbow_c: [0.0; 2],
            O_T_EE_c: [0.0; 16],
            O_dP_EE_c: [0.0; 6],
            O_ddP_EE_c: [0.0; 6],
            theta: [0.0; 7],
            dtheta: [0.0; 7],
            accelerometer_top: [0.0; 18],
            accelerometer_bottom: [0.0; 18],
            motion_generator_mode: 0,
            controller_mode: 0,
            errors: [false; NUM_ERRORS],
            reflex_reason: [false; NUM_ERRORS],
            robot_mode: 0,
            control_command_success_rate: 0.0,
        }
    }
}

/// How a `RobotState` field is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// `uint64_t`.
    U64,
    /// `n` floats: `double` in version 5, `float` in version 10.
    Float(usize),
    /// `n` floats that only version 10 has (the accelerometers).
    Float10(usize),
    /// `n` bytes (modes, error flags).
    Bytes(usize),
}

/// The `RobotState` fields in wire order (`rbk_types.h`).
const STATE_FIELDS: [(&str, Kind); 48] = {
    use Kind::*;
    [
        ("message_id", U64),
        ("O_T_EE", Float(16)),
        ("O_T_EE_d", Float(16)),
        ("F_T_EE", Float(16)),
        ("EE_T_K", Float(16)),
        ("F_T_NE", Float(16)),
        ("NE_T_EE", Float(16)),
        ("m_ee", Float(1)),
        ("I_ee", Float(9)),
        ("F_x_Cee", Float(3)),
        ("m_load", Float(1)),
        ("I_load", Float(9)),
        ("F_x_Cload", Float(3)),
        ("elbow", Float(2)),
        ("elbow_d", Float(2)),
        ("tau_J", Float(7)),
        ("tau_J_d", Float(7)),
        ("dtau_J", Float(7)),
        ("q", Float(7)),
        ("q_d", Float(7)),
        ("dq", Float(7)),
        ("dq_d", Float(7)),
        ("ddq_d", Float(7)),
        ("joint_contact", Float(7)),
        ("cartesian_contact", Float(6)),
        ("joint_collision", Float(7)),
        ("cartesian_collision", Float(6)),
        ("tau_ext_hat_filtered", Float(7)),
        ("O_F_ext_hat_K", Float(6)),
        ("K_F_ext_hat_K", Float(6)),
        ("O_dP_EE_d", Float(6)),
        ("O_ddP_O", Float(3)),
        ("elbow_c", Float(2)),
        ("delbow_c", Float(2)),
        ("ddelbow_c", Float(2)),
        ("O_T_EE_c", Float(16)),
        ("O_dP_EE_c", Float(6)),
        ("O_ddP_EE_c", Float(6)),
        ("theta", Float(7)),
        ("dtheta", Float(7)),
        ("accelerometer_top", Float10(18)),
        ("accelerometer_bottom", Float10(18)),
        ("motion_generator_mode", Bytes(1)),
        ("controller_mode", Bytes(1)),
        ("errors", Bytes(NUM_ERRORS)),
        ("reflex_reason", Bytes(NUM_ERRORS)),
        ("robot_mode", Bytes(1)),
        ("control_command_success_rate", Float(1)),
    ]
};

/// Each `RobotState` field of protocol `p` in wire order: (name, byte offset, size in bytes)
/// (documented in the README).
pub fn robot_state_layout(p: Protocol) -> Vec<(&'static str, usize, usize)> {
    let f = p.state_float_size();
    let mut off = 0;
    let mut out = Vec::with_capacity(STATE_FIELDS.len());
    for (name, kind) in STATE_FIELDS {
        let size = match kind {
            Kind::U64 => 8,
            Kind::Float(n) => n * f,
            Kind::Float10(n) if p == Protocol::V10 => n * f,
            Kind::Float10(_) => continue,
            Kind::Bytes(n) => n,
        };
        out.push((name, off, size));
        off += size;
    }
    out
}

impl RobotStateMsg {
    /// Encodes the memory image of protocol `p` (2373 bytes in v5, 1377 in v10, whose floats
    /// are `float`: each value rounded to the nearest f32).
    pub fn encode(&self, p: Protocol) -> Vec<u8> {
        let mut w = Writer {
            w: Vec::with_capacity(p.robot_state_size()),
            p,
        };
        w.w.extend_from_slice(&self.message_id.to_le_bytes());
        for a in [
            &self.O_T_EE,
            &self.O_T_EE_d,
            &self.F_T_EE,
            &self.EE_T_K,
            &self.F_T_NE,
            &self.NE_T_EE,
        ] {
            w.floats(a);
        }
        w.floats(&[self.m_ee]);
        w.floats(&self.I_ee);
        w.floats(&self.F_x_Cee);
        w.floats(&[self.m_load]);
        w.floats(&self.I_load);
        w.floats(&self.F_x_Cload);
        w.floats(&self.elbow);
        w.floats(&self.elbow_d);
        for a in [
            &self.tau_J,
            &self.tau_J_d,
            &self.dtau_J,
            &self.q,
            &self.q_d,
            &self.dq,
            &self.dq_d,
            &self.ddq_d,
            &self.joint_contact,
        ] {
            w.floats(a);
        }
        w.floats(&self.cartesian_contact);
        w.floats(&self.joint_collision);
        w.floats(&self.cartesian_collision);
        w.floats(&self.tau_ext_hat_filtered);
        w.floats(&self.O_F_ext_hat_K);
        w.floats(&self.K_F_ext_hat_K);
        w.floats(&self.O_dP_EE_d);
        w.floats(&self.O_ddP_O);
        w.floats(&self.elbow_c);
        w.floats(&self.delbow_c);
        w.floats(&self.ddelbow_c);
        w.floats(&self.O_T_EE_c);
        w.floats(&self.O_dP_EE_c);
        w.floats(&self.O_ddP_EE_c);
        w.floats(&self.theta);
        w.floats(&self.dtheta);
        if p == Protocol::V10 {
            w.floats(&self.accelerometer_top);
            w.floats(&self.accelerometer_bottom);
        }
        w.w.push(self.motion_generator_mode);
        w.w.push(self.controller_mode);
        w.w.extend(self.errors.iter().map(|&b| u8::from(b)));
        w.w.extend(self.reflex_reason.iter().map(|&b| u8::from(b)));
        w.w.push(self.robot_mode);
        w.floats(&[self.control_command_success_rate]);
        debug_assert_eq!(w.w.len(), p.robot_state_size());
        w.w
    }

    /// Decodes a memory image of protocol `p` (v10's floats widened to f64).
    pub fn decode(p: Protocol, b: &[u8]) -> Result<RobotStateMsg, WireError> {
        let mut r = Reader::new(b, "RobotState", p.robot_state_size(), p)?;
        Ok(RobotStateMsg {
            message_id: r.u64(),
            O_T_EE: r.floats(),
            O_T_EE_d: r.floats(),
            F_T_EE: r.floats(),
            EE_T_K: r.floats(),
            F_T_NE: r.floats(),
            NE_T_EE: r.floats(),
            m_ee: r.float(),
            I_ee: r.floats(),
            F_x_Cee: r.floats(),
            m_load: r.float(),
            I_load: r.floats(),
            F_x_Cload: r.floats(),
            elbow: r.floats(),
            elbow_d: r.floats(),
            tau_J: r.floats(),
            tau_J_d: r.floats(),
            dtau_J: r.floats(),
            q: r.floats(),
            q_d: r.floats(),
            dq: r.floats(),
            dq_d: r.floats(),
            ddq_d: r.floats(),
            joint_contact: r.floats(),
            cartesian_contact: r.floats(),
            joint_collision: r.floats(),
            cartesian_collision: r.floats(),
            tau_ext_hat_filtered: r.floats(),
            O_F_ext_hat_K: r.floats(),
            K_F_ext_hat_K: r.floats(),
            O_dP_EE_d: r.floats(),
            O_ddP_O: r.floats(),
            elbow_c: r.floats(),
            delbow_c: r.floats(),
            ddelbow_c: r.floats(),
            O_T_EE_c: r.floats(),
            O_dP_EE_c: r.floats(),
            O_ddP_EE_c: r.floats(),
            theta: r.floats(),
            dtheta: r.floats(),
            accelerometer_top: if p == Protocol::V10 {
                r.floats()
            } else {
                [0.0; 18]
            },
            accelerometer_bottom: if p == Protocol::V10 {
                r.floats()
            } else {
                [0.0; 18]
            },
            motion_generator_mode: r.u8(),
            controller_mode: r.u8(),
            errors: r.bools(),
            reflex_reason: r.bools(),
            robot_mode: r.u8(),
            control_command_success_rate: r.float(),
        })
    }

    /// Names of the flags set in `errors`.
    pub fn error_names(&self) -> Vec<&'static str> {
        flag_names(&self.errors)
    }

    /// Names of the flags set in `reflex_reason`.
    pub fn reflex_reason_names(&self) -> Vec<&'static str> {
        flag_names(&self.reflex_reason)
    }
}

fn flag_names(flags: &[bool; NUM_ERRORS]) -> Vec<&'static str> {
    flags
        .iter()
        .zip(ERROR_NAMES)
        .filter(|(b, _)| **b)
        .map(|(_, n)| n)
        .collect()
}

/// `rbk_types.h` `RobotCommand`: `message_id`, `MotionGeneratorCommand`, `ControllerCommand`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case, missing_docs)]
pub struct RobotCommandMsg {
    /// The message id of the state this command answers.
    pub message_id: u64,
    pub q_c: [f64; 7],
    pub dq_c: [f64; 7],
    pub O_T_EE_c: [f64; 16],
    pub O_dP_EE_c: [f64; 6],
    pub elbow_c: [f64; 2],
    pub valid_elbow: bool,
    pub motion_generation_finished: bool,
    /// `ControllerCommand::tau_J_d` (Nm, without gravity).
    pub tau_J_d: [f64; 7],
    /// `ControllerCommand::torque_command_finished` (version 10): ends a motion without a
    /// motion generator.
    pub torque_command_finished: bool,
}

impl Default for RobotCommandMsg {
    fn default() -> Self {
        RobotCommandMsg {
            message_id: 0,
            q_c: [0.0; 7],
            dq_c: [0.0; 7],
            O_T_EE_c: [0.0; 16],
            O_dP_EE_c: [0.0; 6],
            elbow_c: [0.0; 2],
            valid_elbow: false,
            motion_generation_finished: false,
            tau_J_d: [0.0; 7],
            torque_command_finished: false,
        }
    }
}

impl RobotCommandMsg {
    /// Encodes the memory image of protocol `p` (370 bytes in v5, 371 in v10).
    pub fn encode(&self, p: Protocol) -> Vec<u8> {
        let mut w = Vec::with_capacity(p.robot_command_size());
        w.extend_from_slice(&self.message_id.to_le_bytes());
        put_f64s(&mut w, &self.q_c);
        put_f64s(&mut w, &self.dq_c);
        put_f64s(&mut w, &self.O_T_EE_c);
        put_f64s(&mut w, &self.O_dP_EE_c);
        put_f64s(&mut w, &self.elbow_c);
        w.push(u8::from(self.valid_elbow));
        w.push(u8::from(self.motion_generation_finished));
        put_f64s(&mut w, &self.tau_J_d);
        if p == Protocol::V10 {
            w.push(u8::from(self.torque_command_finished));
        }
        debug_assert_eq!(w.len(), p.robot_command_size());
        w
    }

    /// Decodes a memory image of protocol `p`.
    pub fn decode(p: Protocol, b: &[u8]) -> Result<RobotCommandMsg, WireError> {
        let mut r = Reader::new(b, "RobotCommand", p.robot_command_size(), p)?;
        Ok(RobotCommandMsg {
            message_id: r.u64(),
            q_c: r.f64s(),
            dq_c: r.f64s(),
            O_T_EE_c: r.f64s(),
            O_dP_EE_c: r.f64s(),
            elbow_c: r.f64s(),
            valid_elbow: r.bool(),
            motion_generation_finished: r.bool(),
            tau_J_d: r.f64s(),
            torque_command_finished: p == Protocol::V10 && r.bool(),
        })
    }
}

fn put_f64s(w: &mut Vec<u8>, a: &[f64]) {
    for x in a {
        w.extend_from_slice(&x.to_le_bytes());
    }
}

/// Writes the robot state's floats at the width of its protocol.
struct Writer {
    w: Vec<u8>,
    p: Protocol,
}

impl Writer {
    fn floats(&mut self, a: &[f64]) {
        match self.p {
            Protocol::V5 => put_f64s(&mut self.w, a),
            Protocol::V10 => {
                for x in a {
                    self.w.extend_from_slice(&(*x as f32).to_le_bytes());
                }
            }
        }
    }
}

/// A reader over a slice whose length was checked once up front, so the getters cannot run
/// past its end. `float`/`floats` read the robot state's floats at its protocol's width; the
/// `f64` getters read `double`s (requests and commands).
struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
    p: Protocol,
}

impl<'a> Reader<'a> {
    fn new(
        b: &'a [u8],
        what: &'static str,
        expected: usize,
        p: Protocol,
    ) -> Result<Self, WireError> {
        if b.len() != expected {
            return Err(WireError::Size {
                what,
                got: b.len(),
                expected,
            });
        }
        Ok(Reader { b, pos: 0, p })
    }

    fn skip(&mut self, n: usize) {
        self.pos += n;
    }

    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        if let Some(s) = self.b.get(self.pos..self.pos + N) {
            out.copy_from_slice(s);
        }
        self.pos += N;
        out
    }

    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }

    fn bool(&mut self) -> bool {
        self.u8() != 0
    }

    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }

    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }

    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }

    fn f64s<const N: usize>(&mut self) -> [f64; N] {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64();
        }
        out
    }

    fn float(&mut self) -> f64 {
        match self.p {
            Protocol::V5 => self.f64(),
            Protocol::V10 => f64::from(f32::from_le_bytes(self.take())),
        }
    }

    fn floats<const N: usize>(&mut self) -> [f64; N] {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.float();
        }
        out
    }

    fn bools<const N: usize>(&mut self) -> [bool; N] {
        let mut out = [false; N];
        for x in &mut out {
            *x = self.bool();
        }
        out
    }

    fn deviation(&mut self) -> Deviation {
        Deviation {
            translation: self.f64(),
            rotation: self.f64(),
            elbow: self.f64(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_sum_to_the_state_sizes() {
        for (p, size, mode_at) in [(Protocol::V5, 2373, 2280), (Protocol::V10, 1377, 1288)] {
            let l = robot_state_layout(p);
            let (_, off, last) = l[l.len() - 1];
            assert_eq!(off + last, size, "{p}");
            assert_eq!(p.robot_state_size(), size);
            let mg = l.iter().find(|f| f.0 == "motion_generator_mode").unwrap();
            assert_eq!(mg.1, mode_at, "{p}");
        }
    }

    #[test]
    fn state_encoding_follows_the_layout() {
        let s = RobotStateMsg {
            message_id: 0x0102030405060708,
            robot_mode: RobotMode::Reflex as u8,
            control_command_success_rate: 0.5,
            q: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            accelerometer_bottom: [9.5; 18],
            ..RobotStateMsg::default()
        };
        for p in Protocol::ALL {
            let b = s.encode(p);
            let l = robot_state_layout(p);
            let at = |name: &str| l.iter().find(|f| f.0 == name).unwrap().1;
            assert_eq!(&b[0..8], &0x0102030405060708u64.to_le_bytes());
            assert_eq!(b[at("robot_mode")], 4);
            let (q, r) = (at("q"), at("control_command_success_rate"));
            match p {
                Protocol::V5 => {
                    assert_eq!(&b[q + 8..q + 16], &2.0f64.to_le_bytes());
                    assert_eq!(&b[r..r + 8], &0.5f64.to_le_bytes());
                }
                Protocol::V10 => {
                    assert_eq!(&b[q + 4..q + 8], &2.0f32.to_le_bytes());
                    assert_eq!(&b[r..r + 4], &0.5f32.to_le_bytes());
                    let a = at("accelerometer_bottom");
                    assert_eq!(&b[a + 68..a + 72], &9.5f32.to_le_bytes());
                }
            }
            // Version 5 has no accelerometers: they decode as zeros.
            let sent = match p {
                Protocol::V5 => RobotStateMsg {
                    accelerometer_bottom: [0.0; 18],
                    ..s
                },
                Protocol::V10 => s,
            };
            assert_eq!(RobotStateMsg::decode(p, &b).unwrap(), sent);
        }
    }

    #[test]
    fn status_tables_agree_with_the_v5_constants() {
        let v5 = Protocol::V5;
        // (status, command, protocol, its code there)
        let codes = [
            (
                Status::ReflexAborted,
                Command::Move,
                v5,
                move_status::REFLEX_ABORTED,
            ),
            (
                Status::Aborted,
                Command::StopMove,
                v5,
                stop_move_status::ABORTED,
            ),
            (
                Status::Aborted,
                Command::AutomaticErrorRecovery,
                v5,
                recovery_status::ABORTED,
            ),
            (
                Status::InvalidArgumentRejected,
                Command::SetLoad,
                v5,
                setter_status::INVALID_ARGUMENT_REJECTED,
            ),
            // Version 10 inserts the safety statuses: kReflexAborted moves from 6 to 8.
            (Status::ReflexAborted, Command::Move, Protocol::V10, 8),
            (
                Status::Aborted,
                Command::AutomaticErrorRecovery,
                Protocol::V10,
                6,
            ),
        ];
        for (status, command, p, code) in codes {
            assert_eq!(
                status.code(command, p),
                Some(code),
                "{status:?} {command:?} {p:?}"
            );
        }
        assert_eq!(Status::MotionStarted.code(Command::StopMove, v5), None);
    }
}
