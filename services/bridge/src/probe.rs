//! Which arm a robot is, before anything is started: one FCI `Connect` handshake.
//!
//! The FCI's `Connect` (libfranka-common's `research_interface::robot::Connect`, packed,
//! little-endian) is a 12-byte header (`command` u32 = 0, `command_id` u32, `size` u32, the
//! header included) and a request of the client's protocol `version` (u16) and `udp_port`
//! (u16); the robot answers with the same header and `status` (u8: 0 `kSuccess`, 1
//! `kIncompatibleLibraryVersion`) and its own `version` (u16). The probe asks for version 10
//! (an FR3's): an FR3 accepts, a Panda answers "incompatible" with version 5. Either way the
//! probe then closes the connection, which ends the session on the robot's side: nothing
//! moves, and a bridge connecting afterwards finds the robot as it was.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use unstuck_model::Arm;

/// The FCI command port.
pub const FCI_PORT: u16 = 1337;
/// `Command::kConnect`.
const CONNECT: u32 = 0;
/// The header: command, command id, size (u32 each).
const HEADER: usize = 12;
/// The request: version and UDP port (u16 each).
const REQUEST: usize = 4;
/// The reply: status (u8) and version (u16).
const REPLY: usize = 3;
/// `Connect::Status::kSuccess`, `kIncompatibleLibraryVersion`.
const SUCCESS: u8 = 0;
const INCOMPATIBLE: u8 = 1;
/// The version asked for: the newest this bridge speaks (an FR3's).
const ASKED: u16 = 10;

/// Why a probe could not tell the arm.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProbeError {
    /// No connection: refused, unreachable, a name that does not resolve.
    #[error("robot at {at}: cannot connect ({why})")]
    Connect {
        /// `ip:1337`.
        at: String,
        /// The system's reason.
        why: String,
    },
    /// Connected, but no reply within the timeout.
    #[error("robot at {at} did not answer FCI Connect within {timeout_s} s")]
    NoAnswer {
        /// `ip:1337`.
        at: String,
        /// The timeout (s).
        timeout_s: f64,
    },
    /// The robot speaks a protocol version that is neither a Panda's nor an FR3's.
    #[error(
        "robot at {at} speaks FCI protocol version {version}: this bridge speaks 5 (Panda) and 10 (FR3)"
    )]
    Version {
        /// `ip:1337`.
        at: String,
        /// The robot's version.
        version: u16,
    },
    /// A reply that is not a `Connect` reply.
    #[error("robot at {at}: not an FCI Connect reply ({why})")]
    Protocol {
        /// `ip:1337`.
        at: String,
        /// What was wrong with it.
        why: String,
    },
}

/// Connects to the robot at `ip` (port 1337, or `ip:port`), sends FCI `Connect` with protocol
/// version 10 and tells the arm from the reply: version 10 accepted, an FR3; version 5 (refused
/// as incompatible, or accepted by a robot that answers with its own version), a Panda.
/// `timeout` bounds the whole exchange.
pub fn probe_arm(ip: &str, timeout: Duration) -> Result<Arm, ProbeError> {
    let at = address_text(ip);
    let deadline = Instant::now() + timeout;
    let addr = resolve(ip).map_err(|why| ProbeError::Connect {
        at: at.clone(),
        why,
    })?;
    let no_answer = || ProbeError::NoAnswer {
        at: at.clone(),
        timeout_s: timeout.as_secs_f64(),
    };
    let mut stream = TcpStream::connect_timeout(&addr, timeout).map_err(|e| match e.kind() {
        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => no_answer(),
        _ => ProbeError::Connect {
            at: at.clone(),
            why: e.to_string(),
        },
    })?;
    // The UDP port the request names: a socket of this process, so that an FR3 that accepts
    // sends its states (until the connection closes) to nobody else.
    let udp = UdpSocket::bind("0.0.0.0:0").map_err(|e| ProbeError::Connect {
        at: at.clone(),
        why: format!("no UDP port: {e}"),
    })?;
    let udp_port = udp.local_addr().map(|a| a.port()).unwrap_or(0);
    let mut request = [0u8; HEADER + REQUEST];
    request[0..4].copy_from_slice(&CONNECT.to_le_bytes());
    request[4..8].copy_from_slice(&0u32.to_le_bytes());
    request[8..12].copy_from_slice(&((HEADER + REQUEST) as u32).to_le_bytes());
    request[12..14].copy_from_slice(&ASKED.to_le_bytes());
    request[14..16].copy_from_slice(&udp_port.to_le_bytes());
    let io = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => no_answer(),
        _ => ProbeError::Connect {
            at: at.clone(),
            why: e.to_string(),
        },
    };
    stream.set_write_timeout(Some(timeout)).map_err(io)?;
    stream.write_all(&request).map_err(io)?;
    let mut reply = [0u8; HEADER + REPLY];
    let mut got = 0;
    while got < reply.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(no_answer());
        }
        stream.set_read_timeout(Some(left)).map_err(io)?;
        match stream.read(&mut reply[got..]) {
            Ok(0) => {
                return Err(ProbeError::Protocol {
                    at: at.clone(),
                    why: format!("the robot closed the connection after {got} bytes"),
                })
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io(e)),
        }
    }
    let _ = stream.shutdown(std::net::Shutdown::Both);
    decode_reply(&reply).map_err(|e| match e {
        Decoded::Version(version) => ProbeError::Version {
            at: at.clone(),
            version,
        },
        Decoded::Protocol(why) => ProbeError::Protocol { at, why },
    })
}

