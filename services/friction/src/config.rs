//! `[friction]`: the filter window, the torque filter, the velocity bins and the statistics
//! period.

use serde::{Deserialize, Serialize};
use unstuck_msgs::MAX_VELOCITY_BINS;

use crate::savgol::MAX_HALF_WINDOW;

/// How τ_applied enters eq. (24).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TorqueFilter {
    /// Smoothed with the same window as the positions (the Savitzky–Golay value kernel), so that
    /// both sides of the dynamics equation are seen through the same low-pass: τ̂ estimates the
    /// friction averaged over the window, and the tick-to-tick sensor and controller noise in the
    /// torques is averaged out with the noise that q̈ loses.
    Savgol,
    /// The torques of the centre tick as measured (the paper's eq. (24) per sample): the estimate
    /// carries the full τ̂_ext noise and the controller's tick-to-tick torque noise.
    Raw,
}

/// Default bin edges (rad/s): symmetric over ±0.5 rad/s, finer towards zero, one bin ±5 mrad/s
/// around zero.
pub const DEFAULT_BIN_EDGES: [f64; 16] = [
    -0.5, -0.3, -0.2, -0.1, -0.05, -0.02, -0.01, -0.005, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3,
    0.5,
];

/// `[friction]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrictionConfig {
    /// Half-width m of the Savitzky–Golay window (ticks), [2, 50]: q̇ and q̈ come from a cubic
    /// fit over 2m + 1 measured positions, and the estimate for tick k − m is published when
    /// state k arrives.
    pub window: usize,
    /// How τ_applied is filtered: `"savgol"` (same window as the positions) or `"raw"`.
    pub torque_filter: TorqueFilter,
    /// Joint-velocity bin edges (rad/s), strictly increasing, 2 to 33 of them (at most 32 bins).
    /// Samples outside [first, last] are counted apart, in no bin.
    pub bin_edges: Vec<f64>,
    /// Statistics are published every `stats_period` seconds of state time (ticks), [0.001,
    /// 3600] s, and at the end of the run.
    pub stats_period: f64,
    /// The bins inside [−near_zero, near_zero] (rad/s) are "near zero velocity" in the
    /// dispersion summary, (0, 10].
    pub near_zero: f64,
    /// Also put samples taken while the robot holds (Idle, Reflex, SafeStop) into the statistics;
    /// by default only samples in Move (applying commands) count, so the statistics describe the
    /// motion and not how long the stack took to start.
    pub include_idle: bool,
}

impl Default for FrictionConfig {
    fn default() -> Self {
        FrictionConfig {
            window: 20,
            torque_filter: TorqueFilter::Savgol,
            bin_edges: DEFAULT_BIN_EDGES.to_vec(),
            stats_period: 0.5,
            near_zero: 0.02,
            include_idle: false,
        }
    }
}

