//! Pacing of log lines: at most one a second for a repeated warning ([`RateLimited`]), and the
//! "waiting for …" / "… arrived" pair of a service's input ([`InputWatch`]).

use std::time::{Duration, Instant};

/// Lets one event through per interval and counts the ones it held back.
#[derive(Debug, Clone, Copy)]
pub struct RateLimited {
    interval: Duration,
    last: Option<Instant>,
    suppressed: u64,
}

impl Default for RateLimited {
    fn default() -> Self {
        Self::new(Duration::from_secs(1))
    }
}

impl RateLimited {
    /// One event per `interval`.
    pub fn new(interval: Duration) -> Self {
        RateLimited {
            interval,
            last: None,
            suppressed: 0,
        }
    }

    /// `Some(n)` when this event may be logged, `n` the events held back since the last one.
    pub fn allow(&mut self) -> Option<u64> {
        let now = Instant::now();
        if self
            .last
            .is_none_or(|l| now.duration_since(l) >= self.interval)
        {
            self.last = Some(now);
            let n = self.suppressed;
            self.suppressed = 0;
            Some(n)
        } else {
            self.suppressed += 1;
            None
        }
    }
}

/// How long a service blocks in one wait before it looks at its stop flag and logs (every
/// service's loop uses this slice).
pub const WAIT_SLICE: Duration = Duration::from_millis(100);

/// Interval of "waiting for …" lines while an input stays silent.
pub const WAITING_LOG: Duration = Duration::from_secs(3);

/// Tells a service's loop when to log that its input is silent ("waiting for state on …", at
/// once and then every [`WAITING_LOG`]) and when it has (re)started ("state arrived", once per
/// streak), so that a user starting processes one by one sees what each one waits for.
#[derive(Debug, Clone, Copy, Default)]
pub struct InputWatch {
    last_input: Option<Instant>,
    last_log: Option<Instant>,
    streaming: bool,
}

impl InputWatch {
    /// A watch that has seen no input yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A wait ended without input: whether to log "waiting for …" now.
    pub fn idle(&mut self) -> bool {
        let due = |t: Option<Instant>| t.is_none_or(|t| t.elapsed() >= WAITING_LOG);
        if due(self.last_input) && due(self.last_log) {
            self.last_log = Some(Instant::now());
            self.streaming = false;
            true
        } else {
            false
        }
    }

    /// Input arrived: whether it is the first of a streak (log "… arrived").
    pub fn arrived(&mut self) -> bool {
        self.last_input = Some(Instant::now());
        !std::mem::replace(&mut self.streaming, true)
    }

    /// Whether input has been arriving since the last "waiting" line.
    pub fn streaming(&self) -> bool {
        self.streaming
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_watch_logs_waiting_then_arrival_once_per_streak() {
        let mut w = InputWatch::new();
        assert!(w.idle(), "waiting is logged at once");
        assert!(!w.idle(), "then not before WAITING_LOG");
        assert!(w.arrived());
        assert!(!w.arrived() && w.streaming());
        assert!(!w.idle(), "input just arrived: not waiting");
        // A silent input: after WAITING_LOG the line comes again and the next arrival is new.
        w.last_input = Some(Instant::now() - WAITING_LOG);
        w.last_log = Some(Instant::now() - WAITING_LOG);
        assert!(w.idle());
        assert!(w.arrived());
    }

    #[test]
    fn one_per_interval() {
        let mut r = RateLimited::new(Duration::from_secs(3600));
        assert_eq!(r.allow(), Some(0));
        assert_eq!(r.allow(), None);
        assert_eq!(r.allow(), None);
        let mut r = RateLimited::new(Duration::ZERO);
        assert_eq!(r.allow(), Some(0));
        assert_eq!(r.allow(), Some(0));
    }
}
