//! The binary: flags, config checks, the ready line, SIGTERM.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_unstuck-fci");

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn bad(args: &[&str], name: &str) {
    let (code, _, err) = run(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(err.contains(name), "{args:?} names {name}: {err}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    bad(&["--clock", "fast"], "--clock");
    bad(&["--q0", "0,0,0"], "--q0");
    bad(&["--q0=0,-0.79,0,0.5,0,1.57,0"], "joint 4");
    bad(&["--address", "10.1.2.3"], "--address");
    bad(&["--bogus"], "--bogus");
    bad(&["--arm", "ur5"], "--arm");
    // q6 = 0.3 is inside the Panda's range, below the FR3's 0.5445.
    bad(
        &["--arm", "fr3", "--q0", "0,-0.79,0,-2.36,0,0.3,0"],
        "joint 6",
    );
    let (code, out, _) = run(&["--q0", "0,-0.79,0,-2.36,0,0.3,0", "--check-config"]);
    assert_eq!((code, out.trim()), (0, "config ok"));
    let (code, out, _) = run(&["--arm", "fr3", "--check-config"]);
    assert_eq!((code, out.trim()), (0, "config ok"));
    let dir = std::env::temp_dir().join(format!("unstuck-fci-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[fci.sim]\nsubsteps = 0\n").unwrap();
    bad(&["--config", f.to_str().unwrap()], "fci.sim.substeps");
    std::fs::write(&f, "[fci]\nbogus = 1\n").unwrap();
    bad(&["--config", f.to_str().unwrap()], "bogus");
    // Flags override the file.
    std::fs::write(&f, "[fci]\nclock = \"lockstep\"\n[planner]\nanything = 1\n").unwrap();
    let (code, out, _) = run(&[
        "--config",
        f.to_str().unwrap(),
        "--clock",
        "realtime",
        "--check-config",
    ]);
    assert_eq!((code, out.trim()), (0, "config ok"));
}

#[test]
fn default_config_is_printed_and_accepted() {
    let (code, out, _) = run(&["--print-default-config"]);
    assert_eq!(code, 0);
    assert!(out.starts_with("[fci]"), "{out}");
    assert!(
        out.contains("clock = \"realtime\"") && out.contains("[fci.sim]"),
        "{out}"
    );
    let c = unstuck_fci::FciConfig::from_toml(&out, "printed").unwrap();
    assert_eq!(c, unstuck_fci::FciConfig::default());
}

#[test]
fn ready_line_serves_then_sigterm_exits_0_and_bind_failure_exits_1() {
    let mut child = Command::new(BIN)
        .args(["--address", "127.0.1.30", "--clock", "lockstep"])
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let t0 = Instant::now();
    loop {
        let line = lines.next().expect("a log line").unwrap();
        if line.contains("unstuck-fci ready") {
            assert!(
                line.contains("127.0.1.30") && line.contains("lockstep"),
                "{line}"
            );
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30));
    }
    // A second one on the same address cannot bind: exit 1, one line.
    let (code, _, err) = run(&["--address", "127.0.1.30"]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(
        err.lines().filter(|l| l.contains("unstuck-fci:")).count(),
        1,
        "{err}"
    );
    assert!(err.contains("127.0.1.30:1337"), "{err}");
    // It serves a client. (Not libfranka-rs here: other tests of this process spawn children,
    // and libfranka-rs panics when a signal interrupts its poll.)
    let mut c = common::RawClient::connect(30);
    let s = c.state();
    assert!((s.q[3] + 2.36).abs() < 1e-3);
    drop(c);
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let code = child.wait().unwrap().code();
    assert_eq!(code, Some(0));
    std::thread::spawn(move || for _ in lines {});
}

#[test]
fn q0_flag_sets_the_start() {
    let (code, out, _) = run(&["--q0", "0.1,-0.5,0,-2,0,1.5,0.3", "--check-config"]);
    assert_eq!((code, out.trim()), (0, "config ok"));
}
