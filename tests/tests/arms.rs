//! `unstuck run` for both arms: the FR3 in the simulator and through the emulator, and
//! `--backend robot` against `unstuck-fci` as a robot the launcher did not start: the arm it
//! reports at connect against `--arm`, and the scenario's `q0` against where the arm is.
//!
//! The FCI command port is fixed (1337): each test binds its own 127.0.4.x address.

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

use serde_json::Value;
use unstuck_e2e::{emulator, explain, f64s, wait_for_state, Killed};
use unstuck_model::{Arm, Limits};

/// Tests that start a stack or an emulator run one at a time (two cores).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// `unstuck run --no-record ARGS` in its own namespace and directory.
fn run(tag: &str, args: &[&str]) -> (Output, Option<Value>, PathBuf) {
    let mut all = vec!["--no-record"];
    all.extend_from_slice(args);
    unstuck_e2e::run_unstuck("a", tag, &all)
}

/// `unstuck run --backend robot --robot-ip ADDRESS` without realtime demands (loopback).
fn robot_run(tag: &str, address: &str, args: &[&str]) -> (Output, Option<Value>, PathBuf) {
    let mut all = vec![
        "--backend",
        "robot",
        "--robot-ip",
        address,
        "--realtime-config",
        "ignore",
        "--no-realtime-priority",
    ];
    all.extend_from_slice(args);
    run(tag, &all)
}

/// A completed run's summary within 1 mm of the goal, inside `arm`'s limits throughout.
fn completed_within_the_arms_limits(out: &Output, json: Option<Value>, dir: &Path, arm: Arm) {
    assert!(out.status.success(), "{}", explain(out, dir));
    let s = json.expect("summary");
    assert_eq!(s["status"], "completed", "{}", explain(out, dir));
    assert_eq!(s["arm"], arm.name());
    let err = s["final_position_error_mm"].as_f64().expect("error");
    assert!(err < 1.0, "final end-effector error {err} mm");
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(s["reflexes"], 0);
    let l = Limits::for_arm(arm);
    for (i, (q, dq)) in f64s(&s["final_q"])
        .into_iter()
        .zip(f64s(&s["max_abs_dq"]))
        .enumerate()
    {
        assert!(
            q >= l.q_min[i] && q <= l.q_max[i],
            "joint {} ends at {q} rad, outside the {arm}'s [{}, {}]",
            i + 1,
            l.q_min[i],
            l.q_max[i]
        );
        assert!(
            dq <= l.dq_max[i],
            "joint {} moved at {dq} rad/s, above the {arm}'s {}",
            i + 1,
            l.dq_max[i]
        );
    }
    // Every process was given the arm.
    let config: toml::Table =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).expect("config"))
            .expect("TOML");
    assert_eq!(config["stack"]["arm"].as_str(), Some(arm.name()));
}

