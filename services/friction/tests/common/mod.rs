//! Drives the simulator and the estimator together at library level (no processes).

#![allow(dead_code)]

use unstuck_bridge::{Backend, BackendCommand, SimBackend};
use unstuck_friction::{FrictionConfig, FrictionNode};
use unstuck_model::ArmModel;
use unstuck_msgs::FrictionMsg;
use unstuck_sim::{Sim, SimConfig, Truth};

/// One estimate with the simulator's truth at the estimate's tick.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    pub est: FrictionMsg,
    pub truth: Truth,
}

/// Runs `ticks` ticks of `command(t)` through the sim and the node; returns every estimate with
/// its truth, and the node.
/// The states are the bridge's own of the simulator ([`unstuck_bridge::BackendState::state_msg`]).
pub fn run(
    sim_config: SimConfig,
    config: FrictionConfig,
    ticks: u64,
    mut command: impl FnMut(f64) -> BackendCommand,
) -> (Vec<Pair>, FrictionNode) {
    let panda = ArmModel::panda().expect("model");
    let mut robot = SimBackend::new(Sim::new(panda.clone(), sim_config).expect("sim"));
    let mut node = FrictionNode::new(panda, config).expect("node");
    let mut truths: Vec<Truth> = Vec::new();
    let mut out = Vec::new();
    for k in 0..=ticks {
        if k > 0 {
            robot
                .step(&command((k - 1) as f64 * 1e-3))
                .expect("the simulator steps");
        }
        truths.push(*robot.sim().truth());
        let s = robot.state();
        if let Some(e) = node.on_state(&s.state_msg(s.tick)).expect("valid state") {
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
