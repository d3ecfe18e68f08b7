//! The MPC plan type (filled in by the planner work).
