//! The real `unstuck-bridge` binary over iceoryx2, driven by a tiny fake supervisor in the test.
//! Each test has its own namespace and a whole-test timeout; nothing asserts on run time.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, CommandMsg, RobotModeCode, RunReport, StateMsg, NJ,
};
use unstuck_runtime::Ipc;
use unstuck_testkit::namespace;

const WHOLE_TEST: Duration = Duration::from_secs(120);

fn write_config(ns: &str, body: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("unstuck-bridge-{ns}"));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("config.toml");
    std::fs::write(&path, format!("[stack]\nnamespace = \"{ns}\"\n{body}")).expect("write");
    path
}

fn spawn(config: &Path) -> Child {
    unstuck_testkit::spawn_with_config(Path::new(env!("CARGO_BIN_EXE_unstuck-bridge")), config)
}

fn velocity(tick: u64, values: [f64; NJ]) -> CommandMsg {
    CommandMsg::velocity(tick, values)
}

struct Run {
    states: Vec<StateMsg>,
    events: Vec<BridgeEvent>,
    report: Option<RunReport>,
    code: Option<i32>,
    stderr: String,
}

/// Starts the bridge and answers each state with `answer(state)` (None: no answer) until the
/// bridge exits.
fn drive(ns: &str, body: &str, mut answer: impl FnMut(&StateMsg) -> Option<CommandMsg>) -> Run {
    let ipc = Ipc::new("fake_supervisor", ns).expect("ipc");
    let states = ipc.subscriber::<StateMsg>().expect("sub");
    let events = ipc.subscriber::<BridgeEvent>().expect("sub");
    let reports = ipc.subscriber::<RunReport>().expect("sub");
    let commands = ipc.publisher::<CommandMsg>().expect("pub");
    let config = write_config(ns, body);
    let mut child = spawn(&config);
    let deadline = Instant::now() + WHOLE_TEST;
    let mut run = Run {
        states: Vec::new(),
        events: Vec::new(),
        report: None,
        code: None,
        stderr: String::new(),
    };
    let mut drain = |run: &mut Run| {
        while let Some(s) = states.receive().expect("receive") {
            if run.states.last().is_some_and(|l| l.tick >= s.tick) {
                continue;
            }
            if let Some(mut c) = answer(&s) {
                // A supervisor answers in the session of the state.
                c.session = s.session;
                commands.send(&c).expect("send");
            }
            run.states.push(s);
        }
        while let Some(e) = events.receive().expect("receive") {
            run.events.push(e);
        }
        while let Some(r) = reports.receive().expect("receive") {
            run.report = Some(r);
        }
    };
    loop {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the bridge did not finish within {WHOLE_TEST:?}");
        }
        states.wait(Duration::from_millis(20)).expect("wait");
        drain(&mut run);
        if let Some(status) = child.try_wait().expect("try_wait") {
            drain(&mut run);
            run.code = status.code();
            break;
        }
    }
    use std::io::Read;
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut run.stderr);
    }
    run
}

fn kinds(run: &Run) -> Vec<(BridgeEventKind, u64)> {
    run.events
        .iter()
        .map(|e| (e.event_kind().expect("kind"), e.tick))
        .collect()
}

/// A smooth velocity bump (zero velocity and acceleration at both ends).
fn bump(tick: u64) -> [f64; NJ] {
    let t = tick as f64 * 1e-3;
    let v = 0.1 * (1.0 - (2.0 * std::f64::consts::PI * t / 0.3).cos());
    [v, -v, v, v, -v, v, -v]
}

#[test]
fn lockstep_states_are_bit_identical_across_runs() {
    let body = "[bridge]\nmax_ticks = 300\n[bridge.sim]\nseed = 4\n";
    let a = drive(&namespace("lsa"), body, |s| {
        Some(velocity(s.tick, bump(s.tick)))
    });
    let b = drive(&namespace("lsb"), body, |s| {
        Some(velocity(s.tick, bump(s.tick)))
    });
    assert_eq!(a.code, Some(0), "{}", a.stderr);
    assert_eq!(b.code, Some(0), "{}", b.stderr);
    assert_eq!(
        a.states.len(),
        301,
        "every state 0..=300 reaches the supervisor"
    );
    // Identical but for the session, which every bridge draws anew (non-zero, one per run).
    let unsessioned = |run: &Run| -> Vec<StateMsg> {
        run.states
            .iter()
            .map(|s| StateMsg { session: 0, ..*s })
            .collect()
    };
    assert_eq!(unsessioned(&a), unsessioned(&b));
    assert_ne!(a.states[0].session, b.states[0].session);
    assert!(a
        .states
        .iter()
        .all(|s| s.session == a.states[0].session && s.session != 0));
    assert!(a.states.iter().all(|s| s.validate().is_ok()));
    assert!(a.states[1..]
        .iter()
        .all(|s| s.applied_command_tick == s.tick - 1));
    let ka = kinds(&a);
    assert_eq!(ka.first(), Some(&(BridgeEventKind::Started, 0)));
    assert_eq!(ka.last(), Some(&(BridgeEventKind::Finished, 300)));
    let r = a.report.expect("run report");
    assert_eq!((r.finished, r.ticks, r.velocity_ticks), (1, 300, 300));
    assert_eq!(r.final_q, a.states[300].q);
    assert_eq!(Some(r), b.report);
}

