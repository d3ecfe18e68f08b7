//! SplitMix64: a small, seeded, deterministic generator (no dependency needed), for the
//! benches' draws and the soak's schedule.

use unstuck_model::{Limits, NJ};

/// The generator; its state is the seed to start with.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Joint positions uniform in the middle 80 % of every joint's range.
    pub fn joints(&mut self, limits: &Limits) -> [f64; NJ] {
        std::array::from_fn(|i| {
            let (lo, hi) = (limits.q_min[i], limits.q_max[i]);
            let (c, w) = (0.5 * (lo + hi), 0.4 * (hi - lo));
            self.uniform(c - w, c + w)
        })
    }
}
