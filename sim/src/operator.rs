//! The simulated operator: pushes on the end effector with a given wrench profile.

use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// One push of the operator on the end effector (the model's end-effector frame origin: the
/// flange, or the tool frame if one is configured). Force and moment are in the base frame.
///
/// The wrench ramps in over `ramp` seconds with a raised cosine, holds, and ramps out over the
/// last `ramp` seconds of `duration`: w(t) = s(t)·[moment; force], with
/// s = ½(1 − cos(π (t − start)/ramp)) on the way in and the mirror image on the way out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Push {
    /// Start time (s from the start of the simulation).
    pub start: f64,
    /// Total duration, ramps included (s).
    pub duration: f64,
    /// Ramp-in and ramp-out time (s), at most half the duration.
    pub ramp: f64,
    /// Force on the end effector, base frame (N).
    pub force: [f64; 3],
    /// Moment on the end effector, base frame (Nm).
    pub moment: [f64; 3],
}

impl Default for Push {
    fn default() -> Self {
        Self {
            start: 1.0,
            duration: 1.0,
            ramp: 0.2,
            force: [0.0; 3],
            moment: [0.0; 3],
        }
    }
}

impl Push {
    /// Profile s(t) ∈ [0, 1] at time `t` (s).
    pub fn profile(&self, t: f64) -> f64 {
        let tau = t - self.start;
        if !(tau > 0.0 && tau < self.duration) {
            return 0.0;
        }
        let edge = tau.min(self.duration - tau);
        if self.ramp <= 0.0 || edge >= self.ramp {
            1.0
        } else {
            0.5 * (1.0 - (std::f64::consts::PI * edge / self.ramp).cos())
        }
    }

    /// The wrench [moment; force] at time `t`, in the Jacobian's [ω; v] row order.
    pub fn wrench(&self, t: f64) -> Vector6<f64> {
        let s = self.profile(t);
        if s == 0.0 {
            return Vector6::zeros();
        }
        let [mx, my, mz] = self.moment;
        let [fx, fy, fz] = self.force;
        Vector6::new(mx, my, mz, fx, fy, fz) * s
    }

    pub(crate) fn validate(&self, field: &str) -> Result<(), ConfigError> {
        check_range(&format!("{field}.start"), self.start, 0.0, 1e6)?;
        check_range(&format!("{field}.duration"), self.duration, 1e-3, 1e6)?;
        check_range(
            &format!("{field}.ramp"),
            self.ramp,
            0.0,
            0.5 * self.duration,
        )?;
        for k in 0..3 {
            check_range(&format!("{field}.force[{k}]"), self.force[k], -500.0, 500.0)?;
            check_range(
                &format!("{field}.moment[{k}]"),
                self.moment[k],
                -100.0,
                100.0,
            )?;
        }
        Ok(())
    }
}

/// Sum of all pushes' wrenches at time `t`.
pub(crate) fn total_wrench(pushes: &[Push], t: f64) -> Vector6<f64> {
    pushes.iter().fold(Vector6::zeros(), |w, p| w + p.wrench(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raised_cosine_profile() {
        let p = Push {
            start: 1.0,
            duration: 2.0,
            ramp: 0.5,
            force: [10.0, 0.0, 0.0],
            moment: [0.0, 0.0, 1.0],
        };
        assert_eq!(p.profile(0.99), 0.0);
        assert!((p.profile(1.25) - 0.5).abs() < 1e-12);
        assert_eq!(p.profile(2.0), 1.0);
        assert!((p.profile(2.75) - 0.5).abs() < 1e-12);
        assert_eq!(p.profile(3.0), 0.0);
        let w = p.wrench(2.0);
        assert_eq!(w[2], 1.0);
        assert_eq!(w[3], 10.0);
    }

    #[test]
    fn ramp_longer_than_half_is_rejected() {
        let p = Push {
            duration: 1.0,
            ramp: 0.6,
            ..Push::default()
        };
        assert_eq!(p.validate("pushes[0]").unwrap_err().field, "pushes[0].ramp");
    }
}
