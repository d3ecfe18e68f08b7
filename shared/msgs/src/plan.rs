//! `plan` and `planner_status`: what the planner publishes.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use unstuck_trajectory::Plan;

use crate::validate::{check_tick, decode};
use crate::{MsgError, Text, MAX_ABS_DDQ, MAX_ABS_DQ, MAX_ABS_JERK, MAX_ABS_Q, NJ};

codes! {
    /// What a plan message carries.
    pub enum PlanStatus {
        /// A new plan, to be used from its deployment time.
        Solved = 0,
        /// The replan failed (infeasible or solver failure); the plan in force stays. `plan` holds
        /// the plan in force, unchanged.
        KeptPrevious = 1,
    }
}

/// One MPC plan (eqs. 5–14) for all joints, with its schedule.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::PlanMsg")]
pub struct PlanMsg {
    /// The session of the state it was planned from ([`crate::StateMsg::session`]).
    pub session: u64,
    /// Goal this plan serves.
    pub goal_id: u64,
    /// Tick at which the plan is deployed (t_k / 1 ms).
    pub deploy_tick: u64,
    /// Tick of the next planned deployment, [`crate::NO_TICK`] after the last replan.
    pub next_deploy_tick: u64,
    /// [`PlanStatus`].
    pub status: u32,
    /// 1 when the initial state came from measurements (closed loop), 0 from the plan (open).
    pub closed_loop: u32,
    /// Time spent solving the 7 QPs (µs).
    pub solve_time_us: f64,
    /// Optimal cost summed over the joints.
    pub cost: f64,
    /// The plan: knots, h, t_k, T_F (`plan.state_tick` is the state it answers).
    pub plan: Plan,
}

impl PlanMsg {
    /// The status.
    pub fn status(&self) -> Result<PlanStatus, MsgError> {
        decode("plan", "status", self.status, PlanStatus::from_code)
    }

    /// Checks the status code and the plan (finite knots, h > 0, …), and that every knot is
    /// within what a robot can move ([`MAX_ABS_Q`], [`MAX_ABS_DQ`], [`MAX_ABS_DDQ`],
    /// [`MAX_ABS_JERK`]): the robot's own limits are the shaper's and the supervisor's to keep.
    pub fn validate(&self) -> Result<(), MsgError> {
        self.status()?;
        check_tick("plan", "deploy_tick", self.deploy_tick)?;
        if self.next_deploy_tick != crate::NO_TICK && self.next_deploy_tick <= self.deploy_tick {
            return Err(MsgError::Invalid {
                msg: "plan",
                field: "next_deploy_tick",
                detail: format!(
                    "{} is not after deploy_tick {}",
                    self.next_deploy_tick, self.deploy_tick
                ),
            });
        }
        self.plan.validate().map_err(|e| MsgError::Invalid {
            msg: "plan",
            field: "plan",
            detail: e.to_string(),
        })?;
        let p = &self.plan;
        for (field, knots, bound) in [
            ("plan.q", &p.q, MAX_ABS_Q),
            ("plan.dq", &p.dq, MAX_ABS_DQ),
            ("plan.ddq", &p.ddq, MAX_ABS_DDQ),
            ("plan.jerk", &p.jerk, MAX_ABS_JERK),
        ] {
            for (i, row) in knots.iter().enumerate() {
                if let Some(j) = row.iter().position(|x| x.abs() > bound) {
                    return Err(MsgError::OutOfRange {
                        msg: "plan",
                        field: format!("{field}[{}] knot {j}", i + 1),
                        value: row[j],
                        lower: -bound,
                        upper: bound,
                    });
                }
            }
        }
        Ok(())
    }
}

codes! {
    /// What the planner is doing.
    pub enum PlannerState {
        /// No goal.
        Idle = 0,
        /// A goal accepted, waiting for the first state to plan from.
        Pending = 1,
        /// Replanning every metaperiod towards the goal.
        Active = 2,
        /// Replanning suspended while a person guides the arm (admittance mode).
        Suspended = 3,
        /// The last replan is done; the plan in force runs out at T_F.
        Finishing = 4,
    }
}

