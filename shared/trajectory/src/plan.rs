//! [`Plan`]: the knots of one MPC solve and the exact FOH trajectory between them (eq. 5).

#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{HORIZON, KNOTS, NJ};

/// One MPC solution for all joints: knots of position, velocity, acceleration and jerk.
///
/// Knot `j` is at `t_k + j·h`; the jerk is linear between knots (predictive first-order hold,
/// eq. 5). See the crate docs for the evaluation rules before `t_k` and after the last knot.
/// Plain data, `#[repr(C)]`, 5 864 bytes, no padding: field order is part of the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("unstuck::Plan"))]
#[repr(C)]
pub struct Plan {
    /// Sequence number given by the planner (increases with every new plan for a goal).
    pub seq: u64,
    /// Tick of the robot state sample this plan answers (the state read at `t_s`).
    pub state_tick: u64,
    /// Deployment time `t_k` (s): the time of knot 0.
    pub t_k: f64,
    /// MPC sampling period `h = (T_F − t_k)/H` (s), eq. (14).
    pub h: f64,
    /// Final time `T_F = t_k + H·h` (s).
    pub t_f: f64,
    /// Joint positions at the knots (rad), `[joint][knot]`.
    pub q: [[f64; KNOTS]; NJ],
    /// Joint velocities at the knots (rad/s).
    pub dq: [[f64; KNOTS]; NJ],
    /// Joint accelerations at the knots (rad/s²).
    pub ddq: [[f64; KNOTS]; NJ],
    /// Jerk knots `u_j` (rad/s³); `jerk[i][H] = 0`.
    pub jerk: [[f64; KNOTS]; NJ],
}

/// Position, velocity, acceleration and jerk of one joint at one time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointSample {
    /// rad
    pub q: f64,
    /// rad/s
    pub dq: f64,
    /// rad/s²
    pub ddq: f64,
    /// rad/s³
    pub jerk: f64,
}

/// A plan evaluated at one time, all joints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// rad
    pub q: [f64; NJ],
    /// rad/s
    pub dq: [f64; NJ],
    /// rad/s²
    pub ddq: [f64; NJ],
    /// rad/s³
    pub jerk: [f64; NJ],
}

/// Why a plan is not usable. Joints and knots are numbered as in the plan: `joint` 1-based,
/// `knot` 0-based.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A knot value is NaN or infinite.
    #[error("plan field `{field}` joint {joint} knot {knot} = {value} is not a finite number")]
    NotFinite {
        /// `q`, `dq`, `ddq` or `jerk`.
        field: &'static str,
        /// 1-based joint.
        joint: usize,
        /// 0-based knot.
        knot: usize,
        /// The value.
        value: f64,
    },
    /// A time field is NaN or infinite.
    #[error("plan field `{field}` = {value} is not a finite number")]
    TimeNotFinite {
        /// `t_k`, `h` or `t_f`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The sampling period is not positive.
    #[error("plan field `h` = {h} s must be > 0")]
    NonPositiveStep {
        /// The value.
        h: f64,
    },
    /// `t_f` disagrees with `t_k + H·h`.
    #[error("plan field `t_f` = {t_f} s must equal t_k + {HORIZON}·h = {expected} s")]
    EndTime {
        /// The value.
        t_f: f64,
        /// `t_k + H·h`.
        expected: f64,
    },
    /// The last jerk knot is not 0.
    #[error("plan field `jerk` joint {joint} knot {HORIZON} = {value} must be 0 (jerk vanishes at the goal)")]
    TerminalJerk {
        /// 1-based joint.
        joint: usize,
        /// The value.
        value: f64,
    },
}

impl Plan {
    /// A plan that holds `q` at rest from `t` on (for a consumer that has no plan yet). Its
    /// nominal step is 1 ms; every knot equals `q`.
    pub fn hold(q: [f64; NJ], t: f64) -> Plan {
        let h = 1e-3;
        Plan {
            seq: 0,
            state_tick: 0,
            t_k: t,
            h,
            t_f: t + HORIZON as f64 * h,
            q: q.map(|qi| [qi; KNOTS]),
            dq: [[0.0; KNOTS]; NJ],
            ddq: [[0.0; KNOTS]; NJ],
            jerk: [[0.0; KNOTS]; NJ],
        }
    }

