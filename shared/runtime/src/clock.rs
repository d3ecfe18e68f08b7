//! The realtime tick clock: tick k is due at `start + k·period`, absolute, so lateness never
//! accumulates into drift.

use std::time::{Duration, Instant};

/// How long before a deadline the clock stops sleeping and spins.
const SPIN: Duration = Duration::from_micros(150);

/// An absolute-deadline clock.
#[derive(Debug, Clone, Copy)]
pub struct TickClock {
    start: Instant,
    period: Duration,
}

impl TickClock {
    /// Tick 0 is due now.
    pub fn start(period: Duration) -> Self {
        TickClock {
            start: Instant::now(),
            period,
        }
    }

    /// When tick `k` is due.
    pub fn deadline(&self, k: u64) -> Instant {
        self.start + Duration::from_nanos((self.period.as_nanos() as u64).saturating_mul(k))
    }

    /// Waits until tick `k` is due (returns at once if it is past) and says how late it woke.
    pub fn wait_for(&self, k: u64) -> Duration {
        let due = self.deadline(k);
        loop {
            let now = Instant::now();
            if now >= due {
                return now - due;
            }
            let left = due - now;
            if left > SPIN {
                std::thread::sleep(left - SPIN);
            } else {
                std::hint::spin_loop();
            }
        }
    }

    /// The tick whose deadline most recently passed.
    pub fn current_tick(&self) -> u64 {
        (self.start.elapsed().as_nanos() / self.period.as_nanos().max(1)) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute() {
        let c = TickClock::start(Duration::from_millis(1));
        assert_eq!(c.deadline(1000) - c.deadline(0), Duration::from_secs(1));
        assert_eq!(c.deadline(3) - c.deadline(2), Duration::from_millis(1));
        // A wait for a past tick returns at once.
        c.wait_for(0);
        assert!(c.current_tick() < 1_000_000);
    }
}
