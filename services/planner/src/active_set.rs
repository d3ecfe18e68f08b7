//! The default QP solver: a dual active-set method (Goldfarb–Idnani) on the condensed form of
//! the joint QP of [`crate::qp`], warm-started from the previous replan's active set.
//!
//! **Condensed form.** With the jerk knots `ũ` (25) as the only variables, `x̃_j = T_j x̃_0 +
//! S_j ũ`. The terminal equality (eq. 11) `S_H ũ = −T_H x̃_0` is eliminated once: `ũ = P x̃_0 +
//! Z v`, `Z` an orthonormal basis of the null space of `S_H` (25 × 22), `P = −S_H⁺ T_H`. The
//! cost (eq. 10, time-scaled) becomes `½ vᵀ H_r v + gᵀ v` with `H_r = I + w₂ A₂ + w₃ A₃`
//! (`w₂ = h⁴/r`, `w₃ = h²/r`, `A₂`, `A₃` constant) and `g = (B₁ + w₂ B₂ + w₃ B₃) x̃_0`. So one
//! replan factors the 22 × 22 `H_r` once for all 7 joints (they share `h`), and each joint only
//! forms its 22-vector `g` and its bounds. Every constraint point (a Bernstein control point or
//! a jerk knot, [`crate::qp::CpRow`]) is a constant row in `v`, normalised to unit length.
//!
//! **Goldfarb–Idnani.** Start from the unconstrained minimum (dual feasible), add the most
//! violated constraint point, step in the primal and the dual, drop a constraint whose
//! multiplier would turn negative, until no point is violated. The active set is kept as
//! `J = L⁻ᵀ Q` and the triangular `R` of `L⁻¹ N_A = Q [R; 0]` (`H_r = L Lᵀ`), updated by Givens
//! rotations: O(22²) per addition or removal. The violation scan runs in stage space (`ũ`, then
//! the 25 knot states by the recursion, then 5 multiply-adds per point), cheaper than the
//! 494 dense rows. Infeasibility is exact: a violated point whose normal lies in the span of the
//! active ones, with no multiplier that can shrink, proves that no point meets all the limits.
//!
//! **Warm start.** The previous replan's active set (same joint) is factored first; while a
//! multiplier of that equality-constrained problem is negative its constraint is dropped, which
//! leaves a dual feasible start, and Goldfarb–Idnani goes on from there. The optimum is the same
//! as from a cold start; only the number of iterations changes.
//!
//! **Degeneracy.** On a velocity plateau every control point of several segments sits at the
//! limit, more points than the plateau has degrees of freedom. Only points violated by more than
//! [`FEAS_TOL`] are added, and a dependent one is handled by the pure dual step of the method.
//!
//! No allocation per solve: every buffer is fixed-size or made in [`ActiveSet::new`].

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use unstuck_model::NJ;
use unstuck_trajectory::HORIZON as H;

use crate::qp::{Enforced, JointBounds, JointOutcome, RowU, Scaled, SolverFailure, Structure, NU};

/// Free variables after eliminating the terminal equality.
const N: usize = NU - 3;
type VecN = SVector<f64, N>;
type MatN = SMatrix<f64, N, N>;

/// A constraint point counts as violated when it is beyond its bound by more than
/// `FEAS_TOL · (1 + |bound|)` (in the scaled units). The bounds are already tightened by 1e-6
/// relative ([`crate::qp`]), so a point accepted at this tolerance is inside the real limit.
pub(crate) const FEAS_TOL: f64 = 1e-9;
/// A new normal is linearly dependent on the active ones when the part of `Jᵀn` outside the
/// active columns is below this fraction of the whole.
const DEP_TOL: f64 = 1e-9;

