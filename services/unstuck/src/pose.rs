//! Cartesian goals, q = K⁻¹(ξ) (eq. 1): an end-effector pose given as a position and ZYX Euler
//! angles, turned into a joint goal by the model's IK (`Panda::inverse_kinematics`).
//!
//! The end effector is the flange (`panda_link8`), as `unstuck model` reports it without
//! `--tool`. The position is in metres in the base frame; the orientation is the ZYX Euler angles
//! `[z, y, x]` (rad) that `unstuck model` prints (`unstuck_model::euler_zyx`): R = Rz(z)·Ry(y)·Rx(x),
//! i.e. yaw about the base z axis, then pitch, then roll.
//!
//! Of the redundant configurations at a pose, the one chosen is the one the damped least-squares
//! iteration reaches from the seed (a scenario's `q0`, or the measured q for `unstuck goal`):
//! close to the seed, with a null-space pull away from the joint limits (towards the middle of
//! every joint's range) while it converges. Only when the iteration from the seed does not
//! converge does the IK go on to its fixed further starts.

use std::fmt;

use anyhow::{bail, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unstuck_model::{ArmModel, IkError, IkOptions, IkSolution, JointVec};

use crate::args::parse_vec;

/// Largest accepted |coordinate| of a goal position (m): twice the Panda's reach.
pub const MAX_POSITION: f64 = 2.0;
/// Largest accepted |angle| of a goal orientation (rad): one turn; a larger value is most
/// likely degrees.
pub const MAX_ANGLE: f64 = std::f64::consts::TAU;

/// The accepted forms of a pose, for error messages.
const FORMS: &str =
    "[x, y, z, rz, ry, rx] (m, rad) or { position = [x, y, z], euler_zyx = [rz, ry, rx] }";

/// An end-effector goal pose: flange position in the base frame and ZYX Euler angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalPose {
    /// Position `[x, y, z]` (m), base frame.
    pub position: [f64; 3],
    /// ZYX Euler angles `[z, y, x]` (rad), as [`unstuck_model::euler_zyx`] returns them.
    pub euler_zyx: [f64; 3],
}

impl fmt::Display for GoalPose {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.position;
        let [rz, ry, rx] = self.euler_zyx;
        write!(f, "[{x}, {y}, {z}, {rz}, {ry}, {rx}]")
    }
}

impl GoalPose {
    /// A pose from `[x, y, z, rz, ry, rx]`, every value checked; errors name `field`.
    pub fn new(field: &str, v: [f64; 6]) -> Result<Self> {
        const NAMES: [&str; 6] = ["x", "y", "z", "rz", "ry", "rx"];
        for (i, x) in v.iter().enumerate() {
            let (max, unit, range) = if i < 3 {
                (
                    MAX_POSITION,
                    "m",
                    format!("[-{MAX_POSITION}, {MAX_POSITION}] m"),
                )
            } else {
                (
                    MAX_ANGLE,
                    "rad",
                    format!("[-{MAX_ANGLE:.4}, {MAX_ANGLE:.4}] rad"),
                )
            };
            if !(x.is_finite() && x.abs() <= max) {
                bail!("{field}: {} = {x} {unit} is outside {range}", NAMES[i]);
            }
        }
        Ok(GoalPose {
            position: [v[0], v[1], v[2]],
            euler_zyx: [v[3], v[4], v[5]],
        })
    }

    /// Parses the command line's `X,Y,Z,RZ,RY,RX`.
    pub fn parse_cli(flag: &str, text: &str) -> Result<Self> {
        Self::new(flag, parse_vec::<6>(flag, text, "m, m, m, rad, rad, rad")?)
    }

    /// Reads a scenario's value: an array of 6 numbers or a table with `position` and
    /// `euler_zyx`.
    pub fn from_toml(field: &str, value: &toml::Value) -> Result<Self> {
        let numbers = |name: &str, v: &toml::Value, n: usize| -> Result<Vec<f64>> {
            let items = v
                .as_array()
                .filter(|a| a.len() == n)
                .ok_or_else(|| anyhow::anyhow!("{name}: expected {n} numbers, got {v}"))?;
            items
                .iter()
                .map(|x| match x {
                    toml::Value::Float(f) => Ok(*f),
                    toml::Value::Integer(i) => Ok(*i as f64),
                    other => bail!("{name}: {other} is not a number"),
                })
                .collect()
        };
        let v: Vec<f64> = match value {
            toml::Value::Array(_) => {
                numbers(field, value, 6).map_err(|e| anyhow::anyhow!("{e} (expected {FORMS})"))?
            }
            toml::Value::Table(t) => {
                if let Some(k) = t.keys().find(|k| *k != "position" && *k != "euler_zyx") {
                    bail!("{field}: unknown field `{k}` (expected {FORMS})");
                }
                let get = |k: &str, n| match t.get(k) {
                    Some(v) => numbers(&format!("{field}.{k}"), v, n),
                    None => bail!("{field}: missing field `{k}` (expected {FORMS})"),
                };
                let mut v = get("position", 3)?;
                v.extend(get("euler_zyx", 3)?);
                v
            }
            other => bail!("{field}: expected {FORMS}, got {other}"),
        };
        Self::new(field, std::array::from_fn(|i| v[i]))
    }

