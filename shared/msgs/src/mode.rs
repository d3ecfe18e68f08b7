//! `mode`: the supervisor's mode switches (Algorithm 1).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::decode;
use crate::MsgError;

codes! {
    /// The supervisor's mode.
    pub enum Mode {
        /// Trajectory following: the shaper's velocity reference (Algorithm 1, line 4).
        Trajectory = 0,
        /// Admittance (HRI): τ_mot = τ_ext through the torque interface (line 2, eq. 21).
        Admittance = 1,
    }
}

impl Mode {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Trajectory => "trajectory",
            Mode::Admittance => "admittance",
        }
    }
}

codes! {
    /// Why the mode changed.
    pub enum ModeReason {
        /// The sensed external torque crossed its threshold for the dwell time.
        ExternalTorque = 0,
        /// An operator asked for it.
        OperatorRequest = 1,
    }
}

/// One mode switch.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::ModeEvent")]
pub struct ModeEvent {
    /// State tick at which the new mode takes effect.
    pub tick: u64,
    /// New [`Mode`].
    pub mode: u32,
    /// Previous [`Mode`].
    pub previous: u32,
    /// [`ModeReason`].
    pub reason: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Largest |τ_h,i| at the switch (Nm): the person's torque, τ_ext less the supervisor's
    /// offset estimate (ARCHITECTURE §6.1; the raw τ_ext with `offset_estimate = false`).
    pub tau_ext_max: f64,
    /// Switches since start, this one included.
    pub switches: u64,
}

impl ModeEvent {
    /// Checks the codes.
    pub fn validate(&self) -> Result<(Mode, Mode, ModeReason), MsgError> {
        crate::validate::check_tick("mode", "tick", self.tick)?;
        Ok((
            decode("mode", "mode", self.mode, Mode::from_code)?,
            decode("mode", "previous", self.previous, Mode::from_code)?,
            decode("mode", "reason", self.reason, ModeReason::from_code)?,
        ))
    }
}

/// An operator's request to switch mode (`unstuck mode admittance|trajectory`), published on
/// `mode_request`; the supervisor answers with a [`ModeEvent`] when it switches.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::ModeRequest")]
pub struct ModeRequest {
    /// Client-chosen id (non-zero).
    pub id: u64,
    /// Requested [`Mode`].
    pub mode: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl ModeRequest {
    /// Checks the id and the mode code.
    pub fn validate(&self) -> Result<Mode, MsgError> {
        if self.id == 0 {
            return Err(MsgError::Invalid {
                msg: "mode_request",
                field: "id",
                detail: "must be non-zero".into(),
            });
        }
        decode("mode_request", "mode", self.mode, Mode::from_code)
    }
}
