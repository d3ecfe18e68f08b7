//! Each arm's joint limits (ARCHITECTURE §8; where each number comes from is in the crate's
//! README), the FR3's position-dependent velocity bounds, and checks that name the joint and the
//! limit.

use crate::{Arm, JointVec, NJ};

/// Which limit a value broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKind {
    /// Joint position `q` (rad), from the URDF.
    Position,
    /// Joint velocity `q̇` (rad/s).
    Velocity,
    /// Joint acceleration `q̈` (rad/s²).
    Acceleration,
    /// Joint jerk (rad/s³).
    Jerk,
    /// Joint torque `τ` (Nm).
    Torque,
    /// Joint torque rate `τ̇` (Nm/s).
    TorqueRate,
}

impl LimitKind {
    /// Short name of the quantity as it appears in messages (`q`, `dq`, …).
    pub fn symbol(self) -> &'static str {
        match self {
            LimitKind::Position => "q",
            LimitKind::Velocity => "dq",
            LimitKind::Acceleration => "ddq",
            LimitKind::Jerk => "jerk",
            LimitKind::Torque => "tau",
            LimitKind::TorqueRate => "dtau",
        }
    }

    /// SI unit of the quantity.
    pub fn unit(self) -> &'static str {
        match self {
            LimitKind::Position => "rad",
            LimitKind::Velocity => "rad/s",
            LimitKind::Acceleration => "rad/s^2",
            LimitKind::Jerk => "rad/s^3",
            LimitKind::Torque => "Nm",
            LimitKind::TorqueRate => "Nm/s",
        }
    }
}

/// A value outside its limit, or not a finite number. `joint` is 1-based, as on the robot.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "joint {joint} {quantity} = {value} {unit} is outside [{lower}, {upper}] {unit}",
    quantity = kind.symbol(),
    unit = kind.unit()
)]
pub struct LimitViolation {
    /// 1-based joint number.
    pub joint: usize,
    /// Which quantity.
    pub kind: LimitKind,
    /// The offending value (may be NaN or infinite).
    pub value: f64,
    /// Accepted lower bound.
    pub lower: f64,
    /// Accepted upper bound.
    pub upper: f64,
}

/// Per-joint limits of one arm. Position limits come from the URDF; the others as Franka
/// publishes them for the arm. The velocity limit `dq_max` is the constant one; the bound that
/// holds at a configuration is [`Limits::dq_bounds`] (narrower near the FR3's position limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The arm the limits are of (it selects the position-dependent velocity bounds).
    pub arm: Arm,
    /// Lower position limit (rad).
    pub q_min: [f64; NJ],
    /// Upper position limit (rad).
    pub q_max: [f64; NJ],
    /// Symmetric velocity limit (rad/s).
    pub dq_max: [f64; NJ],
    /// Symmetric acceleration limit (rad/s²).
    pub ddq_max: [f64; NJ],
    /// Symmetric jerk limit (rad/s³).
    pub jerk_max: [f64; NJ],
    /// Symmetric torque limit (Nm).
    pub tau_max: [f64; NJ],
    /// Symmetric torque-rate limit (Nm/s).
    pub dtau_max: [f64; NJ],
}

/// Panda datasheet velocity limits (rad/s).
pub const PANDA_DQ_MAX: [f64; NJ] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Panda datasheet acceleration limits (rad/s²).
pub const PANDA_DDQ_MAX: [f64; NJ] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Panda datasheet jerk limits (rad/s³).
pub const PANDA_JERK_MAX: [f64; NJ] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
/// Panda datasheet torque limits (Nm).
pub const PANDA_TAU_MAX: [f64; NJ] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Panda datasheet torque-rate limit (Nm/s), the same for every joint.
pub const PANDA_DTAU_MAX: f64 = 1000.0;
/// Lower position limits of the vendored Panda URDF (rad); [`crate::ArmModel`] reads them from
/// the URDF itself.
pub const PANDA_Q_MIN: [f64; NJ] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper position limits of the vendored Panda URDF (rad).
pub const PANDA_Q_MAX: [f64; NJ] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];

