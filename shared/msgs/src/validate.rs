//! Checks applied to every message read from shared memory.

use std::time::{Duration, Instant};

use crate::NJ;

/// Why a message was refused. Names the message and field; joints are 1-based.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MsgError {
    /// A value is NaN or infinite.
    #[error("{msg}.{field}: {value} is not a finite number")]
    NotFinite {
        /// Message type.
        msg: &'static str,
        /// Field (with joint index where it applies).
        field: String,
        /// The value.
        value: f64,
    },
    /// A value is outside its accepted range.
    #[error("{msg}.{field}: {value} is outside [{lower}, {upper}]")]
    OutOfRange {
        /// Message type.
        msg: &'static str,
        /// Field.
        field: String,
        /// The value.
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// A tick older than or equal to one already seen, or an enum code no variant has.
    #[error("{msg}.{field}: {detail}")]
    Invalid {
        /// Message type.
        msg: &'static str,
        /// Field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
}

/// Every entry of a joint vector is finite.
pub fn check_finite(msg: &'static str, field: &'static str, v: &[f64; NJ]) -> Result<(), MsgError> {
    for (i, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(MsgError::NotFinite {
                msg,
                field: format!("{field}[{}]", i + 1),
                value: x,
            });
        }
    }
    Ok(())
}

/// The largest |q| (rad) a message may carry for a joint, …
pub const MAX_ABS_Q: f64 = 10.0;
/// … |q̇| (rad/s), …
pub const MAX_ABS_DQ: f64 = 100.0;
/// … |q̈| (rad/s²), …
pub const MAX_ABS_DDQ: f64 = 1e4;
/// … |jerk| (rad/s³) …
pub const MAX_ABS_JERK: f64 = 1e6;
/// … and |τ| (Nm): far beyond any arm this stack drives (the Panda's limits are at most
/// 2.9 rad, 2.6 rad/s, 20 rad/s², 7500 rad/s³, 87 Nm), so that only garbage is refused (a
/// corrupt or rogue message), never a measurement slightly past a limit.
pub const MAX_ABS_TAU: f64 = 1e4;

/// Every entry of a joint vector is finite and within ±`bound`.
pub fn check_joints(
    msg: &'static str,
    field: &'static str,
    v: &[f64; NJ],
    bound: f64,
) -> Result<(), MsgError> {
    check_finite(msg, field, v)?;
    match v.iter().position(|x| x.abs() > bound) {
        None => Ok(()),
        Some(i) => Err(MsgError::OutOfRange {
            msg,
            field: format!("{field}[{}]", i + 1),
            value: v[i],
            lower: -bound,
            upper: bound,
        }),
    }
}

/// A tick field is at most [`MAX_TICK`] (a tick beyond it is garbage; see [`MAX_TICK`]).
pub fn check_tick(msg: &'static str, field: &'static str, tick: u64) -> Result<(), MsgError> {
    if tick > MAX_TICK {
        return Err(MsgError::Invalid {
            msg,
            field,
            detail: format!("tick {tick} is beyond the largest tick {MAX_TICK}"),
        });
    }
    Ok(())
}

/// A scalar is finite and in `[lower, upper]`.
pub fn check_range(
    msg: &'static str,
    field: &'static str,
    x: f64,
    lower: f64,
    upper: f64,
) -> Result<(), MsgError> {
    if !x.is_finite() {
        return Err(MsgError::NotFinite {
            msg,
            field: field.to_string(),
            value: x,
        });
    }
    if !(x >= lower && x <= upper) {
        return Err(MsgError::OutOfRange {
            msg,
            field: field.to_string(),
            value: x,
            lower,
            upper,
        });
    }
    Ok(())
}

/// The largest tick a stream accepts: 2^40 ticks, 35 years of 1 ms ticks. A tick beyond it is
/// garbage (a corrupt or rogue message), and arithmetic on an accepted tick (`k + 1`, `k` plus
/// a period) cannot overflow.
pub const MAX_TICK: u64 = 1 << 40;

/// A tick may run ahead of the last accepted one by this many ticks (10 s of stack time) at
/// any moment, …
pub const MAX_TICK_JUMP: u64 = 10_000;

