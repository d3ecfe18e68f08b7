//! `unstuck bench plan [--goals N] [--metaperiod S] [--seed N] [--json]`: the planner's solvers
//! side by side on the same replans (issue 10).
//!
//! Random goals (start and goal positions uniform in the middle 80 % of every joint's range, as
//! the planner's `cargo bench` draws them; `T_F` uniform in [0.3, 6] s), each run through every
//! replan of its shrinking horizon (the [`Schedule`] of the default [`PlannerConfig`], first plan
//! deployed at δ = 20 ms, replans every metaperiod until `T_F − t_k < min_remaining`). The initial
//! state of each replan is the default solver's plan in force at `t_k` (perfect tracking; a failed
//! replan keeps the plan in force, as the MPC does). At every replan BOTH solvers solve the very
//! same `(x0, q_f, t_k, t_f)`, each timed with [`Instant`] around the whole 7-joint
//! [`Planner::plan`] (which solver goes first alternates from one replan to the next, so neither
//! always finds the caches warm from the other). Every counted replan is timed whatever its
//! outcome: a failed one (the plan in force stays) includes the planner's infeasibility diagnosis,
//! so the few failures are usually the maximum. A goal the default solver finds infeasible at
//! its first replan is drawn again, and that replan is not counted. Before the timed goals, a few
//! warm-up goals (from a generator of their own) run untimed.

use std::time::Instant;

use anyhow::{bail, Result};
use clap::Subcommand;
use serde::Serialize;
use unstuck_model::{Limits, NJ};
use unstuck_planner::{
    JointState, PlanError, Planner, PlannerConfig, Schedule, SolveInfo, SolverKind,
};
use unstuck_trajectory::Plan;

use crate::rng::{seeded, Draw, SplitMix64};

/// Shortest and longest `T_F` drawn (s).
const TF_RANGE: (f64, f64) = (0.3, 6.0);
/// Replans run untimed before the timed goals (at least this many, whole goals).
const WARMUP_REPLANS: usize = 30;
/// Largest `--goals`.
const MAX_GOALS: u64 = 100_000;
/// One tick (s): the metaperiod is a whole number of them, as `[planner] metaperiod`.
const TICK: f64 = 1e-3;

/// Arguments of `unstuck bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Debug, Subcommand)]
enum BenchWhat {
    /// Both QP solvers (the default active-set one and Clarabel) on the same shrinking-horizon
    /// replans: p50/p99/max µs per 7-joint replan and their ratio.
    Plan(PlanBenchArgs),
    /// The realtime stack's state → command latency p50/p99/max and missed commands, idle and
    /// beside two CPU hogs, with and without realtime priority: four runs of the stack.
    Loop(crate::bench_loop::LoopBenchArgs),
    /// Null-space motion, the paper's profile against the sustained one, open and closed loop:
    /// stiction exposure, end-effector deviation from the motion without it, MPC changes.
    Nullspace(crate::bench_nullspace::NullspaceBenchArgs),
}

/// Arguments of `unstuck bench plan`.
#[derive(Debug, clap::Args)]
pub struct PlanBenchArgs {
    /// Number of random feasible goals (each runs its whole shrinking horizon), in [1, 100000].
    #[arg(long, value_name = "N", default_value_t = 200)]
    goals: u64,
    /// Replanning period (s): a whole number of 1 ms ticks in [0.001, 10] s.
    #[arg(
        long,
        value_name = "S",
        allow_hyphen_values = true,
        default_value_t = 0.1
    )]
    metaperiod: f64,
    /// Seed of the goals' random generator (the same seed gives the same replans).
    #[arg(long, value_name = "N", default_value_t = 2021)]
    seed: u64,
    /// Print JSON instead of a human-readable report.
    #[arg(long)]
    json: bool,
}

/// Timing of one solver.
#[derive(Debug, Serialize)]
struct SolverReport {
    solver: &'static str,
    p50_us: f64,
    p90_us: f64,
    p99_us: f64,
    max_us: f64,
    mean_us: f64,
    /// Replans (of the counted ones) that returned an error.
    failures: usize,
}

/// The JSON report; `replans`, `default`, `clarabel` (each with `p50_us`, `p99_us`, `max_us`)
/// and `ratio_p99` are the contract of issue 10.
#[derive(Debug, Serialize)]
struct BenchReport {
    /// Timed replans (each solved by both solvers).
    replans: usize,
    goals: u64,
    /// Goals drawn again because the default solver found them infeasible at the first replan.
    redrawn_goals: usize,
    /// Of those, the ones Clarabel solved (a disagreement too, not counted in `replans`).
    redrawn_disagreements: usize,
    /// Timed replans whose status (solved, infeasible, solver_failure, invalid_input) differed.
    status_disagreements: usize,
    metaperiod: f64,
    seed: u64,
    t_f_range: [f64; 2],
    default: SolverReport,
    clarabel: SolverReport,
    /// clarabel / default at the median.
    ratio_p50: f64,
    /// clarabel / default at the 99th percentile.
    ratio_p99: f64,
}