/// Rows that never change: the condensed maps and every constraint point's normal.
#[derive(Debug)]
struct Condensed {
    /// Orthonormal null-space basis of the terminal map `S_H`.
    z: SMatrix<f64, NU, N>,
    /// `P = −S_H⁺ T_H`: the minimum-norm jerk knots that reach the goal.
    p: SMatrix<f64, NU, 3>,
    a2: MatN,
    a3: MatN,
    b1: SMatrix<f64, N, 3>,
    b2: SMatrix<f64, N, 3>,
    b3: SMatrix<f64, N, 3>,
    /// Per constraint point: its row in `v`, normalised (`ν_r a_r`).
    normals: Vec<VecN>,
    /// Per constraint point: `ν_r = 1/‖a_r‖`.
    nu: Vec<f64>,
    /// Per constraint point: `k_r`, its value is `a_r·v + k_r·x̃_0`.
    k: Vec<Vector3<f64>>,
    /// The point types of a segment (the same coefficients in every segment), for the scan.
    types: [PointType; TYPES],
    /// `ν` of type `t` in segment `j` at `t·H + j`; 0 where the point does not exist (last
    /// segment) or depends on `x̃_0` alone (never violated by a choice of `v`).
    scan_nu: [[f64; H]; TYPES],
    /// Constraint point of slot `t·H + j` (`u16::MAX`: none).
    row_of: [u16; TYPES * H],
    /// Slot `t·H + j` of each constraint point.
    slot_of: Vec<u16>,
    /// The points that depend on `x̃_0` alone (`ν = 0`).
    fixed: Vec<usize>,
}

/// Kinds of constraint point per segment: q's b₁…b₄, q̇'s b₁…b₃, q̈'s b₁, b₂ and the jerk knot.
const TYPES: usize = 10;

/// One kind of constraint point: its coefficients over `(x̃_j, ũ_j, ũ_{j+1})` and limit.
#[derive(Debug, Clone, Copy, Default)]
struct PointType {
    c: [f64; 5],
    /// Index into [`Scaled::bounds`].
    kind: usize,
}

impl Condensed {
    fn new(st: &Structure) -> Condensed {
        let e = st.s[H];
        // Full QR of Eᵀ (25 × 3): the first 3 columns of Q span the range of Eᵀ, the other 22
        // the null space of E.
        let qr = e.transpose().qr();
        let mut qt = SMatrix::<f64, NU, NU>::identity();
        qr.q_tr_mul(&mut qt);
        let q_full = qt.transpose();
        let z: SMatrix<f64, NU, N> = q_full.fixed_columns::<N>(3).into_owned();
        // E⁺ = Q₁ R⁻ᵀ (Eᵀ = Q₁ R); R is invertible because the jerk knots control the terminal
        // state of the triple integrator.
        let q1: SMatrix<f64, NU, 3> = q_full.fixed_columns::<3>(0).into_owned();
        let r = qr.r();
        let r_inv_t = r
            .transpose()
            .try_inverse()
            .unwrap_or_else(Matrix3::zeros)
            .transpose();
        let e_pinv = q1 * r_inv_t.transpose();
        let p = -(e_pinv * st.t[H]);

        let (mut m2, mut m3) = (
            SMatrix::<f64, NU, NU>::zeros(),
            SMatrix::<f64, NU, NU>::zeros(),
        );
        let (mut n2, mut n3) = (
            SMatrix::<f64, NU, 3>::zeros(),
            SMatrix::<f64, NU, 3>::zeros(),
        );
        for j in 1..=H {
            let (s1, s2) = (st.s[j].row(1).transpose(), st.s[j].row(2).transpose());
            m2 += s1 * s1.transpose();
            m3 += s2 * s2.transpose();
            n2 += s1 * st.t[j].row(1);
            n3 += s2 * st.t[j].row(2);
        }
        let zt = z.transpose();
        let a2 = zt * m2 * z;
        let a3 = zt * m3 * z;
        let b1 = zt * p;
        let b2 = zt * (m2 * p + n2);
        let b3 = zt * (m3 * p + n3);

        let mut normals = Vec::with_capacity(st.rows.len());
        let mut nu = Vec::with_capacity(st.rows.len());
        let mut k = Vec::with_capacity(st.rows.len());
        for row in &st.rows {
            let (a_u, k_t) = st.point_map(row);
            let k_r = k_t + (a_u.transpose() * p).transpose();
            let a_v: VecN = zt * a_u;
            // A point of the first segment that depends on x̃_0 alone (e.g. q̇'s b₁ = q̇₀ + h q̈₀/3)
            // has no row in v: ν = 0 marks it, and it is checked once per solve.
            let norm = a_v.norm();
            let inv = if norm > 1e-12 * (a_u.norm() + k_r.norm()) {
                1.0 / norm
            } else {
                0.0
            };
            normals.push(a_v * inv);
            nu.push(inv);
            k.push(k_r);
        }
        // Point types in the order of their first appearance (segment 0 has all 10).
        let mut types = [PointType::default(); TYPES];
        let mut n_types = 0;
        let mut scan_nu = [[0.0; H]; TYPES];
        let mut row_of = [u16::MAX; TYPES * H];
        let mut slot_of = Vec::with_capacity(st.rows.len());
        for (r, row) in st.rows.iter().enumerate() {
            let kind = row.kind_index();
            let t = match types[..n_types]
                .iter()
                .position(|ty| ty.kind == kind && ty.c == row.c)
            {
                Some(t) => t,
                None => {
                    assert!(n_types < TYPES, "more than {TYPES} point types");
                    types[n_types] = PointType { c: row.c, kind };
                    n_types += 1;
                    n_types - 1
                }
            };
            let slot = t * H + row.seg;
            scan_nu[t][row.seg] = nu[r];
            row_of[slot] = r as u16;
            slot_of.push(slot as u16);
        }
        let fixed = (0..st.rows.len()).filter(|&r| nu[r] == 0.0).collect();
        Condensed {
            z,
            p,
            a2,
            a3,
            b1,
            b2,
            b3,
            normals,
            nu,
            k,
            types,
            scan_nu,
            row_of,
            slot_of,
            fixed,
        }
    }
}

