//! [`PlannerSection`]: the `[planner]` section of the stack's config file, read by the
//! `unstuck-planner` process. It holds every [`PlannerConfig`] field (with the service's own
//! defaults) and the few settings of the service itself.

use serde::{Deserialize, Serialize};
use unstuck_model::{Limits, NJ};
use unstuck_msgs::TICK;

use crate::config::{GoalUpdate, InitialStateMode, PlannerConfig, SolverKind};

/// Largest velocity margin, as a fraction of the joint's `q̇_max`: the planning bound
/// `q̇_max − dq_margin` must keep at least a quarter of the datasheet limit.
pub const MAX_MARGIN_FRACTION: f64 = 0.75;

/// `[planner]`. Every field has a default; unknown fields are an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerSection {
    /// Replanning period (s), a whole number of 1 ms ticks. Default 0.1 (ARCHITECTURE §3.1).
    pub metaperiod: f64,
    /// Planning delay δ (s), a whole number of 1 ms ticks in [0.001, metaperiod]: the state is
    /// read at `t_s = t_k − δ`. Default 0.02 (one 7-joint replan measured p99 11.5 ms on the
    /// loaded 2-core machine; the library's 0.01 would miss deadlines in realtime).
    /// `metaperiod = delay = 0.001` replans on every state: the plan answering state `k` deploys
    /// at tick `k + 1`.
    pub delay: f64,
    /// No replan starts when `T_F − t_k` is below this (s). Default 0.05.
    pub min_remaining: f64,
    /// Per-joint reduction of the planning velocity bound (rad/s): the shaper's null-space
    /// amplitude α (eq. 18), set by the launcher. Each in [0, 0.75·q̇_max].
    pub dq_margin: [f64; NJ],
    /// Fraction of the datasheet acceleration limit used for planning, in (0, 1].
    pub ddq_scale: f64,
    /// Fraction of the datasheet jerk limit used for planning, in (0, 1].
    pub jerk_scale: f64,
    /// `"closed"` (measured q carried over δ, default) or `"open"` (the plan in force).
    pub initial_state: InitialStateMode,
    /// `"self-motion"` (default: a closed-loop replan moves the goal along the self-motion
    /// manifold of its pose, so the null-space motion is not undone) or `"fixed"` (the paper).
    pub goal_update: GoalUpdate,
    /// `"active-set"` (default) or `"clarabel"` (the reference).
    pub solver: SolverKind,
    /// Iteration limit per joint QP (Clarabel: interior-point iterations; active set: constraint
    /// additions and removals), ≥ 1.
    pub max_iter: u32,
    /// A measured state is "at rest" when every `|q̇ᵢ|` is below this (rad/s); the first plan
    /// after a goal or an intervention then starts from `q̇ = 0` instead of the sensor noise.
    /// In [0, 0.1]; default 0.005 (10× the simulator's velocity noise).
    pub rest_speed: f64,
}

impl Default for PlannerSection {
    fn default() -> Self {
        let lib = PlannerConfig::default();
        PlannerSection {
            metaperiod: lib.metaperiod,
            delay: 0.02,
            min_remaining: lib.min_remaining,
            dq_margin: lib.dq_margin,
            ddq_scale: lib.ddq_scale,
            jerk_scale: lib.jerk_scale,
            initial_state: lib.initial_state,
            goal_update: lib.goal_update,
            solver: lib.solver,
            max_iter: lib.max_iter,
            rest_speed: 0.005,
        }
    }
}

/// Whether `x` is a whole number ≥ 1 of ticks.
fn whole_ticks(x: f64) -> bool {
    let n = x / TICK;
    x.is_finite() && n >= 1.0 - 1e-9 && (n - n.round()).abs() < 1e-6
}

impl PlannerSection {
    /// The library config.
    pub fn planner_config(&self) -> PlannerConfig {
        PlannerConfig {
            metaperiod: self.metaperiod,
            delay: self.delay,
            min_remaining: self.min_remaining,
            dq_margin: self.dq_margin,
            ddq_scale: self.ddq_scale,
            jerk_scale: self.jerk_scale,
            initial_state: self.initial_state,
            goal_update: self.goal_update,
            solver: self.solver,
            max_iter: self.max_iter,
        }
    }

    /// Whether the planner replans on every state (`metaperiod` of one tick).
    pub fn every_tick(&self) -> bool {
        self.metaperiod_ticks() == 1
    }

    /// Metaperiod in ticks.
    pub fn metaperiod_ticks(&self) -> u32 {
        (self.metaperiod / TICK).round() as u32
    }

    /// Planning delay in ticks.
    pub fn delay_ticks(&self) -> u32 {
        (self.delay / TICK).round() as u32
    }

