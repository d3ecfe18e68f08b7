//! Helpers shared by the integration tests: an emulator on its own 127.0.1.x address.
#![allow(dead_code)]

use std::time::Duration;

use franka::robot::robot_state::RobotState;
use franka::{FrankaResult, JointVelocities, MotionFinished, Robot};
use unstuck_fci::{Clock, FciConfig, Server};

/// Starts an emulator on 127.0.1.`n` (each test its own `n` in 1..=99).
pub fn start(n: u8, clock: Clock) -> Server {
    start_with(n, clock, |_| {})
}

/// Same, with the config adjusted by `f`.
pub fn start_with(n: u8, clock: Clock, f: impl FnOnce(&mut FciConfig)) -> Server {
    assert!((1..=99).contains(&n));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_test_writer()
        .try_init();
    let mut c = FciConfig {
        address: format!("127.0.1.{n}"),
        clock,
        ..FciConfig::default()
    };
    f(&mut c);
    let s = Server::start(c).expect("emulator starts");
    std::thread::sleep(Duration::from_millis(5));
    s
}

pub fn address(n: u8) -> String {
    format!("127.0.1.{n}")
}

/// A smooth velocity bump on `joints`: ω(t) = a/2 (1 − cos 2πt/T), T = `duration` s.
pub fn bump(t: f64, duration: f64, a: f64) -> f64 {
    if t >= duration {
        0.0
    } else {
        a / 2.0 * (1.0 - (2.0 * std::f64::consts::PI * t / duration).cos())
    }
}

/// A joint-velocity motion through libfranka-rs: `f` gives each cycle's velocities from the
/// state and the time since the last cycle, and whether they end the motion.
pub fn joint_velocity_motion(
    robot: &mut Robot,
    mut f: impl FnMut(&RobotState, &Duration) -> ([f64; 7], bool),
) -> FrankaResult<()> {
    robot.control_joint_velocities(
        |state: &RobotState, dt: &Duration| {
            let (v, last) = f(state, dt);
            let out = JointVelocities::new(v);
            if last {
                out.motion_finished()
            } else {
                out
            }
        },
        None,
        None,
        None,
    )
}

/// The [`bump`] of height `a` over `duration` s, as the velocities `joints(ω)`; `record` sees
/// each state.
pub fn bump_motion(
    robot: &mut Robot,
    duration: f64,
    a: f64,
    joints: impl Fn(f64) -> [f64; 7],
    mut record: impl FnMut(&RobotState),
) -> FrankaResult<()> {
    let mut t = 0.0;
    joint_velocity_motion(robot, |state, dt| {
        t += dt.as_secs_f64();
        record(state);
        (joints(bump(t, duration, a)), t >= duration)
    })
}

use std::io::{Read, Write};
use std::net::{TcpStream, UdpSocket};

use unstuck_fci::wire::{Command, Protocol, Reply, Request, RobotCommandMsg, RobotStateMsg};

/// A client written from the headers alone: TCP requests, UDP states and commands.
pub struct RawClient {
    pub tcp: TcpStream,
    pub udp: UdpSocket,
    pub next_id: u32,
    pub last_state: Option<RobotStateMsg>,
    /// The version it speaks.
    pub p: Protocol,
}

impl RawClient {
    /// TCP connection without Connect.
    pub fn open(n: u8) -> RawClient {
        let tcp = TcpStream::connect((address(n).as_str(), 1337)).expect("tcp connect");
        tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        tcp.set_nodelay(true).unwrap();
        let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
        udp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        RawClient {
            tcp,
            udp,
            next_id: 1,
            last_state: None,
            p: Protocol::V5,
        }
    }

    /// Opened and connected (protocol version 5); waits for the first state.
    pub fn connect(n: u8) -> RawClient {
        RawClient::connect_as(n, Protocol::V5)
    }

    /// Opened and connected with protocol `p`; waits for the first state.
    pub fn connect_as(n: u8, p: Protocol) -> RawClient {
        let mut c = RawClient::open(n);
        c.p = p;
        let r = c.request(&Request::Connect {
            version: p.version(),
            udp_port: c.udp.local_addr().unwrap().port(),
        });
        assert_eq!(r.status_byte(), 0, "{r:?}");
        c.state();
        c
    }

