//! Experiment 2 (Sec. III-C, Table I): the end-effector position error at the end of the motion
//! (eq. 23) in four cases — closed and open loop, with and without null-space motion — over
//! several trajectories, each run `--repeats` times with a different sensor-noise seed. As in
//! the paper: the sine of eq. (18) with its period T_F, the null-space vector sampled every
//! 1 ms, the goal fixed.

use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};
use unstuck_planner::GoalUpdate;
use unstuck_shaper::NullspaceProfile;

use super::{fmt, mean_std, num, per_joint, Case, Claim, Ctx, Outcome};
use crate::scenario::{LoopMode, Scenario, EQ22_Q0};

/// A point-to-point motion.
pub struct Trajectory {
    pub name: &'static str,
    pub q0: [f64; 7],
    pub goal: [f64; 7],
    pub tf: f64,
}

/// The trajectories: Experiment 3's motion from eq. (22)'s q0, another goal from the same
/// start, and a motion between two other configurations.
pub const TRAJECTORIES: [Trajectory; 3] = [
    Trajectory {
        name: "exp3 motion (eq. 22 start)",
        q0: EQ22_Q0,
        goal: [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6],
        tf: 5.0,
    },
    Trajectory {
        name: "eq. 22 start, other goal",
        q0: EQ22_Q0,
        goal: [-0.5, -0.2, 0.3, -1.7, -0.3, 1.6, -0.4],
        tf: 4.0,
    },
    Trajectory {
        name: "other start and goal",
        q0: [0.4, -0.3, -0.3, -2.0, 0.2, 2.0, 0.5],
        goal: [-0.2, -0.8, 0.2, -2.5, -0.2, 1.6, -0.2],
        tf: 6.0,
    },
];

/// The four cases of Table I: name, loop, null-space motion.
pub const CASES: [(&str, LoopMode, bool); 4] = [
    ("CL-NS", LoopMode::Closed, true),
    ("CL", LoopMode::Closed, false),
    ("OL-NS", LoopMode::Open, true),
    ("OL", LoopMode::Open, false),
];

/// Table I of the paper: mean and standard deviation of the final position error (mm).
pub const PAPER: [(&str, f64, f64); 4] = [
    ("CL-NS", 1.43, 0.78),
    ("CL", 0.48, 0.25),
    ("OL-NS", 5.97, 0.39),
    ("OL", 1.18, 0.11),
];

