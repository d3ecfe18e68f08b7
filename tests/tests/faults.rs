//! Scenario faults, as a user injects them (`[[faults]]` in a scenario file): a stalled control
//! process, lost observers, a planner that dies. The assertions are about safety and about the
//! truth of the run's status, not about a number of late commands, which a busy machine
//! changes.

use std::path::PathBuf;
use std::process::Output;

use serde_json::Value;
use unstuck_e2e::explain;

/// One stack at a time: each starts six processes on a 2-core machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The default motion (6 s, closed loop, null space) with `faults` (TOML `[[faults]]` tables)
/// on `clock`.
fn run(tag: &str, clock: &str, faults: &str) -> (Output, Value, PathBuf) {
    run_on(tag, clock, faults, &[])
}

/// [`run`] with more `unstuck run` arguments (e.g. the backend).
fn run_on(tag: &str, clock: &str, faults: &str, extra: &[&str]) -> (Output, Value, PathBuf) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, _) = unstuck_e2e::place("f", &format!("{tag}-scenario"));
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"fault-{tag}\"\nclock = \"{clock}\"\n\
             goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 6.0\n{faults}"
        ),
    )
    .expect("scenario");
    let mut args = vec!["--scenario", scenario.to_str().expect("utf-8")];
    args.extend_from_slice(extra);
    let (out, json, dir) = unstuck_e2e::run_unstuck("f", tag, &args);
    let s = json.unwrap_or_else(|| panic!("no summary: {}", explain(&out, &dir)));
    (out, s, dir)
}

/// What every fault must leave: no limit violated, no reflex, and a status that is the truth
/// (`completed` exactly when the goal check passed, and the exit status to match).
fn assert_safe_and_truthful(out: &Output, s: &Value) {
    assert_eq!(s["limit_violations"], 0, "{s}");
    assert_eq!(s["reflexes"], 0, "{s}");
    let reached = s["goal_check"]["reached"]
        .as_bool()
        .expect("goal_check.reached");
    assert_eq!(s["status"] == "completed", reached, "{s}");
    assert_eq!(
        out.status.success(),
        reached,
        "exit status {:?}: {s}",
        out.status
    );
}

#[test]
fn a_supervisor_stalled_for_50_ms_stops_the_arm_safely_and_the_motion_goes_on() {
    let (out, s, dir) = run(
        "sup",
        "realtime",
        "[[faults]]\nat = 2.0\nstop = \"supervisor\"\nstop_for = 0.05\n",
    );
    assert_safe_and_truthful(&out, &s);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let events = s["events"].to_string();
    assert!(events.contains("stopped supervisor (SIGSTOP"), "{events}");
    assert!(
        events.contains("continued supervisor (SIGCONT)"),
        "{events}"
    );
    // 50 ms without commands is past the bridge's 20 missed ticks: a safe stop, within the
    // robot's limits, then the closed loop replans from where the arm stopped.
    assert!(s["safe_stops"].as_u64().expect("safe stops") >= 1, "{s}");
}

#[test]
fn losing_the_observers_changes_nothing_for_the_arm_and_loses_no_recording() {
    let (out, s, dir) = run(
        "obs",
        "lockstep",
        "[[faults]]\nat = 1.5\nkill = \"recorder\"\nrestart_after = 0.5\n\
         [[faults]]\nat = 2.5\nkill = \"friction\"\n",
    );
    assert_safe_and_truthful(&out, &s);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    assert_eq!(s["safe_stops"], 0, "{s}");
    assert_eq!(s["deadline_misses"], 0, "lockstep: {s}");
    let events = s["events"].to_string();
    assert!(events.contains("killed recorder (SIGKILL)"), "{events}");
    assert!(events.contains("killed friction (SIGKILL)"), "{events}");
    // What the recorder wrote before it was killed stays on disk; the recorder started again
    // writes a file of its own.
    assert!(events.contains("recording goes on in"), "{events}");
    for file in ["recording.rrd", "recording.1.rrd"] {
        let rrd = dir.join(file);
        let len = std::fs::metadata(&rrd).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} is empty", rrd.display());
    }
}

#[test]
fn a_planner_killed_mid_motion_is_reported_and_never_completed_unless_the_goal_was_met() {
    let (out, s, _) = run(
        "pk",
        "realtime",
        "[[faults]]\nat = 2.0\nkill = \"planner\"\n",
    );
    assert_safe_and_truthful(&out, &s);
    let status = s["status"].as_str().expect("status");
    if status != "completed" {
        assert!(status.starts_with("aborted: planner"), "{s}");
    }
}

