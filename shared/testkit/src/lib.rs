#![doc = include_str!("../README.md")]

pub mod build;
pub mod fuzz;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use unstuck_model::{JointVec, Panda};
use unstuck_msgs::{RobotModeCode, StateMsg, NJ, PROTOCOL_VERSION};
use unstuck_sim::{RobotMode, RobotState};

/// Whole-test limit for anything that waits on a process.
pub const LIMIT: Duration = Duration::from_secs(60);

/// Starts `bin` with `args` (stdout discarded, `RUST_LOG=info`) and forwards its stderr lines
/// to the returned channel, which closes when the process exits.
pub fn start(bin: &str, args: &[&str]) -> (Child, mpsc::Receiver<String>) {
    let mut child = Command::new(bin)
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("start {bin}: {e}"));
    let err = child.stderr.take().expect("stderr");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

/// Waits for a line containing `needle` (or finds it among the lines already `seen`); every
/// line read is added to `seen`.
pub fn wait_for_line(rx: &mpsc::Receiver<String>, needle: &str, seen: &mut Vec<String>) -> String {
    if let Some(l) = seen.iter().find(|l| l.contains(needle)) {
        return l.clone();
    }
    let deadline = Instant::now() + LIMIT;
    while Instant::now() < deadline {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            let hit = l.contains(needle);
            seen.push(l.clone());
            if hit {
                return l;
            }
        }
    }
    panic!(
        "no line with {needle:?} within {LIMIT:?}; saw:\n{}",
        seen.join("\n")
    );
}

/// Collects the remaining lines until the channel closes (the process exited).
pub fn drain_lines(rx: &mpsc::Receiver<String>, seen: &mut Vec<String>) {
    let deadline = Instant::now() + LIMIT;
    while Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(l) => seen.push(l),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return,
        }
    }
}

/// Waits for the process to exit by itself (kills it and panics after [`LIMIT`]).
pub fn wait_exit(child: &mut Child) -> ExitStatus {
    let deadline = Instant::now() + LIMIT;
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("process {} did not exit within {LIMIT:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends SIGTERM and waits for the exit.
pub fn terminate(child: &mut Child) -> ExitStatus {
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success(), "kill -TERM {}", child.id());
    wait_exit(child)
}

/// The state message the bridge publishes for a simulator state (as `services/bridge` maps it:
/// `tau_d` = the simulator's `tau_j_d`, `gravity` = g(q) of the measured q).
pub fn state_msg(panda: &Panda, s: &RobotState) -> StateMsg {
    let a = |v: &JointVec| -> [f64; NJ] { (*v).into() };
    let mut m = StateMsg::zeroed(s.tick);
    m.protocol = PROTOCOL_VERSION;
    m.q = a(&s.q);
    m.dq = a(&s.dq);
    m.tau_j = a(&s.tau_j);
    m.tau_ext_hat = a(&s.tau_ext_hat);
    m.q_d = a(&s.q_d);
    m.dq_d = a(&s.dq_d);
    m.tau_d = a(&s.tau_j_d);
    m.gravity = a(&panda.gravity(&s.q));
    m.robot_mode = match s.mode {
        RobotMode::Idle => RobotModeCode::Idle,
        RobotMode::Move => RobotModeCode::Move,
        RobotMode::Reflex => RobotModeCode::Reflex,
    } as u32;
    m
}
