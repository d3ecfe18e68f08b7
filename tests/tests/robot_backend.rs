//! The robot backend end to end: the real `unstuck-bridge` (backend `robot`, franka-rs 0.4)
//! against the real `unstuck-fci` (a Franka arm on loopback moving the simulator) over the FCI
//! protocol, driven by a small fake supervisor in the test over iceoryx2, and the whole stack
//! through `unstuck run --backend emulator`.
//!
//! The FCI command port is fixed (1337): each test binds its own 127.0.3.x address.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Output};
use std::time::{Duration, Instant};

use serde_json::Value;
use unstuck_e2e::{explain, f64s, Killed};
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, CommandMsg, RobotModeCode, RunReport, StateMsg, NJ,
};
use unstuck_runtime::Ipc;

const WHOLE_TEST: Duration = Duration::from_secs(180);

/// Tests that start a stack or an emulator run one at a time (two cores).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn place(tag: &str) -> (PathBuf, String) {
    unstuck_e2e::place("p", tag)
}

/// Starts `unstuck-fci` (a Panda) on `address` and waits until it listens.
fn emulator(dir: &Path, address: &str, clock: &str) -> Killed {
    emulator_of(dir, address, clock, "panda")
}

/// Starts `unstuck-fci --arm arm` on `address` and waits until it listens.
fn emulator_of(dir: &Path, address: &str, clock: &str, arm: &str) -> Killed {
    unstuck_e2e::emulator(dir, address, &["--clock", clock, "--arm", arm]).0
}

fn stop(child: &mut Killed) {
    let status = unstuck_testkit::terminate(&mut child.0);
    assert!(status.success(), "unstuck-fci ended with {status}");
}

fn velocity(tick: u64, values: [f64; NJ]) -> CommandMsg {
    CommandMsg::velocity(tick, values)
}

/// The config body of a robot-backend bridge on `address` (without realtime priority):
/// `bridge` and `robot` are extra lines of `[bridge]` and `[bridge.robot]`.
fn robot_body(clock: &str, address: &str, bridge: &str, robot: &str) -> String {
    format!(
        "clock = \"{clock}\"\n[bridge]\nbackend = \"robot\"\n{bridge}\
         [bridge.robot]\nrobot_ip = \"{address}\"\nrealtime_config = \"ignore\"\n{robot}"
    )
}

fn bridge_config(dir: &Path, ns: &str, name: &str, body: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("[stack]\nnamespace = \"{ns}\"\n{body}")).expect("write");
    path
}

/// Runs `unstuck-bridge` with a config of `body` to its end: exit code and stderr.
fn bridge_once(dir: &Path, ns: &str, name: &str, body: &str) -> (Option<i32>, String) {
    let config = bridge_config(dir, ns, name, body);
    let out = unstuck_e2e::bin("unstuck-bridge")
        .arg("--config")
        .arg(&config)
        .output()
        .expect("runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn spawn_bridge(config: &Path) -> Child {
    unstuck_testkit::spawn_with_config(&unstuck_e2e::bin_path("unstuck-bridge"), config)
}

/// One test's emulator and bridge, set up in this order: the test's turn, its directory and
/// namespace (`tag`), `unstuck-fci` on `address` with `clock`, the bridge's config (`clock`, and
/// `bridge` and `robot` as in [`robot_body`]), the fake supervisor, the bridge started.
struct Stack {
    dir: PathBuf,
    ns: String,
    fci: Killed,
    fake: Fake,
    bridge: Child,
    /// Last: dropped after the emulator is killed.
    turn: std::sync::MutexGuard<'static, ()>,
}

fn emulator_and_bridge(tag: &str, address: &str, clock: &str, bridge: &str, robot: &str) -> Stack {
    let turn = turn();
    let (dir, ns) = place(tag);
    let fci = emulator(&dir, address, clock);
    let config = bridge_config(
        &dir,
        &ns,
        "bridge",
        &robot_body(clock, address, bridge, robot),
    );
    let fake = Fake::new(&ns);
    let bridge = spawn_bridge(&config);
    Stack {
        dir,
        ns,
        fci,
        fake,
        bridge,
        turn,
    }
}

#[derive(Default)]
struct Seen {
    /// Every state received, as (session, tick), before duplicates are dropped.
    raw: Vec<(u64, u64)>,
    states: Vec<StateMsg>,
    events: Vec<BridgeEvent>,
    report: Option<RunReport>,
}

struct Fake {
    _ipc: Ipc,
    states: unstuck_runtime::Subscriber<StateMsg>,
    events: unstuck_runtime::Subscriber<BridgeEvent>,
    reports: unstuck_runtime::Subscriber<RunReport>,
    commands: unstuck_runtime::Publisher<CommandMsg>,
}

impl Fake {
    fn new(ns: &str) -> Fake {
        let ipc = Ipc::new("fake_supervisor", ns).expect("ipc");
        Fake {
            states: ipc.subscriber().expect("sub"),
            events: ipc.subscriber().expect("sub"),
            reports: ipc.subscriber().expect("sub"),
            commands: ipc.publisher().expect("pub"),
            _ipc: ipc,
        }
    }

    /// Answers states with `answer` until `until(seen)` or the bridge exits; returns the
    /// bridge's exit code (None: still running).
    fn drive(
        &self,
        bridge: &mut Child,
        seen: &mut Seen,
        mut answer: impl FnMut(&StateMsg) -> Option<CommandMsg>,
        mut until: impl FnMut(&Seen) -> bool,
    ) -> Option<i32> {
        let deadline = Instant::now() + WHOLE_TEST;
        loop {
            assert!(Instant::now() < deadline, "the bridge did not finish");
            self.states.wait(Duration::from_millis(20)).expect("wait");
            while let Some(s) = self.states.receive().expect("receive") {
                seen.raw.push((s.session, s.tick));
                if seen.states.last().is_some_and(|l| l.tick >= s.tick) {
                    continue;
                }
                if let Some(mut c) = answer(&s) {
                    // A supervisor answers in the session of the state.
                    c.session = s.session;
                    self.commands.send(&c).expect("send");
                }
                seen.states.push(s);
            }
            while let Some(e) = self.events.receive().expect("receive") {
                seen.events.push(e);
            }
            while let Some(r) = self.reports.receive().expect("receive") {
                seen.report = Some(r);
            }
            if until(seen) {
                return None;
            }
            if let Some(status) = bridge.try_wait().expect("try_wait") {
                return status.code();
            }
        }
    }
}

fn stderr(child: &mut Child) -> String {
    let mut s = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut s);
    }
    s
}

