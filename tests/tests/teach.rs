//! Teach and replay (README, "Teach and replay"; ARCHITECTURE §11.2, §12): the simulated hand
//! leads the arm in latched admittance through the shipped `teach-demo`'s waypoints, the
//! scenario's marks make a taught scenario (`unstuck run --teach`), and `unstuck run` replays it
//! as fixed-time MPC motions: each waypoint reached within 1 mm at its T_F. And `unstuck mark`
//! and `unstuck teach` on a running stack.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use serde_json::Value;
use unstuck_e2e::{explain, wait_for_state};
use unstuck_model::{ArmModel, JointVec, NJ};

/// The shipped demo, as the test reads it (its guide's waypoints and marks).
fn demo() -> toml::Table {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../services/unstuck/scenarios/teach-demo.toml");
    toml::from_str(&std::fs::read_to_string(path).expect("teach-demo.toml")).expect("TOML")
}

fn floats(v: &toml::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| {
            x.as_float()
                .or(x.as_integer().map(|i| i as f64))
                .expect("number")
        })
        .collect()
}

/// The joint goals of a taught scenario's `[[goals]]` and its `q0`.
fn taught(file: &Path) -> ([f64; NJ], Vec<[f64; NJ]>, Vec<f64>) {
    let t: toml::Table =
        toml::from_str(&std::fs::read_to_string(file).expect("taught file")).expect("taught TOML");
    let q = |v: &toml::Value| -> [f64; NJ] {
        let f = floats(v);
        std::array::from_fn(|i| f[i])
    };
    let goals = t["goals"].as_array().expect("[[goals]]");
    (
        q(&t["q0"]),
        goals.iter().map(|g| q(&g["goal"])).collect(),
        goals
            .iter()
            .map(|g| g["tf"].as_float().expect("tf"))
            .collect(),
    )
}

/// One stack at a time: the realtime one needs the machine's two cores for its 1 ms deadlines.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn a_lead_through_taught_from_the_simulated_hand_replays_within_1_mm() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, _) = unstuck_e2e::place("tch", "f");
    let file = dir.join("taught.toml");
    let file_arg = file.to_string_lossy().into_owned();
    let (out, json, run_dir) = unstuck_e2e::run_unstuck(
        "tch",
        "t",
        &[
            "--scenario",
            "teach-demo",
            "--no-record",
            "--teach",
            &file_arg,
        ],
    );
    assert!(out.status.success(), "{}", explain(&out, &run_dir));
    let s = json.expect("summary");
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(s["safe_stops"], 0);
    // The whole run in admittance: one switch, the requested one at tick 0.
    assert_eq!(s["mode_switches"], 1, "{}", s["events"]);

    // One waypoint per mark, each where the hand rested: the grip point (the flange at q0,
    // gripped at 0.05 s) plus the guide's waypoint offset, less the sag of the arm on the hand's
    // spring (7–8 mm measured; at most 13 mm, the scenario's comment) and what the flange lags.
    let d = demo();
    let marks = floats(&d["marks"]);
    let offsets = d["guides"].as_array().expect("guides")[0]["waypoints"].clone();
    let offsets: Vec<Vec<f64>> = offsets
        .as_array()
        .expect("waypoints")
        .iter()
        .map(floats)
        .collect();
    let (q0, goals, tfs) = taught(&file);
    assert_eq!(goals.len(), marks.len(), "one waypoint per mark");
    let panda = ArmModel::panda().expect("model");
    let grip = panda.ee_pose(&JointVec::from(q0)).translation.vector;
    for (k, q) in goals.iter().enumerate() {
        let p = panda.ee_pose(&JointVec::from(*q)).translation.vector;
        let mm = 1e3
            * (0..3)
                .map(|i| (p[i] - grip[i] - offsets[k][i]).powi(2))
                .sum::<f64>()
                .sqrt();
        eprintln!(
            "waypoint {}: {mm:.1} mm from where the hand rested, tf {} s",
            k + 1,
            tfs[k]
        );
        assert!(
            mm < 25.0,
            "waypoint {}: {mm:.1} mm from the hand's rest",
            k + 1
        );
    }
    // Each motion's duration is the taught time (from one mark to the next), rounded up.
    let mut prev = 0.0;
    for (k, &m) in marks.iter().enumerate() {
        assert!(
            tfs[k] >= m - prev && tfs[k] < m - prev + 0.15,
            "tf {k}: {} for {}",
            tfs[k],
            m - prev
        );
        prev = m;
    }

    // Replayed: every waypoint reached within 1 mm at its T_F, one after the other.
    let (out, json, run_dir) =
        unstuck_e2e::run_unstuck("tch", "r", &["--scenario", &file_arg, "--no-record"]);
    assert!(out.status.success(), "{}", explain(&out, &run_dir));
    let s = json.expect("summary");
    assert_eq!(s["status"], "completed");
    let seq = &s["sequence"];
    let reached = seq["goals"].as_array().expect("per-goal report");
    assert_eq!(reached.len(), goals.len());
    let mut t_f = 0.0;
    for (k, g) in reached.iter().enumerate() {
        t_f += tfs[k];
        let mm = g["error_mm"].as_f64().expect("error_mm");
        eprintln!(
            "replay goal {}: {} at T_F {} s, {mm:.3} mm, {} deg",
            g["id"], g["outcome"], g["t_f"], g["error_deg"]
        );
        assert_eq!(g["outcome"], "reached", "{g}");
        assert!(mm <= 1.0, "{g}");
        assert!((g["t_f"].as_f64().expect("t_f") - t_f).abs() < 1e-9, "{g}");
    }
    assert_eq!(s["limit_violations"], 0);
}