#[test]
fn a_planner_killed_and_started_again_takes_up_the_goal_and_the_motion_completes() {
    let (out, s, dir) = run(
        "pr",
        "realtime",
        "[[faults]]\nat = 1.37\nkill = \"planner\"\nrestart_after = 0.4\n",
    );
    assert_safe_and_truthful(&out, &s);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    assert!(s["events"].to_string().contains("restarted planner"), "{s}");
    // The restarted planner found the goal in force in the shaper's reference and replanned.
    let log = std::fs::read_to_string(dir.join("planner.log")).expect("planner log");
    assert!(
        log.contains("goal in force taken from the shaper's reference"),
        "{log}"
    );
    assert!(s["replans"].as_u64().expect("replans") > 0, "{s}");
}

/// The bridge killed mid-motion and started again, with a robot that outlives it (the emulated
/// Panda, unstuck-fci): the new bridge starts a new session and continues the stack's clock; the
/// robot's reflex left by the missing commands is recovered; every other process drops what
/// belonged to the old session and picks up the new one without a restart; the motion completes.
#[test]
fn a_bridge_killed_and_started_again_reconnects_in_a_new_session_and_the_motion_completes() {
    let (out, s, dir) = run_on(
        "bridge",
        "realtime",
        "[[faults]]\nat = 2.0\nkill = \"bridge\"\nrestart_after = 0.3\n",
        &["--backend", "emulator", "--robot-ip", "127.0.4.1"],
    );
    assert_safe_and_truthful(&out, &s);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let events = s["events"].to_string();
    assert!(events.contains("restarted the bridge"), "{events}");
    assert!(events.contains("left by the bridge before"), "{events}");
    let log = std::fs::read_to_string(dir.join("bridge.log")).expect("bridge log");
    assert!(log.contains("session started at tick 0"), "{log}");
    assert!(log.contains("the stack's clock continues"), "{log}");
    // Nobody else was restarted.
    for p in s["processes"].as_array().expect("processes") {
        let expected = u64::from(p["name"] == "bridge");
        assert_eq!(p["restarts"], expected, "{p}");
    }
    let planner = std::fs::read_to_string(dir.join("planner.log")).expect("planner log");
    assert!(planner.contains("a new bridge session"), "{planner}");
}

/// The bridge stalled (SIGSTOP at 2.0 s for `stop_for` seconds, then SIGCONT) with the emulated
/// Panda behind it, which stops itself after 20 cycles without a command
/// (`communication_constraints_violation`). The bridge goes on by itself, as a restarted bridge
/// does: it connects again in a new session (the stack's clock continues after its last tick:
/// the stall does not count against T_F), recovers the reflex the stall left, the others pick up
/// the new session without a restart, and the motion completes. Wherever the stop caught the
/// bridge: in franka-rs's wait for the robot's state (the wait is taken up again after SIGCONT,
/// and the next state is the robot's reflex) or in the bridge's own loop (the robot's next state
/// is its reflex, after the loop did not answer for longer than 20 cycles).
///
/// No limit violation, no reflex but the robot's communication reflex (so no command the robot
/// refused as outside its limits), no process started again, no panic, the status the truth.
fn a_stalled_bridge_goes_on_by_itself(tag: &str, ip: &str, stop_for: &str) {
    let (out, s, dir) = run_on(
        tag,
        "realtime",
        &format!("[[faults]]\nat = 2.0\nstop = \"bridge\"\nstop_for = {stop_for}\n"),
        &["--backend", "emulator", "--robot-ip", ip],
    );
    let why = || explain(&out, &dir);
    assert_eq!(s["limit_violations"], 0, "{}", why());
    let reached = s["goal_check"]["reached"]
        .as_bool()
        .expect("goal_check.reached");
    assert_eq!(s["status"] == "completed", reached, "{}", why());
    assert_eq!(out.status.success(), reached, "{}", why());
    let events = s["events"].to_string();
    assert!(events.contains("stopped bridge (SIGSTOP"), "{events}");
    assert!(events.contains("continued bridge (SIGCONT)"), "{events}");
    // The robot's own reflex on the missing commands, and nothing else it refused.
    let fci = std::fs::read_to_string(dir.join("fci.log")).expect("fci log");
    let reflexes: Vec<&str> = fci
        .lines()
        .filter(|l| l.contains("motion aborted by reflex"))
        .collect();
    assert!(
        !reflexes.is_empty(),
        "the robot never stopped itself: {fci}"
    );
    for r in &reflexes {
        assert!(r.contains("communication_constraints_violation"), "{r}");
    }
    assert_eq!(s["reflexes"], reflexes.len(), "{}", why());
    // Taken up in a new session, the reflex recovered.
    assert!(
        events.contains("link to the robot was interrupted"),
        "{events}"
    );
    assert!(events.contains("left by the bridge before"), "{events}");
    assert!(
        events.contains("automatic error recovery after the reflex"),
        "the reflex was not recovered: {events}"
    );
    let bridge = std::fs::read_to_string(dir.join("bridge.log")).expect("bridge log");
    assert!(
        bridge.contains("a new session after tick"),
        "a new session, after this bridge's last tick:\n{bridge}"
    );
    let planner = std::fs::read_to_string(dir.join("planner.log")).expect("planner log");
    assert!(planner.contains("a new bridge session"), "{planner}");
    // Nobody was started again, and no panic reached a log as one.
    for p in s["processes"].as_array().expect("processes") {
        assert_eq!(p["restarts"], 0, "{p}");
        let log = std::fs::read_to_string(p["log"].as_str().expect("log")).unwrap_or_default();
        assert!(!log.contains("panicked at"), "{p}:\n{log}");
    }
    // The stall did not count against T_F: the motion completes, unless the machine was busy
    // enough to make the robot stop itself once more on late commands without a stall (held:
    // `auto_recover` is off), and then the status says so.
    if reflexes.len() == 1 {
        assert_eq!(s["status"], "completed", "{}", why());
    } else {
        assert!(events.contains("the robot refused a command"), "{events}");
    }
}

