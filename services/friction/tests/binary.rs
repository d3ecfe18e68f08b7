//! The real `unstuck-friction` binary: prints its default config, rejects a bad config with one
//! line, waits for state saying so, answers states with estimates, and publishes its final
//! statistics on SIGTERM.

use std::process::{Child, Command};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use unstuck_friction::validate_stats;
use unstuck_msgs::{FrictionMsg, FrictionStatsMsg, RobotModeCode, StateMsg};
use unstuck_runtime::Ipc;
use unstuck_testkit::{build, namespace, terminate, wait_for_line, LIMIT};

const BIN: &str = env!("CARGO_BIN_EXE_unstuck-friction");

/// Starts the binary in namespace `ns` and forwards its stderr lines to a channel.
fn start(ns: &str) -> (Child, mpsc::Receiver<String>) {
    unstuck_testkit::start(BIN, &["--namespace", ns])
}

#[test]
fn prints_its_default_config() {
    let out = Command::new(BIN)
        .arg("--print-default-config")
        .output()
        .expect("run");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).expect("utf-8");
    assert!(
        text.contains("[stack]") && text.contains("[friction]"),
        "{text}"
    );
    assert!(text.contains("window = 20"), "{text}");
    assert!(text.contains("torque_filter = \"savgol\""), "{text}");
    // What it prints is a valid config file.
    let dir = std::env::temp_dir().join(namespace("cfg"));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("default.toml");
    std::fs::write(&path, &text).expect("write");
    let (_, c) = unstuck_runtime::load_config::<unstuck_friction::FrictionConfig>(
        Some(&path),
        "friction",
        unstuck_friction::FrictionConfig::validate,
    )
    .expect("loads");
    assert_eq!(c, unstuck_friction::FrictionConfig::default());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rejects_a_bad_config_with_one_line() {
    let dir = std::env::temp_dir().join(namespace("bad"));
    std::fs::create_dir_all(&dir).expect("dir");
    for (name, text, expect) in [
        (
            "range.toml",
            "[friction]\nwindow = 0\n",
            "[friction] window = 0 ticks is outside [2, 50] ticks",
        ),
        (
            "unknown.toml",
            "[friction]\nwindoww = 3\n",
            "unknown field `windoww`",
        ),
        (
            "edges.toml",
            "[friction]\nbin_edges = [0.1, -0.1]\n",
            "bin_edges[1]",
        ),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write");
        let out = Command::new(BIN)
            .arg("--config")
            .arg(&path)
            .output()
            .expect("run");
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8(out.stderr).expect("utf-8");
        assert_eq!(err.lines().count(), 1, "{name}: {err}");
        assert!(err.starts_with("error: config "), "{name}: {err}");
        assert!(err.contains(expect), "{name}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn waits_for_state_then_estimates_and_stops_cleanly() {
    let ns = namespace("run");
    let (mut child, rx) = start(&ns);
    let mut seen = Vec::new();
    wait_for_line(&rx, "friction ready", &mut seen);
    wait_for_line(&rx, "waiting for state on unstuck/state", &mut seen);

    let ipc = Ipc::new("friction-test", &ns).expect("ipc");
    let states = ipc.publisher::<StateMsg>().expect("state publisher");
    let estimates = ipc.subscriber::<FrictionMsg>().expect("friction sub");
    let stats = ipc.subscriber::<FrictionStatsMsg>().expect("stats sub");
    // A robot at rest in Move, its gravity held by the motors: zero friction.
    let q = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
    let g = unstuck_model::ArmModel::panda()
        .expect("model")
        .gravity(&q.into());
    let state = |k: u64| {
        build::state(k)
            .q(q)
            .gravity(g.into())
            .mode(RobotModeCode::Move)
            .build()
    };
    // Connections form lazily: let the subscribers connect, then resend tick 0 until it
    // reached the process.
    for _ in 0..5 {
        assert!(estimates.receive().expect("receive").is_none());
        let _ = stats.receive().expect("receive");
        std::thread::sleep(Duration::from_millis(10));
    }
    let deadline = Instant::now() + LIMIT;
    while states.send(&state(0)).expect("send") == 0 {
        assert!(Instant::now() < deadline, "never connected");
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut bad = state(1);
    bad.q[0] = f64::NAN;
    states.send(&bad).expect("send");
    for k in 1..100u64 {
        states.send(&state(k)).expect("send");
        std::thread::sleep(Duration::from_millis(1));
    }
    let deadline = Instant::now() + LIMIT;
    let mut got = Vec::new();
    while got.len() < 60 && Instant::now() < deadline {
        estimates.wait(Duration::from_millis(100)).expect("wait");
        while let Some(e) = estimates.receive().expect("receive") {
            got.push(e);
        }
    }
    // Window 20: state k answers with the estimate for tick k − 20, from state 40 on (the
    // window is 41 ticks): 60 estimates, ticks 20..=79.
    wait_for_line(&rx, "publishing estimates", &mut seen);
    assert_eq!(got.len(), 60, "estimates; log:\n{}", seen.join("\n"));
    assert_eq!(got[0].tick, 20, "log:\n{}", seen.join("\n"));
    assert_eq!(got[59].tick, 79);
    for e in &got {
        for i in 0..7 {
            assert!(e.tau_fric[i].abs() < 1e-6, "{e:?}");
        }
    }
    wait_for_line(&rx, "state dropped", &mut seen);

    let status = terminate(&mut child);
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(status.success(), "exit {status:?}: {}", rest.join("\n"));
    let mut last = None;
    while let Some(m) = stats.receive().expect("receive") {
        last = Some(m);
    }
    let m = last.expect("final statistics");
    validate_stats(&m).expect("valid");
    assert_eq!(m.tick, 99);
    let total: u64 = m.count[0].iter().sum();
    assert_eq!(total, 60);
    assert!(
        rest.iter().any(|l| l.contains("friction stopped")),
        "{}",
        rest.join("\n")
    );
}
