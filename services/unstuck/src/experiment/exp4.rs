//! Experiment 4 (Sec. III-E, Fig. 8): 15 s of lead-through in the torque admittance mode
//! (eq. 21, the offset cancelled, ARCHITECTURE §6.1) by the simulated operator, on the default
//! supervisor, the friction estimate of eq. (24), and the dispersion σ
//! of joint 3's estimate per velocity bin (the run's `friction_stats.csv`). Beside it, the
//! paper's conclusion: Experiment 3's motion, whose joint 3 only null-space motion moves, with
//! and without it — keeping the joint moving reduces its friction-torque dispersion.
//!
//! The lead-through is the shipped scenario [`LEADTHROUGH`] when it ships (a guiding hand that
//! drags the end effector along a path), else [`PUSHES`]: strokes of a hand in changing
//! directions, as `[[pushes]]`.

use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};
use unstuck_dashboards::{Panel, Source, Style, Table};

use super::{figure, fmt, per_joint, Case, Claim, Ctx, Outcome, COLORS};
use crate::scenario::{Scenario, EMBEDDED};
use unstuck_friction::FrictionConfig;
use unstuck_model::ArmModel;
use unstuck_sim::Push;

/// The joint of Fig. 8 (1-based).
pub const JOINT: u32 = 3;
/// The shipped lead-through scenario (a guiding operator), used when it ships.
pub const LEADTHROUGH: &str = "exp4-leadthrough";
/// The paper's σ near zero velocity and elsewhere (Nm).
pub const PAPER_SIGMA: (f64, f64) = (0.13, 0.03);

/// The lead-through without a guiding operator: the arm holds its start pose (trajectory
/// mode, the goal is the start) and a hand pushes the end effector in [`STROKES`].
pub const PUSHES: &str = r#"
name = "exp4-leadthrough-pushes"
q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]
goal = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]
tf = 16.0
loop = "closed"
nullspace = false
seed = 1
goal_tolerance_mm = 1000.0
goal_tolerance_deg = 180.0
"#;

/// Six strokes of the hand (start s, force N in the base frame): 1.8 s each with 0.3 s ramps,
/// 10–14 N in changing directions, from 0.5 s to 14.8 s with 0.7 s releases in between.
pub const STROKES: [(f64, [f64; 3]); 6] = [
    (0.5, [0.0, 12.0, 0.0]),
    (3.0, [-10.0, 0.0, 6.0]),
    (5.5, [0.0, -14.0, 0.0]),
    (8.0, [10.0, 0.0, -6.0]),
    (10.5, [0.0, 10.0, 8.0]),
    (13.0, [0.0, -10.0, -8.0]),
];

/// The lead-through scenario: the shipped guiding one, or the pushes; and which.
fn base(ctx: &Ctx) -> Result<(Scenario, &'static str)> {
    if EMBEDDED.iter().any(|(n, _)| *n == LEADTHROUGH) {
        Ok((Scenario::load(LEADTHROUGH, &ctx.panda)?, "guides"))
    } else {
        Ok((pushes_scenario(&ctx.panda)?, "pushes"))
    }
}

/// [`PUSHES`] with the [`STROKES`].
fn pushes_scenario(model: &ArmModel) -> Result<Scenario> {
    let mut s = Scenario::parse(PUSHES, model)?;
    s.pushes = STROKES
        .iter()
        .map(|&(start, force)| Push {
            start,
            duration: 1.8,
            ramp: 0.3,
            force,
            moment: [0.0; 3],
        })
        .collect();
    s.validate(model)?;
    Ok(s)
}

/// Joint [`JOINT`]'s bins of a run's `friction_stats.csv` (the last statistics message).
fn bins(run_dir: &Path) -> Result<Vec<(f64, f64, f64, f64)>> {
    let t = Table::read(&run_dir.join(unstuck_dashboards::FRICTION_FILE))?;
    let get = |c: &str| t.column(c).map(<[f64]>::to_vec).unwrap_or_default();
    let (joint, lo, hi, count, std) =
        (get("joint"), get("lo"), get("hi"), get("count"), get("std"));
    Ok((0..joint.len())
        .filter(|&i| joint[i] == f64::from(JOINT))
        .map(|i| (lo[i], hi[i], count[i], std[i]))
        .collect())
}

