//! The sockets and the clock around [`Robot`]: TCP 1337 for the commands, UDP for states and
//! robot commands, one thread.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::config::{Clock, FciConfig, InputError};
use crate::robot::{Robot, Stats};
use crate::wire::{
    connect_status, Command, CommandHeader, Protocol, Reply, ReplyBody, Request, RobotCommandMsg,
    COMMAND_PORT, HEADER_SIZE,
};

/// The robot's cycle.
pub const CYCLE: Duration = Duration::from_millis(1);
/// Largest request (SetCollisionBehavior); a client buffering more than this unparsed is
/// broken.
const MAX_PENDING: usize = 4096;

/// Why the server did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A bad config value (exit status 2).
    #[error(transparent)]
    Input(#[from] InputError),
    /// A socket could not be bound (exit status 1).
    #[error("cannot listen on {address}: {source}")]
    Bind {
        /// What was being bound.
        address: String,
        /// Why.
        source: std::io::Error,
    },
    /// The server thread could not be started.
    #[error("cannot start the robot thread: {0}")]
    Thread(std::io::Error),
}

/// A running emulator: a thread serving one address. Stop it with [`Server::stop`] (dropping it
/// stops it too).
#[derive(Debug)]
pub struct Server {
    ip: Ipv4Addr,
    clock: Clock,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<Stats>>,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    /// Checks the config, binds TCP `address:1337` and a UDP socket on `address`, builds the
    /// simulator and starts the robot thread. Returns once it listens (then it logs
    /// `unstuck-fci ready`).
    pub fn start(config: FciConfig) -> Result<Server, StartError> {
        config.validate()?;
        let ip = config.ip()?;
        let robot = Robot::new(
            config.arm,
            config.sim.clone(),
            config.clock == Clock::Lockstep,
            config.lockstep_timeout,
        )
        .map_err(|e| InputError::new("fci.sim", e.to_string()))?;
        let tcp_addr = SocketAddr::new(IpAddr::V4(ip), COMMAND_PORT);
        let listener = TcpListener::bind(tcp_addr).map_err(|source| StartError::Bind {
            address: format!("{tcp_addr} (TCP)"),
            source,
        })?;
        listener
            .set_nonblocking(true)
            .map_err(|source| StartError::Bind {
                address: format!("{tcp_addr} (TCP)"),
                source,
            })?;
        let udp = UdpSocket::bind(SocketAddr::new(IpAddr::V4(ip), 0)).map_err(|source| {
            StartError::Bind {
                address: format!("{ip}:0 (UDP)"),
                source,
            }
        })?;
        udp.set_nonblocking(true)
            .map_err(|source| StartError::Bind {
                address: format!("{ip}:0 (UDP)"),
                source,
            })?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(Stats::default()));
        let protocol = robot.protocol();
        let mut looper = Loop {
            protocol,
            clock: config.clock,
            robot,
            listener,
            udp,
            conn: None,
            stop: stop.clone(),
            stats: stats.clone(),
            last_reply: None,
        };
        let thread = std::thread::Builder::new()
            .name(format!("unstuck-fci {ip}"))
            .spawn(move || looper.run())
            .map_err(StartError::Thread)?;
        tracing::info!(
            "unstuck-fci ready: {} ({protocol}) on {ip}:{COMMAND_PORT}, clock {}",
            arm_article(config.arm),
            config.clock.name()
        );
        Ok(Server {
            ip,
            clock: config.clock,
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// The address it serves (TCP port 1337).
    pub fn ip(&self) -> Ipv4Addr {
        self.ip
    }

    /// Its clock.
    pub fn clock(&self) -> Clock {
        self.clock
    }

    /// Counters (physics steps, states, misses …), updated every cycle.
    pub fn stats(&self) -> Stats {
        self.stats.lock().map(|s| *s).unwrap_or_default()
    }

    /// Whether the robot thread ended (it only ends when stopped, or on a panic).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Stops the arm (a running motion is aborted, the arm brought to rest) and the thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!("the robot thread panicked");
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[derive(Debug)]
struct Connection {
    stream: TcpStream,
    peer: SocketAddr,
    rx: Vec<u8>,
    tx: Vec<u8>,
    /// Where states go (set by Connect).
    udp_target: Option<SocketAddr>,
}

struct Loop {
    protocol: Protocol,
    clock: Clock,
    robot: Robot,
    listener: TcpListener,
    udp: UdpSocket,
    conn: Option<Connection>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<Stats>>,
    last_reply: Option<Instant>,
}

impl Loop {
    fn run(&mut self) {
        let mut next = Instant::now();
        let mut buf = [0u8; 2048];
        while !self.stop.load(Ordering::SeqCst) {
            // Until the cycle's deadline: take robot commands as they come.
            loop {
                let now = Instant::now();
                if now >= next {
                    // Commands that came while this loop did not run (a loaded machine
                    // descheduled it past the deadline) are taken before the cycle, as a
                    // robot's network takes them: the emulator's own lateness is not the
                    // client's missed command (it made a starved emulator stop itself on 20
                    // "missed" commands that were waiting in its socket).
                    // (Realtime only: in lockstep the commands pace the robot, nothing is late.)
                    while self.clock == Clock::Realtime {
                        let Ok((n, from)) = self.udp.recv_from(&mut buf) else {
                            break;
                        };
                        self.datagram(&buf[..n], from);
                    }
                    break;
                }
                // ppoll with a nanosecond timeout: a socket timeout (SO_RCVTIMEO) is rounded
                // up to whole scheduler ticks (8 ms measured here), which made the cycles
                // come in bursts.
                let wait = next - now;
                let ts = rustix::event::Timespec {
                    tv_sec: 0,
                    tv_nsec: wait.subsec_nanos().into(),
                };
                let mut fds = [rustix::event::PollFd::new(
                    &self.udp,
                    rustix::event::PollFlags::IN,
                )];
                match rustix::event::poll(&mut fds, Some(&ts)) {
                    Ok(0) => continue,
                    Ok(_) => {}
                    Err(_) => {
                        std::thread::sleep(wait);
                        break;
                    }
                }
                match self.udp.recv_from(&mut buf) {
                    Ok((n, from)) => self.datagram(&buf[..n], from),
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                    Err(e) => {
                        tracing::debug!("UDP receive: {e}");
                    }
                }
            }
            next += CYCLE;
            let now = Instant::now();
            if now > next {
                // Late by more than a cycle (a loaded machine): no burst of catch-up cycles
                // (a client cannot answer those); the next cycle is a full period away.
                tracing::debug!("cycle {} µs late", (now - next).as_micros());
                next = now + CYCLE;
            }
            self.cycle();
        }
        self.robot.shutdown();
        self.write_all_replies();
        tracing::info!("unstuck-fci stopped (the arm is at rest)");
    }

    /// One timer cycle: TCP, then the robot's tick and its state.
    fn cycle(&mut self) {
        self.serve_tcp();
        let due = match self.clock {
            Clock::Realtime => {
                self.robot.realtime_tick();
                true
            }
            Clock::Lockstep => self.robot.lockstep_tick(),
        };
        self.write_reply();
        if due {
            self.send_state();
        }
        if let Ok(mut s) = self.stats.lock() {
            *s = self.robot.stats();
        }
    }

    fn datagram(&mut self, bytes: &[u8], from: SocketAddr) {
        let Some(conn) = &self.conn else {
            return;
        };
        if conn.udp_target.is_none() || from.ip() != conn.peer.ip() {
            tracing::debug!("UDP datagram from {from} ignored (not the connected client)");
            return;
        }
        let size = self.protocol.robot_command_size();
        if bytes.len() != size {
            tracing::warn!(
                "UDP datagram of {} bytes ignored (a RobotCommand has {size})",
                bytes.len()
            );
            return;
        }
        let Ok(cmd) = RobotCommandMsg::decode(self.protocol, bytes) else {
            return;
        };
        match self.clock {
            Clock::Realtime => self.robot.receive_command(cmd),
            Clock::Lockstep => {
                if self.robot.lockstep_command(cmd) {
                    self.write_reply();
                    self.send_state();
                }
            }
        }
    }

    fn send_state(&mut self) {
        let Some(target) = self.conn.as_ref().and_then(|c| c.udp_target) else {
            return;
        };
        let msg = self.robot.state_msg().encode(self.protocol);
        if let Err(e) = self.udp.send_to(&msg, target) {
            tracing::debug!("UDP send to {target}: {e}");
        }
    }

    /// Writes at most one queued reply, at least one cycle after the previous one (libfranka-rs
    /// reads one TCP message per wake-up: two replies back to back would strand the second).
    fn write_reply(&mut self) {
        self.flush();
        let Some(conn) = &mut self.conn else {
            return;
        };
        if !conn.tx.is_empty() || !self.robot.has_reply() {
            return;
        }
        if self.last_reply.is_some_and(|t| t.elapsed() < CYCLE) {
            return;
        }
        if let Some(r) = self.robot.pop_reply() {
            tracing::debug!(
                "reply {} #{}: status {}",
                r.command.name(),
                r.command_id,
                r.status_byte()
            );
            conn.tx.extend_from_slice(&r.encode(self.protocol));
            self.last_reply = Some(Instant::now());
            self.flush();
        }
    }

    fn write_all_replies(&mut self) {
        while self.robot.has_reply() && self.conn.is_some() {
            self.last_reply = None;
            self.write_reply();
            std::thread::sleep(CYCLE);
        }
    }

    fn flush(&mut self) {
        let Some(conn) = &mut self.conn else {
            return;
        };
        while !conn.tx.is_empty() {
            match conn.stream.write(&conn.tx) {
                Ok(0) => break,
                Ok(n) => {
                    conn.tx.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => {
                    tracing::warn!("client {}: write failed: {e}; closing", conn.peer);
                    self.drop_connection();
                    return;
                }
            }
        }
    }

    fn drop_connection(&mut self) {
        if let Some(c) = self.conn.take() {
            tracing::info!("client {} disconnected", c.peer);
        }
        self.robot.client_lost();
    }

    fn serve_tcp(&mut self) {
        self.read_connection();
        loop {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    if self.conn.is_some() {
                        tracing::warn!("connection from {peer} refused: a client is connected");
                        drop(stream);
                        continue;
                    }
                    if stream.set_nonblocking(true).is_err() {
                        continue;
                    }
                    let _ = stream.set_nodelay(true);
                    tracing::info!("client {peer} connected");
                    self.conn = Some(Connection {
                        stream,
                        peer,
                        rx: Vec::new(),
                        tx: Vec::new(),
                        udp_target: None,
                    });
                    self.read_connection();
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => {
                    tracing::debug!("accept: {e}");
                    break;
                }
            }
        }
    }

    fn read_connection(&mut self) {
        let Some(conn) = &mut self.conn else {
            return;
        };
        let mut buf = [0u8; 4096];
        let mut closed = false;
        loop {
            match conn.stream.read(&mut buf) {
                Ok(0) => {
                    closed = true;
                    break;
                }
                Ok(n) => {
                    conn.rx.extend_from_slice(&buf[..n]);
                    if conn.rx.len() > MAX_PENDING {
                        break;
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => {
                    tracing::info!("client {}: {e}", conn.peer);
                    closed = true;
                    break;
                }
            }
        }
        // Every complete request.
        loop {
            let Some(conn) = &mut self.conn else {
                return;
            };
            match next_request(self.protocol, &conn.rx) {
                Ok(None) => break,
                Ok(Some((len, header, request))) => {
                    conn.rx.drain(..len);
                    self.request(header, request);
                }
                Err(why) => {
                    tracing::warn!("client {}: {why}; closing the connection", conn.peer);
                    self.drop_connection();
                    return;
                }
            }
        }
        if closed {
            if let Some(conn) = &self.conn {
                if !conn.rx.is_empty() {
                    tracing::warn!(
                        "client {}: connection closed inside a message ({} bytes of it)",
                        conn.peer,
                        conn.rx.len()
                    );
                }
            }
            self.drop_connection();
        }
    }

    fn request(&mut self, header: CommandHeader, request: Request) {
        let Some(conn) = &mut self.conn else {
            return;
        };
        tracing::debug!(
            "request {} #{}",
            request.command().name(),
            header.command_id
        );
        let ours = self.protocol.version();
        if let Request::Connect { version, udp_port } = request {
            let status = if version == ours {
                conn.udp_target = Some(SocketAddr::new(conn.peer.ip(), udp_port));
                tracing::info!(
                    "client {} connected (library version {version}, UDP port {udp_port})",
                    conn.peer
                );
                connect_status::SUCCESS
            } else {
                tracing::warn!(
                    "client {}: library protocol version {version}, this robot speaks {ours}",
                    conn.peer
                );
                connect_status::INCOMPATIBLE_LIBRARY_VERSION
            };
            // Through the robot's queue, so that replies stay spaced and ordered.
            let reply = Reply {
                command: Command::Connect,
                command_id: header.command_id,
                body: ReplyBody::Connect {
                    status,
                    version: ours,
                },
            };
            self.robot_reply(reply);
            return;
        }
        if conn.udp_target.is_none() {
            tracing::warn!(
                "client {}: {} before a successful Connect; closing the connection",
                conn.peer,
                request.command().name()
            );
            self.drop_connection();
            return;
        }
        self.robot.handle(header.command_id, &request);
    }

    fn robot_reply(&mut self, reply: Reply) {
        self.robot.push_reply(reply);
    }
}

/// "a Panda", "an FR3": the ready line's words for `arm`.
fn arm_article(arm: unstuck_model::Arm) -> &'static str {
    match arm {
        unstuck_model::Arm::Panda => "a Panda",
        unstuck_model::Arm::Fr3 => "an FR3",
    }
}

/// The first complete request of protocol `p` in `rx`: its length, header and decoded request;
/// `Ok(None)` if incomplete; `Err` for bytes that cannot be a request (unknown command, wrong
/// size). A Connect is read whatever the version: its layout is the same in every version, so
/// that a client of another version gets its kIncompatibleLibraryVersion.
fn next_request(p: Protocol, rx: &[u8]) -> Result<Option<(usize, CommandHeader, Request)>, String> {
    if rx.len() < HEADER_SIZE {
        return Ok(None);
    }
    let header = CommandHeader::decode(&rx[..HEADER_SIZE]).map_err(|e| e.to_string())?;
    let command = Command::from_wire(p, header.command).map_err(|e| e.to_string())?;
    let size = command.request_size(p);
    if header.size as usize != size {
        return Err(format!(
            "{} request with size {} (it has {size} bytes)",
            command.name(),
            header.size
        ));
    }
    if rx.len() < size {
        return Ok(None);
    }
    let (h, r) = Request::decode(p, &rx[..size]).map_err(|e| e.to_string())?;
    Ok(Some((size, h, r)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_and_bad_requests() {
        for p in Protocol::ALL {
            let bytes = Request::StopMove.encode(p, 7);
            assert!(next_request(p, &bytes[..5]).unwrap().is_none());
            let (n, h, r) = next_request(p, &bytes).unwrap().unwrap();
            assert_eq!((n, h.command_id, r), (12, 7, Request::StopMove));
            let mut bad = bytes.clone();
            bad[0] = 99;
            assert!(next_request(p, &bad).is_err());
            let mut bad = bytes;
            bad[8] = 13;
            assert!(next_request(p, &bad).is_err());
        }
        // Version 10 has no SetFilters (11 is GetRobotModel there).
        let filters = Request::SetFilters {
            frequencies: [100.0; 5],
        };
        assert!(next_request(Protocol::V10, &filters.encode(Protocol::V10, 1)).is_err());
        let model = Request::GetRobotModel.encode(Protocol::V10, 2);
        assert_eq!(
            next_request(Protocol::V10, &model).unwrap().unwrap().2,
            Request::GetRobotModel
        );
    }
}
