//! The per-joint QP (ARCHITECTURE §4.1) in sparse (non-condensed) form, in time-scaled units so
//! that its constraint matrix does not depend on `h`.
//!
//! Scaling, for a sampling period `h` and a magnitude `σ` (see [`JointQp::solve`]):
//! `x̃ = [(q − q_F)/σ, h q̇/σ, h² q̈/σ]`, `ũ = h³ u/σ`. Eq. (5) then reads
//! `x̃_{j+1} = Φ̃ x̃_j + (Γ̃ − Γ̃₁) ũ_j + Γ̃₁ ũ_{j+1}` with `Φ̃, Γ̃, Γ̃₁` the matrices of eq. (5) at
//! `h = 1`: constant. The variables are `ũ_0 … ũ_{H−1}` and `x̃_1 … x̃_H` (100); eq. (5) is 75
//! equality rows, eq. (11) 3 more, and every constraint point (below) touches at most 5
//! variables, so the KKT system is banded and cheap to factor. Every row is constant; a replan
//! only rewrites the diagonal `P` (the cost weights depend on `h`) and `b` (bounds and initial
//! state), in place. The condensed maps `x̃_j = T_j x̃_0 + S_j ũ` (`T_j = Φ̃ʲ`) are kept for the
//! exact terminal projection.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use unstuck_model::LimitKind;
use unstuck_trajectory::HORIZON as H;

/// Number of jerk variables per joint: `u_0 … u_{H−1}` (`u_H = 0`).
pub(crate) const NU: usize = H;
/// All QP variables per joint: the jerk knots, then `x̃_1 … x̃_H`.
const NV: usize = NU + 3 * H;
/// Equality rows: eq. (5) for `j = 0 … H−1`, then eq. (11).
const NEQ: usize = 3 * H + 3;

/// Column of `x̃_{j, r}`, `j ≥ 1`.
fn xcol(j: usize, r: usize) -> usize {
    NU + 3 * (j - 1) + r
}
/// Relative tightening of every bound handed to the solver, so that the interior-point
/// tolerance (~1e-8 relative) never shows as a violation of the real limit.
const TIGHTEN: f64 = 1e-6;
/// Factor by which a relaxed limit (infeasibility diagnosis) is widened. Finite on purpose:
/// Clarabel's presolve would drop infinite rows and forbid in-place updates.
const RELAX: f64 = 1e4;

pub(crate) type RowU = SVector<f64, NU>;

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

/// One joint's problem in the time-scaled units: `σ`, the scaled initial state `x̃_0` and the
/// scaled bounds of each limit kind (tightened by [`TIGHTEN`], or relaxed by [`RELAX`] when not
/// enforced). Both solvers build their problem from it, so they solve the same QP.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Scaled {
    pub sigma: f64,
    pub xt: Vector3<f64>,
    /// `(lo, hi)` of a constraint point's value, by [`CpRow::kind_index`]: q, q̇, q̈, jerk.
    pub bounds: [(f64, f64); 4],
}

impl Scaled {
    pub fn new(x0: [f64; 3], q_f: f64, h: f64, bd: &JointBounds, enforced: Enforced) -> Scaled {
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
        let sym = |lim: f64, on: bool| {
            let v = lim / sigma * if on { 1.0 - TIGHTEN } else { RELAX };
            (-v, v)
        };
        let dq_lim = if enforced.dq { bd.dq } else { bd.dq * RELAX };
        let width = bd.q_max - bd.q_min;
        let (lo, hi) = if enforced.q {
            (bd.q_min + TIGHTEN * width, bd.q_max - TIGHTEN * width)
        } else {
            (bd.q_min - RELAX * width, bd.q_max + RELAX * width)
        };
        // Clip to what the velocity bound lets the control points reach (|Δb| ≤ h q̇/4 per
        // control point, so ≤ H h q̇ over the horizon): the same feasible set, but no huge
        // entries in the bounds when σ is small.
        let reach = 1.5 * H as f64 * h * dq_lim / sigma;
        let position = (
            ((lo - q_f) / sigma).max(xt[0] - reach),
            ((hi - q_f) / sigma).min(xt[0] + reach),
        );
        Scaled {
            sigma,
            xt,
            bounds: [
                position,
                sym(h * bd.dq, enforced.dq),
                sym(h * h * bd.ddq, enforced.ddq),
                sym(h * h * h * bd.jerk, enforced.jerk),
            ],
        }
    }
}

/// One constraint "point": a Bernstein control point of a segment polynomial, or a jerk knot.
/// Its value is `c · (x̃_j, ũ_j, ũ_{j+1})` for segment `j`.
#[derive(Debug, Clone)]
pub(crate) struct CpRow {
    pub kind: LimitKind,
    pub seg: usize,
    pub c: [f64; 5],
    /// Row scale (1/max|c|), applied to the row and its bounds (Clarabel's rows).
    pub scale: f64,
}

