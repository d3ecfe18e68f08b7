//! The plant: M(q) q̈ + C(q, q̇) q̇ + g(q) + τ_f = τ_motor + τ_ext, with stick–slip friction,
//! integrated by RK4 substeps with the stuck joints locked.
//!
//! Per substep of length h:
//!
//! 1. **Stick/slip decisions** (active set). The trial set S is the joints stuck so far plus the
//!    sliding joints flagged as sticking candidates at the end of the previous substep (their
//!    velocity changed sign, or it is inside the Karnopp window and either was outside it since
//!    the joint last stuck or broke away, or is decreasing).
//!    The velocities are projected onto {q̇_S = 0} in the M(q) metric (the perfectly inelastic
//!    "sticking impulse": it can only remove kinetic energy), and the constrained accelerations
//!    and the torques λ_S that hold S at rest are computed. Any joint of S whose holding torque
//!    exceeds its breakaway level is released (the one with the largest excess first) and the
//!    test repeats; at most 7 rounds.
//! 2. **RK4** on the reduced system: the joints in S keep q̇ = q̈ = 0 exactly (so a stuck joint
//!    does not creep), the free joints obey the rigid-body dynamics with the sliding friction
//!    law of their own velocity inside every stage.
//!
//! The sliding law is smooth and monotone, the constraint forces do no work (q̇_S = 0), the
//! sticking projection cannot add kinetic energy: friction is dissipative by construction, and
//! what remains is RK4's own error, O(h⁴).

use nalgebra::{Cholesky, Vector3, Vector6};
use unstuck_model::{ArmModel, JointMatrix, JointVec, NJ};

use crate::config::FrictionConfig;
use crate::friction::{breakaway_level, SlidingLaw};
use crate::operator::{total_wrench, Guide, Push};
use crate::rng::SimRng;

/// Inputs held over one tick: the motor torque (zero-order hold), the operator's pushes and
/// guiding hands, and the constant wrench of the load the robot's model does not have.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Inputs<'a> {
    pub(crate) tau_motor: JointVec,
    pub(crate) pushes: &'a [Push],
    pub(crate) guides: &'a [Guide],
    /// [moment; force] of the unmodelled load at the end effector (base frame).
    pub(crate) load: Vector6<f64>,
}

/// The accelerations and friction torques at one state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Eval {
    pub(crate) ddq: JointVec,
    /// Sliding law on free joints, holding torque on stuck joints.
    pub(crate) tau_fric: JointVec,
    pub(crate) tau_ext: JointVec,
    pub(crate) wrench: nalgebra::Vector6<f64>,
}

/// True mechanical state of the arm and the stick–slip bookkeeping.
#[derive(Debug, Clone)]
pub(crate) struct Plant {
    pub(crate) q: JointVec,
    pub(crate) dq: JointVec,
    pub(crate) stuck: [bool; NJ],
    /// The joint has been above the Karnopp window since it last stuck or broke away, so
    /// falling back into the window makes it a sticking candidate.
    armed: [bool; NJ],
    /// To be tested for sticking at the start of the next substep.
    candidate: [bool; NJ],
    /// Breakaway level of the current (or last) sticking episode (Nm).
    pub(crate) breakaway: [f64; NJ],
    /// Where each guiding hand gripped the end effector (base frame), once it has started.
    grips: Vec<Option<Vector3<f64>>>,
    law: SlidingLaw,
    stiction: bool,
    variation: bool,
    nominal: [f64; NJ],
    rel_sigma: f64,
    window: f64,
}

/// Solves M x = rhs with the rows and columns of the joints in `lock` replaced by the identity
/// and their right-hand side by 0: x_S = 0 and M_FF x_F = rhs_F. Fixed-size, no allocation.
fn masked_solve(m: &JointMatrix, rhs: &JointVec, lock: &[bool; NJ]) -> JointVec {
    let mut mm = *m;
    let mut r = *rhs;
    for i in 0..NJ {
        if lock[i] {
            for j in 0..NJ {
                mm[(i, j)] = 0.0;
                mm[(j, i)] = 0.0;
            }
            mm[(i, i)] = 1.0;
            r[i] = 0.0;
        }
    }
    match Cholesky::new(mm) {
        Some(c) => c.solve(&r),
        None => JointVec::from_element(f64::NAN),
    }
}

impl Plant {
    pub(crate) fn new(
        q: JointVec,
        dq: JointVec,
        fc: &FrictionConfig,
        guides: usize,
        rng: &mut SimRng,
    ) -> Self {
        let stiction = fc.enabled && fc.stiction;
        let mut p = Self {
            q,
            dq,
            stuck: [false; NJ],
            armed: [false; NJ],
            candidate: [false; NJ],
            breakaway: fc.breakaway,
            grips: vec![None; guides],
            law: SlidingLaw::new(fc),
            stiction,
            variation: fc.stiction_variation,
            nominal: fc.breakaway,
            rel_sigma: fc.breakaway_rel_sigma,
            window: fc.stick_velocity,
        };
        if stiction {
            for i in 0..NJ {
                // The level of the current episode (stuck joints) or of the next one (free).
                p.breakaway[i] = p.draw_level(i, rng);
                if dq[i] == 0.0 {
                    p.stuck[i] = true;
                } else {
                    p.armed[i] = dq[i].abs() >= p.window;
                }
            }
        }
        p
    }