    /// Builds the knots from the initial state at `t_k` and the jerk knots by the FOH recursion
    /// (eq. 5): `x_{j+1} = Φ x_j + (Γ − Γ₁/h) u_j + (Γ₁/h) u_{j+1}` with
    /// `Φ = [[1, h, h²/2], [0, 1, h], [0, 0, 1]]`, `Γ = [h³/6, h²/2, h]ᵀ`,
    /// `Γ₁ = [h⁴/24, h³/6, h²/2]ᵀ`. `jerk[i][H]` is used as given (an MPC plan has it 0).
    /// `seq` and `state_tick` are 0; set them afterwards.
    pub fn from_jerk(
        t_k: f64,
        h: f64,
        q0: &[f64; NJ],
        dq0: &[f64; NJ],
        ddq0: &[f64; NJ],
        jerk: &[[f64; KNOTS]; NJ],
    ) -> Plan {
        let mut p = Plan {
            seq: 0,
            state_tick: 0,
            t_k,
            h,
            t_f: t_k + HORIZON as f64 * h,
            q: [[0.0; KNOTS]; NJ],
            dq: [[0.0; KNOTS]; NJ],
            ddq: [[0.0; KNOTS]; NJ],
            jerk: *jerk,
        };
        p.integrate(q0, dq0, ddq0);
        p
    }

    /// Recomputes knots `1..=H` of `q`, `dq`, `ddq` from the given initial state and the jerk
    /// knots in `self.jerk`, by eq. (5) (see [`Plan::from_jerk`]). Writes in place.
    pub fn integrate(&mut self, q0: &[f64; NJ], dq0: &[f64; NJ], ddq0: &[f64; NJ]) {
        let h = self.h;
        let (h2, h3) = (h * h, h * h * h);
        for i in 0..NJ {
            let (mut q, mut dq, mut ddq) = (q0[i], dq0[i], ddq0[i]);
            self.q[i][0] = q;
            self.dq[i][0] = dq;
            self.ddq[i][0] = ddq;
            for j in 0..HORIZON {
                let u = self.jerk[i][j];
                let du = self.jerk[i][j + 1] - u;
                q += dq * h + ddq * h2 / 2.0 + u * h3 / 6.0 + du * h3 / 24.0;
                dq += ddq * h + u * h2 / 2.0 + du * h2 / 6.0;
                ddq += u * h + du * h / 2.0;
                self.q[i][j + 1] = q;
                self.dq[i][j + 1] = dq;
                self.ddq[i][j + 1] = ddq;
            }
        }
    }

    /// Time of knot `j` (s).
    pub fn knot_time(&self, j: usize) -> f64 {
        self.t_k + j as f64 * self.h
    }

    /// Time of the last knot, `t_k + H·h` (s).
    pub fn end_time(&self) -> f64 {
        self.knot_time(HORIZON)
    }

    /// Segment index and local time `τ` for time `t`, or `None` after the last knot.
    fn locate(&self, t: f64) -> Option<(usize, f64)> {
        let s = (t - self.t_k) / self.h;
        if s >= HORIZON as f64 {
            return None;
        }
        // Before t_k: segment 0 extended backwards (τ < 0).
        let j = if s > 0.0 {
            (s.floor() as usize).min(HORIZON - 1)
        } else {
            0
        };
        Some((j, t - self.t_k - j as f64 * self.h))
    }

    /// Joint `i` (0-based) at time `t`: the FOH model's exact trajectory, jerk linear between
    /// knots (ARCHITECTURE §4.4).
    pub fn sample_joint(&self, i: usize, t: f64) -> JointSample {
        match self.locate(t) {
            None => JointSample {
                q: self.q[i][HORIZON],
                dq: self.dq[i][HORIZON],
                ddq: self.ddq[i][HORIZON],
                jerk: 0.0,
            },
            Some((j, tau)) => self.eval_segment(i, j, tau),
        }
    }

