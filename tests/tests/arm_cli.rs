//! `unstuck model --arm` and `unstuck plan --arm` as a user runs them: the real binary, its
//! stdout, stderr and exit code, for the FR3 beside the Panda.

use std::process::Output;

fn unstuck(args: &[&str]) -> Output {
    unstuck_e2e::bin("unstuck")
        .args(args)
        .output()
        .expect("the unstuck binary starts")
}

/// `unstuck ARGS`, which must succeed (its stderr in the message): its stdout as JSON.
fn succeeded(args: &[&str]) -> serde_json::Value {
    let out = unstuck(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

#[test]
fn model_of_each_arm() {
    // Joint 6 at 0.3 rad is inside the Panda's range and outside the FR3's [0.5445, 4.5169].
    let q = "0,0,0,-1.6,0,0.3,0";
    let v = succeeded(&["model", "--arm", "panda", "--q", q, "--json"]);
    assert_eq!(v["arm"], "panda");
    let out = unstuck(&["model", "--arm", "fr3", "--q", q, "--json"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--q: joint 6 q = 0.3 rad is outside [0.5445, 4.5169] rad"),
        "{err}"
    );
    // Near the ends of its joints 4 and 6 the FR3 is inside its range.
    let v = succeeded(&[
        "model",
        "--arm",
        "fr3",
        "--q",
        "0,0,0,-0.2,0,0.6,0",
        "--json",
    ]);
    assert_eq!(v["arm"], "fr3");
    let out = unstuck(&["model", "--arm", "ur5", "--q", q]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected panda or fr3"));
}

#[test]
fn an_fr3_plan_keeps_its_velocity_bounds_between_knots() {
    let (q0, qf) = ("1.0,0,0,-1.6,0,1.8,0", "2.7,0,0,-1.6,0,1.8,0");
    let v = succeeded(&[
        "plan", "--arm", "fr3", "--q0", q0, "--qf", qf, "--tf", "6", "--json",
    ]);
    assert_eq!(v["arm"], "fr3");
    assert_eq!(
        v["exceeded_between_knots"].as_array().map(Vec::len),
        Some(0)
    );
    // Joint 1's knots never exceed what libfranka allows 0.044 rad before its end:
    // −0.30 + √(12 (2.7501 − 2.7)) = 0.4754 rad/s.
    let dq1: Vec<f64> = v["dq"][0]
        .as_array()
        .expect("dq")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    assert!(dq1.iter().all(|x| x.abs() <= 0.4754), "{dq1:?}");
    // The human report says so.
    let out = unstuck(&["plan", "--arm", "fr3", "--q0", q0, "--qf", qf, "--tf", "6"]);
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains(
            "against the fr3 limits (velocity bounds at each sample's position): none exceeded"
        ),
        "{s}"
    );
    // In 1.2 s joint 1 would arrive faster than the FR3 allows: refused, naming it. The Panda's
    // constant bounds (and a shorter range of motion) have no such bound.
    let out = unstuck(&[
        "plan", "--arm", "fr3", "--q0", q0, "--qf", qf, "--tf", "1.2",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("joint 1 cannot reach its goal in 1.200 s within its velocity limit"),
        "{err}"
    );
}
