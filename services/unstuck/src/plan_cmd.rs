//! `unstuck plan --q0 Q --qf Q --tf S [--dq0 Q --ddq0 Q] [--arm panda|fr3] [--solver NAME]
//! [--json]`: one MPC solve for the arm's limits, no processes (ARCHITECTURE §11.2). The plan is
//! then sampled every 1 ms and each sample checked against the arm's own limits (the FR3's
//! velocity bounds at the sample's position included): what lies between the knots.

use anyhow::{bail, Result};
use serde::Serialize;
use unstuck_model::{Arm, JointVec, LimitKind, LimitViolation, Limits, NJ};
use unstuck_planner::{JointState, PlanError, Planner, PlannerConfig, SolverKind, MIN_STEP};
use unstuck_trajectory::{Plan, HORIZON, KNOTS};

use crate::args::{parse_joints, parse_solver};

/// Arguments of `unstuck plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Initial joint positions at t = 0: 7 comma-separated numbers (rad), inside the URDF limits.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    q0: String,
    /// Goal joint positions: 7 comma-separated numbers (rad), inside the URDF limits.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    qf: String,
    /// Final time T_F (s), > 0: the goal is reached at rest at t = T_F.
    #[arg(long, allow_hyphen_values = true, value_name = "S")]
    tf: f64,
    /// Initial joint velocities (rad/s), default zero.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    dq0: Option<String>,
    /// Initial joint accelerations (rad/s²), default zero.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    ddq0: Option<String>,
    /// Null-space velocity margin α (rad/s) taken off every joint's velocity bound, default 0.
    #[arg(
        long,
        allow_hyphen_values = true,
        value_name = "A",
        default_value_t = 0.0
    )]
    alpha: f64,
    /// The arm whose limits the plan keeps: "panda" (the default) or "fr3".
    #[arg(long, value_name = "ARM", default_value_t = Arm::Panda)]
    arm: Arm,
    /// QP solver: "active-set" (the default) or "clarabel" (the reference). Same problem, same
    /// optimum.
    #[arg(long, value_name = "NAME", default_value_t = SolverKind::default().to_string())]
    solver: String,
    /// Print JSON instead of a human-readable report.
    #[arg(long)]
    json: bool,
}

/// The JSON report; field names are part of the CLI contract (ARCHITECTURE §11.3).
#[derive(Debug, Serialize)]
struct PlanReport {
    status: &'static str,
    arm: Arm,
    solver: &'static str,
    h: f64,
    horizon: usize,
    t_f: f64,
    /// Each 7 rows (joints) × H+1 knots.
    jerk: Vec<[f64; KNOTS]>,
    q: Vec<[f64; KNOTS]>,
    dq: Vec<[f64; KNOTS]>,
    ddq: Vec<[f64; KNOTS]>,
    cost: f64,
    solve_time_us: f64,
    iterations: u32,
    terminal_error: f64,
    /// The 1 ms samples outside the arm's limits (at most [`MAX_REPORTED`]; empty: none).
    exceeded_between_knots: Vec<String>,
}

/// Violations between knots listed at most.
const MAX_REPORTED: usize = 10;

/// Every 1 ms sample of `p` (and the last knot) against the robot's limits `l`: position,
/// velocity within the bounds at the sample's position ([`Limits::dq_bounds`]), acceleration and
/// jerk. The first [`MAX_REPORTED`] violations, and how many samples were checked.
fn between_knots(p: &Plan, l: &Limits) -> (Vec<LimitViolation>, usize) {
    let n = ((p.t_f - p.t_k) / 1e-3).floor() as usize;
    let mut out = Vec::new();
    for k in 0..=n + 1 {
        let t = if k <= n {
            p.t_k + k as f64 * 1e-3
        } else {
            p.t_f
        };
        let s = p.sample(t);
        let q = JointVec::from(s.q);
        let checks = [
            l.check_q(&q),
            l.check_dq_at(&q, &JointVec::from(s.dq), 0.0),
            l.check_ddq(&JointVec::from(s.ddq)),
            l.check(LimitKind::Jerk, &JointVec::from(s.jerk), 0.0),
        ];
        for e in checks.into_iter().filter_map(Result::err) {
            if out.len() < MAX_REPORTED {
                out.push(e);
            }
        }
    }
    (out, n + 2)
}

/// The JSON report of a goal without a plan.
#[derive(Debug, Serialize)]
struct FailureReport {
    status: &'static str,
    arm: Arm,
    solver: &'static str,
    message: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    joint: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    limit: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    required_s: Option<f64>,
}

fn parse_state(args: &PlanArgs, limits: &Limits) -> Result<(JointState, [f64; NJ])> {
    let q0 = parse_joints("--q0", &args.q0, limits, LimitKind::Position)?;
    let qf = parse_joints("--qf", &args.qf, limits, LimitKind::Position)?;
    let opt = |flag: &str, text: &Option<String>, kind| -> Result<[f64; NJ]> {
        Ok(match text {
            Some(t) => parse_joints(flag, t, limits, kind)?.into(),
            None => [0.0; NJ],
        })
    };
    let dq0 = opt("--dq0", &args.dq0, LimitKind::Velocity)?;
    let ddq0 = opt("--ddq0", &args.ddq0, LimitKind::Acceleration)?;
    let min = HORIZON as f64 * MIN_STEP;
    if !(args.tf.is_finite() && args.tf >= min) {
        bail!("--tf: {} s is outside [{min}, inf) s", args.tf);
    }
    Ok((
        JointState {
            q: q0.into(),
            dq: dq0,
            ddq: ddq0,
        },
        qf.into(),
    ))
}

