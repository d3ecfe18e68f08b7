//! Experiment 1 (Sec. III-B, Figs. 3–4): null-space motion only, from eq. (22)'s q0 for 10 s,
//! open loop, α = 3, a 1 Hz sine, the null-space vector sampled every 1, 2, 5 and 10 ms. The end
//! effector should stay where it is; how far it drifts is measured from the run's series (the
//! forward kinematics of the measured q against its pose at tick 0).

use std::path::Path;

use anyhow::Result;
use serde_json::json;

use super::{ee_figures, ee_pose, fmt, pose_distance, series, Case, Claim, Ctx, Outcome};
use crate::scenario::Scenario;

/// The null-space sampling periods of the paper (ms).
pub const PERIODS_MS: [u32; 4] = [1, 2, 5, 10];

/// Drift of one run: the largest and the final end-effector distance from its start pose.
struct Drift {
    max_mm: f64,
    final_mm: f64,
    max_deg: f64,
    final_deg: f64,
}

fn drift(t: &unstuck_dashboards::Table) -> Drift {
    let mut d = Drift {
        max_mm: 0.0,
        final_mm: f64::NAN,
        max_deg: 0.0,
        final_deg: f64::NAN,
    };
    let Some(start) = ee_pose(t, 0) else { return d };
    for row in 0..t.len() {
        let Some(p) = ee_pose(t, row) else { continue };
        let (mm, deg) = pose_distance(&p, &start);
        if mm.is_finite() && deg.is_finite() {
            d.max_mm = d.max_mm.max(mm);
            d.max_deg = d.max_deg.max(deg);
            d.final_mm = mm;
            d.final_deg = deg;
        }
    }
    d
}

pub fn run(ctx: &Ctx, dir: &Path) -> Result<Outcome> {
    let base = Scenario::load("exp1-nullspace-only", &ctx.panda)?;
    let cases = PERIODS_MS
        .iter()
        .map(|&p| {
            let mut s = base.clone();
            s.name = format!("exp1-period-{p}ms");
            s.nullspace_period = f64::from(p) * 1e-3;
            if ctx.quick {
                s.tf = 3.02; // three whole periods of the 1 Hz sine
            }
            s.clock = None;
            s.faults.clear();
            Case {
                label: format!("{p} ms"),
                scenario: s,
                dir: dir.join("runs").join(format!("period-{p}ms")),
                config: None,
            }
        })
        .collect();
    let ran = ctx.run_cases("exp1", cases)?;
    let mut tables = vec![];
    let mut drifts = vec![];
    for r in &ran {
        let t = series(&r.run_dir)?;
        drifts.push(drift(&t));
        tables.push(t);
    }
    let labels: Vec<String> = PERIODS_MS
        .iter()
        .map(|p| format!("null-space sampling {p} ms"))
        .collect();
    let runs: Vec<(&str, &unstuck_dashboards::Table)> = labels
        .iter()
        .map(String::as_str)
        .zip(tables.iter())
        .collect();
    let figures = ee_figures(
        dir,
        ["fig3_ee_position", "fig4_ee_orientation"],
        [
            "Fig. 3: end-effector position, null-space motion only (open loop, α = 3, 1 Hz)",
            "Fig. 4: end-effector orientation, ZYX angles (open loop, α = 3, 1 Hz)",
        ],
        &runs,
    )?;

    let max_mm: Vec<f64> = drifts.iter().map(|d| d.max_mm).collect();
    let mut table = String::from(
        "| null-space sampling | max position drift (mm) | final position drift (mm) | max orientation drift (deg) | final orientation drift (deg) |\n|---|---|---|---|---|\n",
    );
    for (p, d) in PERIODS_MS.iter().zip(&drifts) {
        table += &format!(
            "| {p} ms | {} | {} | {} | {} |\n",
            fmt(d.max_mm, 3),
            fmt(d.final_mm, 3),
            fmt(d.max_deg, 3),
            fmt(d.final_deg, 3)
        );
    }
    table +=
        "\nThe paper gives no numbers for Experiment 1, only Figs. 3 and 4: the drift grows as \
              the sampling slows, and 1 ms still leaves a slight deviation.\n";
    // The drift accumulates: judged by where the end effector ends (the largest distance on
    // the way also holds the oscillation within each period, the same at 1 and 2 ms).
    let final_mm: Vec<f64> = drifts.iter().map(|d| d.final_mm).collect();
    let grows = final_mm.windows(2).all(|w| w[1] > w[0]) && max_mm[3] > max_mm[0];
    let list = |v: &[f64]| {
        v.iter()
            .zip(PERIODS_MS)
            .map(|(x, p)| format!("{p} ms {}", fmt(*x, 2)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let claims = vec![
        Claim {
            paper: "a slower null-space sampling makes the end effector drift further from its \
                    constant pose (Figs. 3, 4)"
                .into(),
            ours: format!(
                "final position drift {} mm; largest on the way {} mm",
                list(&final_mm),
                list(&max_mm)
            ),
            holds: grows,
        },
        Claim {
            paper: "sampling every 1 ms still leaves a slight deviation".into(),
            ours: format!(
                "1 ms: {} mm, {} deg at most ({}× less than 10 ms)",
                fmt(max_mm[0], 3),
                fmt(drifts[0].max_deg, 3),
                fmt(max_mm[3] / max_mm[0], 1)
            ),
            holds: max_mm[0] > 0.01 && max_mm[0] < 0.25 * max_mm[3],
        },
    ];
    let results = json!({
        "periods_ms": PERIODS_MS,
        "max_position_drift_mm": max_mm,
        "final_position_drift_mm": final_mm,
        "max_orientation_drift_deg": drifts.iter().map(|d| d.max_deg).collect::<Vec<_>>(),
        "final_orientation_drift_deg": drifts.iter().map(|d| d.final_deg).collect::<Vec<_>>(),
        "tf_s": ran.first().map(|_| if ctx.quick { 3.02 } else { base.tf }),
        "runs": ran.iter().map(|r| json!({
            "period": r.label,
            "run_dir": r.run_dir.display().to_string(),
            "status": r.summary["status"],
            "max_abs_dq": r.summary["max_abs_dq"],
            "limit_violations": r.summary["limit_violations"],
        })).collect::<Vec<_>>(),
    });
    Ok(Outcome {
        name: "exp1",
        title: "Experiment 1 (Sec. III-B, Figs. 3-4): null-space sampling period and drift",
        results,
        table_md: table,
        figures,
        claims,
        notes: vec![
            "The drift is the distance of the end effector (forward kinematics of the measured, \
             noisy and quantised joint positions) from its pose at t = 0, over the whole run \
             (10 s of null-space motion and 0.5 s at rest)."
                .into(),
            "The simulated robot tracks the velocity reference through its joint impedance \
             loop; the drift is that of the held null-space vector, integrated open loop."
                .into(),
        ],
    })
}