    /// The pose as an isometry: R = Rz(z)·Ry(y)·Rx(x), the inverse of
    /// [`unstuck_model::euler_zyx`].
    pub fn isometry(&self) -> Isometry3<f64> {
        let [p, [z, y, x]] = [self.position, self.euler_zyx];
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(x, y, z),
        )
    }

    /// The joint goal at this pose, solved from `seed` with the default IK settings (1e-6 m,
    /// 1e-6 rad). An unreachable pose is one line naming `field` with the best residual.
    pub fn solve(&self, panda: &ArmModel, seed: &JointVec, field: &str) -> Result<IkSolution> {
        match panda.inverse_kinematics(&self.isometry(), seed, &IkOptions::default()) {
            Ok(s) => Ok(s),
            Err(IkError::Unreachable {
                position_error_mm,
                orientation_error_deg,
            }) => bail!(
                "{field} = {self} is unreachable within the joint limits: best IK residual \
                 {position_error_mm:.3} mm, {orientation_error_deg:.3} deg"
            ),
            Err(e) => bail!("{field}: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_model::{euler_zyx, pose_error};

    fn panda() -> ArmModel {
        ArmModel::panda().expect("model")
    }

    /// The pose `unstuck model` reports at `q`, as a goal.
    fn pose_at(p: &ArmModel, q: &[f64; 7]) -> GoalPose {
        let ee = p.ee_pose(&JointVec::from(*q));
        GoalPose {
            position: ee.translation.vector.into(),
            euler_zyx: euler_zyx(&ee.rotation),
        }
    }

    #[test]
    fn isometry_inverts_euler_zyx() {
        for angles in [[0.3, -0.4, 2.9], [-3.0, 1.2, -0.1], [0.0, 0.0, 0.0]] {
            let g = GoalPose {
                position: [0.1, 0.2, 0.3],
                euler_zyx: angles,
            };
            let back = euler_zyx(&g.isometry().rotation);
            for (a, b) in angles.iter().zip(back) {
                assert!((a - b).abs() < 1e-12, "{angles:?} → {back:?}");
            }
        }
    }

    #[test]
    fn solved_q_reaches_the_pose_by_forward_kinematics() {
        let p = panda();
        let seed = JointVec::from(crate::scenario::EQ22_Q0);
        for q in [
            [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6],
            [-0.8, 0.2, 0.5, -1.4, -0.6, 2.4, -1.2],
            [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0],
        ] {
            let goal = pose_at(&p, &q);
            let s = goal.solve(&p, &seed, "goal_pose").expect("reachable");
            // Independent of the IK's own residual: FK of the answer against the given numbers.
            let ee = p.ee_pose(&s.q);
            let e = pose_error(&goal.isometry(), &ee);
            assert!(e.fixed_rows::<3>(3).norm() <= 1e-6, "{goal}: {e}");
            assert!(e.fixed_rows::<3>(0).norm() <= 1e-6, "{goal}: {e}");
            // The angles `unstuck model` would print there: the same, to the Euler map's
            // amplification of a 1e-6 rad rotation.
            let angles = euler_zyx(&ee.rotation);
            for (a, b) in goal.euler_zyx.iter().zip(angles) {
                assert!((a - b).abs() <= 1e-5, "{goal}: ZYX {angles:?}");
            }
            assert!(p
                .limits()
                .check(unstuck_model::LimitKind::Position, &s.q, 0.0)
                .is_ok());
        }
    }

    #[test]
    fn the_start_pose_solves_to_the_start() {
        // The pose at the seed is reached where it is: the solution nearest the start.
        let p = panda();
        let q0 = crate::scenario::EQ22_Q0;
        let s = pose_at(&p, &q0)
            .solve(&p, &JointVec::from(q0), "goal_pose")
            .expect("reachable");
        assert!(
            (s.q - JointVec::from(q0)).amax() < 1e-6,
            "{}",
            s.q.transpose()
        );
    }

    #[test]
    fn unreachable_pose_is_refused_with_the_residual() {
        let p = panda();
        let g = GoalPose::new("goal_pose", [1.5, 0.0, 0.5, 0.0, 0.0, 0.0]).expect("in range");
        let e = format!(
            "{:#}",
            g.solve(&p, &JointVec::from(crate::scenario::EQ22_Q0), "goal_pose")
                .unwrap_err()
        );
        assert!(
            e.starts_with("goal_pose = [1.5, 0, 0.5, 0, 0, 0] is unreachable"),
            "{e}"
        );
        assert!(e.contains(" mm, ") && e.ends_with(" deg"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }

    #[test]
    fn bad_poses_are_named() {
        let err = |t: &str| format!("{:#}", GoalPose::parse_cli("--pose", t).unwrap_err());
        assert!(err("0.5,0,0.4,0,0").contains("--pose: expected 6 comma-separated numbers"));
        assert!(err("0.5,0,0.4,0,NaN,0").contains("--pose: entry 5 is NaN"));
        assert!(err("0.5,0,0.4,0,x,0").contains("--pose: entry 5 is not a number: 'x'"));
        assert_eq!(
            err("0.5,0,0.4,180,0,0"),
            "--pose: rz = 180 rad is outside [-6.2832, 6.2832] rad"
        );
        assert_eq!(
            err("500,0,0.4,0,0,0"),
            "--pose: x = 500 m is outside [-2, 2] m"
        );
        assert_eq!(
            GoalPose::parse_cli("--pose", "0.5, 0, 0.4, 3.1, 0, -3.1").expect("valid"),
            GoalPose {
                position: [0.5, 0.0, 0.4],
                euler_zyx: [3.1, 0.0, -3.1]
            }
        );
    }
}