impl Condensed {
    /// The most violated constraint point at `v`, `(row, upper)`, by its distance in `v` (the
    /// violation times `ν`), among those beyond [`FEAS_TOL`] and not active. Stage space: `ũ`,
    /// the knot states by eq. (5), then each point type over all segments at once.
    fn most_violated(&self, sc: &Scaled, up: &RowU, v: &VecN, w: &Work) -> Option<(usize, bool)> {
        let u: RowU = up + self.z * v;
        let (mut x0, mut x1, mut x2) = ([0.0; H], [0.0; H], [0.0; H]);
        let mut u1 = [0.0; H];
        (x0[0], x1[0], x2[0]) = (sc.xt[0], sc.xt[1], sc.xt[2]);
        for j in 0..H - 1 {
            let (a, b) = (u[j], u[j + 1]);
            u1[j] = b;
            // Φ̃ x + (Γ̃ − Γ̃₁) u_j + Γ̃₁ u_{j+1} (eq. 5 at h = 1).
            x0[j + 1] = x0[j] + x1[j] + 0.5 * x2[j] + a / 8.0 + b / 24.0;
            x1[j + 1] = x1[j] + x2[j] + a / 3.0 + b / 6.0;
            x2[j + 1] = x2[j] + 0.5 * a + 0.5 * b;
        }
        let mut u0 = [0.0; H];
        u0.copy_from_slice(&u.as_slice()[..H]);
        // Fixed-size rows, so that the loop over the segments has no bounds check and
        // vectorises.
        let mut score = [[0.0; H]; TYPES];
        for ((ty, nu), out) in self.types.iter().zip(&self.scan_nu).zip(&mut score) {
            let c = ty.c;
            let (lo, hi) = sc.bounds[ty.kind];
            let (tlo, thi) = (FEAS_TOL * (1.0 + lo.abs()), FEAS_TOL * (1.0 + hi.abs()));
            for j in 0..H {
                let g = c[0] * x0[j] + c[1] * x1[j] + c[2] * x2[j] + c[3] * u0[j] + c[4] * u1[j];
                let (a, b) = (lo - g, g - hi);
                // Signed: negative for a point above its upper bound; 0 within tolerance or
                // where ν = 0 (no point, or one fixed by x̃₀).
                let s_lo = if a > tlo { a * nu[j] } else { 0.0 };
                let s_hi = if b > thi { -b * nu[j] } else { 0.0 };
                out[j] = s_lo + s_hi;
            }
        }
        // At an optimum (the last scan of every solve) no point is beyond its tolerance: no
        // search for the worst.
        let any = score
            .iter()
            .flatten()
            .fold(false, |any, &s| any | (s != 0.0));
        if !any {
            return None;
        }
        let score = score.as_flattened_mut();
        for b in &w.active[..w.q] {
            score[self.slot_of[b.row as usize] as usize] = 0.0;
        }
        let (mut best, mut worst) = (usize::MAX, 0.0);
        for (k, s) in score.iter().enumerate() {
            if s.abs() > worst {
                worst = s.abs();
                best = k;
            }
        }
        (best != usize::MAX).then(|| (self.row_of[best] as usize, score[best] < 0.0))
    }

