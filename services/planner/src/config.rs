//! [`PlannerConfig`]: every choice of the planner that is not fixed by ARCHITECTURE §4.1, for the
//! library and the process alike.

use serde::{Deserialize, Serialize};
use unstuck_model::{Limits, NJ};

/// The MPC weights fixed by ARCHITECTURE §4.1 / paper Sec. III-A: `Q̃ = diag(0, 1, 1)`, `R = r I`.
pub const R_WEIGHT: f64 = 0.001;

/// How the initial state of a replan is estimated (ARCHITECTURE §4.5, paper Sec. II-B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialStateMode {
    /// Measured `q` at `t_s`, carried to `t_k` with the plan in force; `q̇`, `q̈` from the plan
    /// in force at `t_k`. The default.
    #[default]
    Closed,
    /// The plan in force evaluated at `t_k` (the paper's earlier open-loop variant).
    Open,
}

/// What a closed-loop replan does with the goal when the arm is off the plan in force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalUpdate {
    /// The goal configuration stays as given: the MPC undoes every deviation, null-space
    /// displacement included (the paper's closed loop).
    Fixed,
    /// The goal moves along the self-motion manifold of its end-effector pose: to the
    /// configuration with the goal's pose nearest to the goal shifted by the measured deviation
    /// (`Panda::project_to_pose`). The MPC then keeps the null-space displacement and corrects
    /// only what moves the end effector; the final pose stays exact. The default.
    #[default]
    SelfMotion,
}

impl GoalUpdate {
    /// The name in config and scenario files.
    pub fn as_str(self) -> &'static str {
        match self {
            GoalUpdate::Fixed => "fixed",
            GoalUpdate::SelfMotion => "self-motion",
        }
    }
}

/// Which QP solver plans (the same problem, the same optimum; see the crate README, "Solvers").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverKind {
    /// The structure-exploiting dual active-set solver (condensed, warm-started). The default.
    #[default]
    ActiveSet,
    /// Clarabel's interior-point method on the sparse form: the reference.
    Clarabel,
}

impl SolverKind {
    /// Every solver, default first.
    pub const ALL: [SolverKind; 2] = [SolverKind::ActiveSet, SolverKind::Clarabel];

    /// The name in config files, on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            SolverKind::ActiveSet => "active-set",
            SolverKind::Clarabel => "clarabel",
        }
    }

    /// Parses a name given by [`SolverKind::as_str`]; the error names the accepted ones.
    pub fn parse(name: &str) -> Result<SolverKind, String> {
        SolverKind::ALL
            .into_iter()
            .find(|k| k.as_str() == name)
            .ok_or_else(|| format!("solver = {name:?} must be \"active-set\" or \"clarabel\""))
    }
}

