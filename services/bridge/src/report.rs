//! The run report: statistics the bridge accumulates over every tick (it sees them all).

use unstuck_model::{Limits, NJ};
use unstuck_msgs::{RunReport, StateMsg};

/// Below this |q̇ᵢ| (rad/s) a joint counts as still (the summary's stiction exposure,
/// ARCHITECTURE §11.3).
pub const STILL_VELOCITY: f64 = 0.01;

/// Latency histogram with 1 µs bins, allocated once; samples past the last bin count in it and
/// the exact maximum is kept apart.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Vec<u64>,
    n: u64,
    max: f64,
}

impl LatencyHistogram {
    /// Bins: 0–1 µs, 1–2 µs, …, up to 20 ms.
    pub const BINS: usize = 20_000;

    /// An empty histogram (the one allocation).
    pub fn new() -> Self {
        LatencyHistogram {
            bins: vec![0; Self::BINS],
            n: 0,
            max: 0.0,
        }
    }

    /// Records one latency (µs); negative and non-finite values are ignored.
    pub fn record(&mut self, us: f64) {
        if !(us >= 0.0 && us.is_finite()) {
            return;
        }
        let b = (us as usize).min(Self::BINS - 1);
        self.bins[b] += 1;
        self.n += 1;
        self.max = self.max.max(us);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The largest sample (µs), 0 when empty.
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Nearest-rank percentile `p` in (0, 1]: the upper edge of the bin holding the
    /// ⌈p·n⌉-th smallest sample (so within 1 µs above the exact value), capped at the maximum;
    /// 0 when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0;
        for (b, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= rank {
                if b == Self::BINS - 1 {
                    return self.max;
                }
                return ((b + 1) as f64).min(self.max);
            }
        }
        self.max
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Which interface a tick applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// Velocity interface.
    Velocity,
    /// Torque interface.
    Torque,
    /// Holding (no command yet, or idle).
    Idle,
}

/// The accumulator behind [`RunReport`].
#[derive(Debug, Clone)]
pub struct RunStats {
    limits: Limits,
    window: [f64; 2],
    r: RunReport,
    /// Realtime: publish of state k → receipt of command k.
    pub latency: LatencyHistogram,
}

impl RunStats {
    /// Empty statistics for a robot with `limits` and the exposure window `[t0, t1]` (s).
    pub fn new(limits: Limits, window: [f64; 2]) -> Self {
        RunStats {
            limits,
            window,
            r: RunReport::zeroed(0),
            latency: LatencyHistogram::new(),
        }
    }

    /// Accounts for one published state (every tick, tick 0 included).
    pub fn on_state(&mut self, s: &StateMsg) {
        let r = &mut self.r;
        r.tick = s.tick;
        r.final_q = s.q;
        let l = &self.limits;
        let mut violated = false;
        for i in 0..NJ {
            let speed = s.dq[i].abs();
            if speed > r.max_abs_dq[i] || speed.is_nan() {
                r.max_abs_dq[i] = speed;
            }
            // The measured velocity within the bounds at the measured position (an FR3's
            // narrow near its ends; a Panda's are ±q̇_max).
            let (lo, hi) = l.dq_bounds_joint(i, s.q[i]);
            violated |=
                !(s.q[i] >= l.q_min[i] && s.q[i] <= l.q_max[i] && s.dq[i] >= lo && s.dq[i] <= hi);
        }
        if violated {
            r.limit_violations += 1;
        }
        let [t0, t1] = self.window;
        if s.time >= t0 - 1e-9 && s.time <= t1 + 1e-9 {
            r.window_ticks += 1;
            for i in 0..NJ {
                if s.dq[i].abs() < STILL_VELOCITY {
                    r.still_ticks[i] += 1;
                }
            }
        }
    }

    /// Accounts for one step and the interface it applied.
    pub fn on_step(&mut self, applied: Applied) {
        self.r.ticks += 1;
        match applied {
            Applied::Velocity => self.r.velocity_ticks += 1,
            Applied::Torque => self.r.torque_ticks += 1,
            Applied::Idle => {}
        }
    }

    /// A command missing at its deadline.
    pub fn on_missed(&mut self) {
        self.r.missed_commands += 1;
    }

    /// A command refused by validation.
    pub fn on_bad_command(&mut self) {
        self.r.bad_commands += 1;
    }

    /// A velocity command changed by the rate limiter.
    pub fn on_rate_limited(&mut self) {
        self.r.rate_limited_commands += 1;
    }

    /// A safe stop started.
    pub fn on_safe_stop(&mut self) {
        self.r.safe_stops += 1;
    }

    /// The robot entered a reflex.
    pub fn on_reflex(&mut self) {
        self.r.reflexes += 1;
    }

    /// Bad commands so far.
    pub fn bad_commands(&self) -> u64 {
        self.r.bad_commands
    }

