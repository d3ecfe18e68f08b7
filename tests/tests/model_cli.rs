//! `unstuck model` as a user runs it: the real binary, its stdout, stderr and exit code.

use std::process::Output;

fn unstuck(args: &[&str]) -> Output {
    unstuck_e2e::bin("unstuck")
        .args(args)
        .output()
        .expect("the unstuck binary starts")
}

#[test]
fn model_json_has_the_contract_fields() {
    let out = unstuck(&[
        "model",
        "--q",
        "0,-0.79,0,-2.36,0,1.57,0",
        "--dq",
        "0.1,0,0,0,0,0,0",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["position"].as_array().map(Vec::len), Some(3));
    assert_eq!(v["rotation"].as_array().map(Vec::len), Some(3));
    let jac = v["jacobian"].as_array().expect("jacobian");
    assert_eq!(jac.len(), 6);
    assert!(jac.iter().all(|r| r.as_array().map(Vec::len) == Some(7)));
    let ns: Vec<f64> = v["nullspace"]
        .as_array()
        .expect("nullspace")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    assert_eq!(ns.len(), 7);
    assert!((ns.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    // J n = 0, computed here from the printed numbers.
    for row in jac {
        let r: Vec<f64> = row
            .as_array()
            .expect("row")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        assert!(r.iter().zip(&ns).map(|(a, b)| a * b).sum::<f64>().abs() < 1e-9);
    }
    assert_eq!(v["mass_matrix"].as_array().map(Vec::len), Some(7));
    assert_eq!(v["gravity"].as_array().map(Vec::len), Some(7));
    assert_eq!(v["coriolis"].as_array().map(Vec::len), Some(7));
}

#[test]
fn model_human_output() {
    let out = unstuck(&["model", "--q", "0,-0.79,0,-2.36,0,1.57,0"]);
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("end effector [m]"), "{s}");
    assert!(s.contains("mass matrix"), "{s}");
}

fn rejects(args: &[&str], expected: &str) {
    let out = unstuck(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains(expected), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn model_rejects_bad_q() {
    rejects(
        &["model", "--q", "0,-0.79,0,-2.36,0,1.57"],
        "--q: expected 7 comma-separated numbers (rad), got 6",
    );
    rejects(
        &["model", "--q", "0,-0.79,NaN,-2.36,0,1.57,0"],
        "--q: entry 3 is NaN",
    );
    rejects(
        &["model", "--q", "0,-0.79,0,-2.36,0,1.57,3.0"],
        "--q: joint 7 q = 3 rad is outside [-2.8973, 2.8973] rad",
    );
    rejects(
        &[
            "model",
            "--q",
            "0,-0.79,0,-2.36,0,1.57,0",
            "--dq",
            "0,0,0,0,0,0,9",
        ],
        "--dq: joint 7 dq = 9 rad/s is outside [-2.61, 2.61]",
    );
}