#[test]
fn a_killed_bridge_leaves_the_robot_stopped_and_a_restarted_one_finishes_the_motion() {
    let address = "127.0.3.1";
    let bridge_lines = |max_ticks: u64| {
        format!("max_ticks = {max_ticks}\nauto_recover = true\nrecover_delay = 0.1\n")
    };
    // First bridge: max_ticks 0, until killed.
    let Stack {
        turn: _turn,
        dir,
        ns,
        mut fci,
        fake,
        bridge: mut first,
    } = emulator_and_bridge("kill", address, "realtime", &bridge_lines(0), "");

    // One motion of joint 1, 0.3 rad from where it starts, by the same law in both bridges:
    // a P controller with a velocity cap and an acceleration limit (the bridge's rate
    // limiter keeps the jerk).
    let goal = std::cell::Cell::new(None::<f64>);
    let law = move |s: &StateMsg, goal: f64| {
        let v = (3.0 * (goal - s.q[0])).clamp(-0.3, 0.3);
        let v = s.dq_d[0] + (v - s.dq_d[0]).clamp(-0.002, 0.002);
        velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    };
    // First bridge: killed in the middle of the motion, at speed.
    let mut seen = Seen::default();
    let code = fake.drive(
        &mut first,
        &mut seen,
        |s| {
            let g = goal.get().unwrap_or(s.q[0] + 0.3);
            goal.set(Some(g));
            Some(law(s, g))
        },
        |seen| {
            seen.states
                .last()
                .is_some_and(|s| goal.get().is_some_and(|g| s.q[0] > g - 0.2) && s.dq[0] > 0.2)
        },
    );
    assert_eq!(
        code,
        None,
        "the first bridge ended early: {}",
        stderr(&mut first)
    );
    let goal = goal.get().expect("goal");
    first.kill().expect("kill");
    let _ = first.wait();
    // Restarted a moment later (as `[[faults]] restart_after` would).
    std::thread::sleep(Duration::from_millis(500));

    // The robot outlives the bridge: a second bridge connects, finds it stopped in a reflex
    // (the commands stopped), recovers and finishes the motion.
    let config2 = bridge_config(
        &dir,
        &ns,
        "bridge2",
        &robot_body("realtime", address, &bridge_lines(4000), ""),
    );
    let mut second = spawn_bridge(&config2);
    let mut seen2 = Seen::default();
    let code = fake.drive(&mut second, &mut seen2, |s| Some(law(s, goal)), |_| false);
    let err = stderr(&mut second);
    assert_eq!(code, Some(0), "{err}");
    let first_state = seen2.states.first().expect("states of the second bridge");
    assert_eq!(
        first_state.robot_mode,
        RobotModeCode::Reflex as u32,
        "the emulator stopped the arm in a reflex when the commands stopped"
    );
    assert!(
        first_state.dq[0].abs() < 0.02,
        "the arm is at rest when the second bridge connects: dq1 = {}",
        first_state.dq[0]
    );
    let kinds: Vec<_> = seen2
        .events
        .iter()
        .map(|e| e.event_kind().expect("kind"))
        .collect();
    assert!(
        kinds.contains(&BridgeEventKind::Resumed),
        "{kinds:?}\n{err}"
    );
    assert_eq!(kinds.last(), Some(&BridgeEventKind::Finished), "{kinds:?}");
    let last = seen2.states.last().expect("last state");
    assert_eq!(last.robot_mode, RobotModeCode::Move as u32);
    assert!(
        (last.q[0] - goal).abs() < 0.002 && last.dq[0].abs() < 0.02,
        "joint 1 at its goal {goal}: q1 = {}, dq1 = {}",
        last.q[0],
        last.dq[0]
    );
    let r = seen2.report.expect("report");
    assert_eq!(r.limit_violations, 0);
    stop(&mut fci);
}