    /// The report as it stands.
    pub fn report(&self, finished: bool) -> RunReport {
        let mut r = self.r;
        r.latency_p50_us = self.latency.percentile(0.5);
        r.latency_p99_us = self.latency.percentile(0.99);
        r.latency_max_us = self.latency.max();
        r.finished = u32::from(finished);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_testkit::build;

    fn state(tick: u64, q: [f64; NJ], dq: [f64; NJ]) -> StateMsg {
        build::state(tick).q(q).dq(dq).build()
    }

    #[test]
    fn accumulates_extremes_violations_and_exposure() {
        let l = Limits::panda();
        let q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
        let mut st = RunStats::new(l, [0.002, 0.004]);
        // Ticks 0..=5: joint 1 moves at k·0.004 rad/s (still below 0.01 until tick 3), joint 2
        // at -0.5, the others still; tick 5 has joint 3 beyond its position limit and joint 7
        // beyond q̇_max.
        let mut expect_still = [0u64; NJ];
        for k in 0..=5u64 {
            let mut q = q0;
            let mut dq = [0.0; NJ];
            dq[0] = 0.004 * k as f64;
            dq[1] = -0.5;
            if k == 5 {
                q[2] = l.q_max[2] + 0.01;
                dq[6] = -(l.dq_max[6] + 0.1);
            }
            let s = state(k, q, dq);
            st.on_state(&s);
            if (2..=4).contains(&k) {
                for i in 0..NJ {
                    if dq[i].abs() < 0.01 {
                        expect_still[i] += 1;
                    }
                }
            }
            if k > 0 {
                st.on_step(if k % 2 == 0 {
                    Applied::Velocity
                } else {
                    Applied::Torque
                });
            }
        }
        st.on_missed();
        st.on_bad_command();
        st.on_bad_command();
        st.on_safe_stop();
        st.on_reflex();
        for us in [10.0, 20.0, 30.0] {
            st.latency.record(us);
        }
        let r = st.report(true);
        assert_eq!(r.tick, 5);
        assert_eq!(r.ticks, 5);
        assert_eq!(r.velocity_ticks, 2);
        assert_eq!(r.torque_ticks, 3);
        assert_eq!(r.final_q[2], l.q_max[2] + 0.01);
        assert!((r.max_abs_dq[0] - 0.02).abs() < 1e-15);
        assert_eq!(r.max_abs_dq[1], 0.5);
        assert_eq!(r.max_abs_dq[6], l.dq_max[6] + 0.1);
        assert_eq!(r.limit_violations, 1);
        assert_eq!(r.window_ticks, 3);
        assert_eq!(r.still_ticks, expect_still);
        // Joint 1 at 0.008 (tick 2) still, 0.012 and 0.016 not.
        assert_eq!(r.still_ticks[0], 1);
        assert_eq!(r.still_ticks[1], 0);
        assert_eq!(r.still_ticks[2], 3);
        assert_eq!(
            (r.missed_commands, r.bad_commands, r.safe_stops, r.reflexes),
            (1, 2, 1, 1)
        );
        assert_eq!(r.latency_max_us, 30.0);
        assert_eq!(r.latency_p50_us, 21.0);
        assert_eq!(r.finished, 1);
        assert_eq!(st.report(false).finished, 0);
    }

    #[test]
    fn nan_counts_as_a_violation() {
        let mut st = RunStats::new(Limits::panda(), [0.0, 0.0]);
        let mut dq = [0.0; NJ];
        dq[3] = f64::NAN;
        st.on_state(&state(0, [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0], dq));
        assert_eq!(st.report(false).limit_violations, 1);
    }

    #[test]
    fn histogram_percentiles_match_a_sorted_list() {
        // A deterministic spread of latencies, including one beyond the last bin.
        let mut h = LatencyHistogram::new();
        let mut xs = Vec::new();
        let mut x: u64 = 12345;
        for _ in 0..5000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let us = 20.0 + ((x >> 33) % 900) as f64 + ((x >> 20) % 1000) as f64 * 1e-3;
            xs.push(us);
            h.record(us);
        }
        xs.push(25_000.0);
        h.record(25_000.0);
        h.record(f64::NAN);
        h.record(-1.0);
        assert_eq!(h.count(), xs.len() as u64);
        xs.sort_by(f64::total_cmp);
        for p in [0.01, 0.5, 0.9, 0.99, 1.0] {
            let rank = (p * xs.len() as f64).ceil() as usize;
            let exact = xs[rank - 1];
            let got = h.percentile(p);
            assert!(
                got >= exact && got <= exact + 1.0,
                "p{p}: {got} vs exact {exact}"
            );
        }
        assert_eq!(h.max(), 25_000.0);
        assert_eq!(LatencyHistogram::new().percentile(0.5), 0.0);
    }
}
