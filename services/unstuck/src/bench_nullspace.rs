//! `unstuck bench nullspace [--scenario NAME]… [--out DIR] [--json]`: what the null-space
//! motion buys and costs, per scenario, for the paper's profile and the `"sustained"` one, open
//! and closed loop, with the goal fixed (the paper) or following the self-motion manifold.
//!
//! Every case is a real run of the stack (`unstuck run` in lockstep, a process per role, its own
//! namespace), so the numbers are those a user gets. Each scenario also runs without null-space
//! motion, open and closed loop: the reference path. Per case:
//!
//! - `stiction_exposure`: the share of the motion's interior ([0.1, 0.9] T_F) in which each
//!   joint's measured |q̇| is below 0.01 rad/s (the run summary's own figure);
//! - `still_while_movable`: the same share counted only over the interior ticks at which the
//!   joint's null-space component |n_i(q)| (the unit basis vector of ker J at the measured q,
//!   from the model, independently of the shaper) is at least [`MOVABLE`]; `null` for a joint
//!   that never is;
//! - `max_ee_deviation_mm` / `_deg`: the largest distance (rotation angle) between the end
//!   effector and where it is at the same tick in the reference run of the same loop;
//! - `peak_dq_mpc_diff`: the largest |q̇_MPC − q̇_MPC of the reference| over joints and ticks:
//!   how much the MPC changes its motion because of the null-space motion;
//! - `movable_at_ends`: whether the joint's null-space component is at least [`MOVABLE`] at the
//!   first and the last tick of the run (start and goal): the joints the profile must keep
//!   moving (issue 22's target: still at most 1 % of the interior);
//! - `max_ddq_ns` / `max_ddq_ns_joint`: the largest |q̈_NS| = |q̇_NS[k+1] − q̇_NS[k]| / 1 ms over
//!   joints and consecutive ticks (rad/s²): what a hand on the arm feels of the null-space
//!   motion (ARCHITECTURE §5.3); `max_step_dq_ref` / `_joint`: the largest |q̇_ref[k+1] −
//!   q̇_ref[k]| (rad/s per tick), the MPC's part included;
//! - the final error (eq. 23), the run's status, limit violations, safe stops and reflexes.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Rotation3;
use serde::Serialize;
use unstuck_model::{ArmModel, JointVec, NullSpace, NJ};
use unstuck_planner::GoalUpdate;
use unstuck_shaper::NullspaceProfile;

use crate::scenario::{LoopMode, Scenario};
use crate::summary::STILL_VELOCITY;

/// The scenarios run by default: short motions (3 and 5 s), a pose held 8 s, a slow motion
/// (25 s, MPC velocities near 0.02 rad/s) and a long one (60 s).
pub const DEFAULT_SCENARIOS: [&str; 5] = [
    "reach-3s",
    "exp3-joint3-still",
    "hold-pose",
    "slow-25s",
    "bench-60s",
];
/// A joint counts as movable by the null space at a tick when its component is at least this.
pub const MOVABLE: f64 = 0.1;

/// Arguments of `unstuck bench nullspace`.
#[derive(Debug, clap::Args)]
pub struct NullspaceBenchArgs {
    /// A shipped scenario's name or a scenario file; repeat for several (default: reach-3s,
    /// exp3-joint3-still, hold-pose, slow-25s, bench-60s).
    #[arg(long = "scenario", value_name = "NAME")]
    scenarios: Vec<String>,
    /// Directory for the runs (default: runs/bench-nullspace-<unix time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print the results as JSON instead of tables.
    #[arg(long)]
    json: bool,
}

/// One case of a scenario.
#[derive(Debug, Clone, Copy)]
struct Case {
    name: &'static str,
    loop_mode: LoopMode,
    nullspace: bool,
    profile: NullspaceProfile,
    goal_update: GoalUpdate,
}

const fn case(
    name: &'static str,
    loop_mode: LoopMode,
    nullspace: bool,
    profile: NullspaceProfile,
    goal_update: GoalUpdate,
) -> Case {
    Case {
        name,
        loop_mode,
        nullspace,
        profile,
        goal_update,
    }
}

use GoalUpdate::{Fixed, SelfMotion};
use LoopMode::{Closed, Open};
use NullspaceProfile::{Paper, Sustained};

/// The references first (one per loop), then the cases compared with them.
const CASES: [Case; 8] = [
    case("reference open", Open, false, Paper, Fixed),
    case("reference closed", Closed, false, Paper, Fixed),
    case("open paper", Open, true, Paper, Fixed),
    case("open sustained", Open, true, Sustained, Fixed),
    case("closed paper fixed", Closed, true, Paper, Fixed),
    case("closed paper self-motion", Closed, true, Paper, SelfMotion),
    case("closed sustained fixed", Closed, true, Sustained, Fixed),
    case(
        "closed sustained self-motion",
        Closed,
        true,
        Sustained,
        SelfMotion,
    ),
];

