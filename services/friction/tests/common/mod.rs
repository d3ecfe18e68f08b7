//! Drives the simulator and the estimator together at library level (no processes).

#![allow(dead_code)]

use unstuck_friction::{FrictionConfig, FrictionNode};
use unstuck_model::Panda;
use unstuck_msgs::FrictionMsg;
use unstuck_sim::{Command, Sim, SimConfig, Truth};

pub use unstuck_testkit::state_msg;

/// One estimate with the simulator's truth at the estimate's tick.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    pub est: FrictionMsg,
    pub truth: Truth,
}

/// Runs `ticks` ticks of `command(t)` through the sim and the node; returns every estimate with
/// its truth, and the node.
pub fn run(
    sim_config: SimConfig,
    config: FrictionConfig,
    ticks: u64,
    mut command: impl FnMut(f64) -> Command,
) -> (Vec<Pair>, FrictionNode) {
    let panda = Panda::from_embedded().expect("model");
    let mut sim = Sim::new(panda.clone(), sim_config).expect("sim");
    let mut node = FrictionNode::new(panda.clone(), config).expect("node");
    let mut truths: Vec<Truth> = vec![*sim.truth()];
    let mut out = Vec::new();
    let first = state_msg(&panda, sim.state());
    if let Some(e) = node.on_state(&first).expect("valid state") {
        out.push(Pair {
            est: e,
            truth: truths[e.tick as usize],
        });
    }
    for k in 0..ticks {
        let c = command(k as f64 * 1e-3);
        let s = *sim.step(&c);
        truths.push(*sim.truth());
        let msg = state_msg(&panda, &s);
        if let Some(e) = node.on_state(&msg).expect("valid state") {
            out.push(Pair {
                est: e,
                truth: truths[e.tick as usize],
            });
        }
    }
    (out, node)
}

/// RMS and max of the estimate's error on joint `i` over the pairs `keep` selects.
pub fn error(pairs: &[Pair], i: usize, keep: impl Fn(&Pair) -> bool) -> (f64, f64, usize) {
    let (mut ss, mut mx, mut n) = (0.0, 0.0f64, 0);
    for p in pairs.iter().filter(|p| keep(p)) {
        let e = p.est.tau_fric[i] - p.truth.tau_fric[i];
        ss += e * e;
        mx = mx.max(e.abs());
        n += 1;
    }
    ((ss / n.max(1) as f64).sqrt(), mx, n)
}

/// Whether joint `i` is sliding with |q̇| > `speed` over the whole window ±`m` around pair `k`
/// (true state): no sticking, breakaway or reversal inside the filter's window.
pub fn away_from_zero(pairs: &[Pair], k: usize, i: usize, m: usize, speed: f64) -> bool {
    if k < m || k + m >= pairs.len() {
        return false;
    }
    pairs[k - m..=k + m]
        .iter()
        .all(|p| p.truth.dq[i].abs() > speed && !p.truth.stuck[i])
}

/// RMS and max of the error on joint `i` over the pairs whose index `keep` selects.
pub fn error_where(pairs: &[Pair], i: usize, keep: impl Fn(usize) -> bool) -> (f64, f64, usize) {
    let (mut ss, mut mx, mut n) = (0.0, 0.0f64, 0);
    for (k, p) in pairs.iter().enumerate() {
        if !keep(k) {
            continue;
        }
        let e = p.est.tau_fric[i] - p.truth.tau_fric[i];
        ss += e * e;
        mx = mx.max(e.abs());
        n += 1;
    }
    ((ss / n.max(1) as f64).sqrt(), mx, n)
}