impl PlannerState {
    /// Its name as `unstuck status` prints it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Pending => "pending",
            Self::Active => "active",
            Self::Suspended => "suspended",
            Self::Finishing => "finishing",
        }
    }
}

/// [`PlannerStatus::arm`] of a Franka Emika Panda (FCI protocol version 5).
pub const ARM_PANDA: u32 = 5;
/// [`PlannerStatus::arm`] of a Franka Research 3 (FCI protocol version 10).
pub const ARM_FR3: u32 = 10;

/// The planner's status. Published once at start-up, at every replan slot (in lockstep the bridge
/// waits for it: it acknowledges state `tick`), and whenever the goal changes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::PlannerStatus")]
pub struct PlannerStatus {
    /// The state tick this status answers ([`crate::NO_TICK`] before the first state).
    pub tick: u64,
    /// [`PlannerState`].
    pub state: u32,
    /// Metaperiod in ticks and planning delay δ in ticks, so the bridge knows the replan slots.
    pub metaperiod_ticks: u32,
    /// Planning delay δ in ticks.
    pub delay_ticks: u32,
    /// The arm the planner plans for, as the FCI protocol version its controller speaks:
    /// [`ARM_PANDA`] or [`ARM_FR3`] (clients check goals against that arm's limits).
    pub arm: u32,
    /// Current goal id (0: none).
    pub goal_id: u64,
    /// Goal joint positions (rad).
    pub goal_q: [f64; NJ],
    /// Goal final time T_F (s, stack time).
    pub t_f: f64,
    /// Replans solved for the current goal.
    pub replans: u64,
    /// Replans that failed (infeasible or solver failure) for the current goal.
    pub failures: u64,
    /// Tick of the next replan slot (the state tick the planner plans from), or NO_TICK.
    pub next_slot_tick: u64,
    /// The last failure, in words.
    pub last_error: Text,
}

impl PlannerStatus {
    /// The planner state.
    pub fn planner_state(&self) -> Result<PlannerState, MsgError> {
        decode(
            "planner_status",
            "state",
            self.state,
            PlannerState::from_code,
        )
    }

    /// The arm's code, [`ARM_PANDA`] or [`ARM_FR3`]; any other value is invalid.
    pub fn arm_code(&self) -> Result<u32, MsgError> {
        match self.arm {
            ARM_PANDA | ARM_FR3 => Ok(self.arm),
            v => Err(MsgError::Invalid {
                msg: "planner_status",
                field: "arm",
                detail: format!("{v} is neither {ARM_PANDA} (Panda) nor {ARM_FR3} (FR3)"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_message_validation() {
        let mut m = PlanMsg {
            session: 0,
            goal_id: 1,
            deploy_tick: 10,
            next_deploy_tick: 110,
            status: 0,
            closed_loop: 1,
            solve_time_us: 100.0,
            cost: 1.0,
            plan: Plan::hold([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0], 0.01),
        };
        assert!(m.validate().is_ok());
        m.next_deploy_tick = 5;
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("next_deploy_tick"));
        m.next_deploy_tick = crate::NO_TICK;
        m.plan.dq[2][3] = f64::NAN;
        assert!(m.validate().is_err());
        m.plan.dq[2][3] = 0.0;
        m.plan.q[6][4] = 100.0;
        assert_eq!(
            m.validate().unwrap_err().to_string(),
            "plan.plan.q[7] knot 4: 100 is outside [-10, 10]"
        );
        m.plan.q[6][4] = 0.0;
        m.deploy_tick = crate::NO_TICK - 1;
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plan.deploy_tick"));
        m.deploy_tick = 10;
        m.status = 7;
        assert_eq!(
            m.validate().unwrap_err().to_string(),
            "plan.status: unknown code 7"
        );
    }
}
