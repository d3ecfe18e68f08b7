//! `unstuck goal` and `unstuck status` against a namespace where nothing runs, and against the
//! real `unstuck-planner` binary.

use std::process::{Child, Command, Output, Stdio};

const CLI: &str = env!("CARGO_BIN_EXE_unstuck");

/// The `unstuck-planner` binary beside the CLI in the target directory; None (the test is
/// skipped, said on stderr) where it is not built.
fn planner_bin() -> Option<std::path::PathBuf> {
    let mut p = std::path::PathBuf::from(CLI);
    p.set_file_name("unstuck-planner");
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} not built", p.display());
        None
    }
}

/// `unstuck status --namespace <ns> EXTRA`, run to its end.
fn status(ns: &str, extra: &[&str]) -> Output {
    Command::new(CLI)
        .args(["status", "--namespace", ns])
        .args(extra)
        .output()
        .expect("runs")
}

/// Ends `planner` with SIGTERM and waits for it.
fn stop(mut planner: Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &planner.id().to_string()])
        .status();
    let _ = planner.wait();
}

/// `unstuck goal` exited 0 and printed that the goal was accepted.
fn assert_accepted(out: &Output) {
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("accepted"));
}

/// `unstuck goal --qf <qf> --tf <tf> --namespace <ns>`, run to its end.
fn goal(qf: &str, tf: &str, ns: &str) -> Output {
    Command::new(CLI)
        .args(["goal", "--qf", qf, "--tf", tf, "--namespace", ns])
        .output()
        .expect("runs")
}

#[test]
fn nothing_running_is_exit_1() {
    let ns = unstuck_testkit::namespace("none");
    let out = goal("0,0,0,-1,0,1,0", "3", &ns);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.trim(),
        format!("error: no planner is running in namespace {ns}")
    );
    let out = status(&ns, &[]);
    assert_eq!(out.status.code(), Some(1));
    let out = goal("0,0,0,1,0,1,0", "3", &ns);
    assert_eq!(out.status.code(), Some(2), "bad --qf");
}

#[test]
fn goal_and_status_with_a_planner() {
    let Some(bin) = planner_bin() else {
        return;
    };
    let ns = unstuck_testkit::namespace("gs");
    let planner = Command::new(&bin)
        .args(["--namespace", &ns])
        .stderr(Stdio::null())
        .spawn()
        .expect("planner starts");
    let ok = goal("0,0,0,-1,0,1,0", "3", &ns);
    let rejected = goal("0,0,0,-1,0,1,0", "0.01", &ns);
    let status = status(&ns, &["--json"]);
    stop(planner);

    assert_accepted(&ok);
    assert_eq!(rejected.status.code(), Some(2));
    let line = String::from_utf8_lossy(&rejected.stdout);
    assert!(
        line.contains("rejected: goal.t_f = 0.01 s must be after"),
        "{line}"
    );
    assert_eq!(status.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&status.stdout).expect("json");
    assert_eq!(v["planner"]["state"], "pending");
    assert_eq!(v["planner"]["arm"], "panda");
    assert!(v["state"].is_null());
}

#[test]
fn goals_are_checked_for_the_running_planners_arm() {
    let Some(bin) = planner_bin() else {
        return;
    };
    // An FR3 planner: joint 6 at 4.0 rad is inside the FR3's range, above the Panda's.
    let ns = unstuck_testkit::namespace("fr3");
    let config = std::env::temp_dir().join(format!("unstuck-goal-{ns}.toml"));
    std::fs::write(&config, "[stack]\narm = \"fr3\"\n").expect("config");
    let planner = Command::new(&bin)
        .args(["--namespace", &ns, "--config"])
        .arg(&config)
        .stderr(Stdio::null())
        .spawn()
        .expect("planner starts");
    let high6 = "0,-0.79,0,-2.36,0,4.0,0";
    let fr3 = goal(high6, "3", &ns);
    // Joint 6 at 0.2 rad: a Panda's, below the FR3's range; refused here, nothing sent.
    let low6 = goal("0,-0.79,0,-2.36,0,0.2,0", "3", &ns);
    let status = status(&ns, &[]);
    stop(planner);
    let _ = std::fs::remove_file(&config);

    assert_accepted(&fr3);
    assert_eq!(low6.status.code(), Some(2));
    let err = String::from_utf8_lossy(&low6.stderr);
    assert!(
        err.trim()
            .starts_with("error: --qf: joint 6 q = 0.2 rad is outside [0.5445")
            && err.trim().ends_with("(the running stack's arm, fr3)"),
        "{err}"
    );
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(text.contains("planner:    pending (fr3)"), "{text}");
}
