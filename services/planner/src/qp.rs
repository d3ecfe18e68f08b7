//! The per-joint QP (DESIGN §3 "MPC"), condensed onto the jerk knots, in time-scaled units so
//! that its constraint matrix does not depend on `h`.
//!
//! Scaling, for a sampling period `h` and a magnitude `σ` (see [`JointQp::solve`]):
//! `x̃ = [(q − q_F)/σ, h q̇/σ, h² q̈/σ]`, `ũ = h³ u/σ`. Eq. (5) then reads
//! `x̃_{j+1} = Φ̃ x̃_j + (Γ̃ − Γ̃₁) ũ_j + Γ̃₁ ũ_{j+1}` with `Φ̃, Γ̃, Γ̃₁` the matrices of eq. (5) at
//! `h = 1`: constant. So `x̃_j = T_j x̃_0 + S_j ũ` with constant `T_j = Φ̃ʲ` and `S_j`, every
//! constraint row is constant, and a replan only rewrites `P` (the cost weights depend on `h`),
//! `q` and `b` (bounds and initial state), in place.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use unstuck_model::LimitKind;
use unstuck_trajectory::HORIZON as H;

/// Number of QP variables per joint: `u_0 … u_{H−1}` (`u_H = 0`).
pub(crate) const NU: usize = H;
/// Relative tightening of every bound handed to the solver, so that the interior-point
/// tolerance (~1e-8 relative) never shows as a violation of the real limit.
const TIGHTEN: f64 = 1e-6;
/// Factor by which a relaxed limit (infeasibility diagnosis) is widened. Finite on purpose:
/// Clarabel's presolve would drop infinite rows and forbid in-place updates.
const RELAX: f64 = 1e4;

type RowU = SVector<f64, NU>;

/// Which limit kinds are enforced (the others are relaxed, for the infeasibility diagnosis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Enforced {
    pub q: bool,
    pub dq: bool,
    pub ddq: bool,
    pub jerk: bool,
}

impl Enforced {
    pub const ALL: Enforced = Enforced {
        q: true,
        dq: true,
        ddq: true,
        jerk: true,
    };

    pub fn all_but(kind: LimitKind) -> Enforced {
        let o = Enforced::only(kind);
        Enforced {
            q: !o.q,
            dq: !o.dq,
            ddq: !o.ddq,
            jerk: !o.jerk,
        }
    }

    pub fn only(kind: LimitKind) -> Enforced {
        Enforced {
            q: kind == LimitKind::Position,
            dq: kind == LimitKind::Velocity,
            ddq: kind == LimitKind::Acceleration,
            jerk: kind == LimitKind::Jerk,
        }
    }
}

/// The bounds one joint is planned with (already reduced by the margins), physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointBounds {
    pub q_min: f64,
    pub q_max: f64,
    pub dq: f64,
    pub ddq: f64,
    pub jerk: f64,
}

/// One constraint "point": a Bernstein control point of a segment polynomial, or a jerk knot.
/// Its value is `off · x̃_0 + lin · ũ`, already multiplied by the row scale.
#[derive(Debug, Clone)]
struct CpRow {
    kind: LimitKind,
    lin: RowU,
    off: Vector3<f64>,
    /// Row scale applied to `lin` and `off` (1/‖lin‖∞), applied to the bounds too.
    scale: f64,
}

