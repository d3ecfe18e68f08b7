//! The external-torque offset (ARCHITECTURE §6.1): what `state.tau_ext_hat` reports while
//! nobody touches the arm. On a Franka arm it is the robot model's error (one dynamic model
//! averaged over many arms, a gripper or tool the model does not have); in the simulator it is
//! the unmodelled load (`[bridge.sim] model_load_error`, §9). Algorithm 1's switch and
//! eq. (21)'s admittance torque both need the person's torque τ_h = τ̂_ext − τ̂_off(q), not the
//! offset: eq. (21) doubles whatever τ̂_ext carries, and a released arm driven by 2 τ_off sinks.
//!
//! The offset is modelled as an unmodelled payload, a mass m at c in the end-effector frame.
//! Its weight m g at the point x = p(q) + R(q) c gives the joint torques
//!
//! ```text
//! τ_load(q) = J_xᵀ m g = m J_vᵀ g + J_ωᵀ ((R m c) × g) = Φ(q) θ,   θ = [m, m c₁, m c₂, m c₃]
//! Φ(q)[i, 0] = (J_vᵀ g)ᵢ,   Φ(q)[i, k] = ωᵢ · ((R e_k) × g) = g · (ωᵢ × R e_k)
//! ```
//!
//! (the gradient of the payload's potential −m g·x; J = [J_ω; J_v] the geometric Jacobian of
//! the end effector, g the gravity vector). θ is fitted by recursive least squares with
//! exponential forgetting (time constant `offset_time_constant`) toward a small prior
//! (θ₀ = 0): the information matrix A ← λ A + (1 − λ) A₀ + w ΦᵀΦ and b ← λ b + w Φᵀ τ̂_ext
//! never lose the prior, so A stays positive definite in the direction one configuration
//! cannot see (c along g), and θ = A⁻¹ b. Fixed-size nalgebra throughout: no allocation on the
//! 1 kHz path. The supervisor updates it only while nobody touches the arm and freezes it
//! otherwise; frozen, it still predicts the offset at the configuration the arm is moved to.

use nalgebra::{Matrix4, SMatrix, Vector3, Vector4};
use unstuck_model::{ArmModel, JointVec, NJ};

/// The payload regressor Φ(q) (7 × 4).
pub type Regressor = SMatrix<f64, NJ, 4>;

/// Prior standard deviation of the payload mass (kg): a 1 kg unknown is a large model error
/// for a 3 kg payload arm, the prior only pins what the data cannot see.
const PRIOR_MASS: f64 = 1.0;
/// Prior standard deviation of each first moment m·c_k (kg·m): 0.2 kg at 10 cm. The moment
/// along gravity is not seen from one configuration (at q0 the flange points down, so m·c_z
/// is that one) and only the prior pins it until the arm has moved.
const PRIOR_MOMENT: f64 = 0.02;
/// Samples wait this many ticks (0.2 s) before they are fitted, and are dropped when the
/// supervisor [`OffsetEstimator::discard`]s them: a hand that grips the arm is on it some
/// 0.1 s before its torque is told from the offset, and what it did then is not fitted.
pub const DELAY: usize = 200;
/// The first samples offered (0.1 s) are fitted at once: before them the estimate is the prior
/// and the residual is the offset itself (the stack starts with nobody touching the arm, §6.1),
/// which must not wait [`DELAY`] to be known.
pub const WARMUP: u64 = 100;
/// Noise standard deviation assumed per τ̂_ext sample (Nm): the weight w = 1/σ² of a tick's
/// seven equations against the prior (a Franka arm's estimate is a few 0.01 Nm noisy; the
/// simulator's `sensors.tau_ext_noise` is 0.03 Nm).
const SAMPLE_SIGMA: f64 = 0.05;

