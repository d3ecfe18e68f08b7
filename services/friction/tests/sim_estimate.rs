//! The estimator on simulated data against the simulator's true friction (`Truth::tau_fric`),
//! away from zero velocity (sliding over the whole filter window) and, with stiction off,
//! everywhere.

mod common;

use common::{away_from_zero, error_where, run};
use unstuck_bridge::BackendCommand;
use unstuck_friction::{FrictionConfig, TorqueFilter};
use unstuck_model::JointVec;
use unstuck_msgs::NJ;
use unstuck_sim::SimConfig;

/// Every joint on A sin(2πt/T) through the velocity interface (A = 0.3 rad/s, 0.5 on the wrist;
/// T = 1.6 … 2.8 s so the joints reverse at different times).
fn sines(t: f64) -> BackendCommand {
    let mut v = JointVec::zeros();
    for i in 0..NJ {
        let amp = if i >= 4 { 0.5 } else { 0.3 };
        let period = 1.6 + 0.2 * i as f64;
        v[i] = amp * (2.0 * std::f64::consts::PI * t / period).sin();
    }
    BackendCommand::Velocity(v)
}

fn check(label: &str, sim: SimConfig, config: FrictionConfig, rms_bound: f64, max_bound: f64) {
    let m = config.window;
    let (pairs, node) = run(sim, config, 4000, sines);
    assert_eq!(node.gaps(), 0);
    for i in 0..NJ {
        let (rms, max, n) = error_where(&pairs, i, |k| away_from_zero(&pairs, k, i, m, 0.05));
        eprintln!(
            "{label}: joint {} rms {rms:.4} Nm max {max:.4} Nm ({n} samples)",
            i + 1
        );
        assert!(n > 3000, "joint {}: {n} samples", i + 1);
        assert!(rms < rms_bound, "{label} joint {}: rms {rms}", i + 1);
        assert!(max < max_bound, "{label} joint {}: max {max}", i + 1);
    }
}

/// Default config (window 20, torques through the same window), default simulator (friction,
/// stiction with variation, sensor noise). Measured (seed 1), joints 1–7, rms / max (Nm):
/// 0.009/0.028, 0.015/0.052, 0.012/0.037, 0.011/0.041, 0.007/0.028, 0.007/0.020, 0.007/0.027.
#[test]
fn matches_the_true_friction_away_from_zero_velocity() {
    check(
        "savgol m=20",
        SimConfig::default(),
        FrictionConfig::default(),
        0.02,
        0.08,
    );
}

/// The paper's per-sample variant: the centre tick's torques. The τ̂_ext noise (0.03 Nm) and
/// the internal controller's tick-to-tick torque noise (its damping times the q̇ noise) go
/// straight into the estimate. Measured rms 0.030–0.048 Nm, max 0.11–0.24 Nm.
#[test]
fn raw_torques_carry_the_sensor_noise() {
    check(
        "raw m=20",
        SimConfig::default(),
        FrictionConfig {
            torque_filter: TorqueFilter::Raw,
            ..FrictionConfig::default()
        },
        0.06,
        0.35,
    );
}

/// Stiction off: the sliding law is smooth through zero, so the estimate follows the truth at
/// every velocity, reversals included (the sigmoid's slope near zero, up to φ1φ2/4 ≈ 1.8 Nm·s/rad,
/// is what limits the window there). Measured rms 0.007–0.015 Nm, max 0.02–0.055 Nm.
#[test]
fn without_stiction_it_matches_everywhere() {
    let mut sim = SimConfig::default();
    sim.friction.stiction = false;
    let config = FrictionConfig::default();
    let m = config.window;
    let (pairs, _) = run(sim, config, 4000, sines);
    for i in 0..NJ {
        let (rms, max, n) = error_where(&pairs, i, |k| k >= m && k + m < pairs.len());
        eprintln!(
            "no stiction: joint {} rms {rms:.4} Nm max {max:.4} Nm ({n})",
            i + 1
        );
        assert!(rms < 0.025, "joint {}: rms {rms}", i + 1);
        assert!(max < 0.1, "joint {}: max {max}", i + 1);
    }
}
