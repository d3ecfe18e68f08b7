//! Online statistics of τ̂_fric per joint in bins of joint velocity (the paper's Fig. 8), and
//! their reduction to "dispersion near zero velocity" and "elsewhere".

use unstuck_msgs::{check_range, FrictionStatsMsg, MsgError, MAX_VELOCITY_BINS, NJ};

/// Welford accumulators per joint and velocity bin. Fixed-size; [`VelocityStats::add`] does not
/// allocate.
#[derive(Debug, Clone)]
pub struct VelocityStats {
    bins: usize,
    edges: [f64; MAX_VELOCITY_BINS + 1],
    count: [[u64; MAX_VELOCITY_BINS]; NJ],
    mean: [[f64; MAX_VELOCITY_BINS]; NJ],
    m2: [[f64; MAX_VELOCITY_BINS]; NJ],
    outside: [u64; NJ],
}

impl VelocityStats {
    /// Empty statistics over `edges` (strictly increasing, finite, 2 to 33 of them).
    pub fn new(edges: &[f64]) -> Result<Self, String> {
        let n = edges.len();
        if !(2..=MAX_VELOCITY_BINS + 1).contains(&n) {
            return Err(format!(
                "{n} bin edges: expected 2 to {}",
                MAX_VELOCITY_BINS + 1
            ));
        }
        if edges.iter().any(|e| !e.is_finite()) || edges.windows(2).any(|w| !(w[1] > w[0])) {
            return Err("bin edges must be finite and strictly increasing".into());
        }
        let mut e = [0.0; MAX_VELOCITY_BINS + 1];
        e[..n].copy_from_slice(edges);
        Ok(VelocityStats {
            bins: n - 1,
            edges: e,
            count: [[0; MAX_VELOCITY_BINS]; NJ],
            mean: [[0.0; MAX_VELOCITY_BINS]; NJ],
            m2: [[0.0; MAX_VELOCITY_BINS]; NJ],
            outside: [0; NJ],
        })
    }

    /// Number of bins.
    pub fn bins(&self) -> usize {
        self.bins
    }

    /// The bin of velocity `v`: [e_b, e_{b+1}), the last bin closed; `None` outside the edges.
    pub fn bin_of(&self, v: f64) -> Option<usize> {
        let e = &self.edges[..=self.bins];
        if !(v >= e[0] && v <= e[self.bins]) {
            return None;
        }
        let p = e.partition_point(|&x| x <= v);
        Some((p - 1).min(self.bins - 1))
    }

    /// Adds one estimate: per joint, τ̂_fric into the bin of that joint's velocity.
    pub fn add(&mut self, dq: &[f64; NJ], tau_fric: &[f64; NJ]) {
        for i in 0..NJ {
            let x = tau_fric[i];
            if !x.is_finite() {
                continue;
            }
            let Some(b) = self.bin_of(dq[i]) else {
                self.outside[i] += 1;
                continue;
            };
            let n = self.count[i][b] + 1;
            let d = x - self.mean[i][b];
            self.mean[i][b] += d / n as f64;
            self.m2[i][b] += d * (x - self.mean[i][b]);
            self.count[i][b] = n;
        }
    }

    /// Samples per joint whose velocity was outside the edges.
    pub fn outside(&self) -> &[u64; NJ] {
        &self.outside
    }

    /// Samples per joint in the bins.
    pub fn total(&self, joint: usize) -> u64 {
        self.count[joint].iter().sum()
    }

    /// The sample standard deviation of joint `i`, bin `b` (0 for fewer than 2 samples).
    pub fn std(&self, i: usize, b: usize) -> f64 {
        let n = self.count[i][b];
        if n < 2 {
            0.0
        } else {
            (self.m2[i][b] / (n - 1) as f64).max(0.0).sqrt()
        }
    }

