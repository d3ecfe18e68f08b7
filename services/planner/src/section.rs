//! The `[planner]` section of the stack's config file, read by the `unstuck-planner` process:
//! [`PlannerConfig`] itself (one type, one set of defaults). This module adds what the process
//! checks beyond the solver's needs and its tick counts.

use unstuck_model::Limits;
use unstuck_msgs::TICK;

use crate::config::PlannerConfig;

/// Largest velocity margin, as a fraction of the joint's `q̇_max`: the planning bound
/// `q̇_max − dq_margin` must keep at least a quarter of the datasheet limit.
pub const MAX_MARGIN_FRACTION: f64 = 0.75;

/// Whether `x` is a whole number ≥ 1 of ticks.
fn whole_ticks(x: f64) -> bool {
    let n = x / TICK;
    x.is_finite() && n >= 1.0 - 1e-9 && (n - n.round()).abs() < 1e-6
}

impl PlannerConfig {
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

    /// Checks every field as the process does (the solver's [`PlannerConfig::check`] and the
    /// process's own ranges); the message names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_with(&Limits::panda())
    }

    /// [`PlannerConfig::validate`] against given robot limits.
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
        self.check(limits)
            .map_err(|e| format!("{} = {} is outside {}", e.field, e.value, e.range))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::InitialStateMode;
    use unstuck_model::NJ;

    #[test]
    fn default_is_valid_and_round_trips() {
        let d = PlannerConfig::default();
        d.validate().expect("default valid");
        assert_eq!(d.delay_ticks(), 20);
        assert_eq!(d.metaperiod_ticks(), 100);
        let text = toml::to_string(&d).expect("toml");
        let back: PlannerConfig = toml::from_str(&text).expect("parses");
        assert_eq!(back, d);
        let e = toml::from_str::<PlannerConfig>("delai = 0.01").unwrap_err();
        assert!(e.to_string().contains("unknown field `delai`"), "{e}");
        let p: PlannerConfig = toml::from_str("initial_state = \"open\"").expect("open");
        assert_eq!(p.initial_state, InitialStateMode::Open);
    }

    #[test]
    fn every_field_is_checked_by_name() {
        let bad = |f: &dyn Fn(&mut PlannerConfig), field: &str| {
            let mut s = PlannerConfig::default();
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
        let s = PlannerConfig {
            metaperiod: 0.001,
            delay: 0.001,
            ..PlannerConfig::default()
        };
        s.validate().expect("a replan on every state");
        assert!(s.every_tick());
        assert_eq!((s.metaperiod_ticks(), s.delay_ticks()), (1, 1));
        assert_eq!(s.delay, 0.001);
        // δ = metaperiod at any metaperiod; the library config keeps the real δ.
        let s = PlannerConfig {
            delay: 0.1,
            ..PlannerConfig::default()
        };
        s.validate().expect("delay = metaperiod");
        assert_eq!(s.delay, 0.1);
        assert!(!s.every_tick());
        let e = PlannerConfig {
            metaperiod: 0.001,
            delay: 0.002,
            ..PlannerConfig::default()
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
        let mut s = PlannerConfig::default();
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
        let render = |(stack, c): &(StackSection, PlannerConfig)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("planner", c)
            )
        };
        let base = render(&(StackSection::default(), PlannerConfig::default()));
        let parse = |t: &str| {
            parse_config::<PlannerConfig>(t, "planner", PlannerConfig::validate)
                .map_err(|e| e.to_string())
        };
        let tally = unstuck_testkit::fuzz::check_parser("[planner]", &base, 3, 3000, parse, render);
        eprintln!("planner: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
