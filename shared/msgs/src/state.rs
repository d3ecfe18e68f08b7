//! `state`: the robot state the bridge publishes every tick. The bridge owns the clock: `tick`
//! and `time` are the stack's time base, and everything downstream is stamped with the tick it
//! answers.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{check_joints, check_range, check_tick, decode};
use crate::{MsgError, MAX_ABS_DQ, MAX_ABS_Q, MAX_ABS_TAU, NJ, PROTOCOL_VERSION, TICK};

codes! {
    /// How the bridge's clock runs (ARCHITECTURE §3.3).
    pub enum ClockMode {
        /// A tick advances only when every answer it needs has arrived; deterministic.
        Lockstep = 0,
        /// 1 kHz wall clock, like the real robot.
        Realtime = 1,
    }
}

codes! {
    /// The robot's mode as the bridge reports it.
    pub enum RobotModeCode {
        /// Holding position, no command applied yet.
        Idle = 0,
        /// Applying commands.
        Move = 1,
        /// The robot refused a command (a libfranka reflex) and stopped.
        Reflex = 2,
        /// The bridge stopped the robot: commands missing (ARCHITECTURE §3.3) or a participant
        /// timed out.
        SafeStop = 3,
    }
}

impl RobotModeCode {
    /// Its name as `unstuck status` prints it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Move => "move",
            Self::Reflex => "reflex",
            Self::SafeStop => "safe_stop",
        }
    }
}

/// One tick's measured robot state (libfranka's `RobotState`, the fields unstuck uses).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::StateMsg")]
pub struct StateMsg {
    /// [`PROTOCOL_VERSION`] of the publisher.
    pub protocol: u32,
    /// [`ClockMode`] code.
    pub clock: u32,
    /// The bridge's session: drawn anew (non-zero) each time a bridge starts. Every plan,
    /// reference and command carries the session of the state it answers; a consumer drops
    /// what belongs to another one, and restarts its own state when the session changes.
    pub session: u64,
    /// Tick number of the stack's clock (1 ms each): from 0 when the stack starts; a bridge
    /// started again continues after the newest tick it finds in the stack's topics.
    pub tick: u64,
    /// Time (s) = tick · 1 ms.
    pub time: f64,
    /// Measured joint positions (rad).
    pub q: [f64; NJ],
    /// Measured joint velocities (rad/s).
    pub dq: [f64; NJ],
    /// Measured link-side joint torques τ_J (Nm).
    pub tau_j: [f64; NJ],
    /// External torque estimate τ_ext (Nm): the torque the environment applies to the joints.
    pub tau_ext_hat: [f64; NJ],
    /// Desired joint positions of the robot's motion generator (rad).
    pub q_d: [f64; NJ],
    /// Last velocity command the robot applied (rad/s): the base for rate limits.
    pub dq_d: [f64; NJ],
    /// Last torque command the robot applied, without gravity (Nm).
    pub tau_d: [f64; NJ],
    /// Gravity torque the robot adds in the torque interface (Nm), from its own model.
    pub gravity: [f64; NJ],
    /// [`RobotModeCode`].
    pub robot_mode: u32,
    /// Commands missing in a row (realtime); 0 in lockstep.
    pub missed_in_a_row: u32,
    /// Commands missed since start (realtime deadline misses at the bridge).
    pub missed_total: u64,
    /// Tick of the command applied during the step that produced this state ([`crate::NO_TICK`]
    /// for none).
    pub applied_command_tick: u64,
}

impl StateMsg {
    /// A state with every field zero at `tick`.
    pub fn zeroed(tick: u64) -> Self {
        StateMsg {
            protocol: PROTOCOL_VERSION,
            clock: ClockMode::Lockstep as u32,
            session: 0,
            tick,
            time: tick as f64 * TICK,
            q: [0.0; NJ],
            dq: [0.0; NJ],
            tau_j: [0.0; NJ],
            tau_ext_hat: [0.0; NJ],
            q_d: [0.0; NJ],
            dq_d: [0.0; NJ],
            tau_d: [0.0; NJ],
            gravity: [0.0; NJ],
            robot_mode: RobotModeCode::Idle as u32,
            missed_in_a_row: 0,
            missed_total: 0,
            applied_command_tick: crate::NO_TICK,
        }
    }

