//! Null-space motion as a user measures it: `unstuck bench nullspace` runs the real stack
//! (lockstep) on the default scenario in every case (the paper's sine and the sustained profile,
//! open and closed loop, the goal fixed or following the self-motion manifold, and the references
//! without null-space motion), and the default (sustained, self-motion) must keep every movable
//! joint moving, end on the goal, and deviate from the motion without null-space motion at most
//! half as much as the paper's closed loop.

use serde_json::Value;
use unstuck_e2e::{bin, f64s, place};

fn case<'a>(cases: &'a [Value], name: &str) -> &'a Value {
    cases
        .iter()
        .find(|c| c["case"] == name)
        .unwrap_or_else(|| panic!("no case {name}"))
}

#[test]
fn sustained_profile_keeps_movable_joints_moving_and_the_closed_loop_leaves_it_alone() {
    let (dir, _) = place("n", "bench");
    let out = bin("unstuck")
        .args([
            "bench",
            "nullspace",
            "--scenario",
            "exp3-joint3-still",
            "--json",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("unstuck bench nullspace starts");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("JSON report");
    let cases = report["scenarios"][0]["cases"]
        .as_array()
        .expect("cases")
        .clone();
    assert_eq!(cases.len(), 8);
    let new = case(&cases, "closed sustained self-motion");
    let old = case(&cases, "closed paper fixed");
    for c in [new, old] {
        assert_eq!(c["status"], "completed", "{c}");
        assert_eq!(c["limit_violations"], 0, "{c}");
        assert_eq!(c["reflexes"], 0, "{c}");
    }
    // Every joint the null space can move most of the time is still at most 2 % of the
    // motion's interior. (Measured 1.65 %, joint 2: movable 68 % of the time, weak at the
    // start, it yields to joint 5, which the MPC carries against the null space and which
    // crossed 0 once before it did, 2.02 %; the joints movable at start and goal 0.00 %.)
    let exposure = f64s(&new["stiction_exposure"]);
    let movable = f64s(&new["movable_share"]);
    for i in 0..7 {
        if movable[i] >= 0.5 {
            assert!(
                exposure[i] <= 0.02,
                "joint {} still {:.2} % (movable {:.0} % of the time)",
                i + 1,
                100.0 * exposure[i],
                100.0 * movable[i]
            );
        }
    }
    assert!(movable.iter().filter(|&&m| m >= 0.5).count() >= 3);
    // The paper's profile leaves a joint still longer (the sine's slow zero crossings).
    let worst = |c: &Value| {
        f64s(&c["stiction_exposure"])
            .into_iter()
            .fold(0.0, f64::max)
    };
    assert!(
        worst(old) > 2.0 * worst(new),
        "{} vs {}",
        worst(old),
        worst(new)
    );
    // On the goal, and at most half the paper's closed-loop deviation from the motion without
    // null-space motion; the MPC barely changes its motion.
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(f64::NAN);
    assert!(f(new, "final_error_mm") <= 0.5, "{new}");
    assert!(
        f(new, "max_ee_deviation_mm") <= 0.5 * f(old, "max_ee_deviation_mm"),
        "{} mm vs {} mm",
        f(new, "max_ee_deviation_mm"),
        f(old, "max_ee_deviation_mm")
    );
    assert!(f(new, "peak_dq_mpc_diff") < f(old, "peak_dq_mpc_diff"));
    // The references have no null-space motion, hence no deviation from themselves.
    assert_eq!(
        f(case(&cases, "reference closed"), "max_ee_deviation_mm"),
        0.0
    );
}
