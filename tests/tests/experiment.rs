//! `unstuck experiment` end to end (issue 11): `all` on the shortened settings (`--quick`: exp1
//! over 3 s, exp2 on one trajectory, exp3 without the paper-sine run, exp4 over its first third;
//! `--repeats 1`) runs once, real stacks in lockstep two at a time, and each test checks one
//! experiment's files and the ordering the paper reports; then bad input.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

use serde_json::Value;
use unstuck_e2e::{bin, f64s, place};

/// The one `unstuck experiment all --quick` run the tests share: its directory and output.
fn all() -> &'static (PathBuf, Output) {
    static RUN: OnceLock<(PathBuf, Output)> = OnceLock::new();
    RUN.get_or_init(|| {
        let (dir, _) = place("xp", "all");
        let out = bin("unstuck")
            .args([
                "experiment",
                "all",
                "--quick",
                "--repeats",
                "1",
                "--jobs",
                "2",
            ])
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("unstuck experiment starts");
        (dir, out)
    })
}

fn results(exp: &str) -> (PathBuf, Value) {
    let (dir, out) = all();
    assert!(
        out.status.success(),
        "unstuck experiment all failed: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let d = dir.join(exp);
    for f in ["results.json", "table.md"] {
        assert!(d.join(f).is_file(), "{exp}/{f} missing");
    }
    let text = std::fs::read_to_string(d.join("results.json")).expect("results.json");
    (
        d,
        serde_json::from_str(&text).expect("results.json is JSON"),
    )
}

fn png(dir: &Path, file: &str) {
    let bytes = std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    assert!(
        bytes.len() > 10_000 && bytes.starts_with(b"\x89PNG"),
        "{file} is not a drawn PNG"
    );
}

fn claim_holds(r: &Value, k: usize) -> bool {
    r["claims"][k]["holds"].as_bool().expect("claims[k].holds")
}

#[test]
fn exp1_drift_grows_with_the_nullspace_sampling_period() {
    let (d, r) = results("exp1");
    assert_eq!(r["periods_ms"], serde_json::json!([1, 2, 5, 10]));
    let max = f64s(&r["max_position_drift_mm"]);
    let fin = f64s(&r["final_position_drift_mm"]);
    let rot = f64s(&r["max_orientation_drift_deg"]);
    assert!(fin.len() == 4 && rot.len() == 4);
    // The drift accumulates with the period: where the end effector ends. (The largest
    // distance on the way also holds the oscillation within each sine period, about the same at
    // 1 and 2 ms.)
    for w in fin.windows(2) {
        assert!(w[1] > w[0], "drift does not grow with the period: {fin:?}");
    }
    assert!(max[3] > max[2] && max[2] > max[0], "{max:?}");
    // The null-space motion runs the whole motion (the bug of issue 11: one sine period, then
    // nothing): at 10 ms the drift keeps growing to the end, so the final drift is most of
    // the largest, and over 3 s it is several mm.
    assert!(max[3] > 3.0, "10 ms drifts only {} mm over 3 s", max[3]);
    assert!(fin[3] > 0.8 * max[3], "final {} of max {}", fin[3], max[3]);
    assert!(claim_holds(&r, 0));
    png(&d, "fig3_ee_position.png");
    png(&d, "fig4_ee_orientation.png");
    let table = std::fs::read_to_string(d.join("table.md")).expect("table.md");
    assert!(table.contains("| 10 ms |"), "{table}");
}

#[test]
fn exp2_table_one_open_loop_with_nullspace_is_worst() {
    let (d, r) = results("exp2");
    let rows = r["rows"].as_array().expect("rows");
    let case = |name: &str| {
        rows.iter()
            .find(|c| c["case"] == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    };
    let mean = |name: &str| case(name)["mean_mm"].as_f64().expect("mean_mm");
    for name in ["CL-NS", "CL", "OL-NS", "OL"] {
        let c = case(name);
        assert!(c["std_mm"].is_number(), "{c}");
        let runs = c["runs"].as_array().expect("runs");
        assert_eq!(
            runs.len(),
            1,
            "--quick --repeats 1: one trajectory, one repeat"
        );
        for k in ["trajectory", "repeat", "error_mm"] {
            assert!(runs[0][k].is_number(), "{k}: {}", runs[0]);
        }
        assert_eq!(f64s(&runs[0]["final_q"]).len(), 7);
        assert_eq!(f64s(&runs[0]["goal_q"]).len(), 7);
        assert!(c["paper_mean_mm"].is_number());
    }
    // OL-NS worst (the paper: 5.97 mm against 1.43, 0.48, 1.18).
    for other in ["CL-NS", "CL", "OL"] {
        assert!(
            mean("OL-NS") > mean(other),
            "OL-NS {} not above {other} {}",
            mean("OL-NS"),
            mean(other)
        );
    }
    let table = std::fs::read_to_string(d.join("table.md")).expect("table.md");
    assert!(
        table.contains(
            "| paper: mean ± std | 1.43 ± 0.78 | 0.48 ± 0.25 | 5.97 ± 0.39 | 1.18 ± 0.11 |"
        ),
        "{table}"
    );
}

/// The paper's CL < OL without null-space motion: the real robot's internal controller does not
/// track the reference perfectly, and only the closed loop corrects it. Needs the simulator's
/// tracking error, noise and friction at plausible sizes (issue 11, the calibration).
#[test]
fn exp2_closed_loop_beats_open_loop_without_nullspace() {
    let (_, r) = results("exp2");
    let mean = |name: &str| {
        r["rows"]
            .as_array()
            .and_then(|rows| rows.iter().find(|c| c["case"] == name))
            .and_then(|c| c["mean_mm"].as_f64())
            .unwrap_or_else(|| panic!("no {name}"))
    };
    assert!(
        mean("CL") < mean("OL"),
        "CL {} OL {}",
        mean("CL"),
        mean("OL")
    );
    assert!(mean("CL-NS") < mean("OL-NS"));
    assert!(claim_holds(&r, 0));
}

#[test]
fn exp3_joint3_is_still_without_nullspace_motion_and_moves_with_it() {
    let (d, r) = results("exp3");
    let with = f64s(&r["with_nullspace"]["stiction_exposure"]);
    let without = f64s(&r["without_nullspace"]["stiction_exposure"]);
    assert!(
        without[2] >= 0.9,
        "joint 3 still only {:.3} without",
        without[2]
    );
    assert!(with[2] <= 0.05, "joint 3 still {:.3} with", with[2]);
    for k in ["with_nullspace", "without_nullspace"] {
        assert_eq!(r[k]["status"], "completed", "{k}: {}", r[k]["status"]);
        assert!(r[k]["final_position_error_mm"].as_f64().expect("error") < 1.0);
    }
    for f in [
        "fig5_joint_velocities.png",
        "fig6_ee_position.png",
        "fig7_ee_orientation.png",
    ] {
        png(&d, f);
    }
}

#[test]
fn exp4_writes_the_dispersion_of_every_run() {
    let (d, r) = results("exp4");
    assert_eq!(r["joint"], 3);
    let bins = r["bins"].as_array().expect("bins");
    assert!(bins.len() >= 10, "{} bins", bins.len());
    for b in bins {
        assert!(
            b["dq_center"].is_number() && b["samples"].is_number(),
            "{b}"
        );
    }
    let samples: u64 = bins.iter().filter_map(|b| b["samples"].as_u64()).sum();
    assert!(samples > 1000, "{samples} samples");
    assert!(r["with_nullspace"]["bins"].is_array());
    png(&d, "fig8_friction_dispersion.png");
    for k in [
        "sigma_near_zero_nm",
        "sigma_elsewhere_nm",
        "sigma_all_nm",
        "near_zero_share",
    ] {
        assert!(r[k].is_number(), "{k}: {}", r[k]);
        assert!(r["with_nullspace"][k].is_number(), "with_nullspace.{k}");
    }
}

/// The paper's conclusion: null-space motion that keeps a joint moving reduces its friction-
/// torque dispersion. Experiment 3's joint 3, which only null-space motion moves: fewer samples
/// near zero velocity and a smaller σ over all of them than without null-space motion.
#[test]
fn exp4_nullspace_motion_reduces_the_dispersion() {
    let (_, r) = results("exp4");
    let g = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    let (with, without) = (&r["with_nullspace"], &r["without_nullspace"]);
    assert!(
        g(with, "near_zero_share") < g(without, "near_zero_share"),
        "near zero: {} with, {} without",
        g(with, "near_zero_share"),
        g(without, "near_zero_share")
    );
    assert!(
        g(with, "sigma_all_nm") < g(without, "sigma_all_nm"),
        "σ: {} with, {} without",
        g(with, "sigma_all_nm"),
        g(without, "sigma_all_nm")
    );
    assert!(claim_holds(&r, 1));
}

/// Fig. 8's ordering in the lead-through (the default supervisor holds the hand until it lets go):
/// σ(τ̂_fric) of joint 3 near zero velocity above σ elsewhere (the paper: 0.13 against 0.03 Nm).
#[test]
fn exp4_friction_dispersion_is_larger_near_zero_velocity() {
    let (_, r) = results("exp4");
    let near = r["sigma_near_zero_nm"]
        .as_f64()
        .expect("sigma_near_zero_nm");
    let elsewhere = r["sigma_elsewhere_nm"]
        .as_f64()
        .expect("sigma_elsewhere_nm");
    assert!(
        near > elsewhere,
        "σ near zero {near} Nm is not above σ elsewhere {elsewhere} Nm ({})",
        r["leadthrough"]
    );
}

#[test]
fn all_writes_a_report_beside_the_paper() {
    let (dir, out) = all();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    for s in [
        "Table I",
        "1.43 ± 0.78",
        "holds",
        "](exp1/fig3_ee_position.png)",
        "](exp3/fig5_joint_velocities.png)",
        "](exp4/fig8_friction_dispersion.png)",
    ] {
        assert!(report.contains(s), "report.md lacks '{s}'");
    }
    // Progress: plain lines when stderr is not a terminal.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("exp2 4/4 "), "{err}");
    assert!(!err.contains('\r'));
}

/// One line on stderr, exit 2, nothing written.
fn refused(args: &[&str], out_dir: &Path, names: &str) {
    let out = bin("unstuck")
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out_dir)
        .output()
        .expect("unstuck starts");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(names), "{args:?}: {err}");
}