/// Sends `signal` (`STOP`, `CONT`) to process `pid`.
fn signal(pid: u32, signal: &str) {
    let ok = std::process::Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .expect("kill")
        .success();
    assert!(ok, "kill -{signal} {pid}");
}

/// The bridge stopped (SIGSTOP) and continued (SIGCONT) four times in the middle of a motion,
/// for 50 ms each, the robot's own clock going on: every stall leaves the robot in its
/// communication reflex; the bridge goes on by itself every time, in a new session, wherever the
/// stop caught it (in franka-rs's wait for a state, which retries the interrupted call, or in
/// its own cycle), recovers the reflex and finishes the motion. The stack's clock never goes back
/// across sessions, and the run report covers the whole run, every session's reflex in it.
#[test]
fn a_bridge_stopped_and_continued_goes_on_by_itself_every_time_and_finishes_the_motion() {
    let address = "127.0.3.11";
    let mut stack = emulator_and_bridge(
        "stall",
        address,
        "realtime",
        "max_ticks = 8000\nauto_recover = true\nrecover_delay = 0.1\n",
        "",
    );
    let pid = stack.bridge.id();
    let goal = std::cell::Cell::new(None::<f64>);
    let stalls = std::cell::Cell::new(0u32);
    let mut seen = Seen::default();
    // Joint 1 to 0.6 rad from its start at up to 0.2 rad/s (3 s without the stalls, 8 s in
    // all: each stall, its recovery and the robot's time count); a stall
    // whenever it moves faster than 0.1 rad/s, at least 300 ticks after the last one.
    let mut last_stall = 0u64;
    let code = stack.fake.drive(
        &mut stack.bridge,
        &mut seen,
        |s| {
            let g: f64 = goal.get().unwrap_or(s.q[0] + 0.6);
            goal.set(Some(g));
            let v = (3.0 * (g - s.q[0])).clamp(-0.2, 0.2);
            let v = s.dq_d[0] + (v - s.dq_d[0]).clamp(-0.002, 0.002);
            Some(velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        },
        |seen| {
            let s = seen.states.last();
            if stalls.get() < 4
                && s.is_some_and(|s| {
                    s.robot_mode == RobotModeCode::Move as u32
                        && s.dq[0] > 0.1
                        && s.tick >= last_stall + 300
                })
            {
                signal(pid, "STOP");
                std::thread::sleep(Duration::from_millis(50));
                signal(pid, "CONT");
                stalls.set(stalls.get() + 1);
                last_stall = s.map_or(0, |s| s.tick);
            }
            false
        },
    );
    let err = stderr(&mut stack.bridge);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(stalls.get(), 4, "the motion never got fast enough: {err}");
    assert!(!err.contains("panicked at"), "{err}");
    let events: Vec<_> = seen
        .events
        .iter()
        .map(|e| (e.event_kind().expect("kind"), e.tick, e.detail.to_string()))
        .collect();
    let fci_log =
        std::fs::read_to_string(stack.dir.join(format!("fci-{address}.log"))).expect("log");
    let robot_reflexes = fci_log.matches("motion aborted by reflex").count();
    assert_eq!(
        fci_log
            .matches("motion aborted by reflex: communication_constraints_violation")
            .count(),
        robot_reflexes,
        "only the robot's communication reflex: {fci_log}"
    );
    // Every stall: the robot's reflex, one Reflex event, recovered. (A machine busy enough can
    // add a communication reflex of its own, late commands without a stall: recovered too,
    // with `auto_recover`, and counted the same.)
    let count = |k: BridgeEventKind| events.iter().filter(|e| e.0 == k).count();
    assert!(robot_reflexes >= 4, "{fci_log}");
    assert_eq!(
        count(BridgeEventKind::Reflex),
        robot_reflexes,
        "{events:#?}"
    );
    let recovered = events
        .iter()
        .filter(|e| e.2.contains("automatic error recovery after the reflex"))
        .count();
    assert_eq!(recovered, robot_reflexes, "{events:#?}");
    // Each stall: a new session (the robot stopped itself while the bridge was away), or the
    // robot's reflex refusing the next command in the same session.
    let interrupted = events
        .iter()
        .filter(|e| e.2.contains("link to the robot was interrupted"))
        .count();
    let away = events.iter().filter(|e| e.2.contains("was away")).count();
    let in_session = events
        .iter()
        .filter(|e| e.0 == BridgeEventKind::Reflex && e.2.contains("the robot refused a command"))
        .count();
    eprintln!(
        "4 stalls: {away} new sessions, {in_session} in the session; {robot_reflexes} reflexes"
    );
    assert_eq!(away, interrupted, "{events:#?}");
    assert!(interrupted + in_session >= 4, "{events:#?}");
    let mut sessions: Vec<u64> = seen.raw.iter().map(|r| r.0).collect();
    sessions.dedup();
    assert_eq!(sessions.len(), 1 + interrupted, "{events:#?}");
    // The clock never goes back, not across sessions either.
    for w in seen.raw.windows(2) {
        assert!(w[1].1 >= w[0].1, "tick {} after {}", w[1].1, w[0].1);
    }
    let r = seen.report.expect("report");
    assert_eq!(r.finished, 1);
    assert_eq!(r.limit_violations, 0);
    assert_eq!(
        r.reflexes as usize, robot_reflexes,
        "the report covers every session"
    );
    assert!(
        r.ticks as usize + 10 >= seen.states.len(),
        "the report covers every session: {} steps, {} states",
        r.ticks,
        seen.states.len()
    );
    let last = seen.states.last().expect("states");
    let goal = goal.get().expect("goal");
    assert!(
        (last.q[0] - goal).abs() < 0.002 && last.dq[0].abs() < 0.02,
        "joint 1 at its goal {goal}: q1 = {}, dq1 = {}",
        last.q[0],
        last.dq[0]
    );
    stop(&mut stack.fci);
}

#[test]
fn a_robot_that_is_not_there_and_a_lockstep_config_get_one_clear_line() {
    let _turn = turn();
    let (dir, ns) = place("bad");
    // Nobody listens on 127.0.3.2:1337: a refused connection.
    let (code, err) = bridge_once(
        &dir,
        &ns,
        "refused",
        &robot_body("realtime", "127.0.3.2", "", ""),
    );
    assert_eq!(code, Some(1), "{err}");
    let line = err.lines().last().unwrap_or_default();
    assert!(
        line.starts_with("error: cannot connect to the robot: ") && line.contains("127.0.3.2:1337"),
        "{err}"
    );
    // A real Panda does not wait: lockstep is refused unless the robot does.
    let (code, err) = bridge_once(
        &dir,
        &ns,
        "lockstep",
        "clock = \"lockstep\"\n[bridge]\nbackend = \"robot\"\n[bridge.robot]\nrobot_ip = \"127.0.3.2\"\n",
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("the robot backend is realtime only"), "{err}");
    // A malformed section (by its old name, `[bridge.panda]`): exit 2, the field named.
    let (code, err) = bridge_once(
        &dir,
        &ns,
        "malformed",
        "[bridge]\nbackend = \"panda\"\n[bridge.panda]\nrobot_ip = \"127.0.3.2\"\ncutoff_frequency = -3.0\n",
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("robot.cutoff_frequency = -3 Hz is outside (0, 1000] Hz"),
        "{err}"
    );
    let (code, err) = bridge_once(&dir, &ns, "unknown", "[bridge]\nbackend = \"kuka\"\n");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("unknown variant `kuka`"), "{err}");
}

