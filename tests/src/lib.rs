//! Helpers for the end-to-end tests in `tests/tests/`: finding the workspace's real binaries.
//!
//! `cargo test --workspace` builds every binary of the workspace before it runs any test (each
//! binary crate has an integration test of its own, which makes cargo build the binary), and puts
//! them beside the test executables' `deps/` folder.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// Path of a workspace binary built in the same profile as this test.
pub fn bin_path(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is not built: run `cargo test --workspace` (or `cargo build --workspace` first)",
        path.display()
    );
    path
}

/// A command for a workspace binary.
pub fn bin(name: &str) -> Command {
    Command::new(bin_path(name))
}

/// A fresh directory and namespace for one run: `<prefix><pid><tag>`.
pub fn place(prefix: &str, tag: &str) -> (PathBuf, String) {
    let ns = format!("{prefix}{}{tag}", std::process::id());
    let dir = std::env::temp_dir().join(format!("unstuck-e2e-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("run dir");
    (dir, ns)
}

/// Runs `unstuck run ARGS` in its own namespace and directory (from [`place`]): its output, the
/// JSON summary (if written) and the directory.
pub fn run_unstuck(prefix: &str, tag: &str, args: &[&str]) -> (Output, Option<Value>, PathBuf) {
    let (dir, ns) = place(prefix, tag);
    let summary = dir.join("summary.json");
    let out = bin("unstuck")
        .arg("run")
        .args(args)
        .arg("--namespace")
        .arg(&ns)
        .arg("--out")
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .output()
        .expect("unstuck run starts");
    let json = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    (out, json, dir)
}

/// What went wrong with a run: its status, output and the last lines of the processes' logs.
pub fn explain(out: &Output, dir: &Path) -> String {
    let mut s = format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    for p in ["fci", "bridge", "planner", "shaper", "supervisor"] {
        let Ok(log) = std::fs::read_to_string(dir.join(format!("{p}.log"))) else {
            continue;
        };
        let tail: Vec<&str> = log.lines().rev().take(8).collect();
        s += &format!(
            "\n--- {p}.log (last lines, newest first)\n{}",
            tail.join("\n")
        );
    }
    s
}

/// A JSON array of numbers.
pub fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Asserts that two runs' summaries agree on every one of `fields` (two lockstep runs must).
pub fn assert_same_fields(a: &Value, b: &Value, fields: &[&str]) {
    for field in fields {
        assert_eq!(
            a[field], b[field],
            "{field} differs between two lockstep runs"
        );
    }
}

/// A child process that is killed when the test ends, whichever way it ends.
#[derive(Debug)]
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `unstuck-fci --address ADDRESS ARGS`, started and listening (30 s at the most); its log,
/// `fci-<address>.log`, in `dir`.
pub fn emulator(dir: &Path, address: &str, args: &[&str]) -> (Killed, PathBuf) {
    let log = dir.join(format!("fci-{address}.log"));
    let f = std::fs::File::create(&log).expect("log");
    let mut child = bin("unstuck-fci")
        .args(["--address", address])
        .args(args)
        .stdout(Stdio::null())
        .stderr(f)
        .spawn()
        .expect("start unstuck-fci");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.contains("unstuck-fci ready") {
            return (Killed(child), log);
        }
        if let Some(s) = child.try_wait().expect("try_wait") {
            panic!("unstuck-fci exited with {s}: {text}");
        }
        assert!(Instant::now() < deadline, "unstuck-fci not ready: {text}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls `unstuck status --json` in namespace `ns` every 100 ms, `tries` times at the most,
/// until the stack there has run 0.5 s; that status.
pub fn wait_for_state(ns: &str, tries: usize) -> Value {
    for _ in 0..tries {
        let out = bin("unstuck")
            .args(["status", "--json", "--namespace", ns])
            .output()
            .expect("status");
        if out.status.success() {
            let v: Value = serde_json::from_slice(&out.stdout).expect("status JSON");
            if v["state"]["time"].as_f64().unwrap_or(0.0) > 0.5 {
                return v;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("the stack in namespace {ns} never published state");
}