/// What a reply said that is not an arm.
#[derive(Debug, PartialEq, Eq)]
enum Decoded {
    Version(u16),
    Protocol(String),
}

/// The arm a `Connect` reply (header and body) names.
fn decode_reply(reply: &[u8; HEADER + REPLY]) -> Result<Arm, Decoded> {
    let u32_at =
        |i: usize| u32::from_le_bytes([reply[i], reply[i + 1], reply[i + 2], reply[i + 3]]);
    let (command, size) = (u32_at(0), u32_at(8));
    if command != CONNECT || size as usize != HEADER + REPLY {
        return Err(Decoded::Protocol(format!(
            "command {command}, size {size}; expected command 0 (Connect), size {}",
            HEADER + REPLY
        )));
    }
    let status = reply[12];
    let version = u16::from_le_bytes([reply[13], reply[14]]);
    match status {
        // A robot that accepted: its version is ours (10), or — a Panda that accepts any
        // client and answers with its own — 5.
        SUCCESS | INCOMPATIBLE => Arm::from_fci_version(version).ok_or(Decoded::Version(version)),
        other => Err(Decoded::Protocol(format!(
            "status {other}; expected 0 (success) or 1 (incompatible library version)"
        ))),
    }
}

/// `ip:1337`, or `ip` as given when it names its port.
fn address_text(ip: &str) -> String {
    if ip.parse::<SocketAddr>().is_ok() {
        ip.to_string()
    } else {
        format!("{ip}:{FCI_PORT}")
    }
}

fn resolve(ip: &str) -> Result<SocketAddr, String> {
    if let Ok(a) = ip.parse::<SocketAddr>() {
        return Ok(a);
    }
    (ip, FCI_PORT)
        .to_socket_addrs()
        .map_err(|e| e.to_string())?
        .next()
        .ok_or_else(|| format!("{ip} resolves to no address"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(command: u32, size: u32, status: u8, version: u16) -> [u8; HEADER + REPLY] {
        let mut r = [0u8; HEADER + REPLY];
        r[0..4].copy_from_slice(&command.to_le_bytes());
        r[4..8].copy_from_slice(&7u32.to_le_bytes());
        r[8..12].copy_from_slice(&size.to_le_bytes());
        r[12] = status;
        r[13..15].copy_from_slice(&version.to_le_bytes());
        r
    }

    #[test]
    fn a_reply_names_the_arm_by_its_version() {
        assert_eq!(decode_reply(&reply(0, 15, 0, 10)), Ok(Arm::Fr3));
        assert_eq!(decode_reply(&reply(0, 15, 1, 5)), Ok(Arm::Panda));
        assert_eq!(decode_reply(&reply(0, 15, 0, 5)), Ok(Arm::Panda));
        assert_eq!(decode_reply(&reply(0, 15, 1, 4)), Err(Decoded::Version(4)));
        assert!(matches!(
            decode_reply(&reply(1, 15, 0, 10)),
            Err(Decoded::Protocol(_))
        ));
        assert!(matches!(
            decode_reply(&reply(0, 16, 0, 10)),
            Err(Decoded::Protocol(_))
        ));
        assert!(matches!(
            decode_reply(&reply(0, 15, 2, 10)),
            Err(Decoded::Protocol(_))
        ));
    }

    /// A robot on `127.0.6.x` that reads the request and answers `answer` (None: nothing).
    fn fake(ip: &str, answer: Option<[u8; HEADER + REPLY]>) -> std::thread::JoinHandle<Vec<u8>> {
        let l = std::net::TcpListener::bind((ip, FCI_PORT)).expect("bind");
        std::thread::spawn(move || {
            let (mut s, _) = l.accept().expect("accept");
            let mut req = vec![0u8; HEADER + REQUEST];
            s.read_exact(&mut req).expect("request");
            if let Some(a) = answer {
                s.write_all(&a).expect("reply");
            }
            let mut rest = vec![];
            let _ = s.read_to_end(&mut rest);
            req
        })
    }

    #[test]
    fn the_probe_sends_connect_for_version_10_and_reads_the_answer() {
        let t = Duration::from_secs(2);
        let h = fake("127.0.6.1", Some(reply(0, 15, 1, 5)));
        assert_eq!(probe_arm("127.0.6.1", t), Ok(Arm::Panda));
        let req = h.join().expect("fake");
        assert_eq!(&req[0..4], &0u32.to_le_bytes(), "Connect");
        assert_eq!(&req[8..12], &16u32.to_le_bytes(), "size, header included");
        assert_eq!(&req[12..14], &10u16.to_le_bytes(), "version 10 asked for");
        let h = fake("127.0.6.2", Some(reply(0, 15, 0, 10)));
        assert_eq!(probe_arm("127.0.6.2", t), Ok(Arm::Fr3));
        h.join().expect("fake");
        let h = fake("127.0.6.3", Some(reply(0, 15, 1, 4)));
        let e = probe_arm("127.0.6.3", t).unwrap_err();
        assert_eq!(
            e.to_string(),
            "robot at 127.0.6.3:1337 speaks FCI protocol version 4: this bridge speaks 5 (Panda) and 10 (FR3)"
        );
        h.join().expect("fake");
        let _silent = fake("127.0.6.4", None);
        let e = probe_arm("127.0.6.4", Duration::from_millis(300)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "robot at 127.0.6.4:1337 did not answer FCI Connect within 0.3 s"
        );
        // Nobody listens there.
        let e = probe_arm("127.0.6.5", t).unwrap_err();
        assert!(
            matches!(&e, ProbeError::Connect { at, .. } if at == "127.0.6.5:1337"),
            "{e}"
        );
    }
}