    /// Normal `n` and right-hand side `b` of constraint `nᵀv ≥ b` for bound `bd`.
    fn constraint(&self, st: &Structure, sc: &Scaled, bd: Bound) -> (VecN, f64) {
        let r = bd.row as usize;
        let (lo, hi) = sc.bounds[st.rows[r].kind_index()];
        let off = self.k[r].dot(&sc.xt);
        let n = self.normals[r];
        let nu = self.nu[r];
        if bd.upper {
            (-n, -nu * (hi - off))
        } else {
            (n, nu * (lo - off))
        }
    }

    /// Factors the warm active set, drops constraints until every multiplier is ≥ 0 and returns
    /// the minimiser on that set: a dual feasible start.
    fn warm_start(
        &self,
        st: &Structure,
        sc: &Scaled,
        j0: &MatN,
        x_unc: &VecN,
        warm: &Warm,
        w: &mut Work,
    ) -> VecN {
        for &bd in &warm.set[..warm.len] {
            if w.q == N {
                break;
            }
            let (n, _) = self.constraint(st, sc, bd);
            let d = w.jt_mul(j0, &n);
            if !dependent(&d, w.q).0 {
                w.add(j0, d, bd);
            }
        }
        loop {
            // y = R⁻ᵀ (b_A − N_Aᵀ x_unc), u = R⁻¹ y.
            let mut y = VecN::zeros();
            for i in 0..w.q {
                let (n, b) = self.constraint(st, sc, w.active[i]);
                y[i] = b - n.dot(x_unc);
            }
            w.rt_solve(&mut y);
            let mut u = y;
            w.r_solve(&mut u);
            let mut worst = 0.0;
            let mut l = usize::MAX;
            for i in 0..w.q {
                if u[i] < worst {
                    worst = u[i];
                    l = i;
                }
            }
            if l == usize::MAX {
                for i in 0..w.q {
                    w.u[i] = u[i].max(0.0);
                }
                let mut x = *x_unc;
                for i in 0..w.q {
                    x.axpy(y[i], &w.j(j0).column(i), 1.0);
                }
                return x;
            }
            w.drop(l);
        }
    }
}

/// One active constraint: point `row`, at its upper bound if `upper`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Bound {
    row: u16,
    upper: bool,
}

/// The active set of one joint's last solve.
#[derive(Debug, Clone, Copy)]
struct Warm {
    len: usize,
    set: [Bound; N],
}

impl Default for Warm {
    fn default() -> Self {
        Warm {
            len: 0,
            set: [Bound::default(); N],
        }
    }
}

/// The active-set solver of the 7 joints: the constant rows, the factor of the current `h`
/// and each joint's warm start.
#[derive(Debug)]
pub(crate) struct ActiveSet {
    c: Condensed,
    max_iter: u32,
    /// `(h, r)` that `j0` and `hr` were made for.
    factored: Option<(f64, f64)>,
    w2: f64,
    w3: f64,
    /// `L⁻ᵀ` of `H_r = L Lᵀ`.
    j0: MatN,
    warm: [Warm; NJ],
    work: Work,
    /// Number of joint solves so far.
    pub calls: u64,
}

/// The working state of one solve (the method's `J`, `R`, active set and multipliers), kept
/// between solves so that a solve neither clears nor copies more than it uses.
#[derive(Debug)]
struct Work {
    /// `J`; while `fresh`, `J = j0` (not copied until the first addition).
    j: MatN,
    fresh: bool,
    /// Only the upper triangle of the first `q` columns is ever read.
    r: MatN,
    q: usize,
    active: [Bound; N],
    /// Multipliers of the active set, plus the one of the constraint being added at `q`.
    u: [f64; N + 1],
}

impl Work {
    fn new() -> Work {
        Work {
            j: MatN::identity(),
            fresh: true,
            r: MatN::zeros(),
            q: 0,
            active: [Bound::default(); N],
            u: [0.0; N + 1],
        }
    }

    /// An empty active set (`J = j0`).
    fn reset(&mut self) {
        self.q = 0;
        self.fresh = true;
    }

    /// The current `J`.
    fn j<'a>(&'a self, j0: &'a MatN) -> &'a MatN {
        if self.fresh {
            j0
        } else {
            &self.j
        }
    }