/// Nearest-rank percentile of sorted samples (as the planner's `cargo bench`).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn status(r: &Result<SolveInfo, PlanError>) -> &'static str {
    match r {
        Ok(_) => "solved",
        Err(e) => e.status(),
    }
}

/// One solver's planner, its output plan and its timings.
struct Side {
    planner: Planner,
    plan: Plan,
    times: Vec<f64>,
    failures: usize,
}

impl Side {
    fn new(limits: &Limits, cfg: PlannerConfig) -> Result<Side> {
        Ok(Side {
            planner: Planner::new(limits, cfg)?,
            plan: Plan::hold([0.0; NJ], 0.0),
            times: Vec::new(),
            failures: 0,
        })
    }

    /// One timed replan (µs and the outcome).
    fn solve(
        &mut self,
        x0: &JointState,
        q_f: &[f64; NJ],
        t_k: f64,
        t_f: f64,
    ) -> (f64, Result<SolveInfo, PlanError>) {
        let start = Instant::now();
        let r = self.planner.plan(x0, q_f, t_k, t_f, &mut self.plan);
        (start.elapsed().as_secs_f64() * 1e6, r)
    }

    fn report(&mut self) -> SolverReport {
        self.times.sort_by(f64::total_cmp);
        let t = &self.times;
        SolverReport {
            solver: self.planner.config().solver.as_str(),
            p50_us: percentile(t, 0.5),
            p90_us: percentile(t, 0.9),
            p99_us: percentile(t, 0.99),
            max_us: t.last().copied().unwrap_or(f64::NAN),
            mean_us: t.iter().sum::<f64>() / t.len().max(1) as f64,
            failures: self.failures,
        }
    }
}

/// What one run of goals counted.
#[derive(Debug, Default)]
struct Tally {
    replans: usize,
    redrawn: usize,
    redrawn_disagree: usize,
    disagree: usize,
}

/// Runs `goals` random feasible goals through both solvers; records timings only if `timed`.
fn run_goals(
    goals: u64,
    rng: &mut SplitMix64,
    cfg: &PlannerConfig,
    limits: &Limits,
    sides: &mut [Side; 2],
    timed: bool,
    stop_after: Option<usize>,
) -> Tally {
    let mut tally = Tally::default();
    let mut done = 0;
    let mut solves = 0usize;
    while done < goals && stop_after.is_none_or(|n| tally.replans < n) {
        let q0 = rng.joints(limits);
        let q_f = rng.joints(limits);
        let t_f = rng.uniform(TF_RANGE.0, TF_RANGE.1);
        let sched = Schedule::new(cfg.delay, t_f, cfg);
        let mut in_force: Option<Plan> = None;
        for (m, t_k) in sched.deploy_times().enumerate() {
            let x0 = match &in_force {
                Some(p) => {
                    let s = p.sample(t_k);
                    JointState {
                        q: s.q,
                        dq: s.dq,
                        ddq: s.ddq,
                    }
                }
                None => JointState::at_rest(q0),
            };
            // Alternate which solver goes first.
            let [d, c] = &mut *sides;
            let ((t_d, r_d), (t_c, r_c)) = if solves.is_multiple_of(2) {
                let d = d.solve(&x0, &q_f, t_k, t_f);
                (d, c.solve(&x0, &q_f, t_k, t_f))
            } else {
                let c = c.solve(&x0, &q_f, t_k, t_f);
                (d.solve(&x0, &q_f, t_k, t_f), c)
            };
            solves += 1;
            if m == 0 && r_d.is_err() {
                tally.redrawn += 1;
                if r_c.is_ok() {
                    tally.redrawn_disagree += 1;
                }
                break;
            }
            if m == 0 {
                done += 1;
            }
            tally.replans += 1;
            if status(&r_d) != status(&r_c) {
                tally.disagree += 1;
            }
            for (side, (t, r)) in sides.iter_mut().zip([(t_d, &r_d), (t_c, &r_c)]) {
                if timed {
                    side.times.push(t);
                    if r.is_err() {
                        side.failures += 1;
                    }
                }
            }
            if r_d.is_ok() {
                in_force = Some(sides[0].plan);
            }
        }
    }
    tally
}

fn check(args: &PlanBenchArgs) -> Result<()> {
    if !(1..=MAX_GOALS).contains(&args.goals) {
        bail!("--goals: {} is outside [1, {MAX_GOALS}]", args.goals);
    }
    let n = args.metaperiod / TICK;
    let whole = args.metaperiod.is_finite() && n >= 1.0 - 1e-9 && (n - n.round()).abs() < 1e-6;
    if !(whole && args.metaperiod <= 10.0) {
        bail!(
            "--metaperiod: {} s must be a whole number of 1 ms ticks in [0.001, 10] s",
            args.metaperiod
        );
    }
    Ok(())
}

