//! Percentile timing for the bench binaries (`cargo bench`): run a closure many times, print
//! p50 / p90 / p99 / max; and the counting allocator of the allocation tests. Wall-clock numbers from a shared 2-core machine: read them as such.

mod alloc;

pub use alloc::{allocations, CountingAllocator};

use std::hint::black_box;
use std::time::Instant;

/// Percentiles of a set of durations, in microseconds.
#[derive(Debug, Clone, Copy)]
pub struct Percentiles {
    /// Number of samples.
    pub n: usize,
    /// Median (µs).
    pub p50: f64,
    /// 90th percentile (µs).
    pub p90: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// Largest sample (µs).
    pub max: f64,
    /// Mean (µs).
    pub mean: f64,
}

impl Percentiles {
    /// Percentiles of samples given in microseconds (sorted in place).
    pub fn of(samples: &mut [f64]) -> Self {
        assert!(!samples.is_empty(), "no samples");
        samples.sort_by(f64::total_cmp);
        let at = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize];
        Percentiles {
            n: samples.len(),
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            max: samples[samples.len() - 1],
            mean: samples.iter().sum::<f64>() / samples.len() as f64,
        }
    }

    /// Prints one aligned line: name, n, p50, p90, p99, max, mean.
    pub fn print(&self, name: &str) {
        println!(
            "{name:<40} n={:<7} p50 {:>9.3} µs  p90 {:>9.3} µs  p99 {:>9.3} µs  max {:>9.3} µs  mean {:>9.3} µs",
            self.n, self.p50, self.p90, self.p99, self.max, self.mean
        );
    }
}

/// Times `f` `iters` times (after `iters / 10` warm-up calls), prints and returns the
/// percentiles. The closure's result goes through `black_box`.
pub fn measure<R>(name: &str, iters: usize, mut f: impl FnMut() -> R) -> Percentiles {
    for _ in 0..iters / 10 {
        black_box(f());
    }
    let mut samples = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        black_box(f());
        samples.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let p = Percentiles::of(&mut samples);
    p.print(name);
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_set() {
        let mut v: Vec<f64> = (1..=101).map(f64::from).rev().collect();
        let p = Percentiles::of(&mut v);
        assert_eq!(
            (p.p50, p.p90, p.p99, p.max, p.mean),
            (51.0, 91.0, 100.0, 101.0, 51.0)
        );
    }
}