/// FR3 velocity limits (rad/s): `joint_limits.yaml` of the FR3 description, the URDF's
/// `velocity` attributes.
pub const FR3_DQ_MAX: [f64; NJ] = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26];
/// FR3 acceleration limits (rad/s²): libfranka 0.21's `kMaxJointAcceleration` (without its
/// 1e-3 margin), the same for every joint.
pub const FR3_DDQ_MAX: [f64; NJ] = [10.0; NJ];
/// FR3 jerk limits (rad/s³): libfranka 0.21's `kMaxJointJerk` (without its 1e-3 margin).
pub const FR3_JERK_MAX: [f64; NJ] = [5000.0; NJ];
/// FR3 torque limits (Nm): `joint_limits.yaml`'s `effort`.
pub const FR3_TAU_MAX: [f64; NJ] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// FR3 torque-rate limit (Nm/s): libfranka 0.21's `kMaxTorqueRate` (without its 1e-3 margin).
pub const FR3_DTAU_MAX: f64 = 1000.0;
/// Lower position limits of the vendored FR3 URDF and `joint_limits.yaml` (rad).
pub const FR3_Q_MIN: [f64; NJ] = [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159];
/// Upper position limits of the vendored FR3 URDF and `joint_limits.yaml` (rad).
pub const FR3_Q_MAX: [f64; NJ] = [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159];

/// One joint's position-dependent velocity bound on the FR3, as libfranka ≥ 0.10 computes it
/// (`computeUpperLimitsJointVelocity` / `computeLowerLimitsJointVelocity` in `rate_limiting.h`,
/// after Franka's "Limits for Franka Research 3"): towards the upper position end the speed is
/// at most `min(v, max(0, −c + √(k (p_hi − q))))`, towards the lower end at most
/// `min(v, max(0, −c + √(k (q − p_lo))))`: the speed from which the joint can still brake
/// before `p_hi` (`p_lo`). The ends `p_lo`, `p_hi` lie slightly outside the URDF's range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fr3VelocityBound {
    /// Constant speed limit (rad/s).
    v: f64,
    /// Offset c (rad/s).
    c: f64,
    /// Gain k (rad/s²).
    k: f64,
    /// Position where the bound towards the lower end reaches zero speed, before the offset (rad).
    p_lo: f64,
    /// Position where the bound towards the upper end reaches zero speed, before the offset (rad).
    p_hi: f64,
}

/// The FR3's seven bounds, the numbers of libfranka 0.21.2's `rate_limiting.h`.
const FR3_VELOCITY_BOUNDS: [Fr3VelocityBound; NJ] = [
    Fr3VelocityBound {
        v: 2.62,
        c: 0.30,
        k: 12.0,
        p_lo: -2.7501,
        p_hi: 2.7501,
    },
    Fr3VelocityBound {
        v: 2.62,
        c: 0.20,
        k: 5.17,
        p_lo: -1.7918,
        p_hi: 1.7918,
    },
    Fr3VelocityBound {
        v: 2.62,
        c: 0.20,
        k: 7.00,
        p_lo: -2.9065,
        p_hi: 2.9065,
    },
    Fr3VelocityBound {
        v: 2.62,
        c: 0.30,
        k: 8.00,
        p_lo: -3.0481,
        p_hi: -0.1458,
    },
    Fr3VelocityBound {
        v: 5.26,
        c: 0.35,
        k: 34.0,
        p_lo: -2.8101,
        p_hi: 2.8101,
    },
    Fr3VelocityBound {
        v: 4.18,
        c: 0.35,
        k: 11.0,
        p_lo: 0.54092,
        p_hi: 4.5205,
    },
    Fr3VelocityBound {
        v: 5.26,
        c: 0.35,
        k: 34.0,
        p_lo: -3.0196,
        p_hi: 3.0196,
    },
];

impl Fr3VelocityBound {
    /// `(lower, upper)` velocity bound at joint position `q`. The upper bound falls as q rises
    /// and the lower bound rises (towards 0) as q falls, both monotonically.
    fn at(&self, q: f64) -> (f64, f64) {
        let speed = |room: f64| (-self.c + (self.k * room).max(0.0).sqrt()).clamp(0.0, self.v);
        (-speed(q - self.p_lo), speed(self.p_hi - q))
    }
}

impl Limits {
    /// `arm`'s limits with the given position limits (normally its URDF's).
    pub fn for_arm_with_positions(arm: Arm, q_min: [f64; NJ], q_max: [f64; NJ]) -> Self {
        let (dq_max, ddq_max, jerk_max, tau_max, dtau_max) = match arm {
            Arm::Panda => (
                PANDA_DQ_MAX,
                PANDA_DDQ_MAX,
                PANDA_JERK_MAX,
                PANDA_TAU_MAX,
                PANDA_DTAU_MAX,
            ),
            Arm::Fr3 => (
                FR3_DQ_MAX,
                FR3_DDQ_MAX,
                FR3_JERK_MAX,
                FR3_TAU_MAX,
                FR3_DTAU_MAX,
            ),
        };
        Limits {
            arm,
            q_min,
            q_max,
            dq_max,
            ddq_max,
            jerk_max,
            tau_max,
            dtau_max: [dtau_max; NJ],
        }
    }