/// The run's `[friction] near_zero` (rad/s): |q̇| below it is "near zero velocity", for the
/// summary's σ and the estimator's, read from the run's config file as the estimator reads it.
fn near_zero(run_dir: &Path) -> Result<f64> {
    let file = run_dir.join("config.toml");
    let (_, friction) = unstuck_runtime::load_config::<FrictionConfig>(
        Some(&file),
        "friction",
        FrictionConfig::validate,
    )?;
    Ok(friction.near_zero)
}

/// What one run says of joint 3's friction dispersion, `near_zero` its threshold (rad/s).
fn dispersion(summary: &Value, bins: &[(f64, f64, f64, f64)], near_zero: f64) -> Value {
    let j = JOINT as usize - 1;
    let near = |b: &(f64, f64, f64, f64)| b.0 >= -near_zero - 1e-12 && b.1 <= near_zero + 1e-12;
    let total: f64 = bins.iter().map(|b| b.2).sum();
    let near_count: f64 = bins.iter().filter(|b| near(b)).map(|b| b.2).sum();
    let (mut s, mut n) = (0.0, 0.0);
    for b in bins.iter().filter(|b| b.2 >= 2.0) {
        s += b.2 * b.3;
        n += b.2;
    }
    json!({
        "bins": bins.iter().map(|b| json!({
            "dq_center": 0.5 * (b.0 + b.1),
            "dq_lo": b.0,
            "dq_hi": b.1,
            "sigma_nm": if b.2 >= 2.0 { Value::from(b.3) } else { Value::Null },
            "samples": b.2 as u64,
        })).collect::<Vec<_>>(),
        "sigma_near_zero_nm": per_joint(summary, "friction_sigma_near_zero_nm").get(j).copied().filter(|x| x.is_finite()),
        "sigma_elsewhere_nm": per_joint(summary, "friction_sigma_elsewhere_nm").get(j).copied().filter(|x| x.is_finite()),
        "sigma_all_nm": (n > 0.0).then(|| s / n),
        "samples": total as u64,
        "near_zero_share": (total > 0.0).then(|| near_count / total),
        "stiction_exposure": per_joint(summary, "stiction_exposure").get(j).copied(),
        "max_abs_dq": per_joint(summary, "max_abs_dq").get(j).copied(),
        "mode_switches": summary["mode_switches"],
        "leadthrough_run": summary["leadthrough"],
        "limit_violations": summary["limit_violations"],
        "status": summary["status"],
    })
}