    /// The statistics as a message, stamped with `tick`.
    pub fn to_msg(&self, tick: u64) -> FrictionStatsMsg {
        let mut msg = FrictionStatsMsg {
            tick,
            bins: self.bins as u32,
            reserved: 0,
            edges: self.edges,
            count: self.count,
            mean: self.mean,
            std: [[0.0; MAX_VELOCITY_BINS]; NJ],
        };
        for i in 0..NJ {
            for b in 0..self.bins {
                msg.std[i][b] = self.std(i, b);
            }
        }
        msg
    }
}

/// A statistics message is consistent: bins in range, edges finite and increasing, means and
/// standard deviations finite, σ ≥ 0, unused bins empty. For readers of `friction_stats`.
pub fn validate_stats(m: &FrictionStatsMsg) -> Result<(), MsgError> {
    const MSG: &str = "friction_stats";
    check_range(
        MSG,
        "bins",
        f64::from(m.bins),
        1.0,
        MAX_VELOCITY_BINS as f64,
    )?;
    let bins = m.bins as usize;
    for b in 0..=bins {
        check_range(MSG, "edges", m.edges[b], -1e3, 1e3)?;
        if b > 0 && !(m.edges[b] > m.edges[b - 1]) {
            return Err(MsgError::Invalid {
                msg: MSG,
                field: "edges",
                detail: format!("edge {b} = {} is not above edge {}", m.edges[b], b - 1),
            });
        }
    }
    for i in 0..NJ {
        for b in 0..MAX_VELOCITY_BINS {
            if b >= bins {
                if m.count[i][b] != 0 {
                    return Err(MsgError::Invalid {
                        msg: MSG,
                        field: "count",
                        detail: format!("joint {} bin {} is beyond bins = {bins}", i + 1, b),
                    });
                }
                continue;
            }
            check_range(MSG, "mean", m.mean[i][b], -1e4, 1e4)?;
            check_range(MSG, "std", m.std[i][b], 0.0, 1e4)?;
        }
    }
    Ok(())
}

/// One joint's friction-torque dispersion: the count-weighted mean of the bins' σ(τ̂_fric),
/// over the bins inside ±`near_zero` and over the others. Bins with fewer than 2 samples have no
/// σ and are skipped; a group with no such bin has `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dispersion {
    /// σ near zero velocity (Nm).
    pub near_zero: Option<f64>,
    /// σ elsewhere (Nm).
    pub elsewhere: Option<f64>,
    /// Samples in the near-zero bins.
    pub near_zero_count: u64,
    /// Samples in the other bins.
    pub elsewhere_count: u64,
}