/// Runs `unstuck bench plan`.
fn plan(args: &PlanBenchArgs) -> Result<()> {
    check(args)?;
    let limits = Limits::panda();
    let lib = PlannerConfig::default();
    // The planning delay only sets the first deployment time here; it must stay below the
    // metaperiod (a 1 ms metaperiod plans from the state of the same tick).
    let cfg = PlannerConfig {
        metaperiod: args.metaperiod,
        delay: lib.delay.min(args.metaperiod - TICK).max(0.0),
        ..lib
    };
    let default = SolverKind::default();
    let mut sides = [
        Side::new(
            &limits,
            PlannerConfig {
                solver: default,
                ..cfg
            },
        )?,
        Side::new(
            &limits,
            PlannerConfig {
                solver: SolverKind::Clarabel,
                ..cfg
            },
        )?,
    ];
    let mut warm_rng = seeded(args.seed ^ 0x7761_726d_7570);
    run_goals(
        MAX_GOALS,
        &mut warm_rng,
        &cfg,
        &limits,
        &mut sides,
        false,
        Some(WARMUP_REPLANS),
    );
    let mut rng = seeded(args.seed);
    let t = run_goals(args.goals, &mut rng, &cfg, &limits, &mut sides, true, None);
    let [d, c] = &mut sides;
    let (d, c) = (d.report(), c.report());
    let report = BenchReport {
        replans: t.replans,
        goals: args.goals,
        redrawn_goals: t.redrawn,
        redrawn_disagreements: t.redrawn_disagree,
        status_disagreements: t.disagree,
        metaperiod: args.metaperiod,
        seed: args.seed,
        t_f_range: [TF_RANGE.0, TF_RANGE.1],
        ratio_p50: c.p50_us / d.p50_us,
        ratio_p99: c.p99_us / d.p99_us,
        default: d,
        clarabel: c,
    };
    if args.json {
        out!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_human(&report);
    }
    Ok(())
}

fn print_human(r: &BenchReport) {
    out!(
        "bench plan: {} replans (7 joints each) over {} goals, T_F in [{}, {}] s, metaperiod {} s, \
         seed {} ({} infeasible goals drawn again)",
        r.replans,
        r.goals,
        r.t_f_range[0],
        r.t_f_range[1],
        r.metaperiod,
        r.seed,
        r.redrawn_goals
    );
    out!(
        "{:<12} {:>10} {:>10} {:>10} {:>10} {:>10} {:>7}",
        "solver",
        "p50 µs",
        "p90 µs",
        "p99 µs",
        "max µs",
        "mean µs",
        "failed"
    );
    for (s, tag) in [(&r.default, " (default)"), (&r.clarabel, "")] {
        out!(
            "{:<12} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>7}{tag}",
            s.solver,
            s.p50_us,
            s.p90_us,
            s.p99_us,
            s.max_us,
            s.mean_us,
            s.failures
        );
    }
    out!(
        "ratio {} / {}: {:.2}x at p50, {:.2}x at p99",
        r.clarabel.solver,
        r.default.solver,
        r.ratio_p50,
        r.ratio_p99
    );
    out!(
        "status disagreements: {} of {} replans ({} of the {} redrawn first replans)",
        r.status_disagreements,
        r.replans,
        r.redrawn_disagreements,
        r.redrawn_goals
    );
}

/// Runs `unstuck bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.what {
        BenchWhat::Plan(a) => plan(a),
        BenchWhat::Loop(a) => crate::bench_loop::run(a),
        BenchWhat::Nullspace(a) => crate::bench_nullspace::run(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_the_generator() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 51.0);
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert!(percentile(&[], 0.5).is_nan());
        let (mut a, mut b) = (seeded(7), seeded(7));
        let l = Limits::panda();
        assert_eq!(a.joints(&l), b.joints(&l));
        for q in a.joints(&l).iter().zip(l.q_min.iter().zip(&l.q_max)) {
            let (q, (lo, hi)) = q;
            assert!(q > lo && q < hi);
        }
    }

    #[test]
    fn bad_arguments_name_the_flag() {
        let args = |goals, metaperiod| PlanBenchArgs {
            goals,
            metaperiod,
            seed: 1,
            json: false,
        };
        let e = check(&args(0, 0.1)).unwrap_err().to_string();
        assert_eq!(e, "--goals: 0 is outside [1, 100000]");
        for m in [0.0, -0.1, 0.0005, 0.1005, 11.0, f64::NAN] {
            let e = check(&args(1, m)).unwrap_err().to_string();
            assert!(e.starts_with("--metaperiod: "), "{e}");
            assert!(e.ends_with("in [0.001, 10] s"), "{e}");
        }
        assert!(check(&args(1, 0.001)).is_ok());
        assert!(check(&args(5, 0.1)).is_ok());
    }
}