#[test]
fn the_default_scenario_on_the_simulated_fr3_completes_within_its_limits() {
    let _turn = turn();
    let (out, json, dir) = run("simfr3", &["--arm", "fr3", "--clock", "lockstep"]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    completed_within_the_arms_limits(&out, json, &dir, Arm::Fr3);
    assert!(text.contains("sim backend, fr3"), "{text}");
}

#[test]
fn the_default_scenario_through_the_emulated_fr3_completes() {
    let _turn = turn();
    let (out, json, dir) = run(
        "emufr3",
        &[
            "--backend",
            "emulator",
            "--arm",
            "fr3",
            "--robot-ip",
            "127.0.4.2",
            "--clock",
            "lockstep",
        ],
    );
    completed_within_the_arms_limits(&out, json.clone(), &dir, Arm::Fr3);
    assert_eq!(json.expect("summary")["backend"], "emulator");
}

/// The last line of a refused run's stderr, after checking it is the only error line and that
/// nothing of the stack started (no summary, no planner log).
fn refused(out: &Output, json: &Option<Value>, dir: &Path) -> String {
    assert_eq!(out.status.code(), Some(2), "{}", explain(out, dir));
    assert!(json.is_none(), "no summary of a run that never started");
    assert!(
        !dir.join("planner.log").exists(),
        "the planner was started: {}",
        explain(out, dir)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    err.trim().to_string()
}

#[test]
fn an_arm_the_robot_is_not_is_refused_in_one_line_before_anything_starts() {
    let _turn = turn();
    let (dir, _) = unstuck_e2e::place("a", "fcis");
    // A Panda (FCI version 5) asked to run an FR3.
    let (_panda, _) = emulator(&dir, "127.0.4.3", &[]);
    let (out, json, rdir) = robot_run("armp", "127.0.4.3", &["--arm", "fr3"]);
    let line = refused(&out, &json, &rdir);
    assert_eq!(
        line,
        "error: --arm fr3: the robot at 127.0.4.3 is a Panda (FCI protocol version 5); give \
         --arm panda, or leave --arm out to run the arm the robot reports"
    );
    // An FR3 (FCI version 10) asked to run a Panda.
    let (_fr3, _) = emulator(&dir, "127.0.4.4", &["--arm", "fr3"]);
    let (out, json, rdir) = robot_run("armf", "127.0.4.4", &["--arm", "panda"]);
    let line = refused(&out, &json, &rdir);
    assert_eq!(
        line,
        "error: --arm panda: the robot at 127.0.4.4 is an FR3 (FCI protocol version 10); give \
         --arm fr3, or leave --arm out to run the arm the robot reports"
    );
    // The config's [stack] arm, without --arm, is checked the same way.
    let config = dir.join("fr3.toml");
    std::fs::write(&config, "[stack]\narm = \"fr3\"\n").expect("config");
    let (out, json, rdir) = robot_run(
        "armc",
        "127.0.4.3",
        &["--config", config.to_str().expect("utf-8")],
    );
    let line = refused(&out, &json, &rdir);
    assert!(
        line.starts_with(
            "error: --config: [stack] arm = \"fr3\", but the robot at 127.0.4.3 is a Panda"
        ),
        "{line}"
    );
}

#[test]
fn a_scenario_q0_where_the_arm_is_not_is_refused_naming_the_joints() {
    let _turn = turn();
    let (dir, _) = unstuck_e2e::place("a", "q0fci");
    // The emulated Panda stands at eq. (22)'s configuration but for joints 2 and 4.
    let (_fci, log) = emulator(
        &dir,
        "127.0.4.5",
        &["--q0", "0.0,-0.5,0.0,-2.0,0.0,1.57,0.0"],
    );
    let scenario = dir.join("from-eq22.toml");
    std::fs::write(
        &scenario,
        "name = \"from-eq22\"\nq0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\n\
         goal = [0.1, -0.7, 0.0, -2.3, 0.0, 1.6, 0.1]\ntf = 1.0\nsettle = 0.1\n",
    )
    .expect("scenario");
    let (out, json, rdir) = robot_run(
        "q0",
        "127.0.4.5",
        &["--scenario", scenario.to_str().expect("utf-8")],
    );
    let line = refused(&out, &json, &rdir);
    // The joints beyond 0.05 rad, both values each (the measured ones as the emulated arm
    // stands, within a millimetre of where it started), and no other joint.
    assert!(
        line.starts_with(
            "error: q0: the arm is not where the scenario starts (beyond 0.05 rad): joint 2 q0 \
             = -0.7900 rad, measured -0.49"
        ) && line.contains("; joint 4 q0 = -2.3600 rad, measured -2.00")
            && line.ends_with(
                " rad; move the arm to q0, or leave q0 out of the scenario to start from where \
                 the arm is"
            ),
        "{line}"
    );
    for j in [1, 3, 5, 6, 7] {
        assert!(!line.contains(&format!("joint {j} ")), "{line}");
    }
    // The bridge read the state and held the arm: the robot did not move.
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(!text.contains("reflex"), "{text}");
    let bridge = std::fs::read_to_string(rdir.join("bridge-start.log")).expect("bridge log");
    assert!(bridge.contains("finished"), "{bridge}");
}

#[test]
fn a_robot_run_without_q0_plans_from_where_the_arm_is_and_reaches_the_goal() {
    let _turn = turn();
    let (dir, _) = unstuck_e2e::place("a", "fromfci");
    let start = [0.1, -0.6, 0.0, -2.2, 0.0, 1.6, 0.0];
    let q0 = start.map(|x| x.to_string()).join(",");
    let scenario = dir.join("from-here.toml");
    std::fs::write(
        &scenario,
        "name = \"from-here\"\ngoal = [0.3, -0.5, 0.1, -2.0, 0.1, 1.7, 0.2]\ntf = 2.0\n\
         settle = 0.3\n",
    )
    .expect("scenario");
    for (arm, address) in [(Arm::Panda, "127.0.4.6"), (Arm::Fr3, "127.0.4.7")] {
        // A robot the launcher did not start, standing away from eq. (22)'s configuration;
        // no --arm: the run is the arm the robot reports.
        let (_fci, _) = emulator(&dir, address, &["--arm", arm.name(), "--q0", &q0]);
        let tag = format!("from{arm}");
        let (out, json, rdir) = robot_run(
            &tag,
            address,
            &["--scenario", scenario.to_str().expect("utf-8")],
        );
        assert!(out.status.success(), "{arm}: {}", explain(&out, &rdir));
        let s = json.expect("summary");
        assert_eq!(s["status"], "completed", "{arm}: {}", explain(&out, &rdir));
        assert_eq!(
            (s["backend"].as_str(), s["arm"].as_str()),
            (Some("robot"), Some(arm.name()))
        );
        assert_eq!(s["robot_ip"], address);
        // Judged at T_F (a realtime run on a loaded machine may see a late cycle's reflex
        // after it, which moves the final pose a little).
        let g = &s["goal_check"];
        assert_eq!(g["reached"], true, "{arm}: {g}");
        assert!(
            g["position_error_mm"].as_f64().expect("error") < 1.0,
            "{arm}: {g}"
        );
    }
}

#[test]
fn goals_to_a_running_fr3_stack_are_the_fr3s() {
    let _turn = turn();
    let (dir, ns) = unstuck_e2e::place("a", "goalfr3");
    // A realtime FR3 stack holding its start for 6 s.
    let scenario = dir.join("hold.toml");
    std::fs::write(
        &scenario,
        "name = \"hold\"\ngoal = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\ntf = 6.0\n\
         nullspace = false\n",
    )
    .expect("scenario");
    let mut stack = Killed(
        unstuck_e2e::bin("unstuck")
            .args(["run", "--arm", "fr3", "--clock", "realtime", "--no-record"])
            .arg("--scenario")
            .arg(&scenario)
            .args(["--namespace", &ns, "--out"])
            .arg(dir.join("run"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("unstuck run starts"),
    );
    let here = wait_for_state(&ns, 200);
    assert_eq!(here["planner"]["arm"], "fr3", "{here}");
    let goal = |flag: &str, v: &str| {
        unstuck_e2e::bin("unstuck")
            .args(["goal", "--namespace", &ns, flag, v, "--tf", "2.0"])
            .output()
            .expect("goal")
    };
    // Joint 6 at 0.2 rad is a Panda's, below the FR3's range: refused, nothing sent.
    let out = goal("--qf", "0,-0.79,0,-2.36,0,0.2,0");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.trim()
            .starts_with("error: --qf: joint 6 q = 0.2 rad is outside [0.5445")
            && err.trim().ends_with("(the running stack's arm, fr3)"),
        "{err}"
    );
    // The FR3's flange pose where the arm is, as a Cartesian goal: the FR3's IK from the
    // measured q keeps q.
    let fr3 = unstuck_model::ArmModel::fr3().expect("model");
    let q = unstuck_model::JointVec::from_column_slice(&f64s(&here["state"]["q"]));
    let ee = fr3.ee_pose(&q);
    let (p, r) = (
        ee.translation.vector,
        unstuck_model::euler_zyx(&ee.rotation),
    );
    let pose = format!("{},{},{},{},{},{}", p.x, p.y, p.z, r[0], r[1], r[2]);
    let out = goal("--pose", &pose);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("(fr3 IK from the measured q, residual"),
        "{text}"
    );
    assert!(text.contains(" accepted: q_f = "), "{text}");
    let status = stack.0.wait().expect("unstuck run ends");
    assert!(status.success(), "{status:?}");
}
