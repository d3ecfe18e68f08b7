//! `unstuck run` as a user runs it: the real binary on the embedded default scenario.

use std::process::Command;

fn unstuck() -> Command {
    unstuck_e2e::bin("unstuck")
}

#[test]
fn default_run_writes_the_summary_fields() {
    let dir = std::env::temp_dir().join(format!("unstuck-e2e-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("summary.json");
    let out = unstuck()
        .args(["run", "--summary"])
        .arg(&path)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("exp3-joint3-still"), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("summary written"))
            .expect("JSON");
    for field in [
        "final_q",
        "goal_q",
        "final_position_error_mm",
        "final_orientation_error_deg",
        "max_abs_dq",
        "limit_violations",
        "stiction_exposure",
        "deadline_misses",
        "ticks",
        "mode_switches",
        "status",
    ] {
        assert!(v.get(field).is_some(), "summary lacks {field}: {v}");
    }
    assert_eq!(v["ticks"], 5500);
    assert_eq!(v["limit_violations"], 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn unknown_scenario_is_one_clear_line() {
    let out = unstuck()
        .args(["run", "--scenario", "no-such-scenario"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--scenario: 'no-such-scenario' is neither a shipped scenario"),
        "{err}"
    );
}