    pub fn send(&mut self, req: &Request) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.tcp.write_all(&req.encode(self.p, id)).unwrap();
        id
    }

    /// Reads one reply (blocking, 5 s).
    pub fn reply(&mut self) -> Reply {
        let mut header = [0u8; 12];
        self.tcp.read_exact(&mut header).expect("reply header");
        let size = u32::from_le_bytes(header[8..12].try_into().unwrap()) as usize;
        let mut rest = vec![0u8; size - 12];
        self.tcp.read_exact(&mut rest).expect("reply payload");
        let mut all = header.to_vec();
        all.extend(rest);
        Reply::decode(self.p, &all).expect("a valid reply")
    }

    /// Sends a request and reads its reply, checking command and id.
    pub fn request(&mut self, req: &Request) -> Reply {
        let id = self.send(req);
        let r = self.reply();
        assert_eq!((r.command, r.command_id), (req.command(), id), "{r:?}");
        r
    }

    /// The newest state, as libfranka reads them: waits for one (5 s), then drains the socket
    /// and keeps the newest.
    pub fn state(&mut self) -> RobotStateMsg {
        let mut buf = [0u8; 4096];
        let (n, from) = self.udp.recv_from(&mut buf).expect("a state within 5 s");
        let mut newest = self.decode(&buf[..n]);
        self.udp.set_nonblocking(true).unwrap();
        while let Ok((n, _)) = self.udp.recv_from(&mut buf) {
            let s = self.decode(&buf[..n]);
            assert!(s.message_id > newest.message_id, "message ids increase");
            newest = s;
        }
        self.udp.set_nonblocking(false).unwrap();
        if let Some(prev) = &self.last_state {
            assert!(newest.message_id > prev.message_id, "message ids increase");
        }
        self.last_state = Some(newest);
        let _ = self.udp.connect(from);
        newest
    }

    fn decode(&self, b: &[u8]) -> RobotStateMsg {
        assert_eq!(b.len(), self.p.robot_state_size());
        RobotStateMsg::decode(self.p, b).unwrap()
    }

    /// States until `f` holds (at most 5000).
    pub fn state_until(&mut self, f: impl Fn(&RobotStateMsg) -> bool) -> RobotStateMsg {
        for _ in 0..5000 {
            let s = self.state();
            if f(&s) {
                return s;
            }
        }
        panic!("no state satisfied the condition");
    }

    /// Sends a command answering the last state.
    pub fn command(&mut self, mut c: RobotCommandMsg) {
        c.message_id = self.last_state.map(|s| s.message_id).unwrap_or(0);
        self.udp.send(&c.encode(self.p)).unwrap();
    }

    /// Sends a command the robot refuses: checks that the motion `id` ends in a reflex, and
    /// returns the first state in Reflex mode.
    pub fn command_refused(&mut self, id: u32, c: RobotCommandMsg) -> RobotStateMsg {
        self.command(c);
        let r = self.reply();
        assert_eq!(
            (r.command_id, r.status_in(self.p)),
            (id, Some(unstuck_fci::wire::Status::ReflexAborted))
        );
        self.state_until(|s| s.robot_mode == unstuck_fci::wire::RobotMode::Reflex as u8)
    }

    /// A Move: joint velocity with the joint impedance controller (or `controller`,
    /// `generator` raw values).
    pub fn move_request(controller: u32, generator: u32) -> Request {
        let d = unstuck_fci::wire::Deviation {
            translation: 10.0,
            rotation: 3.12,
            elbow: 2.0 * std::f64::consts::PI,
        };
        Request::Move(unstuck_fci::wire::MoveRequest::new(
            controller, generator, d,
        ))
    }

    /// Whether the server closed the connection (within 2 s).
    pub fn closed_by_server(&mut self) -> bool {
        self.tcp
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let mut b = [0u8; 64];
        match self.tcp.read(&mut b) {
            Ok(0) => true,
            Ok(_) => false,
            Err(e) => !matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ),
        }
    }
}

pub const MOVE: Command = Command::Move;