    /// Checks every field; the message names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_with(&Limits::panda())
    }

    /// [`PlannerSection::validate`] against given robot limits.
    pub fn validate_with(&self, limits: &Limits) -> Result<(), String> {
        if !(whole_ticks(self.metaperiod) && self.metaperiod <= 10.0) {
            return Err(format!(
                "metaperiod = {} s must be a whole number of 1 ms ticks in [0.001, 10] s",
                self.metaperiod
            ));
        }
        // δ = metaperiod is fine (each replan reads the state its predecessor deploys at);
        // compared in ticks, so that 0.003 vs 0.003 is not decided by rounding.
        if !(whole_ticks(self.delay) && self.delay_ticks() <= self.metaperiod_ticks()) {
            return Err(format!(
                "delay = {} s must be a whole number of 1 ms ticks in [0.001, metaperiod = {}] s",
                self.delay, self.metaperiod
            ));
        }
        for (i, (&m, &dq)) in self.dq_margin.iter().zip(&limits.dq_max).enumerate() {
            let max = MAX_MARGIN_FRACTION * dq;
            if !(m.is_finite() && m >= 0.0 && m <= max) {
                return Err(format!(
                    "dq_margin[{i}] = {m} rad/s is outside [0, {max:.4}] rad/s (at most \
                     {MAX_MARGIN_FRACTION} of joint {} velocity limit {dq} rad/s, so that the \
                     planning bound keeps a quarter of it)",
                    i + 1
                ));
            }
        }
        if !(self.rest_speed.is_finite() && self.rest_speed >= 0.0 && self.rest_speed <= 0.1) {
            return Err(format!(
                "rest_speed = {} rad/s is outside [0, 0.1] rad/s",
                self.rest_speed
            ));
        }
        self.planner_config()
            .validate(limits)
            .map_err(|e| format!("{} = {} is outside {}", e.field, e.value, e.range))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let d = PlannerSection::default();
        d.validate().expect("default valid");
        assert_eq!(d.delay_ticks(), 20);
        assert_eq!(d.metaperiod_ticks(), 100);
        let text = toml::to_string(&d).expect("toml");
        let back: PlannerSection = toml::from_str(&text).expect("parses");
        assert_eq!(back, d);
        let e = toml::from_str::<PlannerSection>("delai = 0.01").unwrap_err();
        assert!(e.to_string().contains("unknown field `delai`"), "{e}");
        let p: PlannerSection = toml::from_str("initial_state = \"open\"").expect("open");
        assert_eq!(p.initial_state, InitialStateMode::Open);
    }

    #[test]
    fn every_field_is_checked_by_name() {
        let bad = |f: &dyn Fn(&mut PlannerSection), field: &str| {
            let mut s = PlannerSection::default();
            f(&mut s);
            let e = s.validate().unwrap_err();
            assert!(e.starts_with(field), "{field}: {e}");
        };
        bad(&|s| s.metaperiod = 0.0, "metaperiod");
        bad(&|s| s.metaperiod = 0.1005, "metaperiod");
        bad(&|s| s.metaperiod = f64::NAN, "metaperiod");
        bad(&|s| s.delay = 0.0, "delay");
        bad(&|s| s.delay = 0.0105, "delay");
        bad(&|s| s.delay = 0.101, "delay");
        bad(
            &|s| {
                s.metaperiod = 0.001;
                s.delay = 0.002;
            },
            "delay",
        );
        bad(&|s| s.min_remaining = 0.001, "min_remaining");
        bad(&|s| s.dq_margin[2] = -0.1, "dq_margin[2]");
        bad(&|s| s.dq_margin[6] = f64::INFINITY, "dq_margin[6]");
        bad(&|s| s.ddq_scale = 1.5, "ddq_scale");
        bad(&|s| s.jerk_scale = 0.0, "jerk_scale");
        bad(&|s| s.max_iter = 0, "max_iter");
        bad(&|s| s.rest_speed = 1.0, "rest_speed");
    }

    #[test]
    fn one_tick_metaperiod_with_one_tick_delay_is_accepted() {
        let s = PlannerSection {
            metaperiod: 0.001,
            delay: 0.001,
            ..PlannerSection::default()
        };
        s.validate().expect("a replan on every state");
        assert!(s.every_tick());
        assert_eq!((s.metaperiod_ticks(), s.delay_ticks()), (1, 1));
        assert_eq!(s.planner_config().delay, 0.001);
        // δ = metaperiod at any metaperiod; the library config keeps the real δ.
        let s = PlannerSection {
            delay: 0.1,
            ..PlannerSection::default()
        };
        s.validate().expect("delay = metaperiod");
        assert_eq!(s.planner_config().delay, 0.1);
        assert!(!s.every_tick());
        let e = PlannerSection {
            metaperiod: 0.001,
            delay: 0.002,
            ..PlannerSection::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e,
            "delay = 0.002 s must be a whole number of 1 ms ticks in [0.001, metaperiod = 0.001] s"
        );
    }

    #[test]
    fn margin_that_leaves_almost_no_velocity_is_refused() {
        let lim = Limits::panda();
        let mut s = PlannerSection::default();
        // Joint 1: q̇_max 2.175 → at most 1.63125 rad/s of margin.
        s.dq_margin[0] = 0.75 * lim.dq_max[0];
        s.validate().expect("exactly the bound is accepted");
        s.dq_margin[0] = 2.1;
        let e = s.validate().unwrap_err();
        assert!(
            e.starts_with("dq_margin[0] = 2.1 rad/s is outside [0, 1.6312] rad/s"),
            "{e}"
        );
        s.dq_margin[0] = 3.0;
        assert!(s.validate().is_err());
        // The usual null-space amplitude is fine everywhere.
        s.dq_margin = [0.5; NJ];
        s.validate().expect("alpha 0.5");
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack] and [planner], each validated): never a panic, a refusal names the
        // field or the line, and what is accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, StackSection};
        let render = |(stack, c): &(StackSection, PlannerSection)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("planner", c)
            )
        };
        let base = render(&(StackSection::default(), PlannerSection::default()));
        let parse = |t: &str| {
            parse_config::<PlannerSection>(t, "planner", PlannerSection::validate)
                .map_err(|e| e.to_string())
        };
        let tally = unstuck_testkit::fuzz::check_parser("[planner]", &base, 3, 3000, parse, render);
        eprintln!("planner: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
