//! Joint friction: the sliding law identified for the Panda by Gaz et al. (RA-L 2019) plus an
//! optional linear viscous term, and the stiction (breakaway) levels of the stick–slip model.
//!
//! The stick–slip logic itself (which joints are stuck, the torque that holds them) is part of
//! the integrator in `dynamics.rs`, because it couples the joints through M(q).

use unstuck_model::NJ;

use crate::config::FrictionConfig;

/// Gaz et al., RA-L 2019, Table (friction parameters), φ1 (Nm).
pub const GAZ_PHI1: [f64; NJ] = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489];
/// Gaz et al., RA-L 2019, φ2 (s/rad).
pub const GAZ_PHI2: [f64; NJ] = [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336];
/// Gaz et al., RA-L 2019, φ3 (rad/s).
pub const GAZ_PHI3: [f64; NJ] = [
    0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526,
];
/// Default nominal breakaway (static friction) torque (Nm): 1.3 × the larger of the two
/// Coulomb levels of the Gaz sigmoid, rounded. Gaz et al. identify no static friction; the
/// factor 1.3 is our assumption (a typical static/kinetic ratio for harmonic-drive joints).
pub const DEFAULT_BREAKAWAY: [f64; NJ] = [0.39, 0.63, 0.51, 0.92, 0.60, 0.23, 0.37];

/// The sliding friction law of one joint, precomputed from the config.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SlidingLaw {
    phi1: [f64; NJ],
    phi2: [f64; NJ],
    phi3: [f64; NJ],
    offset: [f64; NJ],
    viscous: [f64; NJ],
    enabled: bool,
}

impl SlidingLaw {
    pub(crate) fn new(c: &FrictionConfig) -> Self {
        // The constant that makes τ_f(0) = 0: φ1/(1+e^{−φ2φ3}).
        let offset = std::array::from_fn(|i| c.phi1[i] / (1.0 + (-c.phi2[i] * c.phi3[i]).exp()));
        Self {
            phi1: c.phi1,
            phi2: c.phi2,
            phi3: c.phi3,
            offset,
            viscous: c.viscous,
            enabled: c.enabled,
        }
    }

    /// Sliding friction torque of joint `i` at velocity `v` (Nm), the Gaz et al. sigmoid
    /// τ_f = φ1/(1+e^{−φ2(q̇+φ3)}) − φ1/(1+e^{−φ2φ3}) plus `viscous·q̇`. Monotone increasing
    /// in `v` and zero at `v = 0`, so τ_f·q̇ ≥ 0: it only dissipates.
    #[inline]
    pub(crate) fn torque_joint(&self, i: usize, v: f64) -> f64 {
        if !self.enabled {
            return 0.0;
        }
        self.phi1[i] / (1.0 + (-self.phi2[i] * (v + self.phi3[i])).exp()) - self.offset[i]
            + self.viscous[i] * v
    }

    /// The two Coulomb levels (v → +∞, v → −∞) of joint `i` without the viscous term.
    #[cfg(test)]
    pub(crate) fn coulomb_levels(&self, i: usize) -> (f64, f64) {
        (self.phi1[i] - self.offset[i], -self.offset[i])
    }
}

/// Draws a breakaway level for a new sticking episode: nominal·(1 + σ_rel·n), n standard normal
/// clipped to ±2.5 so the level stays positive for the accepted σ_rel < 0.4.
pub(crate) fn breakaway_level(nominal: f64, rel_sigma: f64, n: f64) -> f64 {
    nominal * (1.0 + rel_sigma * n.clamp(-2.5, 2.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> SlidingLaw {
        SlidingLaw::new(&FrictionConfig::default())
    }

    #[test]
    fn zero_at_rest_and_dissipative() {
        let l = law();
        for i in 0..NJ {
            assert!(l.torque_joint(i, 0.0).abs() < 1e-15);
            let mut prev = f64::NEG_INFINITY;
            for k in -400..=400 {
                let v = k as f64 * 0.01;
                let t = l.torque_joint(i, v);
                assert!(t * v >= 0.0, "joint {i} v {v} t {t}");
                assert!(t >= prev, "not monotone at joint {i} v {v}");
                prev = t;
            }
        }
    }

    #[test]
    fn coulomb_levels_match_closed_form() {
        // Independent closed form: for v → ±∞ the sigmoid tends to φ1 − φ1 s0 and −φ1 s0 with
        // s0 = 1/(1+e^{−φ2φ3}).
        let l = law();
        for i in 0..NJ {
            let s0 = 1.0 / (1.0 + (-GAZ_PHI2[i] * GAZ_PHI3[i]).exp());
            let (up, down) = l.coulomb_levels(i);
            assert!((up - GAZ_PHI1[i] * (1.0 - s0)).abs() < 1e-12);
            assert!((down + GAZ_PHI1[i] * s0).abs() < 1e-12);
            assert!((l.torque_joint(i, 50.0) - up).abs() < 1e-9);
            assert!((l.torque_joint(i, -50.0) - down).abs() < 1e-9);
            // Default breakaway = 1.3 × larger Coulomb level, to the rounding of the table.
            let c = up.max(-down);
            assert!((DEFAULT_BREAKAWAY[i] - 1.3 * c).abs() < 0.006, "joint {i}");
        }
    }

    #[test]
    fn huge_velocity_is_finite() {
        let l = law();
        for i in 0..NJ {
            assert!(l.torque_joint(i, 1e6).is_finite());
            assert!(l.torque_joint(i, -1e6).is_finite());
        }
    }
}
