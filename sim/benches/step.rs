//! Benchmark of one `Sim::step` (velocity interface, friction and stiction on, noise on, the
//! default 4 substeps), printing percentiles. `cargo bench -p unstuck-sim`.

use std::time::Instant;

use unstuck_model::{ArmModel, JointVec};
use unstuck_sim::{Command, Push, Sim, SimConfig};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn run(name: &str, cfg: SimConfig, n: usize) {
    let panda = ArmModel::panda().expect("vendored URDF");
    let mut sim = Sim::new(panda, cfg).expect("config");
    let mut times = Vec::with_capacity(n);
    let warmup = 1000;
    for k in 0..n + warmup {
        let t = k as f64 * 1e-3;
        // Slow enough that joints stick at the reversals: the stick–slip paths are exercised.
        let dq = JointVec::from_fn(|i, _| 0.1 * (2.0 * t + i as f64).sin() * (1.5 * t).sin());
        let c = Command::Velocity(dq);
        let t0 = Instant::now();
        let st = sim.step(&c);
        let dt = t0.elapsed().as_secs_f64() * 1e6;
        assert!(st.error.is_none(), "{:?}", st.error);
        if k >= warmup {
            times.push(dt);
        }
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / n as f64;
    println!(
        "{name:<34} n={n}  p50 {:7.1} µs  p99 {:7.1} µs  max {:7.1} µs  mean {:7.1} µs",
        percentile(&times, 0.5),
        percentile(&times, 0.99),
        times[n - 1],
        mean
    );
}

fn main() {
    let n = 20_000;
    run(
        "step, velocity, friction, 4 substeps",
        SimConfig::default(),
        n,
    );
    run(
        "step, same, with an operator push",
        SimConfig {
            pushes: vec![Push {
                start: 0.0,
                duration: 100.0,
                ramp: 0.5,
                force: [5.0, 0.0, -3.0],
                moment: [0.0; 3],
            }],
            ..SimConfig::default()
        },
        n,
    );
    run(
        "step, 2 substeps",
        SimConfig {
            substeps: 2,
            ..SimConfig::default()
        },
        n,
    );
}
