//! Numerical inverse kinematics q = K⁻¹(ξ) (eq. 1) that uses the redundancy.
//!
//! Damped least squares on the pose error e = [ω_err; p_err] (orientation error as the rotation
//! vector of R_goal R(q)ᵀ, both in the base frame, the Jacobian's [ω; v] order):
//!
//! Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e + N(q) k ∇w(q)
//!
//! with the secondary objective w(q) = −½ Σ ((qᵢ − q̄ᵢ)/(qᵢ,max − qᵢ,min))² (distance from the
//! joint-limit midpoints q̄) projected into the null space, so it never disturbs the pose. Steps
//! are bounded and q is kept inside the joint limits. Several deterministic starts are tried; a
//! pose none of them reaches is reported as unreachable with the best residual.

use nalgebra::{Isometry3, Matrix6, Vector6};

use crate::{ArmModel, JointVec, NullSpace};

/// Settings of the IK solver.
#[derive(Debug, Clone, Copy)]
pub struct IkOptions {
    /// Position tolerance (m).
    pub position_tolerance: f64,
    /// Orientation tolerance (rad).
    pub orientation_tolerance: f64,
    /// Iterations per start.
    pub max_iterations: usize,
    /// Damping λ of the least-squares step.
    pub damping: f64,
    /// Gain k of the null-space secondary objective.
    pub nullspace_gain: f64,
    /// Largest joint step per iteration (rad, max norm).
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            position_tolerance: 1e-6,
            orientation_tolerance: 1e-6,
            max_iterations: 300,
            damping: 1e-3,
            nullspace_gain: 0.5,
            max_step: 0.2,
        }
    }
}

/// A configuration that reaches the goal pose.
#[derive(Debug, Clone, Copy)]
pub struct IkSolution {
    /// Joint positions (rad), inside the limits.
    pub q: JointVec,
    /// Remaining position error (m).
    pub position_error: f64,
    /// Remaining orientation error (rad).
    pub orientation_error: f64,
    /// Iterations used, all starts together.
    pub iterations: usize,
}

/// Why IK found no configuration.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// No start converged; the best residual found is reported.
    #[error(
        "pose unreachable within the joint limits: best residual {position_error_mm:.3} mm, \
         {orientation_error_deg:.3} deg"
    )]
    Unreachable {
        /// Best position residual (mm).
        position_error_mm: f64,
        /// Best orientation residual (deg).
        orientation_error_deg: f64,
    },
    /// The goal or the seed holds NaN or infinity.
    #[error("IK input is not finite: {0}")]
    NotFinite(&'static str),
}

/// Pose error [ω_err; p_err] of `current` towards `goal`, base frame.
pub fn pose_error(goal: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let r = goal.rotation * current.rotation.inverse();
    let w = r.scaled_axis();
    let p = goal.translation.vector - current.translation.vector;
    Vector6::new(w.x, w.y, w.z, p.x, p.y, p.z)
}

