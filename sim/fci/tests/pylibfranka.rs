//! The FR3 emulator against an unmodified libfranka 0.21.3 (pylibfranka from PyPI, FCI
//! protocol version 10): `tests/pylibfranka_fr3.py` connects, reads states, sets, moves in joint
//! velocity, joint position and torque control, is refused a torque jump by the robot's reflex
//! and recovers. The interpreter is `$UNSTUCK_PYLIBFRANKA_PYTHON` or
//! `$HOME/venv-franka/bin/python`; without pylibfranka the test fails, naming the setup.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_unstuck-fci");
const SETUP: &str =
    "python3 -m venv ~/venv-franka && ~/venv-franka/bin/pip install pylibfranka==0.21.3";

/// The interpreter with pylibfranka 0.21.x, or a panic naming the setup command.
fn python() -> PathBuf {
    let python = std::env::var_os("UNSTUCK_PYLIBFRANKA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let home = std::env::var_os("HOME").unwrap_or_else(|| "/root".into());
            Path::new(&home).join("venv-franka/bin/python")
        });
    let probe = Command::new(&python)
        .args([
            "-c",
            "import importlib.metadata as m, pylibfranka; print(m.version('pylibfranka'))",
        ])
        .output();
    match probe {
        Ok(out) if out.status.success() => {
            let v = String::from_utf8_lossy(&out.stdout).trim().to_string();
            assert!(
                v.starts_with("0.21."),
                "{} has pylibfranka {v}; this test needs 0.21.x (FCI protocol version 10): {SETUP}",
                python.display()
            );
            python
        }
        Ok(out) => panic!(
            "pylibfranka is not importable with {} ({}); set it up with: {SETUP} \
             (or point UNSTUCK_PYLIBFRANKA_PYTHON at an interpreter that has it)",
            python.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(e) => panic!(
            "no Python at {} ({e}); set it up with: {SETUP} (or point \
             UNSTUCK_PYLIBFRANKA_PYTHON at an interpreter that has pylibfranka)",
            python.display()
        ),
    }
}

/// `unstuck-fci --arm fr3` on `address`, once it logged its ready line.
struct Emulator(Child);

impl Emulator {
    fn start(args: &[&str]) -> Emulator {
        let mut child = Command::new(BIN)
            .args(args)
            .env("RUST_LOG", "info")
            .stderr(Stdio::piped())
            .spawn()
            .expect("unstuck-fci starts");
        let mut lines = BufReader::new(child.stderr.take().expect("stderr")).lines();
        let t0 = Instant::now();
        let mut seen = Vec::new();
        loop {
            let Some(Ok(line)) = lines.next() else {
                panic!(
                    "unstuck-fci {args:?} ended before its ready line:\n{}",
                    seen.join("\n")
                );
            };
            seen.push(line.clone());
            if line.contains("unstuck-fci ready") {
                assert!(line.contains("FCI protocol version 10"), "{line}");
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "no ready line");
        }
        // Keep draining its log so that it never blocks on a full pipe.
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                if line.contains("WARN") || line.contains("ERROR") {
                    eprintln!("unstuck-fci: {line}");
                }
            }
        });
        Emulator(child)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pylibfranka_fr3.py")
}

fn run_client(address: &str, load: f64, stalls: u32) -> String {
    let q0 = "0,-0.79,0,-2.36,0,1.57,0";
    let out = Command::new(python())
        .arg(script())
        .args([address, q0, &load.to_string(), &stalls.to_string()])
        .output()
        .expect("the client runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the pylibfranka client failed:\n{stdout}\n{stderr}"
    );
    eprintln!("{stdout}");
    stdout
}

/// Lockstep: the robot waits for the client, so the whole script runs as written however
/// loaded the machine is.
#[test]
fn an_unmodified_libfranka_0_21_client_uses_the_fr3() {
    let address = "127.0.1.40";
    let _emulator = Emulator::start(&["--arm", "fr3", "--address", address, "--clock", "lockstep"]);
    // The client declares the load the simulator's arm carries beyond the model
    // (`fci.sim.model_load_error`, 0.2 kg at the flange by default): the robot's model then
    // has it, and a zero torque leaves the arm floating.
    let load = unstuck_sim::SimConfig::default().model_load_error;
    let out = run_client(address, load, 0);
    for step in [
        "ok connect",
        "ok setters",
        "ok joint velocity motion",
        "ok joint position motion",
        "ok zero torque",
        "ok torque pulse",
        "ok torque jump refused",
        "ok automatic_error_recovery",
        "ok a motion after the recovery",
    ] {
        assert!(out.contains(step), "{step} missing:\n{out}");
    }
}

/// Realtime, as the robot: a Python client on a loaded machine can miss 20 cycles in a row
/// (the robot answers communication_constraints_violation) or send a position command a cycle
/// late (a motion generator discontinuity); such stops are recovered and the motion run again
/// (at most 10 in the run). Every step must still complete.
#[test]
fn a_realtime_fr3_serves_the_same_client() {
    let address = "127.0.1.41";
    let _emulator = Emulator::start(&["--arm", "fr3", "--address", address]);
    let load = unstuck_sim::SimConfig::default().model_load_error;
    let out = run_client(address, load, 10);
    assert!(out.contains("ok a motion after the recovery"), "{out}");
}
