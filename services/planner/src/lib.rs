//! The MPC planner (filled in by the planner work).
