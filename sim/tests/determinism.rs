//! One seed for all randomness: the same seed and the same commands give bit-identical states.

mod common;

use unstuck_model::JointVec;
use unstuck_sim::{Command, Push, RobotState, SimConfig, Truth};

fn bits(v: &JointVec) -> [u64; 7] {
    std::array::from_fn(|i| v[i].to_bits())
}

/// Everything observable of a tick, as bit patterns.
fn fingerprint(s: &RobotState, t: &Truth) -> Vec<u64> {
    let mut f = vec![s.tick, s.time.to_bits()];
    for v in [
        &s.q,
        &s.dq,
        &s.tau_j,
        &s.tau_ext_hat,
        &s.q_d,
        &s.dq_d,
        &s.tau_j_d,
        &t.q,
        &t.dq,
        &t.ddq,
        &t.tau_fric,
        &t.tau_motor,
        &t.breakaway,
    ] {
        f.extend(bits(v));
    }
    f.extend(t.stuck.iter().map(|&b| u64::from(b)));
    f
}

/// 2 s: a velocity sine slow enough for the joints to stick at each reversal, a push, noise and
/// stiction variation on (the defaults).
fn run(seed: u64) -> Vec<Vec<u64>> {
    let cfg = SimConfig {
        seed,
        pushes: vec![Push {
            start: 0.5,
            duration: 1.0,
            ramp: 0.2,
            force: [5.0, -3.0, 2.0],
            moment: [0.0, 0.1, 0.0],
        }],
        ..SimConfig::default()
    };
    let mut s = common::sim(cfg);
    let mut out = Vec::with_capacity(2000);
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let dq = JointVec::from_fn(|i, _| 0.05 * (6.0 * t + i as f64).sin() * (4.0 * t).sin());
        let st = *s.step(&Command::Velocity(dq));
        out.push(fingerprint(&st, s.truth()));
    }
    out
}

#[test]
fn same_seed_same_bits() {
    let a = run(7);
    let b = run(7);
    assert_eq!(a.len(), b.len());
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "tick {k} differs");
    }
}

#[test]
fn other_seed_other_noise() {
    let a = run(7);
    let c = run(8);
    assert_ne!(a[10], c[10]);
}