/// … plus this many ticks per millisecond of wall time since the last accepted tick: ten
/// times as fast as the fastest lockstep run. A reader that stalled (stopped, or fell behind)
/// takes up the stream again however far it moved meanwhile; a lone tick from the far future
/// (a rogue or corrupt message) is refused, so it cannot make the reader refuse every real
/// tick after it.
pub const MAX_TICKS_PER_MS: u64 = 20;

/// Rejects stale and out-of-order ticks of one topic: each accepted tick must be newer than the
/// last accepted one (or equal, when `allow_repeat`, for topics that may resend a tick), at
/// most [`MAX_TICK`], and no further ahead of the last accepted one than the stream can have
/// moved since ([`MAX_TICK_JUMP`], [`MAX_TICKS_PER_MS`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct TickOrder {
    last: Option<u64>,
    /// When `last` was accepted.
    at: Option<Instant>,
}

impl TickOrder {
    /// No tick seen yet.
    pub fn new() -> Self {
        TickOrder {
            last: None,
            at: None,
        }
    }

    /// The last accepted tick.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// Accepts `tick` if it is newer than the last accepted one, at most [`MAX_TICK`], and not
    /// further ahead than the stream can have moved since the last accepted tick.
    pub fn accept(&mut self, msg: &'static str, tick: u64) -> Result<(), MsgError> {
        let invalid = |detail: String| MsgError::Invalid {
            msg,
            field: "tick",
            detail,
        };
        if tick > MAX_TICK {
            return Err(invalid(format!(
                "tick {tick} is beyond the largest tick {MAX_TICK}"
            )));
        }
        let now = Instant::now();
        if let Some(last) = self.last {
            if tick <= last {
                return Err(invalid(format!(
                    "tick {tick} is not newer than the last accepted tick {last}"
                )));
            }
            let ms = self.at.map_or(0, |t| now.duration_since(t).as_millis());
            let ms = u64::try_from(ms).unwrap_or(u64::MAX);
            let reach = MAX_TICK_JUMP.saturating_add(ms.saturating_mul(MAX_TICKS_PER_MS));
            if tick - last > reach {
                return Err(invalid(format!(
                    "tick {tick} is {} ticks ahead of the last accepted tick {last}, {ms} ms ago \
                     (at most {reach})",
                    tick - last
                )));
            }
        }
        self.last = Some(tick);
        self.at = Some(now);
        Ok(())
    }

    /// Forgets the last tick (after the publisher restarted its clock).
    pub fn reset(&mut self) {
        self.last = None;
        self.at = None;
    }
}

/// How long the bridge session in force must have been silent before a state of another
/// session starts a new one. A restarted bridge is silent far longer (it starts, connects to the
/// robot and listens for the planner first); a state of another session while the one in force
/// is alive comes from a second publisher (a bridge started twice, a rogue) and is refused, so
/// that it cannot make every reader start over.
pub const SESSION_SILENCE: Duration = Duration::from_millis(100);

/// What a state's session is to a reader ([`SessionWatch::check`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionChange {
    /// The session in force.
    Same,
    /// The first session this reader sees.
    First,
    /// Another session after the one in force went silent: a bridge started again, and what
    /// belonged to the one before goes.
    New,
}

/// The bridge session a reader follows ([`SESSION_SILENCE`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct SessionWatch {
    current: Option<u64>,
    /// When the last state of `current` was taken.
    heard: Option<Instant>,
}

impl SessionWatch {
    /// No session yet.
    pub fn new() -> Self {
        SessionWatch::default()
    }

    /// The session in force.
    pub fn current(&self) -> Option<u64> {
        self.current
    }

    /// What a `msg` of `session` is to this reader; refused when another session is still
    /// alive. Changes nothing: call [`SessionWatch::heard`] once the message is taken.
    pub fn check(&self, msg: &'static str, session: u64) -> Result<SessionChange, MsgError> {
        match self.current {
            None => Ok(SessionChange::First),
            Some(c) if c == session => Ok(SessionChange::Same),
            Some(c) => {
                let quiet = self.heard.map_or(Duration::MAX, |t| t.elapsed());
                if quiet >= SESSION_SILENCE {
                    Ok(SessionChange::New)
                } else {
                    Err(MsgError::Invalid {
                        msg,
                        field: "session",
                        detail: format!(
                            "{session} is not the session {c} in force, heard {} ms ago (another \
                             session is taken after {} ms of silence)",
                            quiet.as_millis(),
                            SESSION_SILENCE.as_millis()
                        ),
                    })
                }
            }
        }
    }

