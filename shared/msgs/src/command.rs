//! `command`: what the supervisor sends the robot each tick, after its safety gate.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{check_finite, decode};
use crate::{Mode, MsgError, NJ};

codes! {
    /// Which robot interface a command uses.
    pub enum CommandKind {
        /// Joint velocities (rad/s), the trajectory mode.
        Velocity = 0,
        /// Joint torques without gravity (Nm), the admittance mode (eq. 21).
        Torque = 1,
    }
}

/// One tick's command.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::CommandMsg")]
pub struct CommandMsg {
    /// The session of the state it answers ([`crate::StateMsg::session`]).
    pub session: u64,
    /// The state tick this command answers; the bridge applies it in the step that follows.
    pub tick: u64,
    /// [`CommandKind`].
    pub kind: u32,
    /// [`Mode`] of the supervisor.
    pub mode: u32,
    /// Bit i set: joint i+1 was limited by the safety gate this tick.
    pub gated_joints: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Velocities (rad/s) or torques (Nm) per `kind`.
    pub values: [f64; NJ],
}

impl CommandMsg {
    /// A trajectory-mode joint-velocity command for tick `tick` of session 0 (no joint gated).
    pub fn velocity(tick: u64, values: [f64; NJ]) -> CommandMsg {
        CommandMsg {
            session: 0,
            tick,
            kind: CommandKind::Velocity as u32,
            mode: Mode::Trajectory as u32,
            gated_joints: 0,
            reserved: 0,
            values,
        }
    }

    /// The interface.
    pub fn command_kind(&self) -> Result<CommandKind, MsgError> {
        decode("command", "kind", self.kind, CommandKind::from_code)
    }

    /// Checks codes and finiteness (the bridge checks the ranges against the robot's limits).
    pub fn validate(&self) -> Result<(), MsgError> {
        self.command_kind()?;
        decode("command", "mode", self.mode, Mode::from_code)?;
        crate::validate::check_tick("command", "tick", self.tick)?;
        check_finite("command", "values", &self.values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_validation() {
        let mut c = CommandMsg {
            session: 0,
            tick: 1,
            kind: 0,
            mode: 0,
            gated_joints: 0,
            reserved: 0,
            values: [0.0; NJ],
        };
        assert!(c.validate().is_ok());
        c.values[6] = f64::NAN;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "command.values[7]: NaN is not a finite number"
        );
        c.values[6] = 0.0;
        c.kind = 2;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "command.kind: unknown code 2"
        );
        c.kind = 1;
        c.mode = 5;
        assert!(c.validate().is_err());
    }
}