/// The constant part of the problem, shared by the 7 joints.
#[derive(Debug)]
pub(crate) struct Structure {
    /// `T_j = Φ̃ʲ`, `j = 0..=H`.
    t: Vec<Matrix3<f64>>,
    /// `S_j`, `j = 0..=H`: `x̃_j = T_j x̃_0 + S_j ũ`.
    s: Vec<SMatrix<f64, 3, NU>>,
    rows: Vec<CpRow>,
    /// `Σ_{j=1..H} S_{j,r}ᵀ S_{j,r}` for the velocity (`r = 1`) and acceleration (`r = 2`) rows.
    g2: SMatrix<f64, NU, NU>,
    g3: SMatrix<f64, NU, NU>,
    /// `Σ_j S_{j,r}ᵀ T_{j,r}` (linear cost term).
    k2: SMatrix<f64, NU, 3>,
    k3: SMatrix<f64, NU, 3>,
    /// Minimum-norm right inverse of the terminal map `E = S_H`: `Eᵀ(EEᵀ)⁻¹`.
    e_pinv: SMatrix<f64, NU, 3>,
    /// Row scale of the 3 terminal equality rows.
    eq_scale: [f64; 3],
    a: CscMatrix<f64>,
}

/// Power-basis coefficients over `(x̃₁, x̃₂, x̃₃, ũ_j, ũ_{j+1})` of a segment polynomial in
/// `s = τ/h ∈ [0, 1]`, converted to Bernstein coefficients `b_k = Σ_{i≤k} C(k,i)/C(n,i) a_i`.
fn bernstein(a: &[[f64; 5]]) -> Vec<[f64; 5]> {
    let n = a.len() - 1;
    let binom = |n: usize, k: usize| -> f64 {
        (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
    };
    (0..=n)
        .map(|k| {
            let mut b = [0.0; 5];
            for (i, ai) in a.iter().enumerate().take(k + 1) {
                let w = binom(k, i) / binom(n, i);
                for (bm, am) in b.iter_mut().zip(ai) {
                    *bm += w * am;
                }
            }
            b
        })
        .collect()
}

impl Structure {
    pub fn new() -> Structure {
        let phi = Matrix3::new(1.0, 1.0, 0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0);
        let gamma = Vector3::new(1.0 / 6.0, 0.5, 1.0);
        let gamma1 = Vector3::new(1.0 / 24.0, 1.0 / 6.0, 0.5);
        let g0 = gamma - gamma1;
        let mut t = vec![Matrix3::identity()];
        let mut s = vec![SMatrix::<f64, 3, NU>::zeros()];
        for j in 0..H {
            let tj = phi * t[j];
            let mut sj = phi * s[j];
            sj.column_mut(j).axpy(1.0, &g0, 1.0);
            if j + 1 < NU {
                sj.column_mut(j + 1).axpy(1.0, &gamma1, 1.0);
            }
            t.push(tj);
            s.push(sj);
        }

        // Constraint points, segment by segment (see the crate README, "Limits between knots").
        let e = |k: usize| {
            let mut v = [0.0; 5];
            v[k] = 1.0;
            v
        };
        let sc = |v: [f64; 5], c: f64| v.map(|x| x * c);
        let du = [0.0, 0.0, 0.0, -1.0, 1.0];
        let q_poly = [
            e(0),
            e(1),
            sc(e(2), 0.5),
            sc(e(3), 1.0 / 6.0),
            sc(du, 1.0 / 24.0),
        ];
        let dq_poly = [e(1), e(2), sc(e(3), 0.5), sc(du, 1.0 / 6.0)];
        let ddq_poly = [e(2), e(3), sc(du, 0.5)];
        let polys: [(LimitKind, Vec<[f64; 5]>); 3] = [
            (LimitKind::Position, bernstein(&q_poly)),
            (LimitKind::Velocity, bernstein(&dq_poly)),
            (LimitKind::Acceleration, bernstein(&ddq_poly)),
        ];
        let mut rows = Vec::new();
        let mut push = |kind: LimitKind, j: usize, c: &[f64; 5]| {
            let cx = Vector3::new(c[0], c[1], c[2]);
            let mut lin: RowU = s[j].transpose() * cx;
            lin[j] += c[3];
            if j + 1 < NU {
                lin[j + 1] += c[4];
            }
            let off = t[j].transpose() * cx;
            let norm = lin.amax();
            let scale = if norm > 0.0 { 1.0 / norm } else { 1.0 };
            rows.push(CpRow {
                kind,
                lin: lin * scale,
                off: off * scale,
                scale,
            });
        };
        for j in 0..H {
            for (kind, b) in &polys {
                let n = b.len() - 1;
                // b_0 is knot j (x̃_0 for j = 0, else the previous segment's b_n); b_n of the
                // last segment is the goal, fixed by the terminal equality.
                let last = if j + 1 == H { n - 1 } else { n };
                for c in &b[1..=last] {
                    push(*kind, j, c);
                }
            }
            push(LimitKind::Jerk, j, &e(3));
        }

        let mut g2 = SMatrix::<f64, NU, NU>::zeros();
        let mut g3 = SMatrix::<f64, NU, NU>::zeros();
        let mut k2 = SMatrix::<f64, NU, 3>::zeros();
        let mut k3 = SMatrix::<f64, NU, 3>::zeros();
        for j in 1..=H {
            let s2 = s[j].row(1).transpose();
            let s3 = s[j].row(2).transpose();
            g2 += s2 * s2.transpose();
            g3 += s3 * s3.transpose();
            k2 += s2 * t[j].row(1);
            k3 += s3 * t[j].row(2);
        }
        let em = s[H];
        let eet = em * em.transpose();
        // EEᵀ is 3×3 and well conditioned (≈ 1e3 … 1e8 before scaling); it is invertible because
        // the jerk knots control the terminal state of a triple integrator.
        let eet_inv = eet.try_inverse().unwrap_or_else(Matrix3::zeros);
        let e_pinv = em.transpose() * eet_inv;
        let mut eq_scale = [1.0; 3];
        for (r, es) in eq_scale.iter_mut().enumerate() {
            *es = 1.0 / em.row(r).amax();
        }

        // A (Clarabel's `Ax + s = b`): 3 equality rows, then each point as `+row ≤ hi` and
        // `−row ≤ −lo`. Constant, so exact zeros are simply not stored.
        let m = 3 + 2 * rows.len();
        let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
        for c in 0..NU {
            for (r, es) in eq_scale.iter().enumerate() {
                if em[(r, c)] != 0.0 {
                    ii.push(r);
                    jj.push(c);
                    vv.push(em[(r, c)] * es);
                }
            }
            for (k, row) in rows.iter().enumerate() {
                if row.lin[c] != 0.0 {
                    ii.extend([3 + 2 * k, 3 + 2 * k + 1]);
                    jj.extend([c, c]);
                    vv.extend([row.lin[c], -row.lin[c]]);
                }
            }
        }
        let a = CscMatrix::new_from_triplets(m, NU, ii, jj, vv);
        Structure {
            t,
            s,
            rows,
            g2,
            g3,
            k2,
            k3,
            e_pinv,
            eq_scale,
            a,
        }
    }

    /// Number of constraint points (each gives two inequality rows).
    pub fn n_points(&self) -> usize {
        self.rows.len()
    }
}

/// Why a solve did not give a solution (mapped from Clarabel's status).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverFailure {
    /// Iteration limit reached.
    MaxIterations,
    /// Time limit reached.
    MaxTime,
    /// Numerical error in the interior-point method.
    NumericalError,
    /// No progress.
    InsufficientProgress,
    /// Any other status (dual infeasible, unsolved, …); should not happen for this QP.
    Other,
}

