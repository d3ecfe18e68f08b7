//! The real `unstuck-planner` binary: it answers goals before any state exists (accepted, to be
//! planned from the first state) and refuses a bad one with the reason; SIGTERM ends it with 0;
//! a bad config is one line naming the field, exit 2.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use unstuck_msgs::{GoalStatus, PlannerState, PlannerStatus, NJ, NO_TICK};
use unstuck_runtime::Ipc;
use unstuck_testkit::build;

const BIN: &str = env!("CARGO_BIN_EXE_unstuck-planner");

#[test]
fn answers_goals_before_any_state_and_stops_on_sigterm() {
    let ns = unstuck_testkit::namespace("bin");
    let ipc = Ipc::new("tester", &ns).expect("node");
    let status = ipc.subscriber::<PlannerStatus>().expect("status");
    let child = Command::new(BIN)
        .args(["--namespace", &ns])
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let goals = ipc.goal_client().expect("client");
    let q_f = [0.3, -0.6, 0.0, -2.1, 0.0, 1.8, 0.3];
    let goal = build::goal_request(1).q_f(q_f).t_f(3.0);
    let r = goals
        .request(&goal.build(), Duration::from_secs(60))
        .expect("request")
        .expect("the planner answers");
    assert_eq!(
        r.goal_status().unwrap(),
        GoalStatus::Accepted,
        "{}",
        r.reason
    );
    assert_eq!(r.now, 0.0);

    let bad = goal.id(2).with(|g| g.q_f[1] = f64::NAN).build();
    let r = goals
        .request(&bad, Duration::from_secs(60))
        .expect("request")
        .expect("answer");
    assert_eq!(r.goal_status().unwrap(), GoalStatus::Rejected);
    assert_eq!(r.reason.as_str(), "goal.q_f[2]: NaN is not a finite number");
    let r = goals
        .request(&goal.id(3).t_f(0.05).build(), Duration::from_secs(60))
        .expect("request")
        .expect("answer");
    assert_eq!(r.goal_status().unwrap(), GoalStatus::Rejected);
    assert!(
        r.reason
            .as_str()
            .starts_with("goal.t_f = 0.05 s must be after"),
        "{}",
        r.reason
    );

    // The status says Pending with goal 1 (rejections changed nothing).
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut last = None;
    while Instant::now() < deadline {
        while let Some(s) = status.receive().expect("receive") {
            last = Some(s);
        }
        if last.is_some_and(|s: PlannerStatus| s.goal_id == 1) {
            break;
        }
        let _ = status.wait(Duration::from_millis(100));
    }
    let s = last.expect("a status");
    assert_eq!(s.tick, NO_TICK);
    assert_eq!(s.goal_id, 1);
    assert_eq!(s.goal_q, q_f);
    assert_eq!(s.planner_state().unwrap(), PlannerState::Pending);
    assert_eq!(s.goal_q.len(), NJ);

    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(kill.success());
    let out = child.wait_with_output().expect("exits");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(err.contains("goal accepted"), "{err}");
    assert!(err.contains("goal rejected"), "{err}");
    assert!(err.contains("planner stopping"), "{err}");
}

#[test]
fn bad_config_is_one_line_and_exit_2() {
    let dir = std::env::temp_dir().join(format!("unstuck-planner-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        "[planner]\ndq_margin = [0.5, 0.5, 2.5, 0.5, 0.5, 0.5, 0.5]\n",
    )
    .expect("write");
    let out = Command::new(BIN)
        .args(["--config", path.to_str().unwrap()])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("[planner] dq_margin[2] = 2.5 rad/s is outside"),
        "{err}"
    );

    let out = Command::new(BIN)
        .arg("--print-default-config")
        .output()
        .expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("[stack]") && text.contains("[planner]"),
        "{text}"
    );
    assert!(text.contains("delay = 0.02"), "{text}");
}
