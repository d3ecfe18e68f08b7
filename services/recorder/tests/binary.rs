//! The real `unstuck-recorder` binary against a fake bridge (a thread with its own iceoryx2
//! node): the `.rrd` decodes again with the expected entities and samples; a SIGKILL leaves a
//! file that still decodes; a stalled (SIGSTOPped) recorder counts what it lost and never slows
//! the publisher.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, CommandMsg, FrictionMsg, FrictionStatsMsg, ModeEvent,
    RobotModeCode, StateMsg, TrajectoryMsg, NJ, TICK,
};
use unstuck_runtime::{Ipc, Publisher, Topic};
use unstuck_testkit::build;

const HOME: [f64; NJ] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

struct FakeBridge {
    states: Publisher<StateMsg>,
    trajectories: Publisher<TrajectoryMsg>,
    commands: Publisher<CommandMsg>,
    friction: Publisher<FrictionMsg>,
    stats: Publisher<FrictionStatsMsg>,
    modes: Publisher<ModeEvent>,
    events: Publisher<BridgeEvent>,
    _ipc: Ipc,
}

impl FakeBridge {
    fn new(ns: &str) -> Self {
        let ipc = Ipc::new("fakebridge", ns).expect("node");
        FakeBridge {
            states: ipc.publisher().unwrap(),
            trajectories: ipc.publisher().unwrap(),
            commands: ipc.publisher().unwrap(),
            friction: ipc.publisher().unwrap(),
            stats: ipc.publisher().unwrap(),
            modes: ipc.publisher().unwrap(),
            events: ipc.publisher().unwrap(),
            _ipc: ipc,
        }
    }

    /// One tick: state, trajectory, command, friction estimate. Returns the longest send.
    fn tick(&self, k: u64) -> Duration {
        let t = k as f64 * TICK;
        let mut s = build::state(k).mode(RobotModeCode::Move).build();
        for (i, home) in HOME.iter().enumerate() {
            s.q[i] = home + 0.2 * (t + i as f64).sin();
            s.dq[i] = 0.2 * (t + i as f64).cos();
        }
        let tr = build::trajectory(k)
            .goal_id(1)
            .q_mpc(s.q)
            .dq_mpc(s.dq)
            .dq_ns([0.01; NJ])
            .dq_ref(s.dq)
            .jacobian_rank(6)
            .nullspace_on(true)
            .build();
        let c = build::command(k).velocity(s.dq).build();
        let f = build::friction(k).tau_fric([0.1; NJ]).dq(s.dq).build();
        let mut longest = Duration::ZERO;
        let mut timed = |f: &dyn Fn()| {
            let t0 = Instant::now();
            f();
            longest = longest.max(t0.elapsed());
        };
        timed(&|| {
            self.states.send(&s).expect("send state");
        });
        timed(&|| {
            self.trajectories.send(&tr).expect("send trajectory");
        });
        timed(&|| {
            self.commands.send(&c).expect("send command");
        });
        timed(&|| {
            self.friction.send(&f).expect("send friction");
        });
        longest
    }

    fn mode(&self, k: u64) {
        self.modes
            .send(&build::mode_event(k).tau_ext_max(12.5).build())
            .unwrap();
    }

    fn stats(&self, k: u64) {
        let mut m = build::friction_stats(k).edges(&[-0.1, -0.01, 0.01, 0.1]);
        for j in 0..NJ {
            for b in 0..3 {
                m = m.bin(j, b, 10, 0.1 * (b as f64 - 1.0), 0.01 * (b + 1) as f64);
            }
        }
        self.stats.send(&m.build()).unwrap();
    }

    fn event(&self, k: u64, kind: BridgeEventKind) {
        self.events
            .send(&build::bridge_event(k, kind).detail("fake bridge").build())
            .unwrap();
    }
}

/// Paces ticks at about 1 kHz (absolute deadlines, so that a slow tick is caught up).
fn pace(start: Instant, k: u64) {
    let due = start + Duration::from_micros(1000 * k);
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
}

fn start_recorder(
    ns: &str,
    file: &std::path::Path,
) -> (
    std::process::Child,
    std::sync::mpsc::Receiver<String>,
    Vec<String>,
) {
    let (child, rx) = start(&["--namespace", ns, "--record", file.to_str().unwrap()]);
    let mut seen = Vec::new();
    wait_for_line(&rx, "recorder ready", &mut seen);
    (child, rx, seen)
}