#[test]
fn bad_input_is_refused_in_one_line_before_anything_runs() {
    let (dir, _) = place("xp", "bad");
    let out = dir.join("out");
    refused(
        &["exp5"],
        &out,
        "experiment: 'exp5' is not an experiment; accepted: exp1, exp2, exp3, exp4, all",
    );
    refused(&[], &out, "experiment: none given; accepted: exp1");
    refused(&["exp2", "--repeats", "0"], &out, "--repeats: '0'");
    refused(&["all", "--jobs", "0"], &out, "--jobs: '0'");
    refused(
        &["exp1", "--clock", "fast"],
        &out,
        "--clock: 'fast' is not a clock; accepted: lockstep",
    );
    assert!(!out.exists(), "a refused command created {}", out.display());
    // An --out that cannot be created (below a file).
    let file = dir.join("a-file");
    std::fs::write(&file, "").expect("file");
    refused(&["exp1"], &file.join("sub"), "--out: ");
}

#[test]
fn a_failed_run_leaves_no_results_that_look_complete() {
    let (dir, _) = place("xp", "fail");
    // The service binaries are not where the child runs look for them: every case fails.
    let out = bin("unstuck")
        .args(["experiment", "exp3", "--quick"])
        .arg("--out")
        .arg(&dir)
        .env("UNSTUCK_BIN_DIR", dir.join("no-binaries-here"))
        .output()
        .expect("unstuck starts");
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!dir.join("exp3/results.json").exists());
    assert!(!dir.join("report.md").exists());
}
