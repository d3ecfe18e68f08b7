//! Benchmark of one full 7-joint replan (`Planner::plan`: 7 Clarabel QPs, terminal projection,
//! knot integration, control-point limit check) along real shrinking-horizon sequences:
//! random feasible goals, every metaperiod from t_k = δ to T_F − min_remaining, initial state
//! from the plan in force (perfect tracking). Prints p50/p99/max wall time in µs.
//!
//! `cargo bench -p unstuck-planner` (optional argument: number of goals, default 80).

use std::time::Instant;

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use unstuck_model::{Limits, NJ};
use unstuck_planner::{JointState, Planner, PlannerConfig, Schedule};
use unstuck_trajectory::Plan;

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let k = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[k]
}

fn main() {
    let goals: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(80);
    let limits = Limits::panda();
    let cfg = PlannerConfig::default();
    let mut planner = match Planner::new(&limits, cfg) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("planner: {e}");
            std::process::exit(1);
        }
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2021);
    let mut times = Vec::new();
    let mut iters = Vec::new();
    let mut failures = 0usize;
    let mut skipped_goals = 0usize;
    let mut plan = Plan::hold([0.0; NJ], 0.0);
    let mut g = 0;
    while g < goals {
        let rand_q = |rng: &mut Xoshiro256PlusPlus| -> [f64; NJ] {
            std::array::from_fn(|i| {
                let (lo, hi) = (limits.q_min[i], limits.q_max[i]);
                let c = 0.5 * (lo + hi);
                let w = 0.4 * (hi - lo);
                uniform(rng, c - w, c + w)
            })
        };
        let q0 = rand_q(&mut rng);
        let q_f = rand_q(&mut rng);
        let t_f = uniform(&mut rng, 2.0, 6.0);
        let sched = Schedule::new(cfg.delay, t_f, &cfg);
        let mut x = JointState::at_rest(q0);
        let mut first = true;
        for t_k in sched.deploy_times() {
            if !first {
                let s = plan.sample(t_k);
                x = JointState {
                    q: s.q,
                    dq: s.dq,
                    ddq: s.ddq,
                };
            }
            let start = Instant::now();
            let r = planner.plan(&x, &q_f, t_k, t_f, &mut plan);
            let us = start.elapsed().as_secs_f64() * 1e6;
            match r {
                Ok(info) => {
                    times.push(us);
                    iters.push(info.iterations as f64);
                }
                Err(_) if first => {
                    // Infeasible random goal: draw another one (not timed).
                    skipped_goals += 1;
                    break;
                }
                Err(e) => {
                    failures += 1;
                    eprintln!("  replan at t_k = {t_k:.2} of T_F = {t_f:.2}: {e}");
                }
            }
            if first {
                first = false;
                g += 1;
            }
        }
    }
    times.sort_by(f64::total_cmp);
    iters.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    println!(
        "replan (7 joints, H = 25, QP (variables, equalities, inequalities) = {:?}): {} replans over {goals} goals ({skipped_goals} infeasible goals redrawn, {failures} failed replans)",
        planner.qp_size(),
        times.len()
    );
    println!(
        "  wall time µs: p50 {:.0}  p99 {:.0}  max {:.0}  mean {:.0}",
        percentile(&times, 0.5),
        percentile(&times, 0.99),
        times.last().copied().unwrap_or(f64::NAN),
        mean
    );
    println!(
        "  Clarabel iterations (max over joints): p50 {:.0}  p99 {:.0}  max {:.0}",
        percentile(&iters, 0.5),
        percentile(&iters, 0.99),
        iters.last().copied().unwrap_or(f64::NAN)
    );
}