impl SolverFailure {
    /// Short name for messages and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            SolverFailure::MaxIterations => "max_iterations",
            SolverFailure::MaxTime => "max_time",
            SolverFailure::NumericalError => "numerical_error",
            SolverFailure::InsufficientProgress => "insufficient_progress",
            SolverFailure::Other => "other",
        }
    }
}

/// Outcome of one joint's solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum JointOutcome {
    Solved { iterations: u32 },
    Infeasible,
    Failed(SolverFailure),
}

/// One joint's Clarabel problem, built once and updated in place.
pub(crate) struct JointQp {
    solver: DefaultSolver<f64>,
    p_vals: Vec<f64>,
    q_vec: Vec<f64>,
    b: Vec<f64>,
}

impl std::fmt::Debug for JointQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JointQp")
            .field("n", &NU)
            .field("m", &self.b.len())
            .finish_non_exhaustive()
    }
}

/// Upper triangle of a dense `NU × NU` matrix in CSC order (column by column, rows `0..=c`).
fn upper_csc_values(p: &SMatrix<f64, NU, NU>, out: &mut [f64]) {
    let mut k = 0;
    for c in 0..NU {
        for r in 0..=c {
            out[k] = p[(r, c)];
            k += 1;
        }
    }
}

impl JointQp {
    pub fn new(st: &Structure, max_iter: u32) -> Result<JointQp, String> {
        // A nominal problem (h = 0.1 s) only to create the solver; every solve overwrites it.
        let nominal = SMatrix::<f64, NU, NU>::identity() * 2.0 + st.g2 * 0.02 + st.g3 * 0.2;
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        for c in 0..NU {
            rowval.extend(0..=c);
            colptr.push(rowval.len());
        }
        let mut p_vals = vec![0.0; rowval.len()];
        upper_csc_values(&nominal, &mut p_vals);
        let p = CscMatrix::new(NU, NU, colptr, rowval, p_vals.clone());
        let m = st.a.m;
        let q_vec = vec![0.0; NU];
        let mut b = vec![1.0; m];
        b[..3].fill(0.0);
        let cones = [
            SupportedConeT::ZeroConeT(3),
            SupportedConeT::NonnegativeConeT(m - 3),
        ];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(max_iter)
            .build()
            .map_err(|e| e.to_string())?;
        let solver = DefaultSolver::new(&p, &q_vec, &st.a, &b, &cones, settings)
            .map_err(|e| e.to_string())?;
        if !solver.is_data_update_allowed() {
            return Err("Clarabel does not allow in-place data updates".into());
        }
        Ok(JointQp {
            solver,
            p_vals,
            q_vec,
            b,
        })
    }