    /// Rotates columns `a`, `b` of `J`: `(J_a, J_b) ← (c J_a + s J_b, −s J_a + c J_b)`.
    fn rotate_j(&mut self, a: usize, b: usize, c: f64, s: f64) {
        let data = self.j.as_mut_slice();
        let (lo, hi) = data.split_at_mut(b * N);
        let ca = &mut lo[a * N..(a + 1) * N];
        let cb = &mut hi[..N];
        for (x, y) in ca.iter_mut().zip(cb.iter_mut()) {
            let (xa, yb) = (*x, *y);
            *x = c * xa + s * yb;
            *y = -s * xa + c * yb;
        }
    }

    /// `d = Jᵀ n`.
    fn jt_mul(&self, j0: &MatN, n: &VecN) -> VecN {
        self.j(j0).tr_mul(n)
    }

    /// Adds the constraint with `d = Jᵀ n` (already checked independent) at position `q`.
    fn add(&mut self, j0: &MatN, mut d: VecN, b: Bound) {
        if self.fresh {
            self.j = *j0;
            self.fresh = false;
        }
        let q = self.q;
        for k in (q + 1..N).rev() {
            let (x, y) = (d[k - 1], d[k]);
            if y == 0.0 {
                continue;
            }
            let hyp = (x * x + y * y).sqrt();
            let (c, s) = (x / hyp, y / hyp);
            d[k - 1] = hyp;
            d[k] = 0.0;
            self.rotate_j(k - 1, k, c, s);
        }
        for i in 0..=q {
            self.r[(i, q)] = d[i];
        }
        self.active[q] = b;
        self.q += 1;
    }

    /// Drops active constraint `l` (its multiplier too, shifting `u[l+1..=q]` down).
    fn drop(&mut self, l: usize) {
        let q = self.q;
        for k in l..q - 1 {
            for i in 0..=k + 1 {
                self.r[(i, k)] = self.r[(i, k + 1)];
            }
            self.active[k] = self.active[k + 1];
        }
        self.u.copy_within(l + 1..=q, l);
        for i in 0..q {
            self.r[(i, q - 1)] = 0.0;
        }
        // Columns l..q−2 now have one entry below the diagonal: rotate it away.
        for k in l..q.saturating_sub(1) {
            let (x, y) = (self.r[(k, k)], self.r[(k + 1, k)]);
            if y == 0.0 {
                continue;
            }
            let hyp = (x * x + y * y).sqrt();
            let (c, s) = (x / hyp, y / hyp);
            for col in k..q - 1 {
                let (a, b) = (self.r[(k, col)], self.r[(k + 1, col)]);
                self.r[(k, col)] = c * a + s * b;
                self.r[(k + 1, col)] = -s * a + c * b;
            }
            self.r[(k + 1, k)] = 0.0;
            self.rotate_j(k, k + 1, c, s);
        }
        self.q -= 1;
    }

    /// Solves `R[..q, ..q] x = b[..q]` in place (back substitution).
    fn r_solve(&self, b: &mut VecN) {
        for i in (0..self.q).rev() {
            let mut v = b[i];
            for k in i + 1..self.q {
                v -= self.r[(i, k)] * b[k];
            }
            b[i] = v / self.r[(i, i)];
        }
    }

    /// Solves `R[..q, ..q]ᵀ x = b[..q]` in place (forward substitution).
    fn rt_solve(&self, b: &mut VecN) {
        for i in 0..self.q {
            let mut v = b[i];
            for k in 0..i {
                v -= self.r[(k, i)] * b[k];
            }
            b[i] = v / self.r[(i, i)];
        }
    }
}

/// Is `d = Jᵀn` (with `q` active columns) linearly dependent on the active normals?
fn dependent(d: &VecN, q: usize) -> (bool, f64) {
    let d2: f64 = d.iter().skip(q).map(|v| v * v).sum();
    let all = d.norm_squared();
    (d2 <= DEP_TOL * DEP_TOL * all, d2)
}

impl ActiveSet {
    pub fn new(st: &Structure, max_iter: u32) -> ActiveSet {
        ActiveSet {
            c: Condensed::new(st),
            max_iter,
            factored: None,
            w2: 0.0,
            w3: 0.0,
            j0: MatN::identity(),
            warm: [Warm::default(); NJ],
            work: Work::new(),
            calls: 0,
        }
    }

