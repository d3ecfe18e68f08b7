//! `trajectory`: the shaper's 1 kHz reference, q̇_ref = q̇_MPC + q̇_NS (eqs. 16–19).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{check_joints, check_tick};
use crate::{MsgError, MAX_ABS_DDQ, MAX_ABS_DQ, MAX_ABS_Q, NJ};

/// One tick's reference.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::TrajectoryMsg")]
pub struct TrajectoryMsg {
    /// The session of the state it answers ([`crate::StateMsg::session`]).
    pub session: u64,
    /// The state tick this reference answers; it is applied during the step after that state.
    pub tick: u64,
    /// Goal id of the plan in force (0: no plan, the reference holds still).
    pub goal_id: u64,
    /// Deployment tick of the plan in force.
    pub plan_deploy_tick: u64,
    /// Plans that were due but not there in time (deadline misses), since start.
    pub plan_misses: u64,
    /// Plan position at the tick's end (rad).
    pub q_mpc: [f64; NJ],
    /// Plan velocity q̇_MPC (rad/s).
    pub dq_mpc: [f64; NJ],
    /// Plan acceleration (rad/s²).
    pub ddq_mpc: [f64; NJ],
    /// Null-space velocity q̇_NS = α sin(2πt/T) q̇_nsu (rad/s), eq. (18).
    pub dq_ns: [f64; NJ],
    /// q̇_ref = q̇_MPC + q̇_NS (rad/s), eq. (19).
    pub dq_ref: [f64; NJ],
    /// The unit null-space vector q̇_nsu in force, eq. (17).
    pub ns_unit: [f64; NJ],
    /// The scale α sin(2πt/T) applied to it.
    pub ns_scale: f64,
    /// Rank of the Jacobian where the null-space vector was last sampled.
    pub jacobian_rank: u32,
    /// 1 while null-space motion is on.
    pub nullspace_on: u32,
    /// The goal of the plan in force: its final knot (rad); the measured q without a plan.
    /// With `goal_t_f`, what a restarted planner takes the goal in force from.
    pub goal_q: [f64; NJ],
    /// The plan in force's final time T_F (s, stack time); 0 without a plan.
    pub goal_t_f: f64,
}

impl TrajectoryMsg {
    /// The reference of tick `tick` with every other field zero (no plan, no null space):
    /// a base for `TrajectoryMsg { field: …, ..TrajectoryMsg::zeroed(k) }`.
    pub fn zeroed(tick: u64) -> Self {
        TrajectoryMsg {
            session: 0,
            tick,
            goal_id: 0,
            plan_deploy_tick: 0,
            plan_misses: 0,
            q_mpc: [0.0; NJ],
            dq_mpc: [0.0; NJ],
            ddq_mpc: [0.0; NJ],
            dq_ns: [0.0; NJ],
            dq_ref: [0.0; NJ],
            ns_unit: [0.0; NJ],
            ns_scale: 0.0,
            jacobian_rank: 0,
            nullspace_on: 0,
            goal_q: [0.0; NJ],
            goal_t_f: 0.0,
        }
    }

    /// Checks that every vector is finite and within what a robot can move ([`MAX_ABS_Q`],
    /// [`MAX_ABS_DQ`], [`MAX_ABS_DDQ`]; the robot's own limits are the supervisor's gate's).
    pub fn validate(&self) -> Result<(), MsgError> {
        check_tick("trajectory", "tick", self.tick)?;
        check_joints("trajectory", "q_mpc", &self.q_mpc, MAX_ABS_Q)?;
        check_joints("trajectory", "dq_mpc", &self.dq_mpc, MAX_ABS_DQ)?;
        check_joints("trajectory", "ddq_mpc", &self.ddq_mpc, MAX_ABS_DDQ)?;
        check_joints("trajectory", "dq_ns", &self.dq_ns, MAX_ABS_DQ)?;
        check_joints("trajectory", "dq_ref", &self.dq_ref, MAX_ABS_DQ)?;
        check_joints("trajectory", "ns_unit", &self.ns_unit, MAX_ABS_DQ)?;
        check_joints("trajectory", "goal_q", &self.goal_q, MAX_ABS_Q)?;
        crate::check_range("trajectory", "goal_t_f", self.goal_t_f, 0.0, 1e9)?;
        crate::check_range("trajectory", "ns_scale", self.ns_scale, -1e3, 1e3)?;
        if self.jacobian_rank > 6 {
            return Err(MsgError::Invalid {
                msg: "trajectory",
                field: "jacobian_rank",
                detail: format!("{} is above 6", self.jacobian_rank),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let mut t = TrajectoryMsg::zeroed(3);
        assert!(t.validate().is_ok());
        t.dq_ref[3] = 1e6;
        assert_eq!(
            t.validate().unwrap_err().to_string(),
            "trajectory.dq_ref[4]: 1000000 is outside [-100, 100]"
        );
        t.dq_ref[3] = f64::NAN;
        assert_eq!(
            t.validate().unwrap_err().to_string(),
            "trajectory.dq_ref[4]: NaN is not a finite number"
        );
        let mut t = TrajectoryMsg::zeroed(3);
        t.jacobian_rank = 9;
        assert!(t
            .validate()
            .unwrap_err()
            .to_string()
            .contains("jacobian_rank"));
    }
}
