//! `goal`: request/response between a client (the CLI, the launcher) and the planner.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{check_finite, check_range, decode};
use crate::{MsgError, Text, NJ};

/// A new goal: reach `q_f` at rest at stack time `t_f`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::GoalRequest")]
pub struct GoalRequest {
    /// Client-chosen id, echoed in the response and carried by the plans (non-zero).
    pub id: u64,
    /// Goal joint positions (rad).
    pub q_f: [f64; NJ],
    /// Final time T_F (s, stack time: the bridge's clock).
    pub t_f: f64,
}

impl GoalRequest {
    /// Checks finiteness and that the id is non-zero (limits and T_F > now are the planner's
    /// checks: it knows the limits and the time).
    pub fn validate(&self) -> Result<(), MsgError> {
        if self.id == 0 {
            return Err(MsgError::Invalid {
                msg: "goal",
                field: "id",
                detail: "must be non-zero".into(),
            });
        }
        check_finite("goal", "q_f", &self.q_f)?;
        check_range("goal", "t_f", self.t_f, 0.0, 1e7)
    }
}

codes! {
    /// Whether the planner took the goal.
    pub enum GoalStatus {
        /// Accepted: plans for it follow.
        Accepted = 0,
        /// Rejected: `reason` says why; nothing changed.
        Rejected = 1,
    }
}

/// The planner's answer.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::GoalResponse")]
pub struct GoalResponse {
    /// The request's id.
    pub id: u64,
    /// [`GoalStatus`].
    pub status: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Stack time when the planner answered (s); NaN-free, 0 before the first state.
    pub now: f64,
    /// Why it was rejected (empty when accepted).
    pub reason: Text,
}

impl GoalResponse {
    /// The status.
    pub fn goal_status(&self) -> Result<GoalStatus, MsgError> {
        decode(
            "goal_response",
            "status",
            self.status,
            GoalStatus::from_code,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_validation() {
        let mut g = GoalRequest {
            id: 1,
            q_f: [0.0; NJ],
            t_f: 5.0,
        };
        assert!(g.validate().is_ok());
        g.q_f[1] = f64::NAN;
        assert_eq!(
            g.validate().unwrap_err().to_string(),
            "goal.q_f[2]: NaN is not a finite number"
        );
        g.q_f[1] = 0.0;
        g.t_f = -1.0;
        assert!(g.validate().is_err());
        g.t_f = 1.0;
        g.id = 0;
        assert!(g.validate().is_err());
    }
}
