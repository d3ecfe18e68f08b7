//! Lead-through with the default supervisor (ARCHITECTURE §6.1, the paper's Experiment 4 and
//! issue 22): the simulated hand grips the end effector and guides it; the supervisor enters the
//! torque admittance mode once on the person's torque (τ_ext less the estimated offset), stays
//! in it while the hand moves the arm however gently and through short hesitations, and hands
//! the arm back within 0.5 s of the release with the arm at rest (the end effector moves less
//! than 1 mm between the release and the hand-over); the MPC then reaches the goal by T_F.
//! The shipped `exp4-leadthrough` also shows the friction dispersion of Fig. 8.

use std::path::Path;

use serde_json::Value;
use unstuck_e2e::explain;

/// The exp4-leadthrough guide's window in the scenario file (grip at 0.3 s, released at 14.9 s).
const GUIDE: (f64, f64) = (0.3, 14.9);

/// The number of reversals of joint 3's measured velocity within the guide, with |q̇₃| reaching
/// 0.05 rad/s between them (turns of the stroke, not sensor noise around zero).
fn reversals(dir: &Path) -> usize {
    let text = std::fs::read_to_string(dir.join("series.csv")).expect("series.csv");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (t, dq3) = (col("time"), col("dq3"));
    let (mut reversals, mut sign) = (0usize, 0.0f64);
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let time: f64 = f[t].parse().expect("time");
        if time < GUIDE.0 || time > GUIDE.1 {
            continue;
        }
        let v: f64 = f[dq3].parse().expect("dq3");
        if v.abs() >= 0.05 {
            if sign != 0.0 && v.signum() != sign {
                reversals += 1;
            }
            sign = v.signum();
        }
    }
    reversals
}

/// Joint 3's `friction_stats.csv` rows of the last report: (samples with |q̇| < 0.02 rad/s,
/// samples elsewhere).
fn joint3_samples(dir: &Path) -> (u64, u64) {
    let text = std::fs::read_to_string(dir.join("friction_stats.csv")).expect("friction_stats");
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let last = rows.iter().map(|r| r[0]).max().expect("a report");
    let (mut near, mut away) = (0, 0);
    for r in rows.iter().filter(|r| r[0] == last && r[1] == "3") {
        let (lo, hi): (f64, f64) = (r[3].parse().expect("lo"), r[4].parse().expect("hi"));
        let count: u64 = r[5].parse().expect("count");
        if lo >= -0.02 && hi <= 0.02 {
            near += count;
        } else {
            away += count;
        }
    }
    (near, away)
}

/// Runs `scenario` with the default config and checks what issue 22 asks of a lead-through:
/// completed (the goal reached by T_F), safe, exactly one entry into admittance and one exit,
/// the hand-over at most 0.5 s after the release, under 1 mm of end-effector drift between
/// them, and at least `share` of the guide in admittance. Returns the run directory.
fn holds_the_hand(tag: &str, scenario: &str, share: f64) -> std::path::PathBuf {
    let (out, json, dir) =
        unstuck_e2e::run_unstuck("lt", tag, &["--scenario", scenario, "--no-record"]);
    assert!(out.status.success(), "{}", explain(&out, &dir));
    let s = json.expect("summary");
    let why = || format!("{scenario}: {}", explain(&out, &dir));
    assert_eq!(s["status"], "completed", "{}", why());
    assert_eq!(s["limit_violations"], 0, "{}", why());
    assert_eq!(s["reflexes"], 0, "{}", why());
    assert_eq!(s["safe_stops"], 0, "{}", why());
    assert_eq!(s["mode_switches"], 2, "{}", why());
    let l = &s["leadthrough"];
    let f = |k: &str| {
        l[k].as_f64()
            .unwrap_or_else(|| panic!("leadthrough.{k}: {l}"))
    };
    eprintln!(
        "{scenario}: {} in admittance ({:.1} % of the guide), hand-over {:+.3} s after the \
         release, drift {:.3} mm",
        f("admittance_s"),
        100.0 * f("admittance_share_of_guides"),
        f("handover_after_release_s"),
        f("drift_after_release_mm")
    );
    assert_eq!(
        (&l["entries"], &l["exits"]),
        (&Value::from(1), &Value::from(1))
    );
    let handover = f("handover_after_release_s");
    assert!(
        (-0.2..=0.5).contains(&handover),
        "hand-over {handover:+.3} s after the release: {}",
        why()
    );
    let drift = f("drift_after_release_mm");
    assert!(
        drift < 1.0,
        "drift {drift:.3} mm after the release: {}",
        why()
    );
    let held = f("admittance_share_of_guides");
    assert!(
        held >= share,
        "{:.1} % of the guide in admittance",
        100.0 * held
    );
    dir
}

/// The shipped lead-through (the paper's Experiment 4) with the default supervisor: one entry,
/// one exit, the guide spent in admittance, and joint 3 turned through zero velocity again and
/// again with friction samples near zero velocity and away from it (Fig. 8).
#[test]
fn the_shipped_leadthrough_holds_the_hand_and_hands_back_at_the_release() {
    let dir = holds_the_hand("d", "exp4-leadthrough", 0.95);
    let reversals = reversals(&dir);
    eprintln!("joint 3 reversals {reversals}");
    assert!(reversals >= 6, "joint 3 turned {reversals} times");
    let (near, away) = joint3_samples(&dir);
    eprintln!("joint 3 friction samples: {near} near zero velocity, {away} elsewhere");
    assert!(near > 500 && away > 5000, "near {near}, elsewhere {away}");
}

/// A hand pulling with 5 N through a loose grip, under the old 4 Nm enter threshold (against
/// the trajectory mode it never entered): the offset-cancelled torque enters once, and the arm
/// moved gently with less than the exit threshold stays in admittance until the release.
#[test]
fn a_gentle_hand_enters_once_and_stays_until_it_lets_go() {
    holds_the_hand("g", "leadthrough-gentle", 0.8);
}

/// A hand that hesitates 0.2-0.3 s at every turn without letting go (4 switches with the torque
/// exit alone): one entry, one exit.
#[test]
fn a_hand_that_pauses_without_letting_go_stays_in_admittance() {
    holds_the_hand("p", "leadthrough-pause", 0.9);
}
