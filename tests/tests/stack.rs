//! The whole stack, as a user runs it: `unstuck run` starts the real bridge, planner, shaper and
//! supervisor processes over iceoryx2 shared memory and writes the JSON summary. Each test uses
//! its own namespace and run directory, so tests can run side by side.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use serde_json::Value;
use unstuck_e2e::{assert_same_fields, explain, f64s, wait_for_state};

/// Stack tests run one at a time: each starts five processes, and the realtime ones need the
/// machine's two cores to keep their 1 ms deadlines.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn place(tag: &str) -> (PathBuf, String) {
    unstuck_e2e::place("e", tag)
}

/// Runs `unstuck run` with `args`, one stack test at a time.
fn run(tag: &str, args: &[&str]) -> (Output, Option<Value>, PathBuf) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    unstuck_e2e::run_unstuck("e", tag, args)
}

#[test]
fn default_scenario_in_lockstep_meets_the_goal_and_keeps_joint_3_moving() {
    let (out, json, dir) = run("d", &[]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary written");
    assert_eq!(s["status"], "completed");
    assert_eq!(s["clock"], "lockstep");
    let err = s["final_position_error_mm"].as_f64().expect("error");
    assert!(err < 1.0, "final end-effector error {err} mm");
    let exposure = f64s(&s["stiction_exposure"]);
    assert!(
        exposure[2] < 0.05,
        "joint 3 still {:.1} % of the motion",
        exposure[2] * 100.0
    );
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(s["deadline_misses"], 0);
    assert!(s["replans"].as_u64().expect("replans") >= 40, "{s}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("final error"), "{text}");
}

#[test]
fn lockstep_runs_are_identical() {
    let (a, sa, da) = run("r1", &["--scenario", "exp3-joint3-still"]);
    let (b, sb, db) = run("r2", &["--scenario", "exp3-joint3-still"]);
    assert!(a.status.success(), "{}", explain(&a, &da));
    assert!(b.status.success(), "{}", explain(&b, &db));
    let (sa, sb) = (sa.expect("summary"), sb.expect("summary"));
    assert_same_fields(
        &sa,
        &sb,
        &[
            "final_q",
            "final_position_error_mm",
            "final_orientation_error_deg",
            "max_abs_dq",
            "stiction_exposure",
            "limit_violations",
            "ticks",
            "replans",
            "mode_switches",
            "deadline_misses",
        ],
    );
}

/// The lead-through on a supervisor that switches on the raw τ_ext with the torque-only exit
/// (the default holds the hand, ARCHITECTURE §6.1) switches to admittance and back about 30
/// times: every resume replans from the state after the switch's tick in every run (the
/// planner once took the switch at the state of its tick or the next, whichever the scheduler
/// let it see first).
#[test]
fn lockstep_runs_with_interventions_are_identical() {
    let (dir, _) = place("icfg");
    let cfg = dir.join("switching.toml");
    std::fs::write(
        &cfg,
        "[supervisor]\noffset_estimate = false\n\
         enter_threshold = [4.0, 4.0, 4.0, 4.0, 2.0, 2.0, 2.0]\n\
         exit_threshold = [2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0]\n\
         exit_velocity = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\nexit_dwell = 0.3\n",
    )
    .expect("config");
    let cfg = cfg.to_string_lossy().into_owned();
    let args = [
        "--scenario",
        "exp4-leadthrough",
        "--no-record",
        "--config",
        &cfg,
    ];
    let (a, sa, da) = run("i1", &args);
    let (b, sb, db) = run("i2", &args);
    assert!(a.status.success(), "{}", explain(&a, &da));
    assert!(b.status.success(), "{}", explain(&b, &db));
    let (sa, sb) = (sa.expect("summary"), sb.expect("summary"));
    assert!(sa["mode_switches"].as_u64().expect("switches") > 10);
    assert_same_fields(
        &sa,
        &sb,
        &[
            "final_q",
            "max_abs_dq",
            "replans",
            "mode_switches",
            "events",
            "friction_sigma_near_zero_nm",
        ],
    );
}

#[test]
fn without_null_space_motion_joint_3_stands_still() {
    let (out, json, dir) = run("n", &["--scenario", "exp3-no-nullspace"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary");
    let exposure = f64s(&s["stiction_exposure"]);
    assert!(
        exposure[2] > 0.9,
        "joint 3 should stand still without null-space motion: {exposure:?}"
    );
    assert!(s["final_position_error_mm"].as_f64().expect("error") < 1.0);
}

#[test]
fn a_short_realtime_run_is_safe_and_completes_with_the_priority() {
    let (dir, _) = place("rts");
    let scenario = dir.join("short.toml");
    std::fs::write(
        &scenario,
        "name = \"short-realtime\"\ngoal = [0.2, -0.6, 0.0, -2.2, 0.1, 1.7, 0.2]\ntf = 1.5\nalpha = 0.3\n",
    )
    .expect("scenario");
    let (out, json, dir) = run(
        "rt",
        &[
            "--scenario",
            scenario.to_str().expect("utf-8"),
            "--clock",
            "realtime",
        ],
    );
    let s = json.unwrap_or_else(|| panic!("no summary: {}", explain(&out, &dir)));
    assert_eq!(s["clock"], "realtime");
    // The safety invariants and the outcome, not the timing: how many commands are late
    // depends on the machine's load. No limit violated, no reflex, no command refused.
    assert_eq!(s["limit_violations"], 0, "{s}");
    assert_eq!(s["reflexes"], 0, "{s}");
    assert_eq!(s["bad_commands"], 0, "{s}");
    assert!(s["latency_max_us"].as_f64().expect("latency") > 0.0);
    // The loop's processes say once whether they got their realtime priority; the others are
    // not asked.
    let granted: Vec<bool> = ["bridge", "shaper", "supervisor"]
        .iter()
        .map(|p| {
            let log = std::fs::read_to_string(dir.join(format!("{p}.log"))).expect("log");
            let g = log.matches(unstuck_runtime::realtime::GRANTED_LOG).count();
            let r = log.matches(unstuck_runtime::realtime::REFUSED_LOG).count();
            assert_eq!(g + r, 1, "{p}: one priority line:\n{log}");
            g == 1
        })
        .collect();
    for p in ["planner", "friction"] {
        let log = std::fs::read_to_string(dir.join(format!("{p}.log"))).expect("log");
        assert!(!log.contains("realtime priority"), "{p}:\n{log}");
    }
    // The status is the truth, and the exit status matches it. With the priority granted the
    // loop keeps its deadlines whatever else runs: the motion completes. Without it (no
    // CAP_SYS_NICE here) a busy machine may starve the loop, and a safe stop or a goal missed
    // is then the truthful outcome.
    let reached = s["goal_check"]["reached"].as_bool().expect("reached");
    assert_eq!(s["status"] == "completed", reached, "{s}");
    assert_eq!(out.status.success(), reached, "{}", explain(&out, &dir));
    if granted.iter().all(|g| *g) {
        assert_eq!(s["status"], "completed", "{}", explain(&out, &dir));
    }
}

#[test]
fn killing_the_shaper_in_realtime_stops_the_arm_safely_and_a_restart_goes_on() {
    let (out, json, dir) = run("k", &["--scenario", "fault-shaper-kill"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary");
    assert!(s["safe_stops"].as_u64().expect("safe stops") >= 1, "{s}");
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(
        s["reflexes"], 0,
        "the stop stays within the robot's limits: {s}"
    );
    let events = s["events"].to_string();
    assert!(events.contains("SafeStop"), "{events}");
    assert!(events.contains("Resumed"), "{events}");
    assert!(events.contains("restarted shaper"), "{events}");
    // The motion went on after the restart and still reached the goal.
    let err = s["final_position_error_mm"].as_f64().expect("error");
    assert!(err < 5.0, "final error {err} mm after the restart");
}

#[test]
fn an_operator_push_switches_to_admittance_and_back_and_the_goal_is_still_met() {
    let (out, json, dir) = run("p", &["--scenario", "push-during-motion"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary");
    assert!(s["mode_switches"].as_u64().expect("switches") >= 2, "{s}");
    let events = s["events"].to_string();
    assert!(events.contains("trajectory → admittance"), "{events}");
    assert!(events.contains("admittance → trajectory"), "{events}");
    assert_eq!(s["limit_violations"], 0);
    let err = s["final_position_error_mm"].as_f64().expect("error");
    assert!(err < 1.0, "final error {err} mm after the intervention");
}

#[test]
fn a_bad_scenario_goal_is_refused_before_anything_moves() {
    let (dir, _) = place("bg");
    let scenario = dir.join("bad.toml");
    std::fs::write(
        &scenario,
        "goal = [0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0]\ntf = 3.0\n",
    )
    .expect("scenario");
    let (out, _, _) = run("bgr", &["--scenario", scenario.to_str().expect("utf-8")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("goal: joint 4 q = 0.5 rad is outside [-3.0718, -0.0698] rad"),
        "{err}"
    );
    let _ = Duration::ZERO;
}

/// The pid of the running `unstuck-<name>` whose config is in run directory `dir` (from /proc).
fn pid_of(name: &str, dir: &Path) -> Option<u32> {
    let exe = format!("unstuck-{name}");
    let dir = dir.to_str()?.as_bytes();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        let is_it =
            args.first()?.ends_with(exe.as_bytes()) && args.iter().any(|a| a.starts_with(dir));
        is_it.then_some(pid)
    })
}

/// Stops and continues a process: on Linux a blocked wait then returns EINTR even without a
/// signal handler (signal(7)), which iceoryx2 reports as an interrupt.
fn stop_and_continue(pid: u32) {
    let kill = |sig: &str| {
        let ok = std::process::Command::new("kill")
            .args([sig, &pid.to_string()])
            .status()
            .expect("kill runs")
            .success();
        assert!(ok, "kill {sig} {pid}");
    };
    kill("-STOP");
    // Longer than one wait slice: the wait's timeout passes while the process is stopped.
    std::thread::sleep(Duration::from_millis(150));
    kill("-CONT");
}

#[test]
fn bad_goals_and_a_second_stack_on_a_running_stack_are_refused_and_the_arm_stays_still() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, ns) = place("g");
    // A realtime stack holding its start configuration (goal = q0, no null-space motion) for 6 s.
    let scenario = dir.join("hold.toml");
    std::fs::write(
        &scenario,
        "name = \"hold\"\ngoal = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\ntf = 6.0\nnullspace = false\n",
    )
    .expect("scenario");
    let summary = dir.join("summary.json");
    let mut stack = unstuck_e2e::bin("unstuck")
        .args(["run", "--clock", "realtime", "--scenario"])
        .arg(&scenario)
        .args(["--namespace", &ns, "--out"])
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("unstuck run starts");
    let before = wait_for_state(&ns, 100);
    // A stray signal is not a stop: the observer and the planner go on (they used to exit 1).
    for name in ["friction", "planner"] {
        let pid = pid_of(name, &dir).unwrap_or_else(|| panic!("unstuck-{name} is running"));
        stop_and_continue(pid);
    }
    // `tf` "@S" is `--at S` (stack time), otherwise `--tf S` (from now).
    let goal = |flag: &str, v: &str, tf: &str| {
        let when = match tf.strip_prefix('@') {
            Some(at) => ["--at", at],
            None => ["--tf", tf],
        };
        unstuck_e2e::bin("unstuck")
            .args(["goal", "--namespace", &ns, flag, v])
            .args(when)
            .output()
            .expect("goal")
    };
    let cases = [
        (
            "--qf",
            "0,-0.79,0,-2.36,0,1.57",
            "4.0",
            "--qf: expected 7 comma-separated numbers",
        ),
        ("--qf", "0,-0.79,NaN,-2.36,0,1.57,0", "4.0", "--qf: entry 3 is NaN"),
        (
            "--qf",
            "0,-0.79,0,0.5,0,1.57,0",
            "4.0",
            "--qf: joint 4 q = 0.5 rad is outside [-3.0718, -0.0698] rad",
        ),
        // T_F in the past (--at: stack time; the stack is past 0.5 s): the planner's own check.
        ("--qf", "0.2,-0.79,0,-2.36,0,1.57,0", "@0.2", "rejected"),
        ("--qf", "0.2,-0.79,0,-2.36,0,1.57,0", "0", "--tf: 0 s must be a finite number > 0"),
        ("--pose", "0.3,0,0.5,0,0", "4.0", "--pose: expected 6 comma-separated numbers"),
        ("--pose", "0.3,0,0.5,NaN,0,3", "4.0", "--pose: entry 4 is NaN"),
        // Out of reach: the IK's residual, and nothing sent.
        (
            "--pose",
            "1.5,0,0.5,0,0,0",
            "9.0",
            "--pose = [1.5, 0, 0.5, 0, 0, 0] is unreachable within the joint limits: best IK residual",
        ),
    ];
    for (flag, qf, tf, expected) in cases {
        let out = goal(flag, qf, tf);
        assert!(!out.status.success(), "goal {qf} @ {tf} should be rejected");
        assert_eq!(out.status.code(), Some(2), "goal {qf} @ {tf}");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(text.contains(expected), "goal {qf} @ {tf}: {text}");
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
    }
    // The pose the arm is at, as a Cartesian goal: the IK from the measured q keeps q, and the
    // planner takes it as it takes --qf (the arm stays where it is).
    let q = |v: &Value| f64s(&v["state"]["q"]);
    let here = wait_for_state(&ns, 100);
    let panda = unstuck_model::ArmModel::panda().expect("model");
    let ee = panda.ee_pose(&unstuck_model::JointVec::from_column_slice(&q(&here)));
    let (p, r) = (
        ee.translation.vector,
        unstuck_model::euler_zyx(&ee.rotation),
    );
    let pose = format!("{},{},{},{},{},{}", p.x, p.y, p.z, r[0], r[1], r[2]);
    let out = unstuck_e2e::bin("unstuck")
        .args(["goal", "--namespace", &ns, "--pose", &pose, "--tf", "1.0"])
        .output()
        .expect("goal");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "--pose {pose}: {}",
        explain(&out, &dir)
    );
    assert!(text.contains("IK from the measured q, residual"), "{text}");
    assert!(text.contains(" accepted: q_f = "), "{text}");
    // A second stack on the namespace in use is refused before anything starts.
    let out = unstuck_e2e::bin("unstuck")
        .args(["run", "--namespace", &ns, "--no-record", "--out"])
        .arg(dir.join("second"))
        .output()
        .expect("second run");
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{}", explain(&out, &dir));
    assert!(
        text.contains(&format!(
            "namespace {ns} is in use by a running stack (bridge (pid"
        )),
        "{text}"
    );
    assert!(!dir.join("second").exists(), "nothing written");
    let after = wait_for_state(&ns, 100);
    for (a, b) in q(&before).iter().zip(q(&after)) {
        assert!(
            (a - b).abs() < 2e-3,
            "the arm moved: {:?} → {:?}",
            q(&before),
            q(&after)
        );
    }
    let status = stack.wait().expect("unstuck run ends");
    assert!(status.success(), "{status:?}");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("JSON");
    let max = f64s(&s["max_abs_dq"]).into_iter().fold(0.0, f64::max);
    assert!(max < 0.02, "the arm stayed still: max |dq| {max} rad/s");
    for p in s["processes"].as_array().expect("processes") {
        // The bridge ends the run (0); the launcher then stops the others with SIGTERM.
        assert_eq!(p["restarts"], 0, "{p}");
        assert!(p["exit"] == "0" || p["exit"] == "terminated", "{p}");
    }
}
