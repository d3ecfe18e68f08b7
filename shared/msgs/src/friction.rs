//! `friction` and `friction_stats`: the online friction estimate (eq. 24) and its dispersion per
//! joint-velocity bin (the paper's Fig. 8).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::NJ;

/// Largest number of velocity bins a statistics message carries.
pub const MAX_VELOCITY_BINS: usize = 32;

/// One tick's friction estimate.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::FrictionMsg")]
pub struct FrictionMsg {
    /// State tick of the estimate.
    pub tick: u64,
    /// τ̂_fric per joint (Nm), eq. (24).
    pub tau_fric: [f64; NJ],
    /// Filtered joint velocity used (rad/s).
    pub dq: [f64; NJ],
    /// Filtered joint acceleration used (rad/s²).
    pub ddq: [f64; NJ],
}

/// Per-joint statistics of τ̂_fric in bins of joint velocity.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::FrictionStatsMsg")]
pub struct FrictionStatsMsg {
    /// State tick of the statistics.
    pub tick: u64,
    /// Bins in use (≤ [`MAX_VELOCITY_BINS`]).
    pub bins: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Bin edges (rad/s), `bins + 1` used.
    pub edges: [f64; MAX_VELOCITY_BINS + 1],
    /// Samples per joint and bin.
    pub count: [[u64; MAX_VELOCITY_BINS]; NJ],
    /// Mean τ̂_fric per joint and bin (Nm).
    pub mean: [[f64; MAX_VELOCITY_BINS]; NJ],
    /// Standard deviation of τ̂_fric per joint and bin (Nm).
    pub std: [[f64; MAX_VELOCITY_BINS]; NJ],
}
