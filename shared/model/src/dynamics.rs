//! Rigid-body dynamics of the arm (eq. 20 without friction): M(q) q̈ + C(q, q̇) q̇ + g(q) = τ,
//! with each motor's reflected rotor inertia (armature) on the diagonal of M.
//!
//! Inverse dynamics is the recursive Newton–Euler algorithm (RNEA) in body frames; the mass
//! matrix is the composite-rigid-body algorithm (CRBA) in spatial (Plücker) algebra, a separate
//! computation, so that comparing the two is a real test. Everything is fixed-size and
//! allocation-free.

use nalgebra::{Cholesky, Matrix3, SMatrix, Vector3, Vector6};

use crate::{ArmModel, JointMatrix, JointVec, NJ};

type Matrix6 = SMatrix<f64, 6, 6>;

impl ArmModel {
    /// Inverse dynamics by RNEA: the joint torques τ = M(q) q̈ + C(q, q̇) q̇ + g(q) that give the
    /// accelerations `ddq` at state (`q`, `dq`), gravity included.
    pub fn inverse_dynamics(&self, q: &JointVec, dq: &JointVec, ddq: &JointVec) -> JointVec {
        self.rnea(q, dq, ddq, &self.gravity)
    }

    /// RNEA with an explicit gravity vector (base frame); zero gravity gives M q̈ + C q̇.
    pub fn rnea(
        &self,
        q: &JointVec,
        dq: &JointVec,
        ddq: &JointVec,
        gravity: &Vector3<f64>,
    ) -> JointVec {
        let mut rot = [Matrix3::zeros(); NJ];
        let mut force = [Vector3::zeros(); NJ];
        let mut moment = [Vector3::zeros(); NJ];
        // Base: at rest; gravity enters as an upward acceleration of the base.
        let mut w = Vector3::zeros();
        let mut dw = Vector3::zeros();
        let mut a = -gravity;
        for (k, b) in self.bodies.iter().enumerate() {
            let r = b.rotation(q[k]);
            let rt = r.transpose();
            let p = b.origin_pos;
            // Linear acceleration of this body's origin, in its own frame.
            let a_new = rt * (a + dw.cross(&p) + w.cross(&w.cross(&p)));
            let w_new = rt * w + b.axis * dq[k];
            let dw_new = rt * dw + b.axis * ddq[k] + w_new.cross(&(b.axis * dq[k]));
            w = w_new;
            dw = dw_new;
            a = a_new;
            let h = b.mass_moment;
            // Newton–Euler about the body origin with first mass moment h = m c.
            force[k] = b.mass * a + dw.cross(&h) + w.cross(&w.cross(&h));
            moment[k] = b.inertia_origin * dw + w.cross(&(b.inertia_origin * w)) + h.cross(&a);
            rot[k] = r;
        }
        let mut tau = JointVec::zeros();
        for k in (0..NJ).rev() {
            if k + 1 < NJ {
                let r = rot[k + 1];
                let f_child = r * force[k + 1];
                let n_child = r * moment[k + 1] + self.bodies[k + 1].origin_pos.cross(&f_child);
                force[k] += f_child;
                moment[k] += n_child;
            }
            tau[k] = self.bodies[k].axis.dot(&moment[k]) + self.armature[k] * ddq[k];
        }
        tau
    }

    /// Gravity torques g(q).
    pub fn gravity(&self, q: &JointVec) -> JointVec {
        self.rnea(q, &JointVec::zeros(), &JointVec::zeros(), &self.gravity)
    }

    /// Coriolis and centrifugal torques C(q, q̇) q̇.
    pub fn coriolis(&self, q: &JointVec, dq: &JointVec) -> JointVec {
        self.rnea(q, dq, &JointVec::zeros(), &Vector3::zeros())
    }

    /// Joint-space mass matrix M(q) by the composite-rigid-body algorithm; symmetric positive
    /// definite.
    pub fn mass_matrix(&self, q: &JointVec) -> JointMatrix {
        // X[k]: Plücker motion transform from body k-1's frame to body k's, [ω; v] order.
        let mut xform = [Matrix6::zeros(); NJ];
        let mut inertia = [Matrix6::zeros(); NJ];
        let mut axis = [Vector6::zeros(); NJ];
        for (k, b) in self.bodies.iter().enumerate() {
            let e = b.rotation(q[k]).transpose();
            let mut x = Matrix6::zeros();
            x.fixed_view_mut::<3, 3>(0, 0).copy_from(&e);
            x.fixed_view_mut::<3, 3>(3, 3).copy_from(&e);
            x.fixed_view_mut::<3, 3>(3, 0)
                .copy_from(&(-e * b.origin_pos.cross_matrix()));
            xform[k] = x;
            let hx = b.mass_moment.cross_matrix();
            let mut i = Matrix6::zeros();
            i.fixed_view_mut::<3, 3>(0, 0).copy_from(&b.inertia_origin);
            i.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
            i.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx.transpose());
            i.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(Matrix3::identity() * b.mass));
            inertia[k] = i;
            axis[k].fixed_rows_mut::<3>(0).copy_from(&b.axis);
        }
        // Composite inertias, tip to base.
        for k in (1..NJ).rev() {
            let add = xform[k].transpose() * inertia[k] * xform[k];
            inertia[k - 1] += add;
        }
        let mut m = JointMatrix::zeros();
        for i in 0..NJ {
            let mut f = inertia[i] * axis[i];
            m[(i, i)] = axis[i].dot(&f) + self.armature[i];
            let mut j = i;
            while j > 0 {
                f = xform[j].transpose() * f;
                j -= 1;
                let v = axis[j].dot(&f);
                m[(i, j)] = v;
                m[(j, i)] = v;
            }
        }
        m
    }

    /// Forward dynamics q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)).
    pub fn forward_dynamics(&self, q: &JointVec, dq: &JointVec, tau: &JointVec) -> JointVec {
        let bias = self.inverse_dynamics(q, dq, &JointVec::zeros());
        self.solve_mass(q, &(tau - bias))
    }

    /// Solves M(q) x = rhs by Cholesky. M is positive definite for any finite q; for a
    /// non-finite q the result is non-finite (NaN), never a panic.
    pub fn solve_mass(&self, q: &JointVec, rhs: &JointVec) -> JointVec {
        match Cholesky::new(self.mass_matrix(q)) {
            Some(c) => c.solve(rhs),
            None => JointVec::from_element(f64::NAN),
        }
    }

    /// Kinetic energy ½ q̇ᵀ M(q) q̇ (J).
    pub fn kinetic_energy(&self, q: &JointVec, dq: &JointVec) -> f64 {
        0.5 * dq.dot(&(self.mass_matrix(q) * dq))
    }

    /// Potential energy −Σ mᵢ gᵀ cᵢ (J), zero with every centre of mass at base height.
    pub fn potential_energy(&self, q: &JointVec) -> f64 {
        let poses = self.link_poses(q);
        self.bodies
            .iter()
            .zip(poses.iter())
            .map(|(b, t)| -b.mass * self.gravity.dot(&t.transform_point(&b.com().into()).coords))
            .sum()
    }
}