    fn draw_level(&self, i: usize, rng: &mut SimRng) -> f64 {
        if self.variation {
            breakaway_level(self.nominal[i], self.rel_sigma, rng.normal())
        } else {
            self.nominal[i]
        }
    }

    /// Accelerations and friction torques at (q, dq) with the joints in `lock` held at rest.
    pub(crate) fn eval(
        &self,
        panda: &ArmModel,
        q: &JointVec,
        dq: &JointVec,
        lock: &[bool; NJ],
        inputs: &Inputs<'_>,
        t: f64,
    ) -> Eval {
        self.eval_with(panda, &panda.mass_matrix(q), q, dq, lock, inputs, t)
    }

    /// [`Plant::eval`] with M(q) already computed.
    #[allow(clippy::too_many_arguments)]
    fn eval_with(
        &self,
        panda: &ArmModel,
        m: &JointMatrix,
        q: &JointVec,
        dq: &JointVec,
        lock: &[bool; NJ],
        inputs: &Inputs<'_>,
        t: f64,
    ) -> Eval {
        let bias = panda.rnea(q, dq, &JointVec::zeros(), &panda.gravity_vector());
        let mut wrench = total_wrench(inputs.pushes, t) + inputs.load;
        let mut jac = None;
        if inputs
            .guides
            .iter()
            .zip(&self.grips)
            .any(|(g, grip)| grip.is_some() && g.grip(t) > 0.0)
        {
            // The hands' force depends on the end effector's position and velocity.
            let j = panda.jacobian(q);
            let p = panda.ee_pose(q).translation.vector;
            let twist = j * dq;
            let w = Vector3::new(twist[0], twist[1], twist[2]);
            let v = Vector3::new(twist[3], twist[4], twist[5]);
            for (g, grip) in inputs.guides.iter().zip(&self.grips) {
                if let Some(grip) = grip {
                    wrench += g.wrench(t, grip, &p, &v, &w);
                }
            }
            jac = Some(j);
        }
        let tau_ext = if wrench.iter().all(|w| *w == 0.0) {
            JointVec::zeros()
        } else {
            jac.unwrap_or_else(|| panda.jacobian(q)).transpose() * wrench
        };
        let mut tau_fric = JointVec::zeros();
        for i in 0..NJ {
            if !lock[i] {
                tau_fric[i] = self.law.torque_joint(i, dq[i]);
            }
        }
        let rhs = inputs.tau_motor + tau_ext - bias - tau_fric;
        let ddq = masked_solve(m, &rhs, lock);
        // Holding torque of the locked joints: τ_f = τ_motor + τ_ext − C q̇ − g − (M q̈).
        let held = rhs - m * ddq;
        for i in 0..NJ {
            if lock[i] {
                tau_fric[i] = held[i];
            }
        }
        Eval {
            ddq,
            tau_fric,
            tau_ext,
            wrench,
        }
    }

    /// Projects `dq` onto {q̇_S = 0} in the M(q) metric: argmin ½‖v − dq‖²_M s.t. v_S = 0,
    /// i.e. v_F = dq_F + M_FF⁻¹ M_FS dq_S.
    fn project(m: &JointMatrix, dq: &JointVec, lock: &[bool; NJ]) -> JointVec {
        if !lock.iter().zip(dq.iter()).any(|(&l, &v)| l && v != 0.0) {
            return *dq;
        }
        let stuck_part = JointVec::from_fn(|i, _| if lock[i] { dq[i] } else { 0.0 });
        let r = m * stuck_part;
        let x = masked_solve(m, &r, lock);
        JointVec::from_fn(|i, _| if lock[i] { 0.0 } else { dq[i] + x[i] })
    }

    /// Step 1 of the substep: decide which joints are stuck, return the first RK4 stage.
    fn decide(&mut self, panda: &ArmModel, inputs: &Inputs<'_>, t: f64, rng: &mut SimRng) -> Eval {
        let mut trial: [bool; NJ] = std::array::from_fn(|i| self.stuck[i] || self.candidate[i]);
        let level = self.breakaway;
        let m = panda.mass_matrix(&self.q);
        let (dq, ev) = loop {
            let dq = Self::project(&m, &self.dq, &trial);
            let ev = self.eval_with(panda, &m, &self.q, &dq, &trial, inputs, t);
            let mut worst = None;
            let mut worst_excess = 0.0;
            for i in 0..NJ {
                if trial[i] {
                    let excess = ev.tau_fric[i].abs() - level[i];
                    // `!(excess <= 0)` also releases on NaN.
                    if !(excess <= worst_excess) {
                        worst_excess = excess;
                        worst = Some(i);
                    }
                }
            }
            match worst {
                None => break (dq, ev),
                Some(i) => trial[i] = false,
            }
        };
        for (i, &keep) in trial.iter().enumerate() {
            if self.stuck[i] && !keep {
                // Broke away: the level of its next sticking episode is drawn now, so that
                // however many attempts that episode takes, it uses one level (no selection
                // bias towards the levels that happen to hold).
                self.breakaway[i] = self.draw_level(i, rng);
            }
            if keep != self.stuck[i] || self.candidate[i] {
                self.armed[i] = false;
            }
            self.candidate[i] = false;
        }
        self.stuck = trial;
        self.dq = dq;
        ev
    }