#[test]
fn sigterm_stops_the_arm_and_ends_the_motion_cleanly() {
    let address = "127.0.3.8";
    let mut stack = emulator_and_bridge("term", address, "realtime", "", "");
    let mut seen = Seen::default();
    // Joint 1 up to 0.2 rad/s at 2 rad/s²; SIGTERM while it moves.
    let code = stack.fake.drive(
        &mut stack.bridge,
        &mut seen,
        |s| {
            let v = (s.dq_d[0] + 0.002).min(0.2);
            Some(velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        },
        |seen| seen.states.last().is_some_and(|s| s.dq[0] > 0.15),
    );
    assert_eq!(code, None, "{}", stderr(&mut stack.bridge));
    let status = unstuck_testkit::terminate(&mut stack.bridge);
    let err = stderr(&mut stack.bridge);
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("shutdown requested"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    stop(&mut stack.fci);
    // The robot saw the motion end on a stop to rest, not on missing commands.
    let log = std::fs::read_to_string(stack.dir.join(format!("fci-{address}.log"))).expect("log");
    assert!(log.contains("motion finished"), "{log}");
    assert!(
        !log.contains("communication_constraints_violation"),
        "{log}"
    );
    assert!(!log.contains("motion finished while moving"), "{log}");
}

/// A robot at `address` that accepts the connection and, to `Connect`, answers `reply` (None:
/// never answers); serves one client.
fn fake_robot(address: &str, reply: Option<(u8, u16)>) -> std::thread::JoinHandle<()> {
    use std::io::Write;
    let listener = std::net::TcpListener::bind((address, unstuck_fci::wire::COMMAND_PORT))
        .expect("bind the fake robot");
    std::thread::spawn(move || {
        let Ok((mut stream, _)) = listener.accept() else {
            return;
        };
        let mut request = [0u8; 16];
        if stream.read_exact(&mut request).is_err() {
            return;
        }
        let header =
            unstuck_fci::wire::CommandHeader::decode(&request[..unstuck_fci::wire::HEADER_SIZE])
                .expect("a header");
        match reply {
            Some((status, version)) => {
                let r = unstuck_fci::wire::Reply {
                    command: unstuck_fci::wire::Command::Connect,
                    command_id: header.command_id,
                    body: unstuck_fci::wire::ReplyBody::Connect { status, version },
                };
                let _ = stream.write_all(&r.encode(unstuck_fci::wire::Protocol::V5));
                std::thread::sleep(Duration::from_secs(2));
            }
            // Holds the connection without a word until the client goes.
            None => {
                let mut rest = Vec::new();
                let _ = stream.read_to_end(&mut rest);
            }
        }
    })
}

#[test]
fn a_robot_that_does_not_answer_or_speaks_another_version_is_one_clear_line() {
    let _turn = turn();
    let (dir, ns) = place("old");
    let run_bridge = |name: &str, address: &str| {
        let body = robot_body("realtime", address, "", "connect_timeout = 1.0\n");
        bridge_once(&dir, &ns, name, &body)
    };
    let old = fake_robot(
        "127.0.3.5",
        Some((
            unstuck_fci::wire::connect_status::INCOMPATIBLE_LIBRARY_VERSION,
            4,
        )),
    );
    let (code, err) = run_bridge("old", "127.0.3.5");
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("the robot speaks FCI protocol version 4; this bridge (franka-rs 0.4) speaks 5 (Panda) and 10 (FR3)"),
        "{err}"
    );
    // One error line; the log's INFO lines (e.g. the realtime priority granted) aside.
    let errors = err.trim().lines().filter(|l| !l.contains("INFO")).count();
    assert_eq!(errors, 1, "one line: {err}");
    let _ = old.join();
    let _silent = fake_robot("127.0.3.6", None);
    let (code, err) = run_bridge("silent", "127.0.3.6");
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("robot at 127.0.3.6:1337 did not answer within 1 s (robot.connect_timeout)"),
        "{err}"
    );
}