/// Φ(q): the joint torques of a unit payload parameter vector at `q` (see the module doc).
pub fn regressor(model: &ArmModel, q: &JointVec) -> Regressor {
    let j = model.jacobian(q);
    let r = model.ee_pose(q).rotation.to_rotation_matrix();
    let g: Vector3<f64> = model.gravity_vector();
    let mut phi = Regressor::zeros();
    for i in 0..NJ {
        let w = Vector3::new(j[(0, i)], j[(1, i)], j[(2, i)]);
        let v = Vector3::new(j[(3, i)], j[(4, i)], j[(5, i)]);
        phi[(i, 0)] = v.dot(&g);
        for k in 0..3 {
            let e = r.matrix().column(k).into_owned();
            phi[(i, k + 1)] = g.dot(&w.cross(&e));
        }
    }
    phi
}

/// The offset estimate (see the module doc).
#[derive(Debug, Clone)]
pub struct OffsetEstimator {
    prior: Matrix4<f64>,
    info: Matrix4<f64>,
    rhs: Vector4<f64>,
    theta: Vector4<f64>,
    lambda: f64,
    weight: f64,
    updates: u64,
    /// Samples offered and not yet fitted, with the regressor computed for them when they were
    /// offered: a ring of [`DELAY`], `head` the oldest.
    pending: [(Regressor, [f64; NJ]); DELAY],
    head: usize,
    len: usize,
    offered: u64,
}

impl OffsetEstimator {
    /// An estimate with forgetting time constant `time_constant` (s, > 0) at 1 kHz; it starts at
    /// the prior (no payload).
    pub fn new(time_constant: f64) -> Self {
        let prior = Matrix4::from_diagonal(&Vector4::new(
            1.0 / (PRIOR_MASS * PRIOR_MASS),
            1.0 / (PRIOR_MOMENT * PRIOR_MOMENT),
            1.0 / (PRIOR_MOMENT * PRIOR_MOMENT),
            1.0 / (PRIOR_MOMENT * PRIOR_MOMENT),
        ));
        let ticks = (time_constant / unstuck_msgs::TICK).max(1.0);
        OffsetEstimator {
            prior,
            info: prior,
            rhs: Vector4::zeros(),
            theta: Vector4::zeros(),
            lambda: 1.0 - 1.0 / ticks,
            weight: 1.0 / (SAMPLE_SIGMA * SAMPLE_SIGMA),
            updates: 0,
            pending: [(Regressor::zeros(), [0.0; NJ]); DELAY],
            head: 0,
            len: 0,
            offered: 0,
        }
    }

    /// Samples offered so far ([`OffsetEstimator::offer`]), fitted or not.
    pub fn offered(&self) -> u64 {
        self.offered
    }

    /// Offers a sample (`tau_ext` at the configuration of regressor `phi`, nobody touching the
    /// arm as far as the supervisor can tell): it is fitted [`DELAY`] samples later unless
    /// discarded before (the first [`WARMUP`] at once). The regressor is kept with it, so the
    /// one computed for the tick's prediction serves the fit too.
    pub fn offer(&mut self, phi: &Regressor, tau_ext: &[f64; NJ]) {
        self.offered += 1;
        if self.offered <= WARMUP {
            self.update(phi, tau_ext);
        } else if self.len == DELAY {
            let (op, ot) = self.pending[self.head];
            self.update(&op, &ot);
            self.pending[self.head] = (*phi, *tau_ext);
            self.head = (self.head + 1) % DELAY;
        } else {
            self.pending[(self.head + self.len) % DELAY] = (*phi, *tau_ext);
            self.len += 1;
        }
    }

    /// Drops the samples not fitted yet (a person may have been touching the arm).
    pub fn discard(&mut self) {
        self.len = 0;
    }

    /// θ = [m (kg), m·c (kg·m, end-effector frame)].
    pub fn parameters(&self) -> [f64; 4] {
        self.theta.into()
    }

    /// Samples fitted so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The predicted offset Φ θ (Nm) at the configuration of regressor `phi`.
    pub fn offset(&self, phi: &Regressor) -> [f64; NJ] {
        (phi * self.theta).into()
    }

    /// The predicted offset τ̂_off(q) = Φ(q) θ (Nm).
    pub fn predict(&self, model: &ArmModel, q: &[f64; NJ]) -> [f64; NJ] {
        self.offset(&regressor(model, &JointVec::from(*q)))
    }