    /// `arm`'s limits, position limits as in its vendored URDF (the model's
    /// [`crate::ArmModel::limits`] are these, read from the URDF).
    pub fn for_arm(arm: Arm) -> Self {
        match arm {
            Arm::Panda => Self::for_arm_with_positions(arm, PANDA_Q_MIN, PANDA_Q_MAX),
            Arm::Fr3 => Self::for_arm_with_positions(arm, FR3_Q_MIN, FR3_Q_MAX),
        }
    }

    /// The Panda's limits, position limits as in the vendored URDF.
    pub fn panda() -> Self {
        Self::for_arm(Arm::Panda)
    }

    /// The velocity bounds `(lower, upper)` (rad/s) of joint `i` (0-based) at joint position
    /// `qi`: the constant `±dq_max` on the Panda; on the FR3 the position-dependent bounds
    /// libfranka ≥ 0.10 enforces (`rate_limiting.h`), never wider than `±dq_max`, zero speed
    /// towards an end the joint can no longer brake before. Without libfranka's further 1e-3
    /// margin, so that zero velocity is always inside.
    pub fn dq_bounds_joint(&self, i: usize, qi: f64) -> (f64, f64) {
        let m = self.dq_max[i];
        match self.arm {
            Arm::Panda => (-m, m),
            Arm::Fr3 => {
                let (lo, hi) = FR3_VELOCITY_BOUNDS[i].at(qi);
                (lo.max(-m), hi.min(m))
            }
        }
    }

    /// The velocity bounds `(lower, upper)` of every joint at configuration `q`
    /// ([`Limits::dq_bounds_joint`]).
    pub fn dq_bounds(&self, q: &JointVec) -> (JointVec, JointVec) {
        let mut lo = JointVec::zeros();
        let mut hi = JointVec::zeros();
        for i in 0..NJ {
            (lo[i], hi[i]) = self.dq_bounds_joint(i, q[i]);
        }
        (lo, hi)
    }

    /// The tightest velocity bounds `(lower, upper)` of joint `i` over positions in
    /// `[q_lo, q_hi]`: a velocity inside them is inside [`Limits::dq_bounds_joint`] wherever
    /// the joint is in that range. The upper bound falls with q and the lower bound rises with
    /// falling q, so they are the upper bound at `q_hi` and the lower bound at `q_lo`.
    pub fn dq_bounds_over(&self, i: usize, q_lo: f64, q_hi: f64) -> (f64, f64) {
        let (lo, _) = self.dq_bounds_joint(i, q_lo.min(q_hi));
        let (_, hi) = self.dq_bounds_joint(i, q_hi.max(q_lo));
        (lo, hi)
    }

    /// Checks the velocities `dq` against the bounds that hold at configuration `q`
    /// ([`Limits::dq_bounds`]), widened by `margin`. NaN and infinity are violations. Reports
    /// the first joint, with the bounds at `q`.
    pub fn check_dq_at(
        &self,
        q: &JointVec,
        dq: &JointVec,
        margin: f64,
    ) -> Result<(), LimitViolation> {
        for i in 0..NJ {
            let (lower, upper) = self.dq_bounds_joint(i, q[i]);
            let x = dq[i];
            if !(x.is_finite() && x >= lower - margin && x <= upper + margin) {
                return Err(LimitViolation {
                    joint: i + 1,
                    kind: LimitKind::Velocity,
                    value: x,
                    lower,
                    upper,
                });
            }
        }
        Ok(())
    }

    /// Accepted range `[lower, upper]` of joint `i` (0-based) for a quantity.
    pub fn range(&self, kind: LimitKind, i: usize) -> (f64, f64) {
        let sym = |m: &[f64; NJ]| (-m[i], m[i]);
        match kind {
            LimitKind::Position => (self.q_min[i], self.q_max[i]),
            LimitKind::Velocity => sym(&self.dq_max),
            LimitKind::Acceleration => sym(&self.ddq_max),
            LimitKind::Jerk => sym(&self.jerk_max),
            LimitKind::Torque => sym(&self.tau_max),
            LimitKind::TorqueRate => sym(&self.dtau_max),
        }
    }

    /// Checks every joint of `v` against the `kind` limit, widened by `margin` on both sides
    /// (use 0 for the exact limit). NaN and infinity are violations. Reports the first joint.
    pub fn check(&self, kind: LimitKind, v: &JointVec, margin: f64) -> Result<(), LimitViolation> {
        for i in 0..NJ {
            let (lower, upper) = self.range(kind, i);
            let x = v[i];
            if !(x.is_finite() && x >= lower - margin && x <= upper + margin) {
                return Err(LimitViolation {
                    joint: i + 1,
                    kind,
                    value: x,
                    lower,
                    upper,
                });
            }
        }
        Ok(())
    }