impl FrictionConfig {
    /// Checks every field; the error names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        if !(2..=MAX_HALF_WINDOW).contains(&self.window) {
            return Err(format!(
                "window = {} ticks is outside [2, {MAX_HALF_WINDOW}] ticks",
                self.window
            ));
        }
        let n = self.bin_edges.len();
        if !(2..=MAX_VELOCITY_BINS + 1).contains(&n) {
            return Err(format!(
                "bin_edges has {n} edges: expected 2 to {} (at most {MAX_VELOCITY_BINS} bins)",
                MAX_VELOCITY_BINS + 1
            ));
        }
        for (i, e) in self.bin_edges.iter().enumerate() {
            if !e.is_finite() || e.abs() > 100.0 {
                return Err(format!(
                    "bin_edges[{i}] = {e} rad/s is outside [-100, 100] rad/s"
                ));
            }
            if i > 0 && !(*e > self.bin_edges[i - 1]) {
                return Err(format!(
                    "bin_edges[{i}] = {e} rad/s must be greater than bin_edges[{}] = {} rad/s \
                     (edges strictly increasing)",
                    i - 1,
                    self.bin_edges[i - 1]
                ));
            }
        }
        if !(self.stats_period >= 0.001 && self.stats_period <= 3600.0) {
            return Err(format!(
                "stats_period = {} s is outside [0.001, 3600] s",
                self.stats_period
            ));
        }
        if !(self.near_zero > 0.0 && self.near_zero <= 10.0) {
            return Err(format!(
                "near_zero = {} rad/s is outside (0, 10] rad/s",
                self.near_zero
            ));
        }
        Ok(())
    }

    /// The statistics period in ticks (≥ 1).
    pub fn stats_period_ticks(&self) -> u64 {
        ((self.stats_period / unstuck_msgs::TICK).round() as u64).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = FrictionConfig::default();
        c.validate().expect("default valid");
        let text = unstuck_runtime::config::default_section_toml::<FrictionConfig>("friction");
        let f = unstuck_runtime::ConfigFile::parse(&text, None).expect("parses");
        let back: FrictionConfig = f.section("friction").expect("section");
        assert_eq!(back, c);
        assert_eq!(c.stats_period_ticks(), 500);
    }

    #[test]
    fn errors_name_the_field_and_range() {
        let bad = |c: FrictionConfig| c.validate().unwrap_err();
        let e = bad(FrictionConfig {
            window: 1,
            ..Default::default()
        });
        assert_eq!(e, "window = 1 ticks is outside [2, 50] ticks");
        let e = bad(FrictionConfig {
            bin_edges: vec![0.0],
            ..Default::default()
        });
        assert!(e.starts_with("bin_edges has 1 edges"), "{e}");
        let e = bad(FrictionConfig {
            bin_edges: vec![0.0; 40],
            ..Default::default()
        });
        assert!(e.contains("at most 32 bins"), "{e}");
        let e = bad(FrictionConfig {
            bin_edges: vec![-0.1, 0.1, 0.1],
            ..Default::default()
        });
        assert!(
            e.starts_with("bin_edges[2] = 0.1 rad/s must be greater"),
            "{e}"
        );
        let e = bad(FrictionConfig {
            bin_edges: vec![-0.1, f64::NAN],
            ..Default::default()
        });
        assert!(e.starts_with("bin_edges[1] = NaN"), "{e}");
        let e = bad(FrictionConfig {
            stats_period: 0.0,
            ..Default::default()
        });
        assert_eq!(e, "stats_period = 0 s is outside [0.001, 3600] s");
        let e = bad(FrictionConfig {
            near_zero: f64::NAN,
            ..Default::default()
        });
        assert!(e.starts_with("near_zero = NaN"), "{e}");
    }

    #[test]
    fn unknown_fields_and_filters_are_errors() {
        let f = unstuck_runtime::ConfigFile::parse("[friction]\nwindw = 3\n", None).expect("top");
        let e = f.section::<FrictionConfig>("friction").unwrap_err();
        assert!(e.to_string().contains("unknown field `windw`"), "{e}");
        let f = unstuck_runtime::ConfigFile::parse("[friction]\ntorque_filter = \"lp\"\n", None)
            .expect("top");
        assert!(f.section::<FrictionConfig>("friction").is_err());
        let f = unstuck_runtime::ConfigFile::parse("[friction]\ntorque_filter = \"raw\"\n", None)
            .expect("top");
        let c: FrictionConfig = f.section("friction").expect("raw");
        assert_eq!(c.torque_filter, TorqueFilter::Raw);
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack] and [friction], each validated): never a panic, a refusal names the
        // field or the line, and what is accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, StackSection};
        let render = |(stack, c): &(StackSection, FrictionConfig)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("friction", c)
            )
        };
        let base = render(&(StackSection::default(), FrictionConfig::default()));
        let parse = |t: &str| {
            parse_config::<FrictionConfig>(t, "friction", FrictionConfig::validate)
                .map_err(|e| e.to_string())
        };
        let tally =
            unstuck_testkit::fuzz::check_parser("[friction]", &base, 5, 3000, parse, render);
        eprintln!("friction: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