/// What one case measured.
#[derive(Debug, Clone, Serialize)]
struct CaseReport {
    case: &'static str,
    #[serde(rename = "loop")]
    loop_mode: &'static str,
    nullspace: bool,
    profile: &'static str,
    goal_update: &'static str,
    status: String,
    stiction_exposure: Vec<f64>,
    still_while_movable: Vec<Option<f64>>,
    /// Share of the interior in which each joint is movable (|n_i| ≥ [`MOVABLE`]).
    movable_share: Vec<f64>,
    /// Whether each joint is movable at the run's first and last tick.
    movable_at_ends: Vec<bool>,
    /// Largest |q̈_NS| per tick over joints (rad/s²), and its joint (1-based).
    max_ddq_ns: f64,
    max_ddq_ns_joint: usize,
    /// Largest |Δq̇_ref| from one tick to the next over joints (rad/s), and its joint.
    max_step_dq_ref: f64,
    max_step_dq_ref_joint: usize,
    max_ee_deviation_mm: f64,
    max_ee_deviation_deg: f64,
    peak_dq_mpc_diff: f64,
    final_error_mm: f64,
    final_error_deg: f64,
    limit_violations: u64,
    safe_stops: u64,
    reflexes: u64,
    run_dir: String,
}

#[derive(Debug, Clone, Serialize)]
struct ScenarioReport {
    scenario: String,
    tf: f64,
    cases: Vec<CaseReport>,
}

#[derive(Debug, Serialize)]
struct Report {
    scenarios: Vec<ScenarioReport>,
}

/// The per-tick series of a run (`series.csv`), the columns used here.
struct Series {
    tick: Vec<u64>,
    q: Vec<[f64; NJ]>,
    dq: Vec<[f64; NJ]>,
    dq_mpc: Vec<[f64; NJ]>,
    dq_ns: Vec<[f64; NJ]>,
    dq_ref: Vec<[f64; NJ]>,
    ee: Vec<[f64; 6]>,
}

impl Series {
    fn read(path: &Path) -> Result<Series> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .context("series.csv is empty")?
            .split(',')
            .collect();
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .with_context(|| format!("series.csv has no column {name}"))
        };
        let cols = |prefix: &str| -> Result<[usize; NJ]> {
            let mut c = [0; NJ];
            for (i, x) in c.iter_mut().enumerate() {
                *x = col(&format!("{prefix}{}", i + 1))?;
            }
            Ok(c)
        };
        let (tick, q, dq, dq_mpc) = (col("tick")?, cols("q")?, cols("dq")?, cols("dq_mpc")?);
        let (dq_ns, dq_ref) = (cols("dq_ns")?, cols("dq_ref")?);
        let ee = ["ee_x", "ee_y", "ee_z", "ee_rz", "ee_ry", "ee_rx"]
            .map(col)
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
        let mut s = Series {
            tick: vec![],
            q: vec![],
            dq: vec![],
            dq_mpc: vec![],
            dq_ns: vec![],
            dq_ref: vec![],
            ee: vec![],
        };
        for (n, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').collect();
            let num = |c: usize| -> Result<f64> {
                f.get(c)
                    .and_then(|x| x.parse().ok())
                    .with_context(|| format!("series.csv line {}: column {c}", n + 2))
            };
            let row = |c: &[usize; NJ]| -> Result<[f64; NJ]> {
                let mut r = [0.0; NJ];
                for (x, &c) in r.iter_mut().zip(c) {
                    *x = num(c)?;
                }
                Ok(r)
            };
            s.tick.push(num(tick)? as u64);
            s.q.push(row(&q)?);
            s.dq.push(row(&dq)?);
            s.dq_mpc.push(row(&dq_mpc)?);
            s.dq_ns.push(row(&dq_ns)?);
            s.dq_ref.push(row(&dq_ref)?);
            let mut e = [0.0; 6];
            for (x, &c) in e.iter_mut().zip(&ee) {
                *x = num(c)?;
            }
            s.ee.push(e);
        }
        Ok(s)
    }
}

fn rotation(ee: &[f64; 6]) -> Rotation3<f64> {
    // ZYX angles: R = Rz(rz) Ry(ry) Rx(rx).
    Rotation3::from_euler_angles(ee[5], ee[4], ee[3])
}