    /// Advances the plant by `h` seconds from time `t`; returns the tick-end evaluation only
    /// through later calls to [`Plant::eval`].
    pub(crate) fn substep(
        &mut self,
        panda: &ArmModel,
        inputs: &Inputs<'_>,
        t: f64,
        h: f64,
        rng: &mut SimRng,
    ) {
        for (g, grip) in inputs.guides.iter().zip(self.grips.iter_mut()) {
            if grip.is_none() && t >= g.start {
                // The hand grips the end effector where it is.
                *grip = Some(panda.ee_pose(&self.q).translation.vector);
            }
        }
        let lock_none = [false; NJ];
        let k1 = if self.stiction {
            self.decide(panda, inputs, t, rng)
        } else {
            self.eval(panda, &self.q, &self.dq, &lock_none, inputs, t)
        };
        let lock = self.stuck;
        let (q0, v0) = (self.q, self.dq);
        let a1 = k1.ddq;
        let (q2, v2) = (q0 + v0 * (0.5 * h), v0 + a1 * (0.5 * h));
        let a2 = self.eval(panda, &q2, &v2, &lock, inputs, t + 0.5 * h).ddq;
        let (q3, v3) = (q0 + v2 * (0.5 * h), v0 + a2 * (0.5 * h));
        let a3 = self.eval(panda, &q3, &v3, &lock, inputs, t + 0.5 * h).ddq;
        let (q4, v4) = (q0 + v3 * h, v0 + a3 * h);
        let a4 = self.eval(panda, &q4, &v4, &lock, inputs, t + h).ddq;
        self.q = q0 + (v0 + (v2 + v3) * 2.0 + v4) * (h / 6.0);
        self.dq = v0 + (a1 + (a2 + a3) * 2.0 + a4) * (h / 6.0);
        for i in 0..NJ {
            if lock[i] {
                // Exactly at rest (the masked solve gives 0 already; this removes any doubt).
                self.q[i] = q0[i];
                self.dq[i] = 0.0;
            }
        }
        if self.stiction {
            for i in 0..NJ {
                if lock[i] {
                    continue;
                }
                let (a, b) = (v0[i], self.dq[i]);
                let crossed = a * b < 0.0 || (b == 0.0 && a != 0.0);
                if b.abs() >= self.window {
                    self.armed[i] = true;
                }
                // In the window: a candidate if armed, or if it is slowing down (a joint that
                // just broke away speeds up through the window and is left alone).
                let in_window = b.abs() < self.window;
                self.candidate[i] = crossed || (in_window && (self.armed[i] || b.abs() < a.abs()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_solve_matches_reduced_system() {
        // A 7×7 SPD matrix, joints 2 and 5 locked: compare with an explicit 5×5 solve.
        let a = JointMatrix::from_fn(|i, j| ((i * 7 + j) as f64 * 0.37).sin());
        let m = a * a.transpose() + JointMatrix::identity() * 2.0;
        let rhs = JointVec::from_fn(|i, _| i as f64 - 3.0);
        let mut lock = [false; NJ];
        lock[2] = true;
        lock[5] = true;
        let x = masked_solve(&m, &rhs, &lock);
        let free = [0usize, 1, 3, 4, 6];
        let mr = nalgebra::SMatrix::<f64, 5, 5>::from_fn(|i, j| m[(free[i], free[j])]);
        let rr = nalgebra::SVector::<f64, 5>::from_fn(|i, _| rhs[free[i]]);
        let xr = mr.lu().solve(&rr).expect("regular");
        assert_eq!(x[2], 0.0);
        assert_eq!(x[5], 0.0);
        for (k, &i) in free.iter().enumerate() {
            assert!((x[i] - xr[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn projection_removes_kinetic_energy() {
        let a = JointMatrix::from_fn(|i, j| ((i * 3 + j * 5) as f64 * 0.21).cos());
        let m = a * a.transpose() + JointMatrix::identity() * 0.5;
        let v = JointVec::from_fn(|i, _| (i as f64 * 1.3).sin());
        let mut lock = [false; NJ];
        lock[0] = true;
        lock[4] = true;
        let p = Plant::project(&m, &v, &lock);
        assert_eq!(p[0], 0.0);
        assert_eq!(p[4], 0.0);
        let ke = |x: &JointVec| 0.5 * x.dot(&(m * x));
        assert!(ke(&p) < ke(&v));
        // Optimality: M(p − v) has no component on the free joints.
        let r = m * (p - v);
        for i in [1, 2, 3, 5, 6] {
            assert!(r[i].abs() < 1e-12);
        }
    }
}
