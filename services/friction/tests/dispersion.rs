//! Dispersion of τ̂_fric near zero velocity against elsewhere (the paper's Fig. 8): joint 1 on a
//! slow velocity sine (0.1 rad/s amplitude, 2 s period: 10 reversals in 10 s) through the
//! velocity interface, the other joints held, default estimator config (window 20, bins of
//! `DEFAULT_BIN_EDGES`, near zero = ±0.02 rad/s).

mod common;

use common::run;
use unstuck_bridge::BackendCommand;
use unstuck_friction::{dispersion, Dispersion, FrictionConfig};
use unstuck_model::JointVec;
use unstuck_sim::SimConfig;

fn joint1_dispersion(seed: u64, stiction: bool, variation: bool) -> Dispersion {
    let mut sim = SimConfig {
        seed,
        ..SimConfig::default()
    };
    sim.friction.stiction = stiction;
    sim.friction.stiction_variation = variation;
    let config = FrictionConfig::default();
    let near_zero = config.near_zero;
    let (_, node) = run(sim, config, 10_000, |t| {
        let mut v = JointVec::zeros();
        v[0] = 0.1 * (2.0 * std::f64::consts::PI * t / 2.0).sin();
        BackendCommand::Velocity(v)
    });
    let m = node.stats_msg();
    unstuck_friction::validate_stats(&m).expect("valid statistics");
    let d = dispersion(&m, near_zero)[0];
    eprintln!(
        "seed {seed} stiction {stiction} variation {variation}: σ near zero {:.4} Nm ({} samples), \
         elsewhere {:.4} Nm ({} samples)",
        d.near_zero.unwrap_or(f64::NAN),
        d.near_zero_count,
        d.elsewhere.unwrap_or(f64::NAN),
        d.elsewhere_count
    );
    d
}

/// With stiction (and its variation) on, a joint that reverses sticks at each reversal: while
/// stuck its friction is the holding torque, which the impedance loop ramps from one side's
/// Coulomb level to the episode's breakaway level, so τ̂_fric spreads widely at zero velocity.
/// Measured (seeds 1, 2): σ near zero 0.051 / 0.042 Nm against 0.012 / 0.012 Nm elsewhere; the
/// ±5 mrad/s bin alone 0.136 / 0.114 Nm (the paper's Fig. 8: 0.13 against 0.03 Nm).
///
/// With stiction off the sliding law is smooth through zero and the dispersion near zero is no
/// larger than elsewhere: measured 0.008 against 0.012 Nm (reversed).
#[test]
fn dispersion_near_zero_velocity_is_larger_with_stiction_only() {
    for seed in [1, 2] {
        let on = joint1_dispersion(seed, true, true);
        let (near, far) = (on.near_zero.expect("near"), on.elsewhere.expect("far"));
        assert!(on.near_zero_count > 500 && on.elsewhere_count > 5000);
        assert!(near > 2.5 * far, "seed {seed}: {near} vs {far}");

        let off = joint1_dispersion(seed, false, false);
        let (near, far) = (off.near_zero.expect("near"), off.elsewhere.expect("far"));
        assert!(off.near_zero_count > 500);
        assert!(near < 1.2 * far, "seed {seed}: {near} vs {far}");
    }
}

/// Stiction on but its per-episode variation off: the spread near zero stays (it comes from the
/// holding-torque ramp within each episode, not from the episodes' different levels), measured
/// 0.047 / 0.046 Nm against 0.012 Nm. Only the presence of stiction is asserted; the variation's
/// own contribution is within the seed-to-seed spread of 10 reversals.
#[test]
fn without_variation_stiction_still_spreads_the_estimate() {
    let d = joint1_dispersion(1, true, false);
    assert!(d.near_zero.expect("near") > 2.5 * d.elsewhere.expect("far"));
}

#[test]
fn the_testkit_statistics_message_passes_validate_stats() {
    use unstuck_testkit::build;
    unstuck_friction::validate_stats(&build::friction_stats(3).build()).expect("the default");
    let m = build::friction_stats(3)
        .edges(&[-0.1, 0.0, 0.1])
        .bin(6, 1, 5, -0.2, 0.01)
        .build();
    unstuck_friction::validate_stats(&m).expect("two bins, one filled");
}