fn rows(a: &[[f64; KNOTS]; NJ]) -> Vec<[f64; KNOTS]> {
    a.to_vec()
}

/// Runs `unstuck plan`.
pub fn run(args: &PlanArgs) -> Result<()> {
    let limits = Limits::for_arm(args.arm);
    let solver = parse_solver("--solver", &args.solver)?;
    let cfg = PlannerConfig {
        solver,
        ..PlannerConfig::with_nullspace_alpha(args.alpha)
    };
    if cfg.check(&limits).is_err() {
        let smallest = limits.dq_max.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        bail!(
            "--alpha: {} rad/s is outside [0, {smallest}) rad/s",
            args.alpha
        );
    }
    let (x0, qf) = parse_state(args, &limits)?;
    let mut planner = Planner::new(&limits, cfg)?;
    let mut plan = Plan::hold(x0.q, 0.0);
    match planner.plan(&x0, &qf, 0.0, args.tf, &mut plan) {
        Ok(info) => {
            let (exceeded, samples) = between_knots(&plan, &limits);
            if args.json {
                let report = PlanReport {
                    status: "solved",
                    arm: args.arm,
                    solver: solver.as_str(),
                    h: plan.h,
                    horizon: HORIZON,
                    t_f: plan.t_f,
                    jerk: rows(&plan.jerk),
                    q: rows(&plan.q),
                    dq: rows(&plan.dq),
                    ddq: rows(&plan.ddq),
                    cost: info.cost,
                    solve_time_us: info.solve_time_us,
                    iterations: info.iterations,
                    terminal_error: info.terminal_error,
                    exceeded_between_knots: exceeded.iter().map(|e| e.to_string()).collect(),
                };
                out!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print_human(&plan, planner.limits(), &info, solver);
                let what = format!(
                    "between knots ({samples} samples every 1 ms) against the {} limits{}",
                    args.arm,
                    if planner.limits().position_dependent() {
                        " (velocity bounds at each sample's position)"
                    } else {
                        ""
                    }
                );
                if exceeded.is_empty() {
                    out!("{what}: none exceeded");
                } else {
                    out!("{what}: exceeded");
                    for e in &exceeded {
                        out!("    {e}");
                    }
                }
            }
            if exceeded.is_empty() {
                Ok(())
            } else {
                bail!("the plan exceeds the {} limits between knots", args.arm)
            }
        }
        Err(e) => {
            if args.json {
                let (joint, limit, required_s) = match e {
                    PlanError::Infeasible {
                        joint,
                        limit,
                        required,
                        ..
                    } => (
                        Some(joint),
                        Some(limit.symbol()),
                        required.is_finite().then_some(required),
                    ),
                    PlanError::Solver { joint, .. } => (Some(joint), None, None),
                    _ => (None, None, None),
                };
                let report = FailureReport {
                    status: e.status(),
                    arm: args.arm,
                    solver: solver.as_str(),
                    message: e.to_string(),
                    joint,
                    limit,
                    required_s,
                };
                out!("{}", serde_json::to_string_pretty(&report)?);
            }
            match e {
                // Invalid input is refused before any solver runs.
                PlanError::Infeasible { .. } | PlanError::Solver { .. } | PlanError::Check(_) => {
                    bail!("{e} (solver {solver})")
                }
                _ => bail!("{e}"),
            }
        }
    }
}

fn print_human(
    p: &Plan,
    lim: &unstuck_planner::PlanningLimits,
    info: &unstuck_planner::SolveInfo,
    solver: SolverKind,
) {
    out!(
        "status: solved   solver {solver}   T_F = {:.3} s   H = {HORIZON}   h = {:.4} s   \
         cost = {:.6}   solve {:.0} µs ({} iterations max)   terminal error {:.1e}",
        p.t_f,
        p.h,
        info.cost,
        info.solve_time_us,
        info.iterations,
        info.terminal_error
    );
    out!(
        "{:>5} {:>9} {:>9} {:>16} {:>16} {:>16}",
        "joint",
        "q0",
        "qF",
        "max|dq| (limit)",
        "max|ddq| (limit)",
        "max|jerk| (lim)"
    );
    let n = (p.t_f / 1e-3).ceil() as usize;
    for i in 0..NJ {
        let (mut v, mut a, mut j) = (0.0_f64, 0.0_f64, 0.0_f64);
        for k in 0..=n {
            let s = p.sample_joint(i, k as f64 * 1e-3);
            v = v.max(s.dq.abs());
            a = a.max(s.ddq.abs());
            j = j.max(s.jerk.abs());
        }
        out!(
            "{:>5} {:>9.4} {:>9.4} {:>7.3} ({:>6.3}) {:>7.2} ({:>6.2}) {:>7.0} ({:>6.0})",
            i + 1,
            p.q[i][0],
            p.q[i][HORIZON],
            v,
            {
                // On an FR3, the tightest position-dependent bound over the joint's positions.
                let (lo, hi) = lim.q_range(p, i);
                lim.dq_over(i, lo, hi)
            },
            a,
            lim.ddq_max[i],
            j,
            lim.jerk_max[i]
        );
    }
}
