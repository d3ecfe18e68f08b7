//! SplitMix64 (`rand_xoshiro`'s): a small, seeded, deterministic generator, for the
//! benches' draws and the soak's schedule.

use rand_core::{Rng, SeedableRng};
use unstuck_model::{Limits, NJ};

pub use rand_xoshiro::SplitMix64;

/// The generator seeded with `seed` (its first state).
pub fn seeded(seed: u64) -> SplitMix64 {
    SplitMix64::seed_from_u64(seed)
}

/// The draws of the benches and the soak's schedule.
pub trait Draw {
    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64;

    /// Joint positions uniform in the middle 80 % of every joint's range.
    fn joints(&mut self, limits: &Limits) -> [f64; NJ];
}

impl Draw for SplitMix64 {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn joints(&mut self, limits: &Limits) -> [f64; NJ] {
        std::array::from_fn(|i| {
            let (lo, hi) = (limits.q_min[i], limits.q_max[i]);
            let (c, w) = (0.5 * (lo + hi), 0.4 * (hi - lo));
            self.uniform(c - w, c + w)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_the_reference_splitmix64() {
        // The reference implementation's first outputs from seed 0 (Vigna's splitmix64.c), so the
        // benches and soak schedules drawn before the generator came from rand_xoshiro stay.
        let mut g = seeded(0);
        assert_eq!(g.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(g.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }
}