pub fn run(ctx: &Ctx, dir: &Path) -> Result<Outcome> {
    let (mut lead, source) = base(ctx)?;
    lead.nullspace = false;
    if ctx.quick {
        // The first third.
        lead.tf = (lead.tf / 3.0).max(3.0);
        let tf = lead.tf;
        lead.pushes.retain(|p| p.start + p.duration <= tf);
        // T_F falls inside the guide: the hand still leads the arm, nothing to judge.
        lead.goal_tolerance_mm = 1000.0;
        lead.goal_tolerance_deg = 180.0;
    }
    let runs = [
        // The default supervisor: it holds the hand through the strokes and hands the arm back
        // once the hand lets go (§6.1).
        ("lead-through", "leadthrough", lead, None),
        (
            "joint 3 kept moving by null-space motion (exp3)",
            "exp3-with-nullspace",
            Scenario::load("exp3-joint3-still", &ctx.panda)?,
            None,
        ),
        (
            "joint 3 still, no null-space motion (exp3)",
            "exp3-without-nullspace",
            Scenario::load("exp3-no-nullspace", &ctx.panda)?,
            None,
        ),
    ];
    let mut cases = vec![];
    for (label, d, mut s, config) in runs {
        s.clock = None;
        s.faults.clear();
        cases.push(Case {
            label: label.into(),
            scenario: s,
            dir: dir.join("runs").join(d),
            config,
        });
    }
    let tf = cases[0].scenario.tf;
    let ran = ctx.run_cases("exp4", cases)?;
    let bins = ran
        .iter()
        .map(|r| bins(&r.run_dir))
        .collect::<Result<Vec<_>>>()?;
    let d: Vec<Value> = ran
        .iter()
        .zip(&bins)
        .map(|(r, b)| Ok(dispersion(&r.summary, b, near_zero(&r.run_dir)?)))
        .collect::<Result<_>>()?;

    // Fig. 8: σ per bin of every run side by side (a bin with fewer than 2 samples has none).
    let n = bins.iter().map(Vec::len).min().unwrap_or(0);
    let sigma = |b: &[(f64, f64, f64, f64)]| -> Vec<f64> {
        b[..n]
            .iter()
            .map(|x| if x.2 >= 2.0 { x.3 } else { f64::NAN })
            .collect()
    };
    let b0 = &bins[0];
    let mut columns = vec![
        ("joint".to_string(), vec![f64::from(JOINT); n]),
        ("lo".into(), b0[..n].iter().map(|x| x.0).collect()),
        ("hi".into(), b0[..n].iter().map(|x| x.1).collect()),
        ("count".into(), b0[..n].iter().map(|x| x.2).collect()),
    ];
    for (k, b) in bins.iter().enumerate() {
        columns.push((format!("std@{k}"), sigma(b)));
    }
    let table = Table::from_columns(Path::new("(friction statistics of the runs)"), columns);
    let bar = |k: usize, label: &str| unstuck_dashboards::Line {
        column: format!("std@{k}"),
        label: label.into(),
        scale: 1.0,
        color: COLORS[k].into(),
        style: Style::Bars,
        stroke: 2,
        unwrap: false,
    };
    let mut fig8 = figure(
        "fig8_friction_dispersion",
        "Fig. 8: dispersion σ of the estimated friction torque (eq. 24) of joint 3 per velocity bin",
        Source::Friction,
        vec![Panel {
            title: "joint {j}".into(),
            y_label: "σ(τ_fric) [Nm]".into(),
            for_each_joint: false,
            lines: vec![
                bar(0, "lead-through, admittance (n = its samples)"),
                bar(1, "exp3: joint 3 moved by null-space motion"),
                bar(2, "exp3 without null-space motion"),
            ],
        }],
    );
    fig8.x_label = Some("joint 3 velocity bin, centre [rad/s]".into());
    fig8.joint = JOINT;
    unstuck_dashboards::render_figure(&fig8, &table, dir)?;

    let g = |d: &Value, k: &str| d[k].as_f64().unwrap_or(f64::NAN);
    let (near, elsewhere) = (
        g(&d[0], "sigma_near_zero_nm"),
        g(&d[0], "sigma_elsewhere_nm"),
    );
    let mut md = String::from(
        "Joint 3: σ of the friction estimate (eq. 24), Nm\n\n| | near zero velocity (abs(dq) < 0.02 rad/s) | elsewhere | all samples | share of samples near zero | joint 3 still (%) |\n|---|---|---|---|---|---|\n",
    );
    for (r, d) in ran.iter().zip(&d) {
        md += &format!(
            "| ours: {} | {} | {} | {} | {} % | {} |\n",
            r.label,
            fmt(g(d, "sigma_near_zero_nm"), 3),
            fmt(g(d, "sigma_elsewhere_nm"), 3),
            fmt(g(d, "sigma_all_nm"), 3),
            fmt(100.0 * g(d, "near_zero_share"), 1),
            fmt(100.0 * g(d, "stiction_exposure"), 1),
        );
    }
    md += &format!(
        "| paper (Fig. 8, lead-through) | {} | {} (average) | - | - | - |\n\nPer bin (lead-through): {}\n",
        PAPER_SIGMA.0,
        PAPER_SIGMA.1,
        b0.iter()
            .map(|b| format!(
                "[{}, {}) {} Nm (n {})",
                b.0,
                b.1,
                if b.2 >= 2.0 { fmt(b.3, 3) } else { "-".into() },
                b.2
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
    md += &format!(
        "\nThe lead-through: {} ({tf} s, the default supervisor: {} mode switch(es), {} s in \
         admittance, handed back {} s after the release). The two exp3 runs are the motion \
         whose joint 3 the MPC leaves still, with and without null-space motion (trajectory \
         mode).\n",
        if source == "guides" {
            format!("the shipped `{LEADTHROUGH}` scenario, a hand guiding the end effector")
        } else {
            "six strokes of a hand on the end effector (`[[pushes]]`, 10-14 N in changing \
             directions, 0.7 s releases between them)"
                .to_string()
        },
        ran[0].summary["mode_switches"],
        fmt(
            ran[0].summary["leadthrough"]["admittance_s"]
                .as_f64()
                .unwrap_or(f64::NAN),
            2
        ),
        fmt(
            ran[0].summary["leadthrough"]["handover_after_release_s"]
                .as_f64()
                .unwrap_or(f64::NAN),
            3
        )
    );
    let (all1, all2) = (g(&d[1], "sigma_all_nm"), g(&d[2], "sigma_all_nm"));
    let (share1, share2) = (g(&d[1], "near_zero_share"), g(&d[2], "near_zero_share"));
    let claims = vec![
        Claim {
            paper: "σ(τ̂_fric) is greater near zero velocity (0.13 Nm) than elsewhere (0.03 Nm) \
                    (Fig. 8, joint 3, lead-through)"
                .into(),
            ours: format!(
                "{} Nm near zero, {} Nm elsewhere",
                fmt(near, 3),
                fmt(elsewhere, 3)
            ),
            holds: near > elsewhere,
        },
        Claim {
            paper: "adding null-space motion to a static joint reduces the friction-torque \
                    dispersion (Sec. IV)"
                .into(),
            ours: format!(
                "exp3's joint 3: σ over all its samples {} Nm with null-space motion, {} Nm \
                 without; samples near zero velocity {} % against {} %",
                fmt(all1, 3),
                fmt(all2, 3),
                fmt(100.0 * share1, 1),
                fmt(100.0 * share2, 1)
            ),
            holds: all1 < all2 && share1 < share2,
        },
    ];
    let mut results = d[0].clone();
    if let Value::Object(m) = &mut results {
        m.insert("joint".into(), Value::from(JOINT));
        m.insert(
            "paper".into(),
            json!({"sigma_near_zero_nm": PAPER_SIGMA.0, "sigma_elsewhere_nm": PAPER_SIGMA.1}),
        );
        m.insert("with_nullspace".into(), d[1].clone());
        m.insert("without_nullspace".into(), d[2].clone());
        m.insert("leadthrough".into(), Value::from(source));
        m.insert("scenario".into(), ran[0].summary["scenario"].clone());
        m.insert("supervisor".into(), Value::from("default"));
        m.insert(
            "run_dir".into(),
            Value::from(ran[0].run_dir.display().to_string()),
        );
    }
    Ok(Outcome {
        name: "exp4",
        title: "Experiment 4 (Sec. III-E, Fig. 8): friction torque dispersion",
        results,
        table_md: md,
        figures: vec![format!("{}.png", fig8.file)],
        claims,
        notes: vec![
            "The friction is the simulator's (Gaz et al.'s identified sliding law with a \
             breakaway drawn anew per sticking episode), estimated by eq. (24) from the noisy \
             sensors; the admittance mode adds a small joint damping (ARCHITECTURE §6.1)."
                .into(),
            "The supervisor is the default one: it switches on the person's torque (τ_ext less \
             the offset it estimates while nobody touches the arm) and leaves admittance only \
             with the arm released and at rest (ARCHITECTURE §6.1), so the guide is one \
             admittance from the grip to the release, without the override \
             (`[supervisor] exit_dwell = 20`) it once needed."
                .into(),
            "With the arm held in admittance null-space motion cannot act (the command is a \
             torque); the joint kept moving by it is exp3's joint 3, as the paper relates \
             Fig. 8 to Experiment 3 (Sec. III-E)."
                .into(),
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pushes_lead_through_is_a_valid_scenario() {
        let s = pushes_scenario(&ArmModel::panda().expect("model")).expect("valid");
        assert_eq!(s.pushes.len(), 6);
        let first = s.pushes[0].start;
        let last = s.pushes[5].start + s.pushes[5].duration;
        assert!((last - first - 14.3).abs() < 1e-9 && last < s.tf);
        for w in s.pushes.windows(2) {
            assert!(
                w[1].start > w[0].start + w[0].duration,
                "a release between strokes"
            );
        }
    }

    #[test]
    fn near_zero_is_the_runs_own() {
        let dir = std::env::temp_dir().join(format!("unstuck-exp4-nz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.toml"), "[friction]\nnear_zero = 0.05\n").unwrap();
        assert_eq!(near_zero(&dir).unwrap(), 0.05);
        // Bins ±0.04 rad/s wide: near zero within 0.05 rad/s, not within the default 0.02.
        let bins = [
            (-0.1, -0.04, 10.0, 1.0),
            (-0.04, 0.04, 30.0, 2.0),
            (0.04, 0.1, 10.0, 1.0),
        ];
        let share = |nz| dispersion(&Value::Null, &bins, nz)["near_zero_share"].as_f64();
        assert_eq!(share(0.05), Some(0.6));
        assert_eq!(share(FrictionConfig::default().near_zero), Some(0.0));
        std::fs::write(dir.join("config.toml"), "[friction]\nnear_zero = 0.0\n").unwrap();
        let e = near_zero(&dir).unwrap_err().to_string();
        assert!(
            e.contains("[friction] near_zero = 0 rad/s is outside"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