    /// Fits one sample: `tau_ext` measured at the configuration of regressor `phi` while nobody
    /// touches the arm. A non-finite sample (a non-finite q gives a non-finite Φ) is ignored.
    pub fn update(&mut self, phi: &Regressor, tau_ext: &[f64; NJ]) {
        if !(phi.iter().chain(tau_ext).all(|x| x.is_finite())) {
            return;
        }
        let y = nalgebra::SVector::<f64, NJ>::from(*tau_ext);
        let l = self.lambda;
        let info = self.info * l + self.prior * (1.0 - l) + phi.transpose() * phi * self.weight;
        let rhs = self.rhs * l + phi.transpose() * y * self.weight;
        // A ≥ (1 − λ) A₀ + λᵏ A₀ is positive definite; a failure (not finite) keeps the last.
        if let Some(ch) = info.cholesky() {
            let theta = ch.solve(&rhs);
            if theta.iter().all(|x| x.is_finite()) {
                self.info = info;
                self.rhs = rhs;
                self.theta = theta;
                self.updates += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    fn panda() -> ArmModel {
        ArmModel::panda().expect("urdf")
    }

    /// The payload's generalised gravity torque by central differences of its potential
    /// V(q) = −m g·(p(q) + R(q) c) through forward kinematics only: τ = −∂V/∂q.
    fn fd_load_torque(model: &ArmModel, q: &[f64; NJ], m: f64, c: [f64; 3]) -> [f64; NJ] {
        let g = model.gravity_vector();
        let potential = |q: &JointVec| {
            let x = model.ee_pose(q) * Point3::from(Vector3::from(c));
            -m * g.dot(&x.coords)
        };
        let h = 1e-6;
        std::array::from_fn(|i| {
            let mut a = JointVec::from(*q);
            let mut b = a;
            a[i] += h;
            b[i] -= h;
            -(potential(&a) - potential(&b)) / (2.0 * h)
        })
    }

    fn phi_at(model: &ArmModel, q: &[f64; NJ]) -> Regressor {
        regressor(model, &JointVec::from(*q))
    }

    fn configs() -> Vec<[f64; NJ]> {
        vec![
            Q0,
            [0.3, -0.4, 0.5, -1.9, 0.4, 2.1, -0.6],
            [-1.0, 0.6, -0.8, -2.6, -1.2, 1.2, 1.5],
            [2.0, -1.2, 1.1, -0.5, 2.0, 3.0, 2.5],
        ]
    }

    #[test]
    fn the_regressor_is_the_gradient_of_the_payload_potential() {
        let model = panda();
        let (m, c) = (0.7, [0.03, -0.05, 0.11]);
        let theta = Vector4::new(m, m * c[0], m * c[1], m * c[2]);
        for q in configs() {
            let fd = fd_load_torque(&model, &q, m, c);
            let phi = regressor(&model, &JointVec::from(q)) * theta;
            for i in 0..NJ {
                assert!(
                    (phi[i] - fd[i]).abs() < 1e-6,
                    "q {q:?} joint {i}: {} vs {}",
                    phi[i],
                    fd[i]
                );
            }
        }
    }

    #[test]
    fn the_point_load_column_is_the_simulators_load_torque() {
        // The simulator's unmodelled load: the weight of `model_load_error` kg at the
        // end-effector origin, τ = Jᵀ [0; m g] (sim.rs `load_wrench`).
        let model = panda();
        for q in configs() {
            let qv = JointVec::from(q);
            let j = model.jacobian(&qv);
            let f = model.gravity_vector() * 0.2;
            let w = nalgebra::Vector6::new(0.0, 0.0, 0.0, f[0], f[1], f[2]);
            let tau = j.transpose() * w;
            let phi = regressor(&model, &qv);
            for i in 0..NJ {
                assert!((phi[(i, 0)] * 0.2 - tau[i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_fit_recovers_a_payload_from_motion_and_predicts_it_elsewhere() {
        let model = panda();
        let (m, c) = (0.4, [0.02, 0.04, 0.08]);
        let mut est = OffsetEstimator::new(2.0);
        // A slow sweep through the first three configurations, with 0.03 Nm of noise.
        let qs = configs();
        let mut seed = 7u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
        };
        for k in 0..6000 {
            let s = k as f64 / 6000.0 * 2.0;
            let (a, b, u) = if s < 1.0 {
                (qs[0], qs[1], s)
            } else {
                (qs[1], qs[2], s - 1.0)
            };
            let q: [f64; NJ] = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * u);
            let tau = fd_load_torque(&model, &q, m, c);
            let y: [f64; NJ] = std::array::from_fn(|i| tau[i] + noise());
            est.update(&phi_at(&model, &q), &y);
        }
        let p = est.parameters();
        assert!((p[0] - m).abs() < 0.02, "{p:?}");
        // Predicted at a configuration never visited, against the finite differences.
        let q = qs[3];
        let want = fd_load_torque(&model, &q, m, c);
        let got = est.predict(&model, &q);
        for i in 0..NJ {
            assert!(
                (got[i] - want[i]).abs() < 0.05,
                "joint {i}: {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn at_rest_the_fit_explains_the_offset_and_stays_bounded() {
        // One configuration sees 3 of the 4 parameters: the prior holds the fourth, the
        // residual at that configuration goes to the noise, and a minute of it does not wind
        // the estimate up.
        let model = panda();
        let mut est = OffsetEstimator::new(2.0);
        let want = fd_load_torque(&model, &Q0, 0.2, [0.0; 3]);
        for _ in 0..60_000 {
            est.update(&phi_at(&model, &Q0), &want);
        }
        let got = est.predict(&model, &Q0);
        for i in 0..NJ {
            assert!((got[i] - want[i]).abs() < 1e-3, "{got:?} vs {want:?}");
        }
        let p = est.parameters();
        assert!(p.iter().all(|x| x.abs() < 0.5), "{p:?}");
        // Nearby (a 10 cm stroke's configuration) it still predicts the point load closely.
        let q = [0.25, -0.7, 0.2, -2.2, 0.1, 1.6, 0.1];
        let want = fd_load_torque(&model, &q, 0.2, [0.0; 3]);
        let got = est.predict(&model, &q);
        for i in 0..NJ {
            assert!((got[i] - want[i]).abs() < 0.05, "{got:?} vs {want:?}");
        }
        // Bad samples change nothing.
        let before = est.parameters();
        let n = est.updates();
        let mut bad = want;
        bad[3] = f64::NAN;
        est.update(&phi_at(&model, &q), &bad);
        assert_eq!((est.parameters(), est.updates()), (before, n));
    }

    #[test]
    fn offered_samples_are_fitted_late_and_discarded_ones_never() {
        let model = panda();
        let load = fd_load_torque(&model, &Q0, 0.3, [0.0; 3]);
        let mut est = OffsetEstimator::new(2.0);
        let phi0 = phi_at(&model, &Q0);
        // The warm-up is fitted at once.
        est.offer(&phi0, &load);
        assert_eq!((est.updates(), est.offered()), (1, 1));
        let got = est.predict(&model, &Q0);
        assert!((got[1] - load[1]).abs() < 1e-2, "{got:?} vs {load:?}");
        for _ in 1..WARMUP {
            est.offer(&phi0, &load);
        }
        for _ in 0..DELAY {
            est.offer(&phi0, &load);
        }
        let w = WARMUP;
        assert_eq!((est.updates(), est.offered()), (w, w + DELAY as u64));
        est.offer(&phi0, &load);
        assert_eq!(est.updates(), w + 1);
        // A hand on the arm: its samples are offered, then discarded at the switch.
        let mut pushed = load;
        pushed[0] += 3.0;
        for _ in 0..DELAY - 1 {
            est.offer(&phi0, &pushed);
        }
        let n = est.updates();
        est.discard();
        for _ in 0..DELAY {
            est.offer(&phi0, &load);
        }
        assert_eq!(est.updates(), n, "nothing fitted within the delay");
        for _ in 0..3 * DELAY {
            est.offer(&phi0, &load);
        }
        let got = est.predict(&model, &Q0);
        for i in 0..NJ {
            assert!((got[i] - load[i]).abs() < 1e-3, "{got:?} vs {load:?}");
        }
    }
}