#[test]
fn a_recorded_run_decodes_with_every_entity() {
    let ns = namespace("rec");
    let file = temp_file("full");
    let bridge = FakeBridge::new(&ns);
    let (mut child, rx, mut seen) = start_recorder(&ns, &file);

    const TICKS: u64 = 300;
    let t0 = Instant::now();
    bridge.event(0, BridgeEventKind::Started);
    for k in 0..TICKS {
        bridge.tick(k);
        if k == 100 {
            bridge.mode(k);
        }
        if k == 250 {
            bridge.stats(k);
        }
        pace(t0, k + 1);
    }
    bridge.event(TICKS - 1, BridgeEventKind::Finished);
    std::thread::sleep(Duration::from_millis(300));
    // The friction estimator's final statistics: the recorder exits once they are in.
    bridge.stats(TICKS - 1);
    let status = wait_exit(&mut child);
    drain_lines(&rx, &mut seen);
    assert!(status.success(), "exit {status:?}:\n{}", seen.join("\n"));
    let summary = wait_for_line(&rx, "recorder finished", &mut seen);
    assert!(summary.contains("; dropped 0 ("), "{summary}");

    let d = decode(&file);
    assert!(d.error.is_none(), "decode error {:?}", d.error);
    assert!(d.timelines.contains("sim_time"), "{:?}", d.timelines);
    for j in 1..=NJ {
        for e in [
            "q/measured",
            "dq/measured",
            "q/plan",
            "dq/mpc",
            "dq/ns",
            "dq/ref",
            "command",
        ] {
            assert_eq!(
                d.rows(&format!("joints/j{j}/{e}")),
                TICKS as usize,
                "j{j} {e}"
            );
        }
        assert_eq!(d.rows(&format!("friction/estimate/j{j}")), TICKS as usize);
        assert_eq!(
            d.rows(&format!("friction/j{j}/std")),
            2,
            "two friction stats"
        );
        assert_eq!(d.rows(&format!("friction/j{j}/mean")), 2);
        assert_eq!(
            d.rows(&format!("arm/link{j}")),
            15,
            "arm every 20 ms: {:?}",
            d.rows
        );
        assert_eq!(d.static_rows.get(&format!("arm/link{j}")), Some(&1), "mesh");
    }
    for e in ["x", "y", "z"] {
        assert_eq!(d.rows(&format!("ee/position/{e}")), TICKS as usize);
    }
    for e in ["yaw_z", "pitch_y", "roll_x"] {
        assert_eq!(d.rows(&format!("ee/orientation/{e}")), TICKS as usize);
    }
    assert_eq!(d.rows("arm/hand"), 15);
    // Path every 100 ms (ticks 0, 100, 200) and once more at the end.
    assert_eq!(d.rows("arm/ee_path"), 4);
    assert_eq!(d.rows("events/mode"), 1);
    assert_eq!(d.rows("mode/switched"), 1);
    assert_eq!(d.rows("mode/commanded"), TICKS as usize);
    // Started (from before the recorder's first wake-up) and Finished.
    assert_eq!(d.rows("events/bridge"), 2, "{:?}", d.rows);
    assert_eq!(d.rows("deadlines/missed_commands"), TICKS as usize);
    assert_eq!(d.rows("deadlines/plan_misses"), TICKS as usize);
    assert!(d.rows("events/recorder") >= 1);
    assert!(d.blueprint_msgs > 0, "blueprint sent with the recording");
    let _ = std::fs::remove_file(&file);
}

#[test]
fn a_recorder_killed_mid_run_leaves_a_readable_file() {
    let ns = namespace("kill");
    let file = temp_file("killed");
    let bridge = FakeBridge::new(&ns);
    let (mut child, _rx, _seen) = start_recorder(&ns, &file);
    let t0 = Instant::now();
    for k in 0..1500 {
        bridge.tick(k);
        pace(t0, k + 1);
    }
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let d = decode(&file);
    // Every complete message decodes; at most the last one is cut off.
    if let Some(e) = &d.error {
        eprintln!("decoder stopped at the cut-off end: {e}");
    }
    assert!(d.messages > 10, "{d:?}");
    let q = d.rows("joints/j1/q/measured");
    assert!(q >= 500, "most of 1.5 s was on disk: {q} rows");
    assert!(q <= 1500);
    // A message cut short anywhere (as a kill during a write leaves it): every message before
    // it still decodes, and the decoder neither panics nor returns garbage.
    let bytes = std::fs::read(&file).unwrap();
    let cut_file = temp_file("cut");
    for cut in [bytes.len() - 3, bytes.len() * 2 / 3, bytes.len() / 3] {
        std::fs::write(&cut_file, &bytes[..cut]).unwrap();
        let c = decode(&cut_file);
        assert!(
            c.messages <= d.messages && c.messages > 0,
            "cut at {cut}: {c:?}"
        );
        assert!(c.rows("joints/j1/q/measured") <= q);
        eprintln!(
            "cut at {cut} of {}: {} of {} messages, error {:?}",
            bytes.len(),
            c.messages,
            d.messages,
            c.error
        );
    }
    // (Rerun 0.36's decoder ends quietly at the last complete message; an error would be fine
    // too, as long as everything before it is there.)
    let c = decode(&cut_file);
    assert!(c.messages < d.messages, "{} of {}", c.messages, d.messages);
    let _ = std::fs::remove_file(&cut_file);
    let _ = std::fs::remove_file(&file);
}

