//! Experiment 3 (Sec. III-D, Figs. 5–7): the motion of Experiment 2 that leaves joint 3 still
//! (start and goal 0 for it), closed loop, with and without null-space motion. With: the
//! shipped `exp3-joint3-still` (the stack's default null-space profile and goal update); the
//! paper's own variant (eq. 18's sine, the goal fixed) runs beside it.

use std::path::Path;

use anyhow::Result;
use serde_json::json;
use unstuck_dashboards::{Panel, Source, Style, Table};
use unstuck_planner::GoalUpdate;
use unstuck_shaper::NullspaceProfile;

use super::{
    ee_figures, ee_pose, figure, fmt, line, num, overlay, per_joint, pose_distance, series, Case,
    Claim, Ctx, Outcome,
};
use crate::scenario::Scenario;

/// Joint 3, 0-based.
const J3: usize = 2;

/// Largest end-effector distance (mm, deg) between two runs at the same rows (ticks).
fn max_distance(a: &Table, b: &Table) -> (f64, f64) {
    let (mut mm, mut deg) = (0.0f64, 0.0f64);
    for row in 0..a.len().min(b.len()) {
        if let (Some(p), Some(q)) = (ee_pose(a, row), ee_pose(b, row)) {
            let (d, r) = pose_distance(&p, &q);
            if d.is_finite() && r.is_finite() {
                mm = mm.max(d);
                deg = deg.max(r);
            }
        }
    }
    (mm, deg)
}