pub fn run(ctx: &Ctx, dir: &Path) -> Result<Outcome> {
    let base = Scenario::load("exp2-open-loop", &ctx.panda)?;
    let trajectories: &[Trajectory] = if ctx.quick {
        &TRAJECTORIES[..1]
    } else {
        &TRAJECTORIES
    };
    let mut cases = vec![];
    let mut keys = vec![];
    for (c, (case, loop_mode, ns)) in CASES.iter().enumerate() {
        for (k, tr) in trajectories.iter().enumerate() {
            for r in 1..=ctx.repeats {
                let mut s = base.clone();
                s.name = format!("exp2-{}-t{}-r{r}", case.to_lowercase(), k + 1);
                s.q0 = Some(tr.q0);
                s.goal = tr.goal;
                s.goal_pose = None;
                s.tf = tr.tf;
                s.loop_mode = *loop_mode;
                s.nullspace = *ns;
                s.nullspace_profile = NullspaceProfile::Paper;
                s.nullspace_sine_period = None;
                s.nullspace_period = 0.001;
                s.goal_update = GoalUpdate::Fixed;
                s.seed = u64::from(r);
                s.clock = None;
                s.faults.clear();
                s.pushes.clear();
                cases.push(Case {
                    label: format!("{case} t{} r{r}", k + 1),
                    scenario: s,
                    dir: dir
                        .join("runs")
                        .join(format!("{}-t{}-r{r}", case.to_lowercase(), k + 1)),
                    config: None,
                });
                keys.push((c, k, r));
            }
        }
    }
    let ran = ctx.run_cases("exp2", cases)?;
    // The series of 4 × trajectories × repeats runs are large and not needed here.
    for r in &ran {
        let _ = std::fs::remove_file(r.run_dir.join(unstuck_dashboards::SERIES_FILE));
        let _ = std::fs::remove_dir_all(r.run_dir.join("figures"));
    }
    let mut rows = vec![];
    let mut stats = vec![];
    for (c, (case, _, _)) in CASES.iter().enumerate() {
        let mut runs = vec![];
        let mut errors = vec![];
        let mut per_traj = vec![];
        for (k, tr) in trajectories.iter().enumerate() {
            let mut e_k = vec![];
            for (ran, &(cc, kk, r)) in ran.iter().zip(&keys) {
                if cc != c || kk != k {
                    continue;
                }
                let e = num(&ran.summary, "final_position_error_mm");
                errors.push(e);
                e_k.push(e);
                runs.push(json!({
                    "trajectory": k + 1,
                    "repeat": r,
                    "seed": r,
                    "final_q": per_joint(&ran.summary, "final_q"),
                    "goal_q": per_joint(&ran.summary, "goal_q"),
                    "error_mm": e,
                    "error_at_tf_mm": ran.summary["goal_check"]["position_error_mm"],
                    "status": ran.summary["status"],
                    "run_dir": ran.run_dir.display().to_string(),
                }));
            }
            let (m, s) = mean_std(&e_k);
            per_traj.push(json!({"trajectory": k + 1, "name": tr.name, "mean_mm": m, "std_mm": s}));
        }
        let (mean, std) = mean_std(&errors);
        stats.push((mean, std, per_traj.clone()));
        let paper = PAPER[c];
        rows.push(json!({
            "case": case,
            "mean_mm": mean,
            "std_mm": std,
            "paper_mean_mm": paper.1,
            "paper_std_mm": paper.2,
            "per_trajectory": per_traj,
            "runs": runs,
        }));
    }

    let mut table =
        String::from("Table I: the end effector's final position error, eq. (23), mm\n\n");
    table += "| | CL-NS | CL | OL-NS | OL |\n|---|---|---|---|---|\n";
    let cells = |f: &dyn Fn(usize) -> String| (0..4).map(f).collect::<Vec<_>>().join(" | ");
    table += &format!(
        "| ours: mean ± std | {} |\n",
        cells(&|c| format!("{} ± {}", fmt(stats[c].0, 3), fmt(stats[c].1, 3)))
    );
    table += &format!(
        "| paper: mean ± std | {} |\n",
        cells(&|c| format!("{} ± {}", PAPER[c].1, PAPER[c].2))
    );
    for (k, tr) in trajectories.iter().enumerate() {
        table += &format!(
            "| ours, trajectory {} ({}, T_F {} s) | {} |\n",
            k + 1,
            tr.name,
            tr.tf,
            cells(&|c| {
                let p = &stats[c].2[k];
                format!(
                    "{} ± {}",
                    fmt(p["mean_mm"].as_f64().unwrap_or(f64::NAN), 3),
                    fmt(p["std_mm"].as_f64().unwrap_or(f64::NAN), 3)
                )
            })
        );
    }
    table += &format!(
        "\n{} trajectories × {} sensor-noise seeds per case ({} runs per case); the paper: several \
         trajectories, each five times.\n",
        trajectories.len(),
        ctx.repeats,
        trajectories.len() * ctx.repeats as usize
    );
    let m = |c: usize| stats[c].0;
    let (clns, cl, olns, ol) = (m(0), m(1), m(2), m(3));
    let claims = vec![
        Claim {
            paper: "without null-space motion the closed loop is more precise than the open loop \
                    (CL 0.48 < OL 1.18 mm)"
                .into(),
            ours: format!("CL {} mm, OL {} mm", fmt(cl, 3), fmt(ol, 3)),
            holds: cl < ol,
        },
        Claim {
            paper: "null-space motion is detrimental to the final precision in the closed loop \
                    (CL-NS 1.43 > CL 0.48 mm)"
                .into(),
            ours: format!("CL-NS {} mm, CL {} mm", fmt(clns, 3), fmt(cl, 3)),
            holds: clns > cl,
        },
        Claim {
            paper: "… and in the open loop (OL-NS 5.97 > OL 1.18 mm)".into(),
            ours: format!("OL-NS {} mm, OL {} mm", fmt(olns, 3), fmt(ol, 3)),
            holds: olns > ol,
        },
        Claim {
            paper: "the open loop with null-space motion has the greatest error; with null-space \
                    motion a closed loop should be used (OL-NS 5.97 > CL-NS 1.43 mm)"
                .into(),
            ours: format!(
                "OL-NS {} mm against CL-NS {}, CL {}, OL {} mm",
                fmt(olns, 3),
                fmt(clns, 3),
                fmt(cl, 3),
                fmt(ol, 3)
            ),
            holds: olns > clns && olns > cl && olns > ol,
        },
    ];
    let results = json!({
        "rows": rows,
        "paper": PAPER.iter().map(|(c, m, s)| json!({"case": c, "mean_mm": m, "std_mm": s})).collect::<Vec<_>>(),
        "repeats": ctx.repeats,
        "trajectories": trajectories.iter().enumerate().map(|(k, t)| json!({
            "trajectory": k + 1, "name": t.name, "q0": t.q0, "goal": t.goal, "tf": t.tf,
        })).collect::<Vec<Value>>(),
        "settings": {
            "nullspace_profile": "paper", "nullspace_sine_period": "T_F", "alpha": base.alpha,
            "nullspace_period_s": 0.001, "goal_update": "fixed", "metaperiod_s": 0.1,
        },
    });
    Ok(Outcome {
        name: "exp2",
        title: "Experiment 2 (Sec. III-C, Table I): closed vs open loop, with and without null-space motion",
        results,
        table_md: table,
        figures: vec![],
        claims,
        notes: vec![
            "The error is eq. (23) at the end of the run (T_F and 0.5 s of rest), the simulated \
             robot's measured joint positions through the model's forward kinematics."
                .into(),
            "Sensor noise differs between repeats (the scenario seed drives every random source \
             of the simulator); lockstep runs are otherwise deterministic."
                .into(),
        ],
    })
}
