//! `unstuck plan --solver` and `unstuck bench plan`: the solver's name in both reports, bad names
//! and ranges refused (exit 2, one line naming the flag), the bench's JSON contract (issue 10).
//! No timing is asserted.

use std::process::{Command, Output};

fn unstuck(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unstuck"))
        .args(args)
        .output()
        .expect("runs")
}

const Q0: &str = "--q0=0,-0.79,0,-2.36,0,1.57,0";
const QF: &str = "--qf=0.5,-0.4,0,-2,0.3,1.9,0.6";

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

fn rejects(args: &[&str], expected: &[&str]) {
    let out = unstuck(args);
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for e in expected {
        assert!(err.contains(e), "{args:?}: {err:?} lacks {e:?}");
    }
}

#[test]
fn plan_names_its_solver() {
    let mut costs = Vec::new();
    for (extra, name) in [
        (None, "active-set"),
        (Some("--solver=active-set"), "active-set"),
        (Some("--solver=clarabel"), "clarabel"),
    ] {
        let mut args = vec!["plan", Q0, QF, "--tf", "5", "--json"];
        args.extend(extra);
        let out = unstuck(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v = json(&out);
        assert_eq!(v["status"], "solved");
        assert_eq!(v["solver"], name);
        costs.push(v["cost"].as_f64().expect("cost"));
    }
    // The same optimum whichever solver.
    let rel = (costs[0] - costs[2]).abs() / costs[2];
    assert!(rel <= 1e-6, "costs {costs:?}");

    let out = unstuck(&["plan", Q0, QF, "--tf", "5", "--solver", "clarabel"]);
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.starts_with("status: solved   solver clarabel "), "{s}");

    // A failure names the solver too (JSON and the error line).
    let far = "--qf=2.5,-0.4,0,-2,0.3,1.9,0.6";
    let out = unstuck(&[
        "plan",
        Q0,
        far,
        "--tf",
        "0.5",
        "--json",
        "--solver=clarabel",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let v = json(&out);
    assert_eq!(
        (v["status"].as_str(), v["solver"].as_str()),
        (Some("infeasible"), Some("clarabel"))
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("(solver clarabel)"), "{err}");
}

#[test]
fn plan_refuses_an_unknown_solver() {
    for bad in ["osqp", "", "Clarabel"] {
        let flag = format!("--solver={bad}");
        rejects(
            &["plan", Q0, QF, "--tf", "5", &flag],
            &["--solver", "\"active-set\"", "\"clarabel\""],
        );
    }
}

#[test]
fn bench_plan_json_has_the_contract_fields() {
    let out = unstuck(&["bench", "plan", "--goals", "2", "--seed", "5", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let replans = v["replans"].as_u64().expect("replans");
    assert!(replans > 0, "{v}");
    assert_eq!(v["default"]["solver"], "active-set");
    assert_eq!(v["clarabel"]["solver"], "clarabel");
    for side in ["default", "clarabel"] {
        for f in ["p50_us", "p99_us", "max_us"] {
            let x = v[side][f]
                .as_f64()
                .unwrap_or_else(|| panic!("{side}.{f}: {v}"));
            assert!(x.is_finite() && x > 0.0, "{side}.{f} = {x}");
        }
        assert!(v[side]["p50_us"].as_f64() <= v[side]["p99_us"].as_f64());
        assert!(v[side]["p99_us"].as_f64() <= v[side]["max_us"].as_f64());
    }
    for f in ["ratio_p99", "ratio_p50"] {
        assert!(v[f].as_f64().is_some_and(f64::is_finite), "{f}: {v}");
    }
    assert_eq!(v["goals"], 2);
    assert!(v["status_disagreements"].as_u64().is_some());
}

#[test]
fn bench_plan_is_deterministic_in_its_replans_and_human_readable() {
    let a = json(&unstuck(&[
        "bench",
        "plan",
        "--goals=1",
        "--seed=9",
        "--json",
    ]));
    let b = json(&unstuck(&[
        "bench",
        "plan",
        "--goals=1",
        "--seed=9",
        "--json",
    ]));
    assert_eq!(a["replans"], b["replans"]);
    assert_eq!(a["redrawn_goals"], b["redrawn_goals"]);
    let out = unstuck(&["bench", "plan", "--goals=1", "--seed=9", "--metaperiod=0.5"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    for w in [
        "bench plan: ",
        "active-set",
        "clarabel",
        "at p99",
        "status disagreements",
    ] {
        assert!(s.contains(w), "{s}");
    }
}

#[test]
fn bench_plan_refuses_bad_ranges() {
    rejects(&["bench", "plan", "--goals=0"], &["--goals", "[1, 100000]"]);
    for m in ["0", "-0.1", "0.0005", "20", "NaN"] {
        let flag = format!("--metaperiod={m}");
        rejects(
            &["bench", "plan", &flag],
            &["--metaperiod", "[0.001, 10] s"],
        );
    }
    // clap's own refusal of a non-number also names the flag, with status 2.
    let out = unstuck(&["bench", "plan", "--goals=many"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("'--goals <N>'"));
}