pub fn run(ctx: &Ctx, dir: &Path) -> Result<Outcome> {
    let with = Scenario::load("exp3-joint3-still", &ctx.panda)?;
    let without = Scenario::load("exp3-no-nullspace", &ctx.panda)?;
    let mut paper = with.clone();
    paper.name = "exp3-paper-sine".into();
    paper.nullspace_profile = NullspaceProfile::Paper;
    paper.goal_update = GoalUpdate::Fixed;
    let mut list = vec![
        ("with null-space motion", "with-nullspace", with),
        ("without null-space motion", "without-nullspace", without),
    ];
    if !ctx.quick {
        list.push((
            "with null-space motion, the paper's sine",
            "with-nullspace-paper-sine",
            paper,
        ));
    }
    let cases = list
        .into_iter()
        .map(|(label, d, mut s)| {
            s.clock = None;
            s.faults.clear();
            Case {
                label: label.into(),
                scenario: s,
                dir: dir.join("runs").join(d),
                config: None,
            }
        })
        .collect();
    let ran = ctx.run_cases("exp3", cases)?;
    let tables = ran
        .iter()
        .map(|r| series(&r.run_dir))
        .collect::<Result<Vec<_>>>()?;
    let (dev_mm, dev_deg) = max_distance(&tables[0], &tables[1]);

    // Fig. 5: the commanded velocities with null-space motion (q̇_MPC, q̇_NS, q̇_ref) and
    // without (q̇_ref = q̇_MPC), per joint.
    let both = overlay(&[&tables[0], &tables[1]], &mode_and_velocities());
    let fig5 = figure(
        "fig5_joint_velocities",
        "Fig. 5: commanded joint velocities, with null-space motion (dq_ref = dq_MPC + dq_NS, eq. 19) and without",
        Source::Series,
        vec![Panel {
            title: "joint {j}".into(),
            y_label: "joint {j} velocity [rad/s]".into(),
            for_each_joint: true,
            lines: vec![
                line("dq_ref{j}", 0, "dq_ref with null-space motion", 1.0, Style::Line),
                line("dq_ns{j}", 0, "dq_NS (eq. 18)", 1.0, Style::Dashed),
                line("dq_ref{j}", 1, "dq_ref without (= dq_MPC)", 1.0, Style::Line),
            ],
        }],
    );
    let mut fig5 = fig5;
    fig5.columns = 2;
    fig5.height = 1500;
    fig5.shade_admittance = false;
    // The dashed q̇_NS in the third colour.
    for p in &mut fig5.panels {
        p.lines[1].color = super::COLORS[2].into();
    }
    unstuck_dashboards::render_figure(&fig5, &both, dir)?;
    let mut figures = vec![format!("{}.png", fig5.file)];
    let labels: Vec<&str> = ran.iter().map(|r| r.label.as_str()).collect();
    let runs: Vec<(&str, &Table)> = labels.iter().copied().zip(tables.iter()).collect();
    figures.extend(ee_figures(
        dir,
        ["fig6_ee_position", "fig7_ee_orientation"],
        [
            "Fig. 6: end-effector position, with and without null-space motion (closed loop)",
            "Fig. 7: end-effector orientation, ZYX angles, with and without null-space motion",
        ],
        &runs,
    )?);

    let exposure: Vec<Vec<f64>> = ran
        .iter()
        .map(|r| per_joint(&r.summary, "stiction_exposure"))
        .collect();
    let e3 = |k: usize| exposure[k].get(J3).copied().unwrap_or(f64::NAN);
    let final_mm: Vec<f64> = ran
        .iter()
        .map(|r| num(&r.summary, "final_position_error_mm"))
        .collect();
    let mut table = String::from(
        "| run | joint 3 still (% of [0.1, 0.9] T_F) | joint 3 max abs(dq) (rad/s) | worst other joint still (%) | final error (mm, deg) | status |\n|---|---|---|---|---|---|\n",
    );
    for (k, r) in ran.iter().enumerate() {
        let worst = exposure[k]
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != J3)
            .fold((0, 0.0f64), |b, (i, &x)| if x > b.1 { (i, x) } else { b });
        table += &format!(
            "| {} | {} | {} | {} (joint {}) | {}, {} | {} |\n",
            r.label,
            fmt(100.0 * e3(k), 2),
            fmt(
                per_joint(&r.summary, "max_abs_dq")
                    .get(J3)
                    .copied()
                    .unwrap_or(f64::NAN),
                3
            ),
            fmt(100.0 * worst.1, 2),
            worst.0 + 1,
            fmt(final_mm[k], 3),
            fmt(num(&r.summary, "final_orientation_error_deg"), 3),
            r.summary["status"].as_str().unwrap_or("?")
        );
    }
    table += &format!(
        "\nThe end effector with null-space motion is at most {} mm, {} deg from where it is \
         without, at the same tick. The paper: joint 3 is not used by the MPC's motion and is \
         kept moving by the null-space motion (Fig. 5); the end-effector pose evolves very \
         similarly in both trials (Figs. 6, 7).\n",
        fmt(dev_mm, 2),
        fmt(dev_deg, 2)
    );
    let tol = 1.0;
    let mut claims = vec![
        Claim {
            paper: "the MPC's motion does not use joint 3 (Fig. 5)".into(),
            ours: format!(
                "without null-space motion joint 3 is still {} % of the motion",
                fmt(100.0 * e3(1), 1)
            ),
            holds: e3(1) >= 0.9,
        },
        Claim {
            paper: "null-space motion keeps joint 3 moving".into(),
            ours: format!(
                "with null-space motion joint 3 is still {} % of the motion{}",
                fmt(100.0 * e3(0), 2),
                if ran.len() > 2 {
                    format!(" ({} % with the paper's sine)", fmt(100.0 * e3(2), 2))
                } else {
                    String::new()
                }
            ),
            holds: e3(0) <= 0.05,
        },
        Claim {
            paper: "the end-effector pose evolves very similarly with and without null-space \
                    motion; the deviations are compensated before the end (Figs. 6, 7)"
                .into(),
            ours: format!(
                "at most {} mm, {} deg apart; final errors {} mm",
                fmt(dev_mm, 2),
                fmt(dev_deg, 2),
                final_mm
                    .iter()
                    .map(|e| fmt(*e, 3))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            holds: final_mm.iter().all(|&e| e < tol),
        },
    ];
    if ran.len() > 2 {
        let (pmm, pdeg) = max_distance(&tables[2], &tables[1]);
        claims[2].ours += &format!(
            " (the paper's sine: {} mm, {} deg apart)",
            fmt(pmm, 2),
            fmt(pdeg, 2)
        );
    }
    let key = |k: usize| ran.get(k).map(|r| r.summary.clone()).unwrap_or_default();
    let results = json!({
        "with_nullspace": key(0),
        "without_nullspace": key(1),
        "with_nullspace_paper_sine": key(2),
        "joint": 3,
        "joint3_stiction_exposure": {
            "with_nullspace": e3(0),
            "without_nullspace": e3(1),
            "with_nullspace_paper_sine": if ran.len() > 2 { e3(2) } else { f64::NAN },
        },
        "max_ee_distance_mm": dev_mm,
        "max_ee_distance_deg": dev_deg,
    });
    Ok(Outcome {
        name: "exp3",
        title: "Experiment 3 (Sec. III-D, Figs. 5-7): joint 3 kept moving by null-space motion",
        results,
        table_md: table,
        figures,
        claims,
        notes: vec![
            "'With null-space motion' is the shipped exp3-joint3-still: the stack's default \
             sustained profile and self-motion goal (README, 'Null-space motion'); the paper's \
             sine with the goal fixed runs beside it."
                .into(),
        ],
    })
}

fn mode_and_velocities() -> Vec<&'static str> {
    const COLS: [&str; 21] = [
        "dq_ref1", "dq_ref2", "dq_ref3", "dq_ref4", "dq_ref5", "dq_ref6", "dq_ref7", "dq_ns1",
        "dq_ns2", "dq_ns3", "dq_ns4", "dq_ns5", "dq_ns6", "dq_ns7", "dq_mpc1", "dq_mpc2",
        "dq_mpc3", "dq_mpc4", "dq_mpc5", "dq_mpc6", "dq_mpc7",
    ];
    COLS.to_vec()
}