#[test]
fn a_bridge_stalled_for_50_ms_reconnects_recovers_the_robots_reflex_and_the_motion_completes() {
    a_stalled_bridge_goes_on_by_itself("bridge-stop50", "127.0.4.2", "0.05");
}

#[test]
fn a_bridge_stalled_for_2_s_reconnects_recovers_the_robots_reflex_and_the_motion_completes() {
    a_stalled_bridge_goes_on_by_itself("bridge-stop2", "127.0.4.3", "2.0");
}

/// With the simulator inside the bridge the robot goes with it: the bridge is not started again
/// and the run says so.
#[test]
fn a_bridge_killed_with_the_simulator_inside_aborts_the_run_and_says_why() {
    let (out, s, _) = run(
        "bridge-sim",
        "realtime",
        "[[faults]]\nat = 2.0\nkill = \"bridge\"\nrestart_after = 0.3\n",
    );
    assert_safe_and_truthful(&out, &s);
    let status = s["status"].as_str().expect("status");
    assert!(
        status.starts_with("aborted: bridge") && status.contains("simulated robot ran inside it"),
        "{status}"
    );
    assert!(s["events"].to_string().contains("not started again"), "{s}");
}

/// The fault matrix (README, "Faults"): one process hit at 2.0 s of the 6 s realtime motion, in
/// the four ways — SIGKILL, SIGKILL and started again 0.5 s later, SIGSTOP for 50 ms and for 2 s
/// — each its own run. What must hold in every cell: no limit violation, no reflex, a truthful
/// status; and per process:
/// - planner: killed, the plan in force runs out (`aborted: planner`); otherwise it completes;
/// - shaper, supervisor: the bridge stops the arm safely (a safe stop) every time; killed, the
///   run is `aborted`; started again or continued, it completes;
/// - friction, recorder (observers): nothing changes for the arm: completed, no safe stop.
fn matrix_row(process: &str) {
    let cells = [
        ("kill", format!("kill = \"{process}\"\n")),
        (
            "restart",
            format!("kill = \"{process}\"\nrestart_after = 0.5\n"),
        ),
        ("stop50", format!("stop = \"{process}\"\nstop_for = 0.05\n")),
        ("stop2", format!("stop = \"{process}\"\nstop_for = 2.0\n")),
    ];
    for (case, fault) in cells {
        let (out, s, dir) = run(
            &format!("m-{process}-{case}"),
            "realtime",
            &format!("[[faults]]\nat = 2.0\n{fault}"),
        );
        let why = || format!("{process} {case}: {}", explain(&out, &dir));
        assert_safe_and_truthful(&out, &s);
        let status = s["status"].as_str().expect("status");
        let safe_stops = s["safe_stops"].as_u64().expect("safe stops");
        let control = matches!(process, "shaper" | "supervisor");
        if case == "kill" && (control || process == "planner") {
            assert!(
                status.starts_with(&format!("aborted: {process}")),
                "{status}: {}",
                why()
            );
        } else {
            assert_eq!(status, "completed", "{}", why());
        }
        if control {
            assert!(safe_stops >= 1, "{}", why());
        } else {
            assert_eq!(safe_stops, 0, "{}", why());
        }
    }
}

#[test]
fn fault_matrix_planner() {
    matrix_row("planner");
}

#[test]
fn fault_matrix_shaper() {
    matrix_row("shaper");
}

#[test]
fn fault_matrix_supervisor() {
    matrix_row("supervisor");
}

#[test]
fn fault_matrix_friction() {
    matrix_row("friction");
}

#[test]
fn fault_matrix_recorder() {
    matrix_row("recorder");
}
