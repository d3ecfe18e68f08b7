//! Centred Savitzky–Golay weights: a least-squares cubic fit over the 2m + 1 samples
//! k − m … k + m, evaluated (value, first and second derivative) at the centre sample k.
//!
//! For a symmetric window the cubic fit's value and second derivative equal the quadratic fit's
//! (the odd term does not change them), and its first derivative equals the quartic fit's: the
//! value and q̈ are exact for cubics, q̇ for quartics. There is no phase lag (the kernel is
//! symmetric or antisymmetric about the centre); the price is a delay of m samples.

use nalgebra::{SMatrix, SVector};

/// Largest half-width m (samples).
pub const MAX_HALF_WINDOW: usize = 50;
/// Largest window 2m + 1.
pub const MAX_WINDOW: usize = 2 * MAX_HALF_WINDOW + 1;

/// The three kernels for one half-width, per sample (multiply by 1, 1/dt, 1/dt²).
#[derive(Debug, Clone, Copy)]
pub struct SavitzkyGolay {
    m: usize,
    /// Value weights, index j + m for offset j ∈ [−m, m].
    w0: [f64; MAX_WINDOW],
    /// First-derivative weights (per sample interval).
    w1: [f64; MAX_WINDOW],
    /// Second-derivative weights (per sample interval squared).
    w2: [f64; MAX_WINDOW],
}

impl SavitzkyGolay {
    /// The cubic-fit kernels for half-width `m` in `2..=MAX_HALF_WINDOW`.
    pub fn new(m: usize) -> Result<Self, String> {
        if !(2..=MAX_HALF_WINDOW).contains(&m) {
            return Err(format!(
                "half-width {m} is outside [2, {MAX_HALF_WINDOW}] samples"
            ));
        }
        // Fit in the scaled abscissa x = j/m (well conditioned): q(x) = Σ c_p x^p, p = 0..3.
        let mf = m as f64;
        let basis = |j: isize| {
            let x = j as f64 / mf;
            SVector::<f64, 4>::new(1.0, x, x * x, x * x * x)
        };
        let mut gram = SMatrix::<f64, 4, 4>::zeros();
        for j in -(m as isize)..=(m as isize) {
            let a = basis(j);
            gram += a * a.transpose();
        }
        let inv = gram
            .try_inverse()
            .ok_or_else(|| format!("half-width {m}: singular fit"))?;
        let mut sg = SavitzkyGolay {
            m,
            w0: [0.0; MAX_WINDOW],
            w1: [0.0; MAX_WINDOW],
            w2: [0.0; MAX_WINDOW],
        };
        for j in -(m as isize)..=(m as isize) {
            let c = inv * basis(j); // coefficient p's weight on sample j
            let idx = (j + m as isize) as usize;
            sg.w0[idx] = c[0];
            sg.w1[idx] = c[1] / mf;
            sg.w2[idx] = 2.0 * c[2] / (mf * mf);
        }
        Ok(sg)
    }

    /// The half-width m.
    pub fn half_width(&self) -> usize {
        self.m
    }

    /// The window length 2m + 1.
    pub fn len(&self) -> usize {
        2 * self.m + 1
    }

    /// Never empty (m ≥ 2); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Value weights, offsets −m … m.
    pub fn value_weights(&self) -> &[f64] {
        &self.w0[..self.len()]
    }

    /// First-derivative weights per sample interval, offsets −m … m.
    pub fn d1_weights(&self) -> &[f64] {
        &self.w1[..self.len()]
    }

    /// Second-derivative weights per sample interval squared, offsets −m … m.
    pub fn d2_weights(&self) -> &[f64] {
        &self.w2[..self.len()]
    }