    /// Joint positions inside the URDF limits.
    pub fn check_q(&self, q: &JointVec) -> Result<(), LimitViolation> {
        self.check(LimitKind::Position, q, 0.0)
    }

    /// Joint velocities inside the datasheet limits.
    pub fn check_dq(&self, dq: &JointVec) -> Result<(), LimitViolation> {
        self.check(LimitKind::Velocity, dq, 0.0)
    }

    /// Joint accelerations inside the datasheet limits.
    pub fn check_ddq(&self, ddq: &JointVec) -> Result<(), LimitViolation> {
        self.check(LimitKind::Acceleration, ddq, 0.0)
    }

    /// Joint torques inside the datasheet limits.
    pub fn check_tau(&self, tau: &JointVec) -> Result<(), LimitViolation> {
        self.check(LimitKind::Torque, tau, 0.0)
    }

    /// Clamps `q` into the position limits.
    pub fn clamp_q(&self, q: &JointVec) -> JointVec {
        JointVec::from_fn(|i, _| q[i].clamp(self.q_min[i], self.q_max[i]))
    }

    /// Under the torque interface (no motion generator keeps the robot within its limits), the
    /// fastest joint `i` may move towards a position limit `room` rad away: braking at half of
    /// q̈_max from it stops [`TORQUE_STOP_ROOM`] short of the limit, i.e. room ≥ 2 v²/q̈_max +
    /// TORQUE_STOP_ROOM. The bridge refuses a torque command that speeds a joint past it; the
    /// supervisor's admittance brakes joints well inside it, so that its own commands are never
    /// refused and a velocity motion can take over from there within the acceleration limit.
    pub fn torque_speed_bound(&self, i: usize, room: f64) -> f64 {
        (0.5 * self.ddq_max[i] * (room - TORQUE_STOP_ROOM).max(0.0)).sqrt()
    }
}