    /// A message of `session` was taken: it is the session in force, heard now.
    pub fn heard(&mut self, session: u64) {
        self.current = Some(session);
        self.heard = Some(Instant::now());
    }
}

/// Builds an enum from its `u32` code, or names the field.
pub(crate) fn decode<T>(
    msg: &'static str,
    field: &'static str,
    code: u32,
    from: impl Fn(u32) -> Option<T>,
) -> Result<T, MsgError> {
    from(code).ok_or_else(|| MsgError::Invalid {
        msg,
        field,
        detail: format!("unknown code {code}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_session_is_taken_only_after_the_one_in_force_went_silent() {
        let mut w = SessionWatch::new();
        assert_eq!(w.check("state", 7), Ok(SessionChange::First));
        w.heard(7);
        assert_eq!(w.check("state", 7), Ok(SessionChange::Same));
        let e = w.check("state", 8).unwrap_err().to_string();
        assert!(
            e.starts_with("state.session: 8 is not the session 7 in force, heard"),
            "{e}"
        );
        assert_eq!(w.current(), Some(7), "a refusal changes nothing");
        std::thread::sleep(SESSION_SILENCE);
        assert_eq!(w.check("state", 8), Ok(SessionChange::New));
        w.heard(8);
        assert_eq!(
            w.check("state", 7).map_err(|_| ()),
            Err(()),
            "and back: refused"
        );
    }

    #[test]
    fn tick_order_rejects_stale_and_repeated() {
        let mut t = TickOrder::new();
        assert!(t.accept("state", 5).is_ok());
        assert!(t.accept("state", 6).is_ok());
        let e = t.accept("state", 6).unwrap_err().to_string();
        assert_eq!(
            e,
            "state.tick: tick 6 is not newer than the last accepted tick 6"
        );
        assert!(t.accept("state", 3).is_err());
        assert_eq!(t.last(), Some(6));
        t.reset();
        assert!(t.accept("state", 0).is_ok());
    }

    #[test]
    fn tick_order_rejects_ticks_from_the_far_future() {
        let mut t = TickOrder::new();
        assert!(t.accept("state", 100).is_ok());
        // A tick no stream reaches, then one just out of reach: refused, nothing changes.
        let e = t.accept("state", u64::MAX - 1).unwrap_err().to_string();
        assert!(
            e.starts_with("state.tick: tick 18446744073709551614 is beyond"),
            "{e}"
        );
        let e = t
            .accept("state", 100 + 1_000_000_000)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ticks ahead of the last accepted tick 100"),
            "{e}"
        );
        assert_eq!(t.last(), Some(100));
        // The real stream goes on, and may jump as far as it can have moved meanwhile.
        assert!(t.accept("state", 101).is_ok());
        assert!(t.accept("state", 101 + MAX_TICK_JUMP).is_ok());
        t.at = Some(Instant::now() - std::time::Duration::from_secs(60));
        assert!(
            t.accept("state", 1_000_000).is_ok(),
            "a reader stalled for a minute"
        );
        // The first tick of a stream may be anything up to MAX_TICK.
        let mut t = TickOrder::new();
        assert!(t.accept("state", MAX_TICK).is_ok());
        assert!(t.accept("state", MAX_TICK + 1).is_err());
    }

    #[test]
    fn finite_check_names_joint() {
        let mut v = [0.0; NJ];
        v[2] = f64::NAN;
        let e = check_finite("command", "values", &v)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "command.values[3]: NaN is not a finite number");
        assert!(check_range("goal", "tf", -1.0, 0.0, 10.0).is_err());
    }

    #[test]
    fn joint_range_check_names_joint_and_range() {
        let mut v = [0.0; NJ];
        assert!(check_joints("state", "q", &v, MAX_ABS_Q).is_ok());
        v[1] = -1e6;
        let e = check_joints("state", "q", &v, MAX_ABS_Q)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "state.q[2]: -1000000 is outside [-10, 10]");
        v[1] = f64::INFINITY;
        let e = check_joints("state", "q", &v, MAX_ABS_Q)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "state.q[2]: inf is not a finite number");
    }
}