    /// Value, first and second derivative at the centre of `samples` (2m + 1 values, oldest
    /// first) with sampling interval `dt`.
    pub fn apply(&self, samples: &[f64], dt: f64) -> (f64, f64, f64) {
        let n = self.len();
        let c = samples[self.m];
        let (mut v, mut d1, mut d2) = (0.0, 0.0, 0.0);
        for (j, &s) in samples.iter().take(n).enumerate() {
            let x = s - c; // the derivative kernels sum to 0: subtracting c only helps precision
            v += self.w0[j] * x;
            d1 += self.w1[j] * x;
            d2 += self.w2[j] * x;
        }
        (c + v, d1 / dt, d2 / (dt * dt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn five_point_kernels_match_the_tables() {
        // Savitzky & Golay (1964) / Press et al.: 5-point quadratic-cubic smoothing, cubic-quartic
        // first derivative, quadratic-cubic second derivative.
        let sg = SavitzkyGolay::new(2).expect("m = 2");
        close(
            sg.value_weights(),
            &[
                -3.0 / 35.0,
                12.0 / 35.0,
                17.0 / 35.0,
                12.0 / 35.0,
                -3.0 / 35.0,
            ],
            1e-14,
        );
        close(
            sg.d1_weights(),
            &[1.0 / 12.0, -8.0 / 12.0, 0.0, 8.0 / 12.0, -1.0 / 12.0],
            1e-14,
        );
        close(
            sg.d2_weights(),
            &[2.0 / 7.0, -1.0 / 7.0, -2.0 / 7.0, -1.0 / 7.0, 2.0 / 7.0],
            1e-14,
        );
        // 7-point second derivative: (5, 0, −3, −4, −3, 0, 5)/42.
        let sg = SavitzkyGolay::new(3).expect("m = 3");
        let w: Vec<f64> = [5.0, 0.0, -3.0, -4.0, -3.0, 0.0, 5.0]
            .iter()
            .map(|x| x / 42.0)
            .collect();
        close(sg.d2_weights(), &w, 1e-14);
    }

    #[test]
    fn exact_on_polynomials() {
        // q(t) = a + b t + c t² + d t³ + e t⁴ around t0: value and q̈ exact for the cubic part,
        // q̇ exact for all of it.
        let dt = 1e-3;
        for m in [2, 10, 20, MAX_HALF_WINDOW] {
            let sg = SavitzkyGolay::new(m).expect("m");
            let t0 = 0.7;
            let (a, b, c, d) = (1.3, -0.4, 2.5, -7.0);
            let cubic = |t: f64| a + b * t + c * t * t + d * t * t * t;
            let s: Vec<f64> = (0..sg.len())
                .map(|i| cubic(t0 + (i as f64 - m as f64) * dt))
                .collect();
            let (v, d1, d2) = sg.apply(&s, dt);
            assert!((v - cubic(t0)).abs() < 1e-12, "m {m}: value {v}");
            let d1_true = b + 2.0 * c * t0 + 3.0 * d * t0 * t0;
            let d2_true = 2.0 * c + 6.0 * d * t0;
            assert!((d1 - d1_true).abs() < 1e-8, "m {m}: q̇ {d1} vs {d1_true}");
            assert!((d2 - d2_true).abs() < 1e-5, "m {m}: q̈ {d2} vs {d2_true}");
            // A quartic term: q̇ still exact (odd derivative of a symmetric fit).
            let e = 40.0;
            let s4: Vec<f64> = (0..sg.len())
                .map(|i| {
                    let t = t0 + (i as f64 - m as f64) * dt;
                    cubic(t) + e * (t - t0).powi(4)
                })
                .collect();
            let (_, d1q, _) = sg.apply(&s4, dt);
            assert!((d1q - d1_true).abs() < 1e-8, "m {m}: quartic q̇ {d1q}");
        }
    }

    #[test]
    fn sine_derivatives_against_closed_form() {
        // q = A sin(ωt): the kernels' error is O((ω m dt)^4) for q̇ (quartic-exact) and
        // O((ω m dt)^2) for q̈. At 1 Hz and m = 15 (15 ms) both are tiny.
        let dt = 1e-3;
        let (amp, w) = (0.3, 2.0 * std::f64::consts::PI);
        let sg = SavitzkyGolay::new(15).expect("m");
        let mut e1: f64 = 0.0;
        let mut e2: f64 = 0.0;
        for k in 0..1000 {
            let t0 = k as f64 * dt;
            let s: Vec<f64> = (0..sg.len())
                .map(|i| amp * (w * (t0 + (i as f64 - 15.0) * dt)).sin())
                .collect();
            let (_, d1, d2) = sg.apply(&s, dt);
            e1 = e1.max((d1 - amp * w * (w * t0).cos()).abs());
            e2 = e2.max((d2 + amp * w * w * (w * t0).sin()).abs());
        }
        // Measured: 3.3e-7 rad/s and 8.0e-3 rad/s² (of 1.88 rad/s and 11.8 rad/s² amplitudes).
        assert!(e1 < 1e-6, "q̇ error {e1}");
        assert!(e2 < 1.2e-2, "q̈ error {e2}");
    }

    #[test]
    fn rejects_bad_half_width() {
        assert!(SavitzkyGolay::new(1).is_err());
        assert!(SavitzkyGolay::new(MAX_HALF_WINDOW + 1).is_err());
    }
}