    /// Factors `H_r` for `(h, r)` unless it already is.
    fn factor(&mut self, h: f64, r: f64) -> bool {
        if self.factored == Some((h, r)) {
            return true;
        }
        let (w2, w3) = (h.powi(4) / r, h * h / r);
        let hr = MatN::identity() + self.c.a2 * w2 + self.c.a3 * w3;
        let Some(chol) = hr.cholesky() else {
            self.factored = None;
            return false;
        };
        // J₀ = L⁻ᵀ, by forward substitution on the columns of the identity (only the part at
        // and below the diagonal of each is non-zero).
        let l = chol.l_dirty();
        let mut linv = MatN::zeros();
        for k in 0..N {
            linv[(k, k)] = 1.0 / l[(k, k)];
            for i in k + 1..N {
                let mut v = 0.0;
                for m in k..i {
                    v += l[(i, m)] * linv[(m, k)];
                }
                linv[(i, k)] = -v / l[(i, i)];
            }
        }
        if linv.iter().any(|v| !v.is_finite()) {
            self.factored = None;
            return false;
        }
        self.j0 = linv.transpose();
        self.w2 = w2;
        self.w3 = w3;
        self.factored = Some((h, r));
        true
    }

    /// Solves joint `joint` (same inputs and outputs as [`crate::qp::JointQp::solve`]). With
    /// `warm`, starts from and then keeps that joint's active set; without (the infeasibility
    /// diagnosis), starts cold and leaves the warm start alone.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        st: &Structure,
        joint: usize,
        x0: [f64; 3],
        q_f: f64,
        h: f64,
        r: f64,
        bd: &JointBounds,
        enforced: Enforced,
        warm: bool,
        jerk: &mut [f64],
    ) -> JointOutcome {
        self.calls += 1;
        if !self.factor(h, r) {
            return JointOutcome::Failed(SolverFailure::NumericalError);
        }
        let (c, j0, w) = (&self.c, &self.j0, &mut self.work);
        let sc = Scaled::new(x0, q_f, h, bd, enforced);
        let g = (c.b1 + c.b2 * self.w2 + c.b3 * self.w3) * sc.xt;
        let x_unc: VecN = -(j0 * j0.tr_mul(&g));
        let up: RowU = c.p * sc.xt;
        // Points fixed by x̃_0: outside their bound, no jerk can help.
        for &r in &c.fixed {
            let g = c.k[r].dot(&sc.xt);
            let (lo, hi) = sc.bounds[st.rows[r].kind_index()];
            if g < lo - FEAS_TOL * (1.0 + lo.abs()) || g > hi + FEAS_TOL * (1.0 + hi.abs()) {
                return JointOutcome::Infeasible;
            }
        }
        w.reset();
        let mut x = x_unc;
        if warm {
            x = c.warm_start(st, &sc, j0, &x_unc, &self.warm[joint], w);
        }
        let mut iterations = 0u32;
        while let Some((p, upper)) = c.most_violated(&sc, &up, &x, w) {
            let cand = Bound {
                row: p as u16,
                upper,
            };
            let (n, b) = c.constraint(st, &sc, cand);
            w.u[w.q] = 0.0;
            loop {
                iterations += 1;
                if iterations > self.max_iter {
                    return JointOutcome::Failed(SolverFailure::MaxIterations);
                }
                let q = w.q;
                let d = w.jt_mul(j0, &n);
                let (dep, d2) = dependent(&d, q);
                // Dual step direction r = R⁻¹ d₁.
                let mut rr = d;
                w.r_solve(&mut rr);
                let rmax = (0..q).fold(0.0_f64, |m, i| m.max(rr[i].abs()));
                // Partial step: the first multiplier to reach zero.
                let mut t1 = f64::INFINITY;
                let mut l = usize::MAX;
                for i in 0..q {
                    if rr[i] > 1e-12 * rmax && rr[i] > 0.0 {
                        let t = w.u[i] / rr[i];
                        if t < t1 {
                            t1 = t;
                            l = i;
                        }
                    }
                }
                // Full step: the one that meets the new constraint.
                let slack = n.dot(&x) - b;
                let t2 = if dep { f64::INFINITY } else { -slack / d2 };
                if t1.is_infinite() && t2.is_infinite() {
                    return JointOutcome::Infeasible;
                }
                let t = t1.min(t2);
                if !dep {
                    // z = J₂ d₂.
                    let jm = w.j(j0);
                    for k in q..N {
                        x.axpy(t * d[k], &jm.column(k), 1.0);
                    }
                }
                for i in 0..q {
                    w.u[i] -= t * rr[i];
                }
                w.u[q] += t;
                if t2 <= t1 {
                    w.add(j0, d, cand);
                    break;
                }
                w.drop(l);
            }
        }
        let u: RowU = up + c.z * x;
        if !st.write_jerk(&sc, h, u, jerk) {
            return JointOutcome::Failed(SolverFailure::NumericalError);
        }
        if warm {
            let wm = &mut self.warm[joint];
            wm.len = w.q;
            wm.set[..w.q].copy_from_slice(&w.active[..w.q]);
        }
        JointOutcome::Solved { iterations }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stage values of every constraint point for jerk knots `u` from `x̃_0`, by the plain
    /// recursion of the `Structure` maps (`x̃_j = T_j x̃_0 + S_j ũ`), independent of `Condensed`.
    fn points(st: &Structure, xt: &Vector3<f64>, u: &RowU) -> Vec<f64> {
        st.rows
            .iter()
            .map(|row| {
                let j = row.seg;
                let x = st.t[j] * xt + st.s[j] * u;
                let u1 = if j + 1 < NU { u[j + 1] } else { 0.0 };
                row.c[0] * x[0]
                    + row.c[1] * x[1]
                    + row.c[2] * x[2]
                    + row.c[3] * u[j]
                    + row.c[4] * u1
            })
            .collect()
    }

    /// Random joint problems (scaled-free inputs in physical units) of every kind: far goals,
    /// moving initial states, short horizons.
    fn cases(n: usize) -> Vec<([f64; 3], f64, f64)> {
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let q0 = -2.5 + 5.0 * rnd();
                let dq0 = (rnd() - 0.5) * 3.0 * rnd();
                let ddq0 = (rnd() - 0.5) * 10.0 * rnd();
                let qf = -2.5 + 5.0 * rnd();
                let h = 0.002 + 0.25 * rnd() * rnd();
                ([q0, dq0, ddq0], qf, h)
            })
            .collect()
    }

    const BD: JointBounds = JointBounds {
        q_min: -2.8973,
        q_max: 2.8973,
        dq: 2.175,
        ddq: 15.0,
        jerk: 7500.0,
    };

    /// The KKT conditions of a solution, checked in the jerk knots `ũ` (25) with the rows and
    /// the cost gradient built from the `Structure` maps, not from `Condensed`: every point
    /// within its bound, the terminal state met, and the cost gradient a combination of the
    /// active rows (multipliers of the right sign) and the terminal rows, by least squares.
    #[test]
    fn solutions_meet_the_kkt_conditions() {
        let st = Structure::new();
        let mut s = ActiveSet::new(&st, 200);
        let (mut solved, mut infeasible, mut most_active) = (0, 0, 0);
        for (x0, qf, h) in cases(3000) {
            let mut jerk = [0.0; H];
            let out = s.solve(&st, 0, x0, qf, h, 1e-3, &BD, Enforced::ALL, true, &mut jerk);
            match out {
                JointOutcome::Solved { .. } => solved += 1,
                JointOutcome::Infeasible => {
                    infeasible += 1;
                    continue;
                }
                JointOutcome::Failed(f) => panic!("{x0:?} {qf} {h}: {f:?}"),
            }
            let sc = Scaled::new(x0, qf, h, &BD, Enforced::ALL);
            let u = RowU::from_iterator(jerk.iter().map(|v| v * h * h * h / sc.sigma));
            let xt = sc.xt;
            let term = st.t[H] * xt + st.s[H] * u;
            assert!(term.abs().max() < 1e-9, "terminal state {term}");
            let g = points(&st, &xt, &u);
            for (r, row) in st.rows.iter().enumerate() {
                let (lo, hi) = sc.bounds[row.kind_index()];
                let tol = 1e-8 * (1.0 + lo.abs().max(hi.abs()));
                assert!(
                    g[r] >= lo - tol && g[r] <= hi + tol,
                    "row {r}: {} not in [{lo}, {hi}]",
                    g[r]
                );
            }
            // ∇f(ũ) = ũ + Σ_j S_jᵀ W x̃_j, W = diag(0, h⁴/r, h²/r).
            let (w2, w3) = (h.powi(4) / 1e-3, h * h / 1e-3);
            let mut grad = u;
            for j in 1..=H {
                let x = st.t[j] * xt + st.s[j] * u;
                grad += st.s[j].row(1).transpose() * (w2 * x[1])
                    + st.s[j].row(2).transpose() * (w3 * x[2]);
            }
            let act = &s.warm[0];
            most_active = most_active.max(act.len);
            let cols = 3 + act.len;
            let mut a = nalgebra::DMatrix::<f64>::zeros(NU, cols);
            for k in 0..3 {
                a.set_column(k, &st.s[H].row(k).transpose());
            }
            for (i, b) in act.set[..act.len].iter().enumerate() {
                let (a_u, _) = st.point_map(&st.rows[b.row as usize]);
                // ∇f = λ ∇g with λ ≥ 0 at a lower bound (g ≥ lo), λ ≤ 0 at an upper one.
                a.set_column(3 + i, &a_u);
            }
            let gd = nalgebra::DVector::from_column_slice(grad.as_slice());
            let svd = a.clone().svd(true, true);
            let lam = svd.solve(&gd, 1e-14).expect("least squares");
            let res = &a * &lam - &gd;
            assert!(
                res.amax() <= 1e-7 * (1.0 + gd.amax()),
                "stationarity residual {} (gradient {})",
                res.amax(),
                gd.amax()
            );
            for (i, b) in act.set[..act.len].iter().enumerate() {
                let l = lam[3 + i] * if b.upper { -1.0 } else { 1.0 };
                assert!(l >= -1e-7 * (1.0 + gd.amax()), "multiplier {l} of {b:?}");
            }
        }
        eprintln!("{solved} solved ({most_active} active at most), {infeasible} infeasible");
        assert!(solved > 1000 && infeasible > 10);
    }

    /// Infeasible exactly when Clarabel (the reference) says so, on the same random problems.
    #[test]
    fn infeasible_exactly_when_clarabel_says_so() {
        let st = Structure::new();
        let mut s = ActiveSet::new(&st, 200);
        let mut c = crate::qp::JointQp::new(&st, 100).expect("clarabel");
        let mut n = [0usize; 2];
        for (x0, qf, h) in cases(600) {
            let mut jerk = [0.0; H];
            let a = s.solve(&st, 0, x0, qf, h, 1e-3, &BD, Enforced::ALL, true, &mut jerk);
            let b = c.solve(&st, x0, qf, h, 1e-3, &BD, Enforced::ALL, &mut jerk);
            let inf = |o: JointOutcome| matches!(o, JointOutcome::Infeasible);
            assert_eq!(inf(a), inf(b), "{x0:?} → {qf} with h = {h}: {a:?} vs {b:?}");
            n[usize::from(inf(a))] += 1;
        }
        eprintln!("{} feasible, {} infeasible", n[0], n[1]);
    }

    #[test]
    fn condensed_maps_are_exact() {
        let st = Structure::new();
        let c = Condensed::new(&st);
        let e = st.s[H];
        assert!((e * c.z).abs().max() < 1e-9 * e.abs().max(), "E Z = 0");
        assert!((c.z.transpose() * c.z - MatN::identity()).abs().max() < 1e-13);
        let res = e * c.p + st.t[H];
        assert!(
            res.abs().max() < 1e-9 * st.t[H].abs().max(),
            "E P = -T_H: {res}"
        );
        // Row maps against the stage recursion, at random points.
        let xt = Vector3::new(0.7, -0.3, 0.2);
        let v = VecN::from_fn(|i, _| ((i * 7919) % 13) as f64 / 13.0 - 0.5);
        let u = c.p * xt + c.z * v;
        let direct = points(&st, &xt, &u);
        for (r, g) in direct.iter().enumerate() {
            let mine = if c.nu[r] == 0.0 {
                c.k[r].dot(&xt)
            } else {
                c.normals[r].dot(&v) / c.nu[r] + c.k[r].dot(&xt)
            };
            assert!(
                (mine - g).abs() < 1e-9 * (1.0 + g.abs()),
                "row {r}: {mine} vs {g}"
            );
        }
    }
}