    /// Solves one joint: from `x0 = [q0, q̇0, q̈0]` (physical) at `t_k` to `[q_f, 0, 0]` at
    /// `t_k + H h`, with the bounds `bd` (the `enforced` kinds only). On success writes the jerk
    /// knots `u_0 … u_{H−1}` (rad/s³) into `jerk[..H]`, after the exact minimum-norm projection
    /// onto the terminal equality (eq. 11): `ũ += Eᵀ(EEᵀ)⁻¹(x̃_goal − T_H x̃_0 − E ũ)`.
    ///
    /// Cost (eq. 10) with `Q̃ = diag(0, 1, 1)` and `r`, times `h⁶/(r σ²)` and normalised so that
    /// `max |P| = 1` (the minimiser does not change):
    /// `Σ_j (h⁴/r) x̃₂ⱼ² + (h²/r) x̃₃ⱼ² + Σ_j ũⱼ²`.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        st: &Structure,
        x0: [f64; 3],
        q_f: f64,
        h: f64,
        r: f64,
        bd: &JointBounds,
        enforced: Enforced,
        jerk: &mut [f64],
    ) -> JointOutcome {
        // σ: the magnitude of the motion still to do, so that the scaled problem is O(1) from
        // the first replan (Δq ~ 1 rad) down to the last ones (Δq ~ 1e-5 rad). Floor: 1e-6 of
        // what one step at the velocity limit covers.
        let sigma = (x0[0] - q_f)
            .abs()
            .max(h * x0[1].abs())
            .max(h * h * x0[2].abs())
            .max(1e-6 * h * bd.dq)
            .max(f64::MIN_POSITIVE);
        let xt = Vector3::new(
            (x0[0] - q_f) / sigma,
            h * x0[1] / sigma,
            h * h * x0[2] / sigma,
        );

        // Cost.
        let w2 = h.powi(4) / r;
        let w3 = h * h / r;
        let mut p = st.g2 * w2 + st.g3 * w3;
        for d in 0..NU {
            p[(d, d)] += 1.0;
        }
        let nu = p.amax();
        let p = p * (2.0 / nu);
        let qv = (st.k2 * w2 + st.k3 * w3) * xt * (2.0 / nu);
        upper_csc_values(&p, &mut self.p_vals);
        self.q_vec.copy_from_slice(qv.as_slice());

        // Bounds (scaled), tightened by TIGHTEN, or relaxed by RELAX.
        let sym = |lim: f64, on: bool| {
            let v = lim / sigma * if on { 1.0 - TIGHTEN } else { RELAX };
            (-v, v)
        };
        let dq_lim = if enforced.dq { bd.dq } else { bd.dq * RELAX };
        let (vlo, vhi) = sym(h * bd.dq, enforced.dq);
        let (alo, ahi) = sym(h * h * bd.ddq, enforced.ddq);
        let (jlo, jhi) = sym(h * h * h * bd.jerk, enforced.jerk);
        let (plo, phi) = {
            let width = bd.q_max - bd.q_min;
            let (lo, hi) = if enforced.q {
                (bd.q_min + TIGHTEN * width, bd.q_max - TIGHTEN * width)
            } else {
                (bd.q_min - RELAX * width, bd.q_max + RELAX * width)
            };
            // Clip to what the velocity bound lets the control points reach (|Δb| ≤ h q̇/4 per
            // control point, so ≤ H h q̇ over the horizon): the same feasible set, but no huge
            // entries in b when σ is small.
            let reach = 1.5 * H as f64 * h * dq_lim / sigma;
            (
                ((lo - q_f) / sigma).max(xt[0] - reach),
                ((hi - q_f) / sigma).min(xt[0] + reach),
            )
        };
        let goal = -(st.t[H] * xt);
        for r in 0..3 {
            self.b[r] = goal[r] * st.eq_scale[r];
        }
        for (k, row) in st.rows.iter().enumerate() {
            let (lo, hi) = match row.kind {
                LimitKind::Position => (plo, phi),
                LimitKind::Velocity => (vlo, vhi),
                LimitKind::Acceleration => (alo, ahi),
                _ => (jlo, jhi),
            };
            let o = row.off.dot(&xt);
            self.b[3 + 2 * k] = hi * row.scale - o;
            self.b[3 + 2 * k + 1] = o - lo * row.scale;
        }

        let updated = self
            .solver
            .update_P(&self.p_vals)
            .and_then(|()| self.solver.update_q(&self.q_vec))
            .and_then(|()| self.solver.update_b(&self.b));
        if updated.is_err() {
            return JointOutcome::Failed(SolverFailure::Other);
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return JointOutcome::Infeasible
            }
            SolverStatus::MaxIterations => {
                return JointOutcome::Failed(SolverFailure::MaxIterations)
            }
            SolverStatus::MaxTime => return JointOutcome::Failed(SolverFailure::MaxTime),
            SolverStatus::NumericalError => {
                return JointOutcome::Failed(SolverFailure::NumericalError)
            }
            SolverStatus::InsufficientProgress => {
                return JointOutcome::Failed(SolverFailure::InsufficientProgress)
            }
            _ => return JointOutcome::Failed(SolverFailure::Other),
        }
        let mut u = RowU::from_column_slice(&sol.x);
        if u.iter().any(|v| !v.is_finite()) {
            return JointOutcome::Failed(SolverFailure::NumericalError);
        }
        // Terminal projection (eq. 11 met to rounding, not to the solver tolerance).
        let res = -(st.t[H] * xt) - st.s[H] * u;
        u += st.e_pinv * res;
        let back = sigma / (h * h * h);
        for (dst, v) in jerk.iter_mut().zip(u.iter()) {
            *dst = v * back;
        }
        JointOutcome::Solved {
            iterations: sol.iterations,
        }
    }
}
