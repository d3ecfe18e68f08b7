#![doc = include_str!("../README.md")]

pub mod build;
pub mod fuzz;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A namespace of this test process's own, `t<pid><tag>`: stacks of tests that run at the same
/// time, in this binary or another, share nothing.
pub fn namespace(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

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

/// Starts `bin --config CONFIG` with stdout discarded and stderr piped (read it once the
/// process ends).
pub fn spawn_with_config(bin: &Path, config: &Path) -> Child {
    Command::new(bin)
        .arg("--config")
        .arg(config)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("start {}: {e}", bin.display()))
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
