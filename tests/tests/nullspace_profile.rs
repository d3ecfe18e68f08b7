//! The `"sustained"` null-space profile in the real stack (lockstep, the simulator's stiction
//! on), on a short motion, the default 5 s one, a slow one (25 s, MPC velocities near
//! 0.02 rad/s) and an 8 s hold (ARCHITECTURE §5.3, issue 22): every joint whose null-space
//! component is at least 0.1 at start and goal stands still (|q̇| < 0.01 rad/s) at most 1 % of
//! [0.1, 0.9] T_F, the end effector ends within 0.5 mm of its goal, and the null-space part of
//! the reference is smooth: its per-tick acceleration |q̇_NS[k+1] − q̇_NS[k]| / 1 ms stays near
//! the profile's bound (0.5 rad/s² per joint, plus the unit vector's own turning), measured from
//! the run's `series.csv`, independently of the shaper. The movable joints are found with the
//! model's null space at the recorded first and last configuration, not from the shaper.

use std::path::Path;

use serde_json::Value;
use unstuck_e2e::{explain, f64s, run_unstuck};
use unstuck_model::{ArmModel, JointVec, NullSpace, NJ};

/// Stack runs one at a time (each starts six processes on a 2-core machine).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// q̇_NS, q (first and last) and the largest per-tick |Δq̇_NS| / 1 ms from `series.csv`.
fn series(dir: &Path) -> ([f64; NJ], [f64; NJ], f64) {
    let text = std::fs::read_to_string(dir.join("series.csv")).expect("series.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: String| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let q: Vec<usize> = (1..=NJ).map(|j| col(format!("q{j}"))).collect();
    let ns: Vec<usize> = (1..=NJ).map(|j| col(format!("dq_ns{j}"))).collect();
    let tick = col("tick".into());
    let (mut first, mut last) = (None, [0.0; NJ]);
    let mut prev: Option<(u64, [f64; NJ])> = None;
    let mut worst: f64 = 0.0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let num = |c: usize| f[c].parse::<f64>().unwrap_or(f64::NAN);
        let k = num(tick) as u64;
        let qs: [f64; NJ] = std::array::from_fn(|i| num(q[i]));
        let v: [f64; NJ] = std::array::from_fn(|i| num(ns[i]));
        first.get_or_insert(qs);
        last = qs;
        if let Some((pk, pv)) = prev {
            if k == pk + 1 {
                for i in 0..NJ {
                    let a = (v[i] - pv[i]).abs() / 1e-3;
                    if a.is_finite() {
                        worst = worst.max(a);
                    }
                }
            }
        }
        prev = Some((k, v));
    }
    (first.expect("rows"), last, worst)
}

fn check(scenario: &str, tag: &str) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, json, dir) = run_unstuck("p", tag, &["--scenario", scenario, "--no-record"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s: Value = json.expect("summary written");
    assert_eq!(s["status"], "completed", "{scenario}: {s}");
    assert_eq!(s["limit_violations"], 0, "{scenario}");
    let err = s["final_position_error_mm"].as_f64().expect("final error");
    assert!(
        err <= 0.5,
        "{scenario}: end effector {err} mm from the goal"
    );
    let exposure = f64s(&s["stiction_exposure"]);
    let (first, last, ddq_ns) = series(&dir);
    let panda = ArmModel::panda().expect("model");
    let movable = |q: &[f64; NJ]| NullSpace::of(&panda.jacobian(&JointVec::from(*q))).basis_vector;
    let (a, b) = (movable(&first), movable(&last));
    let mut kept = 0;
    for i in 0..NJ {
        if a[i].abs() >= 0.1 && b[i].abs() >= 0.1 {
            kept += 1;
            assert!(
                exposure[i] <= 0.01,
                "{scenario}: joint {} (component {:.2} → {:.2}) still {:.2} % of the interior",
                i + 1,
                a[i],
                b[i],
                100.0 * exposure[i]
            );
        }
    }
    assert!(kept >= 3, "{scenario}: {kept} movable joints");
    // The profile bounds each joint's |uᵢ ṡ| by 0.5 rad/s²; s·u̇ (the vector turning as the arm
    // moves) adds a little. The old profile reached 4.4 rad/s².
    assert!(ddq_ns <= 0.8, "{scenario}: |q̈_NS| up to {ddq_ns} rad/s²");
    eprintln!(
        "{scenario}: exposure {:?}, final {err:.3} mm, max |q̈_NS| {ddq_ns:.3} rad/s²",
        exposure
    );
}

#[test]
fn a_short_motion_keeps_every_movable_joint_moving_smoothly() {
    check("reach-3s", "short");
}

#[test]
fn a_slow_motion_keeps_every_movable_joint_moving_smoothly() {
    check("slow-25s", "slow");
}

#[test]
fn an_8_s_hold_keeps_every_movable_joint_moving_smoothly() {
    check("hold-pose", "hold");
}

/// The default 5 s motion, on which joint 2 (component 0.02 at the start) enters the movable
/// set and would force joint 5 across 0: it yields instead.
#[test]
fn the_default_motion_keeps_every_movable_joint_moving_smoothly() {
    check("exp3-joint3-still", "exp3");
}
