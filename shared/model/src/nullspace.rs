//! The null space of the Jacobian (eqs. 16–17): the projector N = I − J⁺J and the unit
//! null-space vector q̇_nsu = N q̇_a / ‖N q̇_a‖, with explicit handling of singular (rank-deficient)
//! configurations.
//!
//! The projector is computed from the singular value decomposition of Jᵀ (padded to a square
//! 7×7 matrix so that the decomposition yields a full orthonormal basis of joint space): the left
//! singular vectors uₖ with σₖ above the rank tolerance span the row space of J, and
//! N = I − Σ uₖ uₖᵀ. This is exact at a singularity too, where J⁺ = Jᵀ(JJᵀ)⁻¹ does not exist and
//! the null space grows beyond one dimension.

use nalgebra::SMatrix;

use crate::{Jacobian, JointMatrix, JointVec, NJ};

/// Singular values of J at or below this are treated as zero (J's singular values are of order
/// 0.1–1 over the Panda's workspace).
pub const DEFAULT_RANK_TOLERANCE: f64 = 1e-6;

/// The null space of J at one configuration.
#[derive(Debug, Clone, Copy)]
pub struct NullSpace {
    /// N = I − J⁺J, symmetric and idempotent.
    pub projector: JointMatrix,
    /// Rank of J (6 away from singularities).
    pub rank: usize,
    /// Smallest of J's six singular values.
    pub sigma_min: f64,
    /// Yoshikawa's manipulability √det(J Jᵀ) (the product of J's singular values).
    pub manipulability: f64,
    /// A unit basis vector of the null space: the left singular vector of Jᵀ with the smallest
    /// singular value, signed so that its largest-magnitude component is positive.
    pub basis_vector: JointVec,
}

impl NullSpace {
    /// Null space of `j` with the default rank tolerance.
    pub fn of(j: &Jacobian) -> Self {
        Self::with_tolerance(j, DEFAULT_RANK_TOLERANCE)
    }

    /// Null space of `j`, singular values ≤ `tol` counted as zero.
    pub fn with_tolerance(j: &Jacobian, tol: f64) -> Self {
        let mut a = SMatrix::<f64, NJ, NJ>::zeros();
        a.fixed_view_mut::<NJ, 6>(0, 0).copy_from(&j.transpose());
        let svd = a.svd_unordered(true, false);
        let mut projector = JointMatrix::identity();
        let mut rank = 0;
        let mut sigma_min = f64::INFINITY;
        let mut manipulability = 1.0;
        let mut smallest = (f64::INFINITY, 0usize);
        let u = svd.u.unwrap_or_else(JointMatrix::identity);
        // Of the seven singular values one belongs to the zero padding column; the six largest
        // are J's. Sort indices by singular value (descending) without allocation.
        let mut order: [usize; NJ] = std::array::from_fn(|i| i);
        order.sort_unstable_by(|&x, &y| svd.singular_values[y].total_cmp(&svd.singular_values[x]));
        for (n, &k) in order.iter().enumerate() {
            let s = svd.singular_values[k];
            if n < 6 {
                sigma_min = sigma_min.min(s);
                manipulability *= s;
            }
            if s > tol {
                rank += 1;
                let uk = u.column(k);
                projector -= uk * uk.transpose();
            }
            if s < smallest.0 {
                smallest = (s, k);
            }
        }
        let mut basis_vector: JointVec = u.column(smallest.1).into_owned();
        let imax = basis_vector.iamax();
        if basis_vector[imax] < 0.0 {
            basis_vector = -basis_vector;
        }
        NullSpace {
            projector,
            rank: rank.min(6),
            sigma_min,
            manipulability,
            basis_vector,
        }
    }

    /// Whether J is rank-deficient (a singular configuration).
    pub fn is_singular(&self) -> bool {
        self.rank < 6
    }

    /// The unit null-space vector of eq. 17, q̇_nsu = N q̇_a / ‖N q̇_a‖. When q̇_a has (almost) no
    /// component in the null space, the basis vector is used instead, so the result is always a
    /// unit vector in the null space. Align its sign with the previous sample using
    /// [`align_sign`].
    pub fn unit_vector(&self, qa: &JointVec) -> JointVec {
        let v = self.projector * qa;
        let n = v.norm();
        if n > 1e-9 * qa.norm().max(1.0) && n.is_finite() {
            v / n
        } else {
            self.basis_vector
        }
    }
}

/// Flips `v` if it points against `previous`, so that the null-space direction is continuous
/// from sample to sample (ARCHITECTURE §5.2). Returns whether it flipped.
pub fn align_sign(v: &mut JointVec, previous: &JointVec) -> bool {
    if v.dot(previous) < 0.0 {
        *v = -*v;
        true
    } else {
        false
    }
}