/// `unstuck teach` attached to a running (realtime) stack keeps what `unstuck mark` marks, and
/// writes it when the stack ends; a mark nobody listens to is an error.
#[test]
fn unstuck_mark_on_a_running_stack_makes_a_waypoint_for_unstuck_teach() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, ns) = unstuck_e2e::place("tch", "m");
    let scenario = dir.join("hold.toml");
    std::fs::write(
        &scenario,
        "name = \"hold\"\ngoal = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\ntf = 5.0\nnullspace = false\n",
    )
    .expect("scenario");
    let nobody = unstuck_e2e::bin("unstuck")
        .args(["mark", "--namespace", &ns])
        .output()
        .expect("mark");
    assert_eq!(nobody.status.code(), Some(1), "{nobody:?}");
    assert!(String::from_utf8_lossy(&nobody.stderr).contains("no `unstuck teach`"));

    let mut stack = unstuck_e2e::bin("unstuck")
        .args(["run", "--clock", "realtime", "--no-record", "--scenario"])
        .arg(&scenario)
        .args(["--namespace", &ns, "--out"])
        .arg(dir.join("run"))
        .stdout(Stdio::null())
        .spawn()
        .expect("unstuck run starts");
    let status = wait_for_state(&ns, 100);
    let file = dir.join("marked.toml");
    let mut teach = unstuck_e2e::bin("unstuck")
        .args(["teach", "--namespace", &ns, "--out"])
        .arg(&file)
        .stdout(Stdio::piped())
        .spawn()
        .expect("unstuck teach starts");
    let mut lines = BufReader::new(teach.stdout.take().expect("stdout")).lines();
    let first = lines.next().expect("a line").expect("text");
    assert!(first.starts_with("teaching in namespace"), "{first}");
    let bad = unstuck_e2e::bin("unstuck")
        .args(["mark", "--namespace", &ns, "--name", "two\nlines"])
        .output()
        .expect("mark");
    assert_eq!(bad.status.code(), Some(2), "{bad:?}");
    assert!(String::from_utf8_lossy(&bad.stderr).starts_with("error: --name: "));
    let mark = unstuck_e2e::bin("unstuck")
        .args(["mark", "--namespace", &ns, "--name", "here"])
        .output()
        .expect("mark");
    assert!(mark.status.success(), "{mark:?}");
    let said = lines.next().expect("a waypoint line").expect("text");
    assert!(said.starts_with("waypoint 1 (mark \"here\")"), "{said}");
    assert!(stack.wait().expect("the run ends").success());
    let deadline = Instant::now() + Duration::from_secs(10);
    let ended = loop {
        if let Some(s) = teach.try_wait().expect("teach") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "unstuck teach did not end with the stack"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(ended.success(), "{rest:?}");
    // The arm held its start: the one waypoint is there.
    let (q0, goals, _) = taught(&file);
    assert_eq!(goals.len(), 1);
    let at_start: Vec<f64> = status["state"]["q"]
        .as_array()
        .expect("q")
        .iter()
        .map(|v: &Value| v.as_f64().expect("q"))
        .collect();
    for i in 0..NJ {
        assert!((goals[0][i] - at_start[i]).abs() < 0.01 && (q0[i] - at_start[i]).abs() < 0.01);
    }
}