/// What a joint under the torque interface keeps between its position limit and where braking
/// at half of q̈_max brings it to rest (rad): [`Limits::torque_speed_bound`].
pub const TORQUE_STOP_ROOM: f64 = 0.1;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_names_joint_and_range() {
        let l = Limits::panda();
        let mut q = JointVec::from_column_slice(&[0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]);
        assert!(l.check_q(&q).is_ok());
        q[3] = 0.5;
        let e = l.check_q(&q).unwrap_err();
        assert_eq!(e.joint, 4);
        assert_eq!(e.kind, LimitKind::Position);
        let msg = e.to_string();
        assert!(msg.contains("joint 4 q = 0.5 rad"), "{msg}");
        assert!(msg.contains("[-3.0718, -0.0698]"), "{msg}");
    }

    #[test]
    fn nan_and_infinity_are_violations() {
        let l = Limits::panda();
        let mut dq = JointVec::zeros();
        dq[6] = f64::NAN;
        assert_eq!(l.check_dq(&dq).unwrap_err().joint, 7);
        dq[6] = 0.0;
        dq[0] = f64::INFINITY;
        assert_eq!(l.check_dq(&dq).unwrap_err().joint, 1);
    }

    #[test]
    fn margin_widens() {
        let l = Limits::panda();
        let mut ddq = JointVec::zeros();
        ddq[1] = 7.6;
        assert!(l.check_ddq(&ddq).is_err());
        assert!(l.check(LimitKind::Acceleration, &ddq, 0.2).is_ok());
    }

    /// The FR3's bounds against the formulas of libfranka 0.21.2's `rate_limiting.h` worked out
    /// by hand (calculator values) at configurations near each joint's ends.
    #[test]
    fn fr3_position_dependent_velocity_bounds_by_hand() {
        let l = Limits::for_arm(Arm::Fr3);
        // Near the upper ends of joints 1, 3, 4, 7 and the lower ends of joints 2, 5, 6.
        let q = JointVec::from_column_slice(&[2.7, -1.7, 2.9, -0.2, -2.8, 0.6, 3.0]);
        let (lo, hi) = l.dq_bounds(&q);
        // j1: −0.30 + √(12 (2.7501 − 2.7)) = −0.30 + √0.6012
        assert!((hi[0] - 0.475_370_879).abs() < 1e-8, "{}", hi[0]);
        // j2: 0.20 − √(5.17 (1.7918 − 1.7)) = 0.20 − √0.474606
        assert!((lo[1] + 0.488_916_541).abs() < 1e-8, "{}", lo[1]);
        // j3: −0.20 + √(7 (2.9065 − 2.9)) = −0.20 + √0.0455
        assert!((hi[2] - 0.013_307_290).abs() < 1e-8, "{}", hi[2]);
        // j4: −0.30 + √(8 (−0.1458 + 0.2)) = −0.30 + √0.4336
        assert!((hi[3] - 0.358_483_105).abs() < 1e-8, "{}", hi[3]);
        // j5: 0.35 − √(34 (2.8101 − 2.8)) = 0.35 − √0.3434
        assert!((lo[4] + 0.236_003_413).abs() < 1e-8, "{}", lo[4]);
        // j6: 0.35 − √(11 (0.6 − 0.54092)) = 0.35 − √0.64988
        assert!((lo[5] + 0.456_151_351).abs() < 1e-8, "{}", lo[5]);
        // j7: −0.35 + √(34 (3.0196 − 3.0)) = −0.35 + √0.6664
        assert!((hi[6] - 0.466_333_265).abs() < 1e-8, "{}", hi[6]);
        // The far sides are the constant limits: √ of a large room minus c exceeds them.
        for (i, v) in [(0, hi[0]), (1, lo[1]), (2, hi[2]), (3, hi[3])] {
            let far = if v > 0.0 { lo[i] } else { hi[i] };
            assert_eq!(far.abs(), FR3_DQ_MAX[i], "joint {}", i + 1);
        }
        // Mid-range the constant limits hold: j1 at −1.0: −0.30 + √(12 · 1.7501) = 4.28 > 2.62.
        let (lo, hi) = l.dq_bounds(&JointVec::from_column_slice(&[
            -1.0, 0.0, 0.0, -1.5, 0.0, 2.5, 0.0,
        ]));
        for i in 0..NJ {
            assert_eq!(
                (lo[i], hi[i]),
                (-FR3_DQ_MAX[i], FR3_DQ_MAX[i]),
                "joint {}",
                i + 1
            );
        }
        // At joint 1's URDF upper end, −0.30 + √(12 · 0.0064) = −0.023 < 0: no speed upwards.
        assert_eq!(l.dq_bounds_joint(0, 2.7437).1, 0.0);
        // Outside the formula's own range the root is of 0: still 0, never NaN.
        assert_eq!(l.dq_bounds_joint(0, 3.0), (-2.62, 0.0));
    }

    #[test]
    fn panda_velocity_bounds_are_constant() {
        let l = Limits::panda();
        for q in [JointVec::zeros(), JointVec::from_column_slice(&PANDA_Q_MAX)] {
            let (lo, hi) = l.dq_bounds(&q);
            for i in 0..NJ {
                assert_eq!((lo[i], hi[i]), (-PANDA_DQ_MAX[i], PANDA_DQ_MAX[i]));
            }
        }
    }

    #[test]
    fn bounds_over_a_range_are_the_tightest_in_it() {
        let l = Limits::for_arm(Arm::Fr3);
        for i in 0..NJ {
            let (a, b) = (l.q_min[i], l.q_max[i]);
            let (q_lo, q_hi) = (a + 0.2 * (b - a), b - 0.001);
            let (lo, hi) = l.dq_bounds_over(i, q_hi, q_lo);
            let mut tight = (f64::NEG_INFINITY, f64::INFINITY);
            for k in 0..=1000 {
                let (x, y) = l.dq_bounds_joint(i, q_lo + (q_hi - q_lo) * k as f64 / 1000.0);
                tight = (tight.0.max(x), tight.1.min(y));
            }
            assert!(
                (lo - tight.0).abs() < 1e-12 && (hi - tight.1).abs() < 1e-12,
                "joint {}: {:?} vs sampled {:?}",
                i + 1,
                (lo, hi),
                tight
            );
        }
    }

    #[test]
    fn velocity_check_at_a_configuration_uses_its_bounds() {
        let l = Limits::for_arm(Arm::Fr3);
        let q = JointVec::from_column_slice(&[2.7, 0.0, 0.0, -1.5, 0.0, 2.0, 0.0]);
        let mut dq = JointVec::zeros();
        dq[0] = 0.5;
        assert!(l.check_dq(&dq).is_ok());
        let e = l.check_dq_at(&q, &dq, 0.0).unwrap_err();
        assert_eq!((e.joint, e.kind), (1, LimitKind::Velocity));
        assert!((e.upper - 0.475_370_879).abs() < 1e-8);
        dq[0] = -2.0;
        assert!(l.check_dq_at(&q, &dq, 0.0).is_ok());
    }
}