    /// The robot mode.
    pub fn mode(&self) -> Result<RobotModeCode, MsgError> {
        decode(
            "state",
            "robot_mode",
            self.robot_mode,
            RobotModeCode::from_code,
        )
    }

    /// The clock mode.
    pub fn clock_mode(&self) -> Result<ClockMode, MsgError> {
        decode("state", "clock", self.clock, ClockMode::from_code)
    }

    /// Checks protocol, enums, that `time` matches `tick`, and that every joint value is
    /// finite and within what a robot can measure ([`MAX_ABS_Q`], [`MAX_ABS_DQ`],
    /// [`MAX_ABS_TAU`]).
    pub fn validate(&self) -> Result<(), MsgError> {
        if self.protocol != PROTOCOL_VERSION {
            return Err(MsgError::Invalid {
                msg: "state",
                field: "protocol",
                detail: format!(
                    "version {} (this process speaks {PROTOCOL_VERSION})",
                    self.protocol
                ),
            });
        }
        self.mode()?;
        self.clock_mode()?;
        check_tick("state", "tick", self.tick)?;
        let t = self.tick as f64 * TICK;
        check_range("state", "time", self.time, t - 1e-9, t + 1e-9)?;
        check_joints("state", "q", &self.q, MAX_ABS_Q)?;
        check_joints("state", "dq", &self.dq, MAX_ABS_DQ)?;
        check_joints("state", "tau_j", &self.tau_j, MAX_ABS_TAU)?;
        check_joints("state", "tau_ext_hat", &self.tau_ext_hat, MAX_ABS_TAU)?;
        check_joints("state", "q_d", &self.q_d, MAX_ABS_Q)?;
        check_joints("state", "dq_d", &self.dq_d, MAX_ABS_DQ)?;
        check_joints("state", "tau_d", &self.tau_d, MAX_ABS_TAU)?;
        check_joints("state", "gravity", &self.gravity, MAX_ABS_TAU)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_fixed() {
        // 2 u32 + 3 × 8 + 8 arrays of 7 f64 + 2 u32 + 2 u64.
        assert_eq!(std::mem::size_of::<StateMsg>(), 8 + 24 + 8 * 56 + 8 + 16);
        assert_eq!(std::mem::align_of::<StateMsg>(), 8);
        assert_eq!(std::mem::offset_of!(StateMsg, session), 8);
        assert_eq!(std::mem::offset_of!(StateMsg, tick), 16);
        assert_eq!(std::mem::offset_of!(StateMsg, q), 32);
    }

    #[test]
    fn validation_names_the_field() {
        let mut s = StateMsg::zeroed(10);
        assert!(s.validate().is_ok());
        s.dq[4] = f64::INFINITY;
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "state.dq[5]: inf is not a finite number"
        );
        let mut s = StateMsg::zeroed(10);
        s.time = 0.5;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("state.time: 0.5 is outside"));
        let mut s = StateMsg::zeroed(10);
        s.robot_mode = 9;
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "state.robot_mode: unknown code 9"
        );
        let mut s = StateMsg::zeroed(10);
        s.protocol = 0;
        assert!(s.validate().is_err());
        // Finite but beyond any robot: garbage.
        let s = StateMsg::zeroed(crate::NO_TICK - 1);
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("state.tick: tick 18446744073709551614 is beyond"));
        let mut s = StateMsg::zeroed(10);
        s.q[0] = 1e6;
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "state.q[1]: 1000000 is outside [-10, 10]"
        );
        let mut s = StateMsg::zeroed(10);
        s.tau_ext_hat[6] = -1e9;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("state.tau_ext_hat[7]: -1000000000 is outside"));
    }
}