#[test]
fn a_stalled_recorder_drops_and_counts_and_never_blocks_the_publisher() {
    let ns = namespace("stall");
    let file = temp_file("stalled");
    let bridge = FakeBridge::new(&ns);
    let (mut child, rx, mut seen) = start_recorder(&ns, &file);
    let pid = child.id().to_string();
    const TICKS: u64 = 1500;
    let t0 = Instant::now();
    let mut longest = Duration::ZERO;
    for k in 0..TICKS {
        if k == 200 {
            assert!(Command::new("kill")
                .args(["-STOP", &pid])
                .status()
                .unwrap()
                .success());
        }
        if k == 900 {
            assert!(Command::new("kill")
                .args(["-CONT", &pid])
                .status()
                .unwrap()
                .success());
        }
        longest = longest.max(bridge.tick(k));
        pace(t0, k + 1);
    }
    bridge.event(TICKS - 1, BridgeEventKind::Finished);
    std::thread::sleep(Duration::from_millis(200));
    bridge.stats(TICKS - 1);
    let status = wait_exit(&mut child);
    drain_lines(&rx, &mut seen);
    assert!(status.success(), "{}", seen.join("\n"));
    // Every send succeeded (each `tick` expects it) and none waited for the stopped reader:
    // a blocking publisher would have waited the whole 700 ms stop.
    assert!(
        longest < Duration::from_millis(200),
        "longest send {longest:?}"
    );
    let summary = wait_for_line(&rx, "recorder finished", &mut seen);
    let dropped: u64 = summary
        .split("; dropped ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no dropped count in {summary}"));
    // 700 ticks stopped: `state` buffers 256 of them (the other per-tick topics 1024, which
    // hold the whole stop): at least 400 states lost.
    assert!(
        Topic::State.qos().buffer <= 300,
        "the stop outlasts the state buffer"
    );
    assert!(dropped >= 400, "{summary}");
    assert!(
        seen.iter().any(|l| l.contains("fell behind")),
        "{}",
        seen.join("\n")
    );
    let d = decode(&file);
    assert!(d.error.is_none(), "{:?}", d.error);
    let q = d.rows("joints/j1/q/measured") as u64;
    assert!(q < TICKS && q + 400 <= TICKS, "{q} states recorded");
    let _ = std::fs::remove_file(&file);
}

#[test]
fn default_config_and_bad_config() {
    let out = Command::new(BIN)
        .arg("--print-default-config")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("[stack]") && text.contains("[recorder]"),
        "{text}"
    );
    assert!(text.contains("file = \"unstuck.rrd\""), "{text}");

    let out = Command::new(BIN)
        .args(["--connect", "rerun+http://10.0.0.1:9876/proxy"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("recorder") && err.contains("not loopback"),
        "{err}"
    );
}

#[test]
fn a_missing_viewer_does_not_hold_up_the_file() {
    let ns = namespace("noviewer");
    let file = temp_file("noviewer");
    let bridge = FakeBridge::new(&ns);
    // Nothing listens on port 1 of loopback: the viewer sink never connects.
    let (mut child, rx) = start(&[
        "--namespace",
        &ns,
        "--record",
        file.to_str().unwrap(),
        "--connect",
        "rerun+http://127.0.0.1:1/proxy",
    ]);
    let mut seen = Vec::new();
    wait_for_line(&rx, "recorder ready", &mut seen);
    let t0 = Instant::now();
    for k in 0..300 {
        bridge.tick(k);
        pace(t0, k + 1);
    }
    bridge.event(299, BridgeEventKind::Finished);
    std::thread::sleep(Duration::from_millis(200));
    bridge.stats(299);
    let status = wait_exit(&mut child);
    drain_lines(&rx, &mut seen);
    assert!(status.success(), "{}", seen.join("\n"));
    let d = decode(&file);
    assert!(d.error.is_none(), "{:?}", d.error);
    assert_eq!(d.rows("joints/j7/dq/ref"), 300);
    let _ = std::fs::remove_file(&file);
}