/// The constant part of the problem, shared by the 7 joints.
#[derive(Debug)]
pub(crate) struct Structure {
    /// `T_j = Φ̃ʲ`, `j = 0..=H`.
    pub t: Vec<Matrix3<f64>>,
    /// `S_j`, `j = 0..=H`: `x̃_j = T_j x̃_0 + S_j ũ`.
    pub s: Vec<SMatrix<f64, 3, NU>>,
    pub rows: Vec<CpRow>,
    /// Minimum-norm right inverse of the terminal map `E = S_H`: `Eᵀ(EEᵀ)⁻¹`.
    pub e_pinv: SMatrix<f64, NU, 3>,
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

impl CpRow {
    /// Index into [`Scaled::bounds`].
    pub fn kind_index(&self) -> usize {
        match self.kind {
            LimitKind::Position => 0,
            LimitKind::Velocity => 1,
            LimitKind::Acceleration => 2,
            _ => 3,
        }
    }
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
            let norm = c.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            rows.push(CpRow {
                kind,
                seg: j,
                c: *c,
                scale: 1.0 / norm,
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

        let em = s[H];
        let eet = em * em.transpose();
        // EEᵀ is 3×3 and well conditioned (≈ 1e3 … 1e8 before scaling); it is invertible because
        // the jerk knots control the terminal state of a triple integrator.
        let eet_inv = eet.try_inverse().unwrap_or_else(Matrix3::zeros);
        let e_pinv = em.transpose() * eet_inv;

        // A (Clarabel's `Ax + s = b`): eq. (5) rows `x̃_{j+1} − Φ̃ x̃_j − (Γ̃−Γ̃₁) ũ_j − Γ̃₁ ũ_{j+1}
        // = 0` (`Φ̃ x̃_0` on the right for j = 0), eq. (11) rows `x̃_H = 0`, then each point as
        // `+row ≤ hi` and `−row ≤ −lo`. Constant, so exact zeros are simply not stored.
        let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
        let mut put = |r: usize, c: usize, v: f64| {
            if v != 0.0 {
                ii.push(r);
                jj.push(c);
                vv.push(v);
            }
        };
        for j in 0..H {
            for r in 0..3 {
                let row = 3 * j + r;
                put(row, xcol(j + 1, r), 1.0);
                if j >= 1 {
                    for c in 0..3 {
                        put(row, xcol(j, c), -phi[(r, c)]);
                    }
                }
                put(row, j, -g0[r]);
                if j + 1 < NU {
                    put(row, j + 1, -gamma1[r]);
                }
            }
        }
        for r in 0..3 {
            put(3 * H + r, xcol(H, r), 1.0);
        }
        for (k, row) in rows.iter().enumerate() {
            let j = row.seg;
            for sign in [1.0, -1.0] {
                let r = NEQ + 2 * k + usize::from(sign < 0.0);
                let v = |x: f64| sign * x * row.scale;
                if j >= 1 {
                    for c in 0..3 {
                        put(r, xcol(j, c), v(row.c[c]));
                    }
                }
                put(r, j, v(row.c[3]));
                if j + 1 < NU {
                    put(r, j + 1, v(row.c[4]));
                }
            }
        }
        let a = CscMatrix::new_from_triplets(NEQ + 2 * rows.len(), NV, ii, jj, vv);
        Structure {
            t,
            s,
            rows,
            e_pinv,
            a,
        }
    }

    /// A constraint point as a map of the jerk knots and the initial state: its value is
    /// `a·ũ + k·x̃_0`, with `a = c[0..3]·S_j + c₃ e_j + c₄ e_{j+1}` and `k = c[0..3]·T_j`.
    pub fn point_map(&self, row: &CpRow) -> (RowU, Vector3<f64>) {
        let j = row.seg;
        let cx = Vector3::new(row.c[0], row.c[1], row.c[2]);
        let mut a: RowU = (cx.transpose() * self.s[j]).transpose();
        a[j] += row.c[3];
        if j + 1 < NU {
            a[j + 1] += row.c[4];
        }
        (a, (cx.transpose() * self.t[j]).transpose())
    }

    /// Writes the solution `ũ` as jerk knots (rad/s³) into `jerk[..H]`, after the exact
    /// minimum-norm projection onto the terminal equality (eq. 11):
    /// `ũ += Eᵀ(EEᵀ)⁻¹(x̃_goal − T_H x̃_0 − E ũ)`, so that it is met to rounding, not to the
    /// solver's tolerance. False (nothing written) if `ũ` is not finite.
    pub fn write_jerk(&self, sc: &Scaled, h: f64, mut u: RowU, jerk: &mut [f64]) -> bool {
        if u.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let res = -(self.t[H] * sc.xt) - self.s[H] * u;
        u += self.e_pinv * res;
        let back = sc.sigma / (h * h * h);
        for (dst, v) in jerk.iter_mut().zip(u.iter()) {
            *dst = v * back;
        }
        true
    }

    /// (variables, equality rows, inequality rows) of each joint QP.
    pub fn size(&self) -> (usize, usize, usize) {
        (NV, NEQ, 2 * self.rows.len())
    }
}

/// Why a solve did not give a solution (Clarabel's status, or the active-set solver's iteration cap).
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
    /// Number of `solve()` calls so far.
    pub calls: u64,
    p_vals: Vec<f64>,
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

const R_NOMINAL: f64 = 1e-3;

/// Diagonal of P: `2·[1 (ũ), 0 (q̃), w2 (x̃₂), w3 (x̃₃)]`, normalised so that its largest entry is 2.
fn diag_values(w2: f64, w3: f64, out: &mut [f64]) {
    let nu = 1.0_f64.max(w2).max(w3);
    for (k, v) in out.iter_mut().enumerate() {
        *v = 2.0 / nu
            * if k < NU {
                1.0
            } else {
                match (k - NU) % 3 {
                    0 => 0.0,
                    1 => w2,
                    _ => w3,
                }
            };
    }
}

impl JointQp {
    pub fn new(st: &Structure, max_iter: u32) -> Result<JointQp, String> {
        // Diagonal P, every entry structural (position entries stay 0: Q̃ = diag(0, 1, 1)).
        // Nominal values (h = 0.1 s) only to create the solver; every solve overwrites them.
        let mut p_vals = vec![0.0; NV];
        diag_values(1e-4 / R_NOMINAL, 1e-2 / R_NOMINAL, &mut p_vals);
        let p = CscMatrix::new(
            NV,
            NV,
            (0..=NV).collect(),
            (0..NV).collect(),
            p_vals.clone(),
        );
        let m = st.a.m;
        let q_vec = vec![0.0; NV];
        let mut b = vec![1.0; m];
        b[..NEQ].fill(0.0);
        let cones = [
            SupportedConeT::ZeroConeT(NEQ),
            SupportedConeT::NonnegativeConeT(m - NEQ),
        ];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(max_iter)
            // Measured: halves the solve time; accuracy is restored by the exact terminal
            // projection and guarded by the post-solve control-point check.
            .iterative_refinement_enable(false)
            // The reference of the active-set solver: tighter than Clarabel's defaults (gap
            // 1e-8, which left the cost up to 4e-6 above the exact optimum on bound-active
            // replans). 1e-12 ends in `InsufficientProgress` on a tenth of them; this costs no
            // measurable time (p50 5.0 ms either way).
            .tol_gap_abs(1e-11)
            .tol_gap_rel(1e-11)
            .tol_feas(1e-9)
            .tol_ktratio(1e-8)
            .build()
            .map_err(|e| e.to_string())?;
        let solver = DefaultSolver::new(&p, &q_vec, &st.a, &b, &cones, settings)
            .map_err(|e| e.to_string())?;
        if !solver.is_data_update_allowed() {
            return Err("Clarabel does not allow in-place data updates".into());
        }
        Ok(JointQp {
            solver,
            calls: 0,
            p_vals,
            b,
        })
    }