impl std::fmt::Display for SolverKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The planner's settings: the library's ([`crate::Planner`], [`crate::Mpc`]) and the
/// `unstuck-planner` process's `[planner]` section alike, with one set of defaults, the ones in effect in runs. Every field has a default; unknown
/// fields are an error; see the crate README for each choice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Replanning period (s), a whole number of 1 ms ticks. Default 0.1 (ARCHITECTURE §3.1).
    pub metaperiod: f64,
    /// Planning delay δ (s), a whole number of 1 ms ticks in [0.001, metaperiod]: the state is
    /// read at `t_s = t_k − δ`. Default 0.02 (one 7-joint replan measured p99 11.5 ms on the
    /// loaded 2-core machine with Clarabel; a shorter δ would miss deadlines in realtime).
    /// `metaperiod = delay = 0.001` replans on every state: the plan answering state `k` deploys
    /// at tick `k + 1`.
    pub delay: f64,
    /// No replan is started when `T_F − t_k` is below this (s); the plan in force then runs
    /// out. Default 0.05 s, i.e. `h ≥ 2 ms`.
    pub min_remaining: f64,
    /// Per-joint reduction of the planning velocity bound (rad/s): the largest null-space
    /// velocity the shaper may add (`α`, since `q̇_nsu` is a unit vector, eq. 18), set by the
    /// launcher; 0 when null space is off. Each in [0, 0.75·q̇_max].
    pub dq_margin: [f64; NJ],
    /// Fraction of the datasheet acceleration limit used for planning, in (0, 1]. Default 1.
    pub ddq_scale: f64,
    /// Fraction of the datasheet jerk limit used for planning, in (0, 1]. Default 1.
    pub jerk_scale: f64,
    /// How the initial state of each replan is estimated: `"closed"` (measured q carried over
    /// δ, default) or `"open"` (the plan in force).
    pub initial_state: InitialStateMode,
    /// What a closed-loop replan does with the goal (needs [`crate::Mpc::with_kinematics`]):
    /// `"self-motion"` (default: the goal moves along the self-motion manifold of its pose, so
    /// the null-space motion is not undone) or `"fixed"` (the paper).
    pub goal_update: GoalUpdate,
    /// The QP solver: `"active-set"` (default) or `"clarabel"` (the reference).
    pub solver: SolverKind,
    /// Iteration limit per joint QP: Clarabel's interior-point iterations, or the active-set
    /// solver's constraint additions and removals, ≥ 1. Past it the solve is a `Solver` failure.
    pub max_iter: u32,
    /// A measured state is "at rest" when every `|q̇ᵢ|` is below this (rad/s); the first plan
    /// after a goal or an intervention then starts from `q̇ = 0` instead of the sensor noise.
    /// In [0, 0.1]; default 0.005 (10× the simulator's velocity noise).
    pub rest_speed: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            metaperiod: 0.1,
            delay: 0.02,
            min_remaining: 0.05,
            dq_margin: [0.0; NJ],
            ddq_scale: 1.0,
            jerk_scale: 1.0,
            initial_state: InitialStateMode::Closed,
            goal_update: GoalUpdate::SelfMotion,
            solver: SolverKind::ActiveSet,
            max_iter: 100,
            rest_speed: 0.005,
        }
    }
}

/// A config field outside its accepted range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("planner config `{field}` = {value} is outside {range}")]
pub struct ConfigError {
    /// Field name (with `[i]` for a per-joint field, 0-based as in the TOML array).
    pub field: String,
    /// The value.
    pub value: f64,
    /// Accepted range, human readable.
    pub range: String,
}

impl PlannerConfig {
    /// The default config with the velocity margin of a null-space amplitude `alpha` (rad/s)
    /// on every joint.
    pub fn with_nullspace_alpha(alpha: f64) -> Self {
        PlannerConfig {
            dq_margin: [alpha; NJ],
            ..Self::default()
        }
    }

    /// The checks the solver itself needs ([`crate::Planner::new`] makes them): every field in
    /// its range, the margins below the velocity limits. The process checks more
    /// ([`PlannerConfig::validate`]: whole ticks, margins that leave a quarter of q̇_max).
    pub fn check(&self, limits: &Limits) -> Result<(), ConfigError> {
        let err = |field: &str, value: f64, range: &str| ConfigError {
            field: field.to_string(),
            value,
            range: range.to_string(),
        };
        if !(self.metaperiod.is_finite() && self.metaperiod > 0.0) {
            return Err(err("metaperiod", self.metaperiod, "(0, inf) s"));
        }
        if !(self.delay.is_finite() && self.delay >= 0.0 && self.delay <= self.metaperiod) {
            return Err(err("delay", self.delay, "[0, metaperiod] s"));
        }
        let min_rem = unstuck_trajectory::HORIZON as f64 * crate::MIN_STEP;
        if !(self.min_remaining.is_finite() && self.min_remaining >= min_rem) {
            return Err(err(
                "min_remaining",
                self.min_remaining,
                &format!("[{min_rem}, inf) s (h >= {} s)", crate::MIN_STEP),
            ));
        }
        for (i, (&m, &dq)) in self.dq_margin.iter().zip(&limits.dq_max).enumerate() {
            if !(m.is_finite() && m >= 0.0 && m < dq) {
                return Err(err(
                    &format!("dq_margin[{i}]"),
                    m,
                    &format!("[0, {dq}) rad/s (joint {} velocity limit)", i + 1),
                ));
            }
        }
        for (field, v) in [
            ("ddq_scale", self.ddq_scale),
            ("jerk_scale", self.jerk_scale),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(err(field, v, "(0, 1]"));
            }
        }
        if self.max_iter == 0 {
            return Err(err("max_iter", 0.0, "[1, 2^32)"));
        }
        Ok(())
    }
}