/// Reduces statistics to [`Dispersion`] per joint. A bin is near zero when both its edges lie in
/// [−near_zero, near_zero] (a bin straddling ±near_zero counts as elsewhere). The message is
/// assumed valid ([`validate_stats`]); bins beyond 32 are ignored.
pub fn dispersion(m: &FrictionStatsMsg, near_zero: f64) -> [Dispersion; NJ] {
    let bins = (m.bins as usize).min(MAX_VELOCITY_BINS);
    let tol = 1e-12 * near_zero.abs().max(1.0);
    let inside = |b: usize| m.edges[b] >= -near_zero - tol && m.edges[b + 1] <= near_zero + tol;
    std::array::from_fn(|i| {
        // (Σ n σ, Σ n) per group.
        let mut acc = [(0.0, 0u64); 2];
        let mut counts = [0u64; 2];
        for b in 0..bins {
            let g = usize::from(!inside(b));
            let n = m.count[i][b];
            counts[g] += n;
            if n >= 2 {
                acc[g].0 += n as f64 * m.std[i][b];
                acc[g].1 += n;
            }
        }
        let mean = |(s, n): (f64, u64)| (n > 0).then(|| s / n as f64);
        Dispersion {
            near_zero: mean(acc[0]),
            elsewhere: mean(acc[1]),
            near_zero_count: counts[0],
            elsewhere_count: counts[1],
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_matches_the_two_pass_formula() {
        let mut s = VelocityStats::new(&[-1.0, 0.0, 1.0]).expect("edges");
        let xs: Vec<f64> = (0..1000)
            .map(|k| 100.0 + ((k * 37) % 101) as f64 * 0.01)
            .collect();
        let mut dq = [0.5; NJ];
        dq[3] = -0.5;
        for &x in &xs {
            s.add(&dq, &[x; NJ]);
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let msg = s.to_msg(7);
        assert_eq!(msg.count[0][1], 1000);
        assert_eq!(msg.count[3][0], 1000);
        assert_eq!(msg.count[0][0], 0);
        assert!((msg.mean[0][1] - mean).abs() < 1e-12);
        assert!(
            (msg.std[0][1] - var.sqrt()).abs() < 1e-12,
            "{}",
            msg.std[0][1]
        );
        assert_eq!(msg.std[0][0], 0.0);
        validate_stats(&msg).expect("valid");
    }

    #[test]
    fn bins_are_half_open_and_the_outside_is_counted() {
        let mut s = VelocityStats::new(&[-0.1, -0.01, 0.01, 0.1]).expect("edges");
        assert_eq!(s.bin_of(-0.1), Some(0));
        assert_eq!(s.bin_of(-0.01), Some(1));
        assert_eq!(s.bin_of(0.0), Some(1));
        assert_eq!(s.bin_of(0.01), Some(2));
        assert_eq!(s.bin_of(0.1), Some(2));
        assert_eq!(s.bin_of(0.1000001), None);
        assert_eq!(s.bin_of(f64::NAN), None);
        s.add(&[0.2; NJ], &[1.0; NJ]);
        s.add(&[0.0; NJ], &[f64::NAN; NJ]);
        assert_eq!(s.outside(), &[1; NJ]);
        assert_eq!(s.total(0), 0);
        assert!(VelocityStats::new(&[0.0, 0.0]).is_err());
        assert!(VelocityStats::new(&[0.0]).is_err());
    }

    #[test]
    fn dispersion_weights_bins_by_count() {
        let mut m = VelocityStats::new(&[-0.5, -0.02, -0.005, 0.005, 0.02, 0.5])
            .expect("edges")
            .to_msg(0);
        // Joint 1: near-zero bins 1..=3; bin 1 σ 0.2 (n 10), bin 2 σ 0.1 (n 30), bin 3 n 1.
        m.count[0][1] = 10;
        m.std[0][1] = 0.2;
        m.count[0][2] = 30;
        m.std[0][2] = 0.1;
        m.count[0][3] = 1;
        m.std[0][3] = 0.0;
        m.count[0][0] = 100;
        m.std[0][0] = 0.03;
        m.count[0][4] = 300;
        m.std[0][4] = 0.01;
        validate_stats(&m).expect("valid");
        let d = dispersion(&m, 0.02);
        let near = d[0].near_zero.expect("near");
        assert!((near - (10.0 * 0.2 + 30.0 * 0.1) / 40.0).abs() < 1e-15);
        let far = d[0].elsewhere.expect("far");
        assert!((far - (100.0 * 0.03 + 300.0 * 0.01) / 400.0).abs() < 1e-15);
        assert_eq!((d[0].near_zero_count, d[0].elsewhere_count), (41, 400));
        assert_eq!(d[1].near_zero, None);
        // A narrower near-zero band: only the centre bin is inside.
        let d = dispersion(&m, 0.005);
        assert_eq!(d[0].near_zero, Some(0.1));
    }

    #[test]
    fn validation_names_the_field() {
        let good = VelocityStats::new(&[-0.1, 0.1]).expect("edges").to_msg(0);
        let mut m = good;
        m.bins = 0;
        assert!(validate_stats(&m).unwrap_err().to_string().contains("bins"));
        let mut m = good;
        m.std[2][0] = f64::NAN;
        assert!(validate_stats(&m)
            .unwrap_err()
            .to_string()
            .starts_with("friction_stats.std"));
        let mut m = good;
        m.edges[1] = -0.2;
        assert!(validate_stats(&m)
            .unwrap_err()
            .to_string()
            .contains("edges"));
        let mut m = good;
        m.count[0][5] = 3;
        assert!(validate_stats(&m)
            .unwrap_err()
            .to_string()
            .contains("count"));
    }
}
