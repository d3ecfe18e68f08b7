//! `bridge_event`: what happened to the robot, beyond the state stream.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::decode;
use crate::{MsgError, Text};

codes! {
    /// Kinds of bridge events.
    pub enum BridgeEventKind {
        /// The clock started.
        Started = 0,
        /// Commands stopped arriving (20 ticks in a row in realtime): the robot decelerates to rest
        /// within its acceleration and jerk limits and holds.
        SafeStop = 1,
        /// Commands arrive again after a safe stop: the bridge applies them again.
        Resumed = 2,
        /// The robot refused a command (a libfranka reflex) and stopped; `detail` says why.
        Reflex = 3,
        /// Lockstep: a participant did not answer within the timeout; the run stops.
        LockstepTimeout = 4,
        /// The bridge reached its configured end (`max_ticks`) and stopped the clock.
        Finished = 5,
        /// A message from another process was refused (bad values, stale tick); `detail` says
        /// which.
        BadInput = 6,
    }
}

/// One bridge event.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::BridgeEvent")]
pub struct BridgeEvent {
    /// Tick at which it happened.
    pub tick: u64,
    /// [`BridgeEventKind`].
    pub kind: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Count of this kind since start, this one included.
    pub count: u64,
    /// Details, in words.
    pub detail: Text,
}

impl BridgeEvent {
    /// The kind.
    pub fn event_kind(&self) -> Result<BridgeEventKind, MsgError> {
        decode(
            "bridge_event",
            "kind",
            self.kind,
            BridgeEventKind::from_code,
        )
    }
}

/// Statistics of a run that the bridge keeps over every tick (it sees them all, so nothing is
/// lost to a slow observer): published with [`BridgeEventKind::Finished`], on a safe stop and
/// on request of the launcher, and at least once a second.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::RunReport")]
pub struct RunReport {
    /// Tick of the last state published.
    pub tick: u64,
    /// Ticks stepped.
    pub ticks: u64,
    /// Measured joint positions at the last tick (rad).
    pub final_q: [f64; crate::NJ],
    /// Largest measured |q̇ᵢ| (rad/s).
    pub max_abs_dq: [f64; crate::NJ],
    /// Ticks at which a measured q or q̇ was outside the robot's limits.
    pub limit_violations: u64,
    /// Ticks inside the exposure window (the motion's interior, from the bridge config).
    pub window_ticks: u64,
    /// Ticks inside the window at which |q̇ᵢ| < 0.01 rad/s, per joint.
    pub still_ticks: [u64; crate::NJ],
    /// Commands missing at their deadline (realtime), since start.
    pub missed_commands: u64,
    /// Safe stops since start.
    pub safe_stops: u64,
    /// Reflexes (refused commands) since start.
    pub reflexes: u64,
    /// Commands refused by validation (NaN, stale tick, bad code).
    pub bad_commands: u64,
    /// Velocity commands the bridge changed to keep them within the q̈ and jerk limits
    /// relative to what the robot last applied (`limit_rate`, libfranka's rate limiter).
    pub rate_limited_commands: u64,
    /// Velocity-interface ticks and torque-interface ticks applied.
    pub velocity_ticks: u64,
    /// Torque-interface ticks applied.
    pub torque_ticks: u64,
    /// Latency from publishing a state to receiving its command, realtime (µs): p50.
    pub latency_p50_us: f64,
    /// Latency p99 (µs).
    pub latency_p99_us: f64,
    /// Latency max (µs).
    pub latency_max_us: f64,
    /// 1 once the bridge has finished (the last report of the run).
    pub finished: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl RunReport {
    /// The report of tick `tick` of a run that has done nothing yet: every count and statistic
    /// zero, not finished.
    pub fn zeroed(tick: u64) -> Self {
        RunReport {
            tick,
            ticks: 0,
            final_q: [0.0; crate::NJ],
            max_abs_dq: [0.0; crate::NJ],
            limit_violations: 0,
            window_ticks: 0,
            still_ticks: [0; crate::NJ],
            missed_commands: 0,
            safe_stops: 0,
            reflexes: 0,
            bad_commands: 0,
            rate_limited_commands: 0,
            velocity_ticks: 0,
            torque_ticks: 0,
            latency_p50_us: 0.0,
            latency_p99_us: 0.0,
            latency_max_us: 0.0,
            finished: 0,
            reserved: 0,
        }
    }
}
