//! Checks applied to every message read from shared memory.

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

/// Rejects stale and out-of-order ticks of one topic: each accepted tick must be newer than the
/// last accepted one (or equal, when `allow_repeat`, for topics that may resend a tick).
#[derive(Debug, Clone, Copy, Default)]
pub struct TickOrder {
    last: Option<u64>,
}

impl TickOrder {
    /// No tick seen yet.
    pub fn new() -> Self {
        TickOrder { last: None }
    }

    /// The last accepted tick.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// Accepts `tick` if it is newer than the last accepted one.
    pub fn accept(&mut self, msg: &'static str, tick: u64) -> Result<(), MsgError> {
        if let Some(last) = self.last {
            if tick <= last {
                return Err(MsgError::Invalid {
                    msg,
                    field: "tick",
                    detail: format!("tick {tick} is not newer than the last accepted tick {last}"),
                });
            }
        }
        self.last = Some(tick);
        Ok(())
    }

    /// Forgets the last tick (after the publisher restarted its clock).
    pub fn reset(&mut self) {
        self.last = None;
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
    fn finite_check_names_joint() {
        let mut v = [0.0; NJ];
        v[2] = f64::NAN;
        let e = check_finite("command", "values", &v)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "command.values[3]: NaN is not a finite number");
        assert!(check_range("goal", "tf", -1.0, 0.0, 10.0).is_err());
    }
}