    /// Solves one joint: from `x0 = [q0, q̇0, q̈0]` (physical) at `t_k` to `[q_f, 0, 0]` at
    /// `t_k + H h`, with the bounds `bd` (the `enforced` kinds only). On success writes the jerk
    /// knots `u_0 … u_{H−1}` (rad/s³) into `jerk[..H]`, after the exact minimum-norm projection
    /// onto the terminal equality (eq. 11): `ũ += Eᵀ(EEᵀ)⁻¹(x̃_goal − T_H x̃_0 − E ũ)`.
    ///
    /// Cost (eq. 10) with `Q̃ = diag(0, 1, 1)` and `r`, times `h⁶/(r σ²)` and normalised so that
    /// `max P = 2` (the minimiser does not change):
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
        let sc = Scaled::new(x0, q_f, h, bd, enforced);
        let xt = sc.xt;

        // Cost: diagonal, no linear term (x̃_0 enters through the constraints only).
        diag_values(h.powi(4) / r, h * h / r, &mut self.p_vals);

        let phi_x0 = st.t[1] * xt;
        self.b[..NEQ].fill(0.0);
        self.b[..3].copy_from_slice(phi_x0.as_slice());
        for (k, row) in st.rows.iter().enumerate() {
            let (lo, hi) = sc.bounds[row.kind_index()];
            let o = if row.seg == 0 {
                row.scale * (row.c[0] * xt[0] + row.c[1] * xt[1] + row.c[2] * xt[2])
            } else {
                0.0
            };
            self.b[NEQ + 2 * k] = hi * row.scale - o;
            self.b[NEQ + 2 * k + 1] = o - lo * row.scale;
        }

        let updated = self
            .solver
            .update_P(&self.p_vals)
            .and_then(|()| self.solver.update_b(&self.b));
        if updated.is_err() {
            return JointOutcome::Failed(SolverFailure::Other);
        }
        self.solver.solve();
        self.calls += 1;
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
        let u = RowU::from_column_slice(&sol.x[..NU]);
        if !st.write_jerk(&sc, h, u, jerk) {
            return JointOutcome::Failed(SolverFailure::NumericalError);
        }
        JointOutcome::Solved {
            iterations: sol.iterations,
        }
    }
}