#[test]
fn a_velocity_jump_is_the_robots_reflex_and_the_bridge_recovers_and_moves_on() {
    let address = "127.0.3.7";
    // Lockstep on both sides: deterministic; the bridge's limiter off, so the jump reaches the
    // robot's velocity interface (the torque interface's law would track it within the torque
    // rate instead).
    let mut stack = emulator_and_bridge(
        "jump",
        address,
        "lockstep",
        "max_ticks = 600\nlimit_rate = false\nauto_recover = true\nrecover_delay = 0.05\n",
        "lockstep_robot = true\ninterface = \"velocity\"\n",
    );
    let mut seen = Seen::default();
    let code = stack.fake.drive(
        &mut stack.bridge,
        &mut seen,
        |s| {
            // Gentle until tick 100, then a jump of 0.5 rad/s in one tick (q̈ = 500 rad/s²),
            // then, after the recovery, gentle again from rest.
            let v = if s.tick == 100 {
                0.5
            } else if s.robot_mode == RobotModeCode::Move as u32 || s.tick < 100 {
                (s.dq_d[0] + 0.001).min(0.1)
            } else {
                0.0
            };
            Some(velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        },
        |_| false,
    );
    let err = stderr(&mut stack.bridge);
    assert_eq!(code, Some(0), "{err}");
    let events: Vec<_> = seen
        .events
        .iter()
        .map(|e| (e.event_kind().expect("kind"), e.tick, e.detail.to_string()))
        .collect();
    let reflex = events
        .iter()
        .find(|e| e.0 == BridgeEventKind::Reflex)
        .unwrap_or_else(|| panic!("no reflex: {events:?}"));
    assert!(reflex.1 > 100 && reflex.1 < 110, "{events:?}");
    assert!(
        reflex.2.contains("VelocityDiscontinuity") || reflex.2.contains("velocity"),
        "the robot's error flag named: {}",
        reflex.2
    );
    assert!(
        events
            .iter()
            .any(|e| e.0 == BridgeEventKind::Resumed && e.1 > reflex.1),
        "{events:?}"
    );
    let last = seen.states.last().expect("states");
    assert_eq!(last.tick, 600);
    assert_eq!(last.robot_mode, RobotModeCode::Move as u32, "{events:?}");
    assert!(
        last.dq[0] > 0.05,
        "moving again after the recovery: {}",
        last.dq[0]
    );
    assert_eq!(seen.report.expect("report").reflexes, 1);
    stop(&mut stack.fci);
}

/// `unstuck run --backend emulator --robot-ip ADDRESS --no-record ARGS`.
fn run(tag: &str, address: &str, args: &[&str]) -> (Output, Option<Value>, PathBuf) {
    let mut all = vec![
        "--backend",
        "emulator",
        "--robot-ip",
        address,
        "--no-record",
    ];
    all.extend_from_slice(args);
    unstuck_e2e::run_unstuck("p", tag, &all)
}

#[test]
fn the_default_scenario_through_the_emulator_completes_with_the_simulators_states() {
    let _turn = turn();
    let (out, json, dir) = run("emu1", "127.0.3.3", &["--clock", "lockstep"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary");
    assert_eq!(s["status"], "completed");
    assert_eq!(s["backend"], "emulator");
    assert_eq!(s["robot_ip"], "127.0.3.3");
    let err = s["final_position_error_mm"].as_f64().expect("error");
    assert!(err < 1.0, "final end-effector error {err} mm");
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(s["reflexes"], 0);
    let still = f64s(&s["stiction_exposure"]);
    assert!(still[2] < 0.05, "joint 3 still {:.1} %", still[2] * 100.0);

    // Lockstep end to end (bridge and emulator): the same run through the simulator backend
    // gives the same states, bit for bit (the same simulator, commanded through the FCI). The
    // friction estimator's statistics are not compared: it is an observer the lockstep clock
    // does not wait for, so on a loaded machine it may skip states (it failed 2 of 4 runs at
    // load 5-11).
    let (out2, json2, dir2) =
        unstuck_e2e::run_unstuck("p", "sim1", &["--no-record", "--clock", "lockstep"]);
    assert!(out2.status.success(), "{}", explain(&out2, &dir2));
    let s2 = json2.expect("summary");
    assert_eq!(s2["backend"], "sim");
    for field in [
        "final_q",
        "max_abs_dq",
        "stiction_exposure",
        "ticks",
        "final_position_error_mm",
    ] {
        assert_eq!(
            s[field], s2[field],
            "{field}: emulator and simulator backends differ"
        );
    }
}

#[test]
fn unstuck_run_with_a_panda_nobody_runs_says_so_in_one_line() {
    let _turn = turn();
    let (out, json, dir) = unstuck_e2e::run_unstuck(
        "p",
        "none",
        &[
            "--backend",
            "panda",
            "--robot-ip",
            "127.0.3.10",
            "--realtime-config",
            "ignore",
            "--no-record",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}", explain(&out, &dir));
    assert!(json.is_none(), "no summary of a run that never started");
    // One line, naming the address: from the launcher's probe of the arm, before any process
    // starts.
    let lines: Vec<_> = err.trim().lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("error: ")
            && lines[0].contains("cannot connect")
            && lines[0].contains("127.0.3.10:1337"),
        "{err}"
    );
}

/// `probe_arm` (one FCI Connect for version 10) against the real emulator: a Panda answers
/// "incompatible, version 5"; the probe leaves it as it was (a second probe, then a bridge's own
/// connection, find it the same); `unstuck-bridge --probe-arm` prints the arm.
#[test]
fn the_probe_tells_the_emulators_arm_and_leaves_it_as_it_was() {
    let _turn = turn();
    let (dir, _ns) = place("probe");
    let address = "127.0.3.12";
    let mut fci = emulator(&dir, address, "realtime");
    let t = Duration::from_secs(5);
    assert_eq!(
        unstuck_bridge::probe_arm(address, t),
        Ok(unstuck_model::Arm::Panda)
    );
    assert_eq!(
        unstuck_bridge::probe_arm(address, t),
        Ok(unstuck_model::Arm::Panda)
    );
    let out = unstuck_e2e::bin("unstuck-bridge")
        .args(["--probe-arm", "--robot-ip", address])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{out:?}");
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "panda");
    let log = std::fs::read_to_string(dir.join(format!("fci-{address}.log"))).expect("log");
    assert!(
        log.contains("library protocol version 10, this robot speaks 5"),
        "{log}"
    );
    // Nobody at another address: one line, exit 1.
    let out = unstuck_e2e::bin("unstuck-bridge")
        .args(["--probe-arm", "--robot-ip", "127.0.3.13"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.trim()
            .starts_with("error: robot at 127.0.3.13:1337: cannot connect"),
        "{err}"
    );
    stop(&mut fci);
}

/// An FR3 (`unstuck-fci --arm fr3`, FCI version 10): the probe says so; a bridge for a Panda
/// stack refuses it in one line (exit 1, nothing moved); a bridge for an FR3 stack connects at
/// version 10, moves joint 1 and, on SIGTERM, stops the arm to rest and ends the motion.
#[test]
fn an_fr3_is_told_refused_by_a_panda_stack_and_driven_by_an_fr3_one() {
    let _turn = turn();
    let (dir, ns) = place("fr3");
    let address = "127.0.3.14";
    let mut fci = emulator_of(&dir, address, "realtime", "fr3");
    assert_eq!(
        unstuck_bridge::probe_arm(address, Duration::from_secs(5)),
        Ok(unstuck_model::Arm::Fr3)
    );
    let (code, err) = bridge_once(
        &dir,
        &ns,
        "panda-stack",
        &robot_body("realtime", address, "", ""),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.trim().lines().last().unwrap_or_default().contains(
            "the robot at 127.0.3.14 is an FR3 (FCI protocol 10), but [stack] arm = \"panda\": set [stack] arm = \"fr3\""
        ),
        "{err}"
    );
    let config = bridge_config(
        &dir,
        &ns,
        "fr3-stack",
        &format!("arm = \"fr3\"\n{}", robot_body("realtime", address, "", "")),
    );
    let fake = Fake::new(&ns);
    let mut bridge = spawn_bridge(&config);
    let mut seen = Seen::default();
    let code = fake.drive(
        &mut bridge,
        &mut seen,
        |s| {
            let v = (s.dq_d[0] + 0.002).min(0.2);
            Some(velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        },
        |seen| seen.states.last().is_some_and(|s| s.dq[0] > 0.15),
    );
    assert_eq!(code, None, "{}", stderr(&mut bridge));
    let status = unstuck_testkit::terminate(&mut bridge);
    let err = stderr(&mut bridge);
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(
        err.contains(
            "robot backend (fr3 at 127.0.3.14, franka-rs 0.4, FCI protocol 10, torque interface)"
        ),
        "{err}"
    );
    // The gravity the bridge publishes is the FR3's, at the measured q.
    let fr3 = unstuck_model::ArmModel::fr3().expect("model");
    let s = seen.states.last().expect("states");
    let g = fr3.gravity(&unstuck_model::JointVec::from(s.q));
    for i in 0..NJ {
        assert!(
            (s.gravity[i] - g[i]).abs() < 1e-12,
            "joint {}: {s:?}",
            i + 1
        );
    }
    stop(&mut fci);
    let log = std::fs::read_to_string(dir.join(format!("fci-{address}.log"))).expect("log");
    assert!(log.contains("library version 10"), "{log}");
    assert!(log.contains("motion finished"), "{log}");
    assert!(
        !log.contains("communication_constraints_violation"),
        "{log}"
    );
}

/// Algorithm 1 on a robot: the bridge's torque interface (the default) runs the robot's torque
/// control for the whole run, so the supervisor's switches to admittance (eq. 21) and back
/// happen inside one motion. `push-during-motion` and `exp4-leadthrough` through the emulator
/// (lockstep: deterministic), for both arms: completed, with their mode switches, no reflex,
/// no limit violated.
#[test]
fn admittance_runs_through_the_emulator_for_both_arms() {
    let _turn = turn();
    for (i, arm) in ["panda", "fr3"].into_iter().enumerate() {
        for (j, scenario, min_switches) in
            [(0, "push-during-motion", 2u64), (1, "exp4-leadthrough", 2)]
        {
            let address = format!("127.0.3.{}", 20 + 2 * i + j);
            let tag = format!("adm{i}{j}");
            let (out, json, dir) = run(
                &tag,
                &address,
                &["--clock", "lockstep", "--arm", arm, "--scenario", scenario],
            );
            let why = || format!("{arm} {scenario}: {}", explain(&out, &dir));
            assert!(out.status.success(), "{}", why());
            let s = json.expect("summary");
            assert_eq!(s["status"], "completed", "{}", why());
            assert_eq!(s["arm"], arm, "{}", why());
            assert_eq!(s["reflexes"], 0, "{}", why());
            assert_eq!(s["limit_violations"], 0, "{}", why());
            let switches = s["mode_switches"].as_u64().expect("mode_switches");
            assert!(switches >= min_switches, "{switches} switches: {}", why());
            if scenario == "push-during-motion" {
                let err = s["final_position_error_mm"].as_f64().expect("error");
                assert!(err < 1.0, "final end-effector error {err} mm: {}", why());
            }
        }
    }
}

/// The torque interface's safe stop: joint 1 moving at 0.2 rad/s under the robot's torque
/// control when the commands stop (a killed supervisor): the bridge's safe stop brakes it to
/// rest through the impedance law and holds it there, without a reflex of the robot; the
/// state's `tau_d` is the torque the bridge sends, within the torque rate from tick to tick.
#[test]
fn commands_that_stop_under_torque_control_brake_the_arm_to_rest_and_hold_it() {
    let address = "127.0.3.15";
    let mut stack = emulator_and_bridge("tstop", address, "realtime", "", "");
    let mut seen = Seen::default();
    let silent = std::cell::Cell::new(false);
    let code = stack.fake.drive(
        &mut stack.bridge,
        &mut seen,
        |s| {
            if s.dq[0] > 0.15 {
                silent.set(true);
            }
            if silent.get() {
                return None;
            }
            let v = (s.dq_d[0] + 0.002).min(0.2);
            Some(velocity(s.tick, [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        },
        |seen| {
            let stop = seen
                .events
                .iter()
                .find(|e| e.event_kind() == Ok(BridgeEventKind::SafeStop));
            stop.is_some_and(|e| seen.states.last().is_some_and(|s| s.tick > e.tick + 1500))
        },
    );
    assert_eq!(code, None, "{}", stderr(&mut stack.bridge));
    let status = unstuck_testkit::terminate(&mut stack.bridge);
    let err = stderr(&mut stack.bridge);
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("torque interface"), "{err}");
    let kinds: Vec<_> = seen
        .events
        .iter()
        .map(|e| e.event_kind().expect("kind"))
        .collect();
    assert!(
        !kinds.contains(&BridgeEventKind::Reflex),
        "{kinds:?}\n{err}"
    );
    let stop_tick = seen
        .events
        .iter()
        .find(|e| e.event_kind() == Ok(BridgeEventKind::SafeStop))
        .expect("safe stop")
        .tick;
    // At rest and held for the last second: every joint still, in SafeStop, where it stopped.
    let held: Vec<&StateMsg> = seen
        .states
        .iter()
        .filter(|s| s.tick > stop_tick + 500)
        .collect();
    assert!(held.len() > 500, "{} states held", held.len());
    for s in &held {
        assert_eq!(
            s.robot_mode,
            RobotModeCode::SafeStop as u32,
            "tick {}",
            s.tick
        );
        assert!(
            s.dq.iter().all(|v| v.abs() < 0.01),
            "tick {}: dq = {:?}",
            s.tick,
            s.dq
        );
    }
    let (first, last) = (held[0], held[held.len() - 1]);
    assert!(
        (0..NJ).all(|i| (first.q[i] - last.q[i]).abs() < 1e-3),
        "held in place: {:?} then {:?}",
        first.q,
        last.q
    );
    // tau_d, the torque sent, never jumps by more than the torque rate allows per tick.
    for w in seen.states.windows(2) {
        if w[1].tick == w[0].tick + 1 && w[0].session == w[1].session {
            for i in 0..NJ {
                let d = (w[1].tau_d[i] - w[0].tau_d[i]).abs();
                assert!(
                    d <= 1.0,
                    "tick {} joint {}: tau_d jumped {d} Nm",
                    w[1].tick,
                    i + 1
                );
            }
        }
    }
    stop(&mut stack.fci);
    let log = std::fs::read_to_string(stack.dir.join(format!("fci-{address}.log"))).expect("log");
    assert!(log.contains("with External"), "{log}");
    assert!(!log.contains("reflex"), "{log}");
}