    fn eval_segment(&self, i: usize, j: usize, tau: f64) -> JointSample {
        let h = self.h;
        let u = self.jerk[i][j];
        let du = self.jerk[i][j + 1] - u;
        let (q, dq, ddq) = (self.q[i][j], self.dq[i][j], self.ddq[i][j]);
        let t2 = tau * tau;
        let t3 = t2 * tau;
        let t4 = t3 * tau;
        JointSample {
            q: q + dq * tau + ddq * t2 / 2.0 + u * t3 / 6.0 + du * t4 / (24.0 * h),
            dq: dq + ddq * tau + u * t2 / 2.0 + du * t3 / (6.0 * h),
            ddq: ddq + u * tau + du * t2 / (2.0 * h),
            jerk: u + du * tau / h,
        }
    }

    /// All joints at time `t` (see [`Plan::sample_joint`]).
    pub fn sample(&self, t: f64) -> Sample {
        let mut s = Sample::default();
        for i in 0..NJ {
            let js = self.sample_joint(i, t);
            s.q[i] = js.q;
            s.dq[i] = js.dq;
            s.ddq[i] = js.ddq;
            s.jerk[i] = js.jerk;
        }
        s
    }

    /// Checks that the plan is usable: every value finite, `h > 0`, `t_f = t_k + H·h`,
    /// `jerk[i][H] = 0`. The error names the field.
    pub fn validate(&self) -> Result<(), PlanError> {
        for (field, value) in [("t_k", self.t_k), ("h", self.h), ("t_f", self.t_f)] {
            if !value.is_finite() {
                return Err(PlanError::TimeNotFinite { field, value });
            }
        }
        if self.h <= 0.0 {
            return Err(PlanError::NonPositiveStep { h: self.h });
        }
        let expected = self.end_time();
        if (self.t_f - expected).abs() > 1e-9 * expected.abs().max(1.0) {
            return Err(PlanError::EndTime {
                t_f: self.t_f,
                expected,
            });
        }
        for (field, arr) in [
            ("q", &self.q),
            ("dq", &self.dq),
            ("ddq", &self.ddq),
            ("jerk", &self.jerk),
        ] {
            for (i, row) in arr.iter().enumerate() {
                for (j, &value) in row.iter().enumerate() {
                    if !value.is_finite() {
                        return Err(PlanError::NotFinite {
                            field,
                            joint: i + 1,
                            knot: j,
                            value,
                        });
                    }
                }
            }
        }
        for (i, row) in self.jerk.iter().enumerate() {
            if row[HORIZON] != 0.0 {
                return Err(PlanError::TerminalJerk {
                    joint: i + 1,
                    value: row[HORIZON],
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Plan {
        let mut jerk = [[0.0; KNOTS]; NJ];
        for (i, row) in jerk.iter_mut().enumerate() {
            for (j, u) in row.iter_mut().enumerate().take(HORIZON) {
                *u = ((i + 1) as f64 * 0.7 + j as f64 * 0.31).sin() * 40.0;
            }
        }
        Plan::from_jerk(
            1.5,
            0.04,
            &[0.1, -0.2, 0.3, -1.5, 0.0, 1.2, 0.4],
            &[0.5, 0.0, -0.3, 0.2, 0.1, 0.0, -0.4],
            &[1.0, -2.0, 0.0, 0.5, 0.0, 3.0, 0.0],
            &jerk,
        )
    }

    #[test]
    fn layout_is_plain() {
        assert_eq!(
            std::mem::size_of::<Plan>(),
            2 * 8 + 3 * 8 + 4 * NJ * KNOTS * 8
        );
        assert_eq!(std::mem::align_of::<Plan>(), 8);
    }

    #[test]
    fn evaluation_hits_knots() {
        let p = example();
        for i in 0..NJ {
            for j in 0..=HORIZON {
                let s = p.sample_joint(i, p.knot_time(j));
                let tol = 1e-9;
                assert!((s.q - p.q[i][j]).abs() < tol, "q {i} {j}");
                assert!((s.dq - p.dq[i][j]).abs() < tol, "dq {i} {j}");
                assert!((s.ddq - p.ddq[i][j]).abs() < tol, "ddq {i} {j}");
                if j < HORIZON {
                    assert!((s.jerk - p.jerk[i][j]).abs() < tol, "jerk {i} {j}");
                }
            }
        }
    }

    /// Derivatives by central differences agree with the analytic ones, including across knots
    /// and before `t_k`.
    #[test]
    fn evaluation_is_consistent() {
        let p = example();
        let d = 1e-5;
        let mut t = p.t_k - 0.01;
        while t < p.end_time() - 2.0 * d {
            for i in 0..NJ {
                let a = p.sample_joint(i, t - d);
                let b = p.sample_joint(i, t + d);
                let m = p.sample_joint(i, t);
                assert!(((b.q - a.q) / (2.0 * d) - m.dq).abs() < 1e-6, "dq at {t}");
                assert!(
                    ((b.dq - a.dq) / (2.0 * d) - m.ddq).abs() < 1e-5,
                    "ddq at {t}"
                );
                assert!(
                    ((b.ddq - a.ddq) / (2.0 * d) - m.jerk).abs() < 1e-3,
                    "jerk at {t}"
                );
            }
            t += 0.0037;
        }
    }

    #[test]
    fn jerk_is_linear_between_knots() {
        let p = example();
        let j = 7;
        let t = p.knot_time(j) + 0.25 * p.h;
        let s = p.sample_joint(2, t);
        let want = 0.75 * p.jerk[2][j] + 0.25 * p.jerk[2][j + 1];
        assert!((s.jerk - want).abs() < 1e-9);
    }

    #[test]
    fn holds_terminal_state_after_end() {
        let p = example();
        let s = p.sample(p.end_time() + 3.0);
        for i in 0..NJ {
            assert_eq!(s.q[i], p.q[i][HORIZON]);
            assert_eq!(s.dq[i], p.dq[i][HORIZON]);
            assert_eq!(s.ddq[i], p.ddq[i][HORIZON]);
            assert_eq!(s.jerk[i], 0.0);
        }
    }

    #[test]
    fn hold_plan_is_at_rest() {
        let q = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
        let p = Plan::hold(q, 2.0);
        assert!(p.validate().is_ok());
        let s = p.sample(2.0105);
        assert_eq!(s.q, q);
        assert_eq!(s.dq, [0.0; NJ]);
    }

    #[test]
    fn validate_names_the_field() {
        let p = example();
        let mut bad = p;
        bad.jerk[3][HORIZON] = 1.0;
        assert_eq!(
            bad.validate(),
            Err(PlanError::TerminalJerk {
                joint: 4,
                value: 1.0
            })
        );
        let mut bad = p;
        bad.jerk = [[0.0; KNOTS]; NJ];
        assert!(bad.validate().is_ok());
        bad.dq[2][5] = f64::NAN;
        let e = bad.validate().expect_err("NaN must be rejected");
        assert!(matches!(
            e,
            PlanError::NotFinite {
                field: "dq",
                joint: 3,
                knot: 5,
                ..
            }
        ));
        assert!(e.to_string().contains("`dq` joint 3 knot 5"), "{e}");
        let mut bad = p;
        bad.h = 0.0;
        assert!(matches!(
            bad.validate(),
            Err(PlanError::NonPositiveStep { .. })
        ));
        let mut bad = p;
        bad.t_f += 0.1;
        assert!(matches!(bad.validate(), Err(PlanError::EndTime { .. })));
        let mut bad = p;
        bad.t_k = f64::INFINITY;
        assert!(matches!(
            bad.validate(),
            Err(PlanError::TimeNotFinite { field: "t_k", .. })
        ));
    }
}