impl ArmModel {
    /// Solves for joint positions that put the end effector at `goal`, starting at `seed` (the
    /// solution stays close to the seed when it can). See the module docs for the method.
    pub fn inverse_kinematics(
        &self,
        goal: &Isometry3<f64>,
        seed: &JointVec,
        opts: &IkOptions,
    ) -> Result<IkSolution, IkError> {
        if !goal.translation.vector.iter().all(|x| x.is_finite())
            || !goal.rotation.coords.iter().all(|x| x.is_finite())
        {
            return Err(IkError::NotFinite("goal pose"));
        }
        if !seed.iter().all(|x| x.is_finite()) {
            return Err(IkError::NotFinite("seed"));
        }
        let l = self.limits();
        let mid = JointVec::from_fn(|i, _| 0.5 * (l.q_min[i] + l.q_max[i]));
        // Deterministic starts: the seed, the limit midpoints, and a few spread configurations.
        let starts = [
            l.clamp_q(seed),
            mid,
            JointVec::from_column_slice(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
            JointVec::from_column_slice(&[1.0, 0.3, -1.0, -1.5, 1.0, 2.0, -1.0]),
            JointVec::from_column_slice(&[-1.0, 0.3, 1.0, -1.5, -1.0, 2.0, 1.0]),
            JointVec::from_column_slice(&[0.0, 0.8, 0.0, -0.8, 0.0, 1.0, 0.0]),
        ];
        let mut iterations = 0;
        let mut best = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for start in starts {
            let (q, it, e) = self.ik_from(goal, &start, &mid, opts);
            iterations += it;
            let (pe, oe) = (e.fixed_rows::<3>(3).norm(), e.fixed_rows::<3>(0).norm());
            if pe <= opts.position_tolerance && oe <= opts.orientation_tolerance {
                return Ok(IkSolution {
                    q,
                    position_error: pe,
                    orientation_error: oe,
                    iterations,
                });
            }
            let score = pe + 0.1 * oe;
            if score < best.0 {
                best = (score, pe, oe);
            }
        }
        Err(IkError::Unreachable {
            position_error_mm: best.1 * 1e3,
            orientation_error_deg: best.2.to_degrees(),
        })
    }

    /// The configuration nearest to `start` (to first order in the distance) whose end
    /// effector is at `goal`: Gauss–Newton steps of least norm, q ← q + J⁺(q) e(q) with
    /// J⁺ = Jᵀ(JJᵀ)⁻¹, so each step stays orthogonal to the self-motion manifold through q.
    /// From a start a small null-space displacement away from a configuration at the goal pose
    /// (the planner's moved goal) it converges quadratically in two or three steps. `None` when
    /// it has not converged within `max_iterations` (to 1e-10 m and 1e-10 rad), a step is
    /// singular, or the result leaves the joint limits less `margin` (rad).
    pub fn project_to_pose(
        &self,
        goal: &Isometry3<f64>,
        start: &JointVec,
        max_iterations: usize,
        margin: f64,
    ) -> Option<JointVec> {
        const TOL: f64 = 1e-10;
        let l = self.limits();
        let mut q = *start;
        for _ in 0..=max_iterations {
            let e = pose_error(goal, &self.ee_pose(&q));
            if !e.iter().all(|x| x.is_finite()) {
                return None;
            }
            if e.fixed_rows::<3>(3).norm() <= TOL && e.fixed_rows::<3>(0).norm() <= TOL {
                let inside = (0..crate::NJ)
                    .all(|i| q[i] >= l.q_min[i] + margin && q[i] <= l.q_max[i] - margin);
                return inside.then_some(q);
            }
            let j = self.jacobian(&q);
            let chol = (j * j.transpose()).cholesky()?;
            q += j.transpose() * chol.solve(&e);
        }
        None
    }

    fn ik_from(
        &self,
        goal: &Isometry3<f64>,
        start: &JointVec,
        mid: &JointVec,
        opts: &IkOptions,
    ) -> (JointVec, usize, Vector6<f64>) {
        let l = self.limits();
        let mut q = *start;
        let mut e = pose_error(goal, &self.ee_pose(&q));
        for it in 0..opts.max_iterations {
            if e.fixed_rows::<3>(3).norm() <= opts.position_tolerance
                && e.fixed_rows::<3>(0).norm() <= opts.orientation_tolerance
            {
                return (q, it, e);
            }
            let j = self.jacobian(&q);
            let jjt = j * j.transpose() + Matrix6::identity() * opts.damping * opts.damping;
            let Some(chol) = jjt.cholesky() else { break };
            let primary = j.transpose() * chol.solve(&e);
            let grad = JointVec::from_fn(|i, _| {
                let range = l.q_max[i] - l.q_min[i];
                -(q[i] - mid[i]) / (range * range)
            });
            let secondary = NullSpace::of(&j).projector * grad * opts.nullspace_gain;
            let mut step = primary + secondary;
            let m = step.amax();
            if m > opts.max_step {
                step *= opts.max_step / m;
            }
            q = l.clamp_q(&(q + step));
            e = pose_error(goal, &self.ee_pose(&q));
        }
        (q, opts.max_iterations, e)
    }
}
