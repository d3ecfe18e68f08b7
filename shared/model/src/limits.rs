//! The Panda's joint limits (Franka's datasheet, ARCHITECTURE §8) and checks that name the joint
//! and the limit.

use crate::{JointVec, NJ};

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

/// Per-joint limits. Position limits come from the URDF; the others from Franka's datasheet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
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

/// Datasheet velocity limits (rad/s).
pub const PANDA_DQ_MAX: [f64; NJ] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Datasheet acceleration limits (rad/s²).
pub const PANDA_DDQ_MAX: [f64; NJ] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Datasheet jerk limits (rad/s³).
pub const PANDA_JERK_MAX: [f64; NJ] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
/// Datasheet torque limits (Nm).
pub const PANDA_TAU_MAX: [f64; NJ] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Datasheet torque-rate limit (Nm/s), the same for every joint.
pub const PANDA_DTAU_MAX: f64 = 1000.0;
/// Position limits of the vendored URDF (rad); [`crate::Panda`] reads them from the URDF itself.
pub const PANDA_Q_MIN: [f64; NJ] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper position limits of the vendored URDF (rad).
pub const PANDA_Q_MAX: [f64; NJ] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];

impl Limits {
    /// The Panda's limits with the given position limits (normally the URDF's).
    pub fn panda_with_positions(q_min: [f64; NJ], q_max: [f64; NJ]) -> Self {
        Limits {
            q_min,
            q_max,
            dq_max: PANDA_DQ_MAX,
            ddq_max: PANDA_DDQ_MAX,
            jerk_max: PANDA_JERK_MAX,
            tau_max: PANDA_TAU_MAX,
            dtau_max: [PANDA_DTAU_MAX; NJ],
        }
    }

    /// The Panda's limits, position limits as in the vendored URDF.
    pub fn panda() -> Self {
        Self::panda_with_positions(PANDA_Q_MIN, PANDA_Q_MAX)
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
}