/// Runs one case: a scenario file of its own, `unstuck run` in lockstep, no recording.
fn run_case(base: &Scenario, c: &Case, dir: &Path, namespace: &str) -> Result<PathBuf> {
    let mut s = base.clone();
    s.loop_mode = c.loop_mode;
    s.nullspace = c.nullspace;
    s.nullspace_profile = c.profile;
    s.goal_update = c.goal_update;
    s.clock = None;
    s.faults.clear();
    crate::cases::run_case(&s, dir, "lockstep", namespace, None).with_context(|| c.name)
}

fn measure(
    panda: &ArmModel,
    c: &Case,
    run_dir: &Path,
    tf: f64,
    reference: Option<&Series>,
) -> Result<(CaseReport, Series)> {
    let summary = crate::cases::read_summary(run_dir)?;
    let series = Series::read(&run_dir.join("series.csv"))?;
    let num = |k: &str| summary[k].as_f64().unwrap_or(f64::NAN);
    let count = |k: &str| summary[k].as_u64().unwrap_or(0);
    let (lo, hi) = (0.1 * tf, 0.9 * tf);
    let mut still = [0u64; NJ];
    let mut movable = [0u64; NJ];
    let mut interior = 0u64;
    for (n, &tick) in series.tick.iter().enumerate() {
        let t = tick as f64 * 1e-3;
        if t < lo || t > hi {
            continue;
        }
        interior += 1;
        let q = JointVec::from(series.q[n]);
        let basis = NullSpace::of(&panda.jacobian(&q)).basis_vector;
        for i in 0..NJ {
            if basis[i].abs() >= MOVABLE {
                movable[i] += 1;
                if series.dq[n][i].abs() < STILL_VELOCITY {
                    still[i] += 1;
                }
            }
        }
    }
    let movable_at = |n: usize| {
        let basis = NullSpace::of(&panda.jacobian(&JointVec::from(series.q[n]))).basis_vector;
        std::array::from_fn::<bool, NJ, _>(|i| basis[i].abs() >= MOVABLE)
    };
    let ends = match series.tick.len() {
        0 => [false; NJ],
        n => {
            let (a, b) = (movable_at(0), movable_at(n - 1));
            std::array::from_fn(|i| a[i] && b[i])
        }
    };
    let (ddq_ns, step_ref) = (
        largest_step(&series.tick, &series.dq_ns),
        largest_step(&series.tick, &series.dq_ref),
    );
    let (mut dev_mm, mut dev_deg, mut dq_diff) = (0.0f64, 0.0f64, 0.0f64);
    if let Some(r) = reference {
        let at: HashMap<u64, usize> = r.tick.iter().enumerate().map(|(n, &k)| (k, n)).collect();
        for (n, tick) in series.tick.iter().enumerate() {
            let Some(&m) = at.get(tick) else { continue };
            let (a, b) = (&series.ee[n], &r.ee[m]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            dev_mm = dev_mm.max(d * 1e3);
            dev_deg = dev_deg.max((rotation(a) * rotation(b).inverse()).angle().to_degrees());
            for i in 0..NJ {
                dq_diff = dq_diff.max((series.dq_mpc[n][i] - r.dq_mpc[m][i]).abs());
            }
        }
    }
    let exposure = summary["stiction_exposure"]
        .as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default();
    let report = CaseReport {
        case: c.name,
        loop_mode: match c.loop_mode {
            Closed => "closed",
            Open => "open",
        },
        nullspace: c.nullspace,
        profile: c.profile.as_str(),
        goal_update: c.goal_update.as_str(),
        status: summary["status"].as_str().unwrap_or("?").to_string(),
        stiction_exposure: exposure,
        still_while_movable: (0..NJ)
            .map(|i| (movable[i] > 0).then(|| still[i] as f64 / movable[i] as f64))
            .collect(),
        movable_share: (0..NJ)
            .map(|i| movable[i] as f64 / interior.max(1) as f64)
            .collect(),
        movable_at_ends: ends.to_vec(),
        max_ddq_ns: ddq_ns.0 / 1e-3,
        max_ddq_ns_joint: ddq_ns.1 + 1,
        max_step_dq_ref: step_ref.0,
        max_step_dq_ref_joint: step_ref.1 + 1,
        max_ee_deviation_mm: dev_mm,
        max_ee_deviation_deg: dev_deg,
        peak_dq_mpc_diff: dq_diff,
        final_error_mm: num("final_position_error_mm"),
        final_error_deg: num("final_orientation_error_deg"),
        limit_violations: count("limit_violations"),
        safe_stops: count("safe_stops"),
        reflexes: count("reflexes"),
        run_dir: run_dir.display().to_string(),
    };
    Ok((report, series))
}

/// The largest |x[n+1][i] − x[n][i]| over joints and rows one tick apart (NaN rows skipped),
/// and its joint (0-based).
fn largest_step(tick: &[u64], x: &[[f64; NJ]]) -> (f64, usize) {
    let mut best = (0.0f64, 0usize);
    for n in 1..x.len().min(tick.len()) {
        if tick[n] != tick[n - 1] + 1 {
            continue;
        }
        for (i, (a, b)) in x[n].iter().zip(&x[n - 1]).enumerate() {
            let d = (a - b).abs();
            if d > best.0 {
                best = (d, i);
            }
        }
    }
    best
}

/// Tables: per case the worst stiction exposure of the joints movable at start and goal (and
/// which joint), the worst share over the ticks a joint is movable, the largest |q̈_NS| and
/// |Δq̇_ref| per tick, the largest end-effector deviation from the reference, the peak
/// |Δq̇_MPC| and the final error.
fn print_human(r: &Report) {
    for s in &r.scenarios {
        println!("\n{}  (T_F {} s)", s.scenario, s.tf);
        println!(
            "  {:<30} {:>14} {:>15} {:>12} {:>14} {:>10} {:>9} {:>9}  status",
            "case",
            "still % (ends)",
            "still-movable %",
            "q̈_NS rad/s²",
            "Δq̇_ref /tick",
            "EE dev mm",
            "Δq̇_MPC",
            "final mm"
        );
        for c in &s.cases {
            // Of the joints the null space can move at start and goal.
            let worst = c
                .stiction_exposure
                .iter()
                .enumerate()
                .filter(|&(i, _)| c.movable_at_ends.get(i).copied().unwrap_or(false))
                .fold(None, |b: Option<(usize, f64)>, (i, &x)| match b {
                    Some((_, y)) if y >= x => b,
                    _ => Some((i, x)),
                });
            let worst_movable = c
                .still_while_movable
                .iter()
                .enumerate()
                .filter_map(|(i, x)| x.map(|x| (i, x)))
                .fold(None, |b: Option<(usize, f64)>, (i, x)| match b {
                    Some((_, y)) if y >= x => b,
                    _ => Some((i, x)),
                });
            let share = |w: Option<(usize, f64)>| {
                w.map(|(i, x)| format!("{:.2} ({})", 100.0 * x, i + 1))
                    .unwrap_or_else(|| "-".into())
            };
            println!(
                "  {:<30} {:>14} {:>15} {:>12} {:>14} {:>10.3} {:>9.3} {:>9.3}  {}",
                c.case,
                share(worst),
                share(worst_movable),
                format!("{:.3} ({})", c.max_ddq_ns, c.max_ddq_ns_joint),
                format!("{:.4} ({})", c.max_step_dq_ref, c.max_step_dq_ref_joint),
                c.max_ee_deviation_mm,
                c.peak_dq_mpc_diff,
                c.final_error_mm,
                c.status
            );
        }
    }
}

/// Runs the bench.
pub fn run(args: &NullspaceBenchArgs) -> Result<()> {
    let panda = ArmModel::panda()?;
    let names: Vec<String> = if args.scenarios.is_empty() {
        DEFAULT_SCENARIOS.iter().map(|s| s.to_string()).collect()
    } else {
        args.scenarios.clone()
    };
    let scenarios = names
        .iter()
        .map(|n| Scenario::load(n, &panda).with_context(|| format!("--scenario {n}")))
        .collect::<Result<Vec<_>>>()?;
    let out = crate::launch::out_dir(args.out.as_deref(), "bench-nullspace");
    let mut report = Report { scenarios: vec![] };
    for (k, s) in scenarios.iter().enumerate() {
        let mut cases = vec![];
        let mut refs: [Option<Series>; 2] = [None, None];
        for (n, c) in CASES.iter().enumerate() {
            let dir = out
                .join(format!("{k}-{}", s.name))
                .join(c.name.replace(' ', "-"));
            let namespace = format!("nsbench{}x{k}x{n}", std::process::id());
            eprintln!("bench nullspace: {} / {}", s.name, c.name);
            let run_dir = run_case(s, c, &dir, &namespace)?;
            let slot = usize::from(c.loop_mode == Closed);
            let reference = if c.nullspace {
                refs[slot].as_ref()
            } else {
                None
            };
            let (r, series) = measure(&panda, c, &run_dir, s.tf, reference)?;
            if !c.nullspace {
                refs[slot] = Some(series);
            }
            cases.push(r);
        }
        report.scenarios.push(ScenarioReport {
            scenario: s.name.clone(),
            tf: s.tf,
            cases,
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_human(&report);
        println!("\nruns in {}", out.display());
    }
    Ok(())
}