#[test]
fn lockstep_timeout_names_the_supervisor_and_exits_3() {
    let body = "lockstep_timeout = 0.3\n[bridge]\nmax_ticks = 1000\n";
    let run = drive(&namespace("lto"), body, |s| {
        (s.tick == 0).then(|| velocity(0, [0.0; NJ]))
    });
    assert_eq!(run.code, Some(3), "{}", run.stderr);
    let timeout = run
        .events
        .iter()
        .find(|e| e.event_kind() == Ok(BridgeEventKind::LockstepTimeout))
        .expect("a LockstepTimeout event");
    assert_eq!(timeout.tick, 1);
    assert!(
        timeout.detail.as_str().starts_with("supervisor (command)"),
        "{}",
        timeout.detail
    );
    assert_eq!(run.report.map(|r| r.finished), Some(1));
    assert!(run.stderr.contains("lockstep timeout"), "{}", run.stderr);
}

#[test]
fn realtime_safe_stop_and_resume() {
    // Answers for 200 ms (a gentle ramp to 0.2 rad/s, from the velocity the robot applied, as
    // the supervisor's gate does), is silent until tick 600, then answers again.
    let body = "clock = \"realtime\"\n[bridge]\nmax_ticks = 1000\n";
    let run = drive(&namespace("rt"), body, |s| {
        if (200..600).contains(&s.tick) {
            return None;
        }
        let target = if s.tick < 200 { 0.2 } else { -0.1 };
        let v = s.dq_d.map(|x| x + (target - x).clamp(-2e-3, 2e-3));
        Some(velocity(s.tick, v))
    });
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let k = kinds(&run);
    assert!(
        k.iter()
            .any(|&(e, t)| e == BridgeEventKind::SafeStop && (200..=221).contains(&t)),
        "{k:?}"
    );
    assert!(
        k.iter()
            .any(|&(e, t)| e == BridgeEventKind::Resumed && t >= 600),
        "{k:?}"
    );
    assert!(
        k.iter().all(|&(e, _)| e != BridgeEventKind::Reflex),
        "{k:?}"
    );
    // At rest before the commands come back.
    let s = run
        .states
        .iter()
        .rev()
        .find(|s| s.tick <= 590)
        .expect("states before 590");
    assert!(s.tick > 500, "{}", s.tick);
    assert_eq!(s.robot_mode, RobotModeCode::SafeStop as u32);
    assert_eq!(s.dq_d, [0.0; NJ]);
    assert!(s.dq.iter().all(|x| x.abs() < 0.01), "{:?}", s.dq);
    let r = run.report.expect("report");
    eprintln!(
        "latency state→command p50 {} µs, p99 {} µs, max {} µs; missed {}",
        r.latency_p50_us, r.latency_p99_us, r.latency_max_us, r.missed_commands
    );
    assert_eq!(r.finished, 1);
    assert!(r.safe_stops >= 1 && r.reflexes == 0);
    assert!(r.missed_commands >= 400);
    assert!(r.latency_p50_us > 0.0 && r.latency_max_us >= r.latency_p99_us);
}

#[test]
fn bad_config_exits_2_and_default_config_parses() {
    let ns = namespace("cfg");
    let config = write_config(&ns, "[bridge]\ncommand_margin_us = 5000\n");
    let out = Command::new(env!("CARGO_BIN_EXE_unstuck-bridge"))
        .arg("--config")
        .arg(&config)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("[bridge] command_margin_us = 5000"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");

    let out = Command::new(env!("CARGO_BIN_EXE_unstuck-bridge"))
        .arg("--print-default-config")
        .output()
        .expect("run");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let f = unstuck_runtime::ConfigFile::parse(&text, None).expect("the default parses");
    let c: unstuck_bridge::BridgeConfig = f.section("bridge").expect("bridge");
    assert_eq!(c, unstuck_bridge::BridgeConfig::default());
}
