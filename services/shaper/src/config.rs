//! `[shaper]`: the null-space motion settings (eqs. 17–18).

use serde::{Deserialize, Serialize};
use unstuck_msgs::{NJ, TICK};

use crate::profile::SustainedSettings;

/// The arbitrary joint velocity q̇_a of eq. (17): `"auto"` or 7 numbers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "QaRaw", into = "QaRaw")]
pub enum Qa {
    /// 1 on the joints the goal's motion leaves still (|q_F − q_0| < [`STILL_JOINT`]), 0 on the
    /// others; all ones if none is still.
    Auto,
    /// Fixed values.
    Values([f64; NJ]),
}

/// A joint whose goal motion is below this (rad) counts as still for `qa = "auto"`.
pub const STILL_JOINT: f64 = 0.05;

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum QaRaw {
    Word(String),
    Numbers(Vec<f64>),
}

impl TryFrom<QaRaw> for Qa {
    type Error = String;
    fn try_from(raw: QaRaw) -> Result<Self, String> {
        match raw {
            QaRaw::Word(w) if w == "auto" => Ok(Qa::Auto),
            QaRaw::Word(w) => Err(format!("qa = {w:?}: expected \"auto\" or 7 numbers")),
            QaRaw::Numbers(v) => {
                let a: [f64; NJ] = v.as_slice().try_into().map_err(|_| {
                    format!("qa has {} numbers: expected \"auto\" or 7 numbers", v.len())
                })?;
                Ok(Qa::Values(a))
            }
        }
    }
}

impl From<Qa> for QaRaw {
    fn from(q: Qa) -> Self {
        match q {
            Qa::Auto => QaRaw::Word("auto".into()),
            Qa::Values(v) => QaRaw::Numbers(v.to_vec()),
        }
    }
}

/// How the unit null-space vector is scaled over a goal's motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NullspaceProfile {
    /// The paper's eq. (18): α sin(2π(t − t_start)/T), T = T_F − t_start by default.
    Paper,
    /// Planned from the MPC's plan to keep every movable joint above the stiction threshold
    /// (`crate::profile`): bounded acceleration and jerk per joint, few reversals, placed where
    /// they cost least, bounded excursion. The default.
    #[default]
    Sustained,
}

impl NullspaceProfile {
    /// The name in config and scenario files.
    pub fn as_str(self) -> &'static str {
        match self {
            NullspaceProfile::Paper => "paper",
            NullspaceProfile::Sustained => "sustained",
        }
    }
}

/// `[shaper]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShaperConfig {
    /// Add null-space motion (eq. 18) to the plan's velocity.
    pub nullspace: bool,
    /// Amplitude α of eq. (18) (rad/s), [0, 5].
    pub alpha: f64,
    /// Period between two samples of the null-space vector (s), a whole number of 1 ms ticks in
    /// [0.001, 1]. The vector is held between samples (the paper's Experiment 1 sweeps 1–10 ms).
    pub nullspace_period: f64,
    /// Period T of the sine of eq. (18) (s), (0, 3600]; absent: T_F − t_start of each goal, so
    /// the sine is 0 at both ends of the motion.
    pub sine_period: Option<f64>,
    /// q̇_a of eq. (17).
    pub qa: Qa,
    /// The scale of the null-space motion over time: `"paper"` (eq. 18) or `"sustained"`.
    pub nullspace_profile: NullspaceProfile,
    /// `"sustained"`: the speed every movable joint is kept at or above (rad/s), (0, 0.5]; a
    /// few times the stiction threshold (0.01 rad/s) so that tracking and noise stay above it.
    pub min_speed: f64,
    /// `"sustained"`: a joint whose |q̇_nsu,i| is at least this is kept moving, [0.01, 1).
    pub movable_component: f64,
    /// `"sustained"`: bound on the null-space coordinate |∫ s dt| (rad), (0, 3]: how far the
    /// configuration may wander along the self-motion manifold before a reversal (each
    /// reversal takes the joints through 0; 2 lets an 8 s hold and a 25–30 s slow motion run
    /// without one).
    pub excursion: f64,
    /// `"sustained"`: largest rate of the scale |ṡ| (rad/s²), (0, 50].
    pub max_scale_rate: f64,
    /// `"sustained"`: largest |s̈| (rad/s³), (0, 10000].
    pub max_scale_jerk: f64,
    /// `"sustained"`: largest acceleration of the null-space part of any joint, |q̇_nsu,i ṡ|
    /// (rad/s²), (0, 10]: what a hand on the arm feels of it (ARCHITECTURE §5.3).
    pub max_nullspace_accel: f64,
    /// `"sustained"`: largest jerk of the null-space part of any joint, |q̇_nsu,i s̈| (rad/s³),
    /// (0, 1000].
    pub max_nullspace_jerk: f64,
}

impl Default for ShaperConfig {
    fn default() -> Self {
        ShaperConfig {
            nullspace: true,
            alpha: 0.5,
            nullspace_period: 0.001,
            sine_period: None,
            qa: Qa::Auto,
            nullspace_profile: NullspaceProfile::Sustained,
            min_speed: 0.03,
            movable_component: 0.1,
            excursion: 2.0,
            max_scale_rate: 6.0,
            max_scale_jerk: 500.0,
            max_nullspace_accel: 0.5,
            max_nullspace_jerk: 10.0,
        }
    }
}

impl ShaperConfig {
    /// Checks every field; the error names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=5.0).contains(&self.alpha) {
            return Err(format!(
                "alpha = {} rad/s is outside [0, 5] rad/s",
                self.alpha
            ));
        }
        let p = self.nullspace_period;
        let ticks = p / TICK;
        if !(TICK - 1e-12..=1.0 + 1e-12).contains(&p) || (ticks - ticks.round()).abs() > 1e-6 {
            return Err(format!(
                "nullspace_period = {p} s must be a whole number of 1 ms ticks in [0.001, 1] s"
            ));
        }
        if let Some(t) = self.sine_period {
            if !(t > 0.0 && t <= 3600.0) {
                return Err(format!("sine_period = {t} s is outside (0, 3600] s"));
            }
        }
        if let Qa::Values(v) = &self.qa {
            if let Some(i) = v.iter().position(|x| !(x.is_finite() && x.abs() <= 1e3)) {
                return Err(format!(
                    "qa[{}] = {} is not a number in [-1000, 1000]",
                    i + 1,
                    v[i]
                ));
            }
            if v.iter().all(|&x| x == 0.0) {
                return Err("qa = all zeros: at least one entry must be non-zero".into());
            }
        }
        for (field, v, lo, closed_lo, hi, unit) in [
            ("min_speed", self.min_speed, 0.0, false, 0.5, " rad/s"),
            (
                "movable_component",
                self.movable_component,
                0.01,
                true,
                1.0,
                "",
            ),
            ("excursion", self.excursion, 0.0, false, 3.0, " rad"),
            (
                "max_scale_rate",
                self.max_scale_rate,
                0.0,
                false,
                50.0,
                " rad/s²",
            ),
            (
                "max_scale_jerk",
                self.max_scale_jerk,
                0.0,
                false,
                10000.0,
                " rad/s³",
            ),
            (
                "max_nullspace_accel",
                self.max_nullspace_accel,
                0.0,
                false,
                10.0,
                " rad/s²",
            ),
            (
                "max_nullspace_jerk",
                self.max_nullspace_jerk,
                0.0,
                false,
                1000.0,
                " rad/s³",
            ),
        ] {
            let above = if closed_lo { v >= lo } else { v > lo };
            let below = if field == "movable_component" {
                v < hi
            } else {
                v <= hi
            };
            if !(above && below) {
                let (l, r) = (
                    if closed_lo { "[" } else { "(" },
                    if field == "movable_component" {
                        ")"
                    } else {
                        "]"
                    },
                );
                return Err(format!(
                    "{field} = {v}{unit} is outside {l}{lo}, {hi}{r}{unit}"
                ));
            }
        }
        Ok(())
    }

    /// The `"sustained"` profile's settings.
    pub fn sustained(&self) -> SustainedSettings {
        SustainedSettings {
            alpha: self.alpha,
            min_speed: self.min_speed,
            movable: self.movable_component,
            excursion: self.excursion,
            accel: self.max_scale_rate,
            jerk: self.max_scale_jerk,
            joint_accel: self.max_nullspace_accel,
            joint_jerk: self.max_nullspace_jerk,
        }
    }

    /// `nullspace_period` in ticks (≥ 1).
    pub fn nullspace_period_ticks(&self) -> u64 {
        ((self.nullspace_period / TICK).round() as u64).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ShaperConfig, String> {
        toml::from_str::<ShaperConfig>(text).map_err(|e| e.message().to_string())
    }

    #[test]
    fn defaults_and_fields() {
        let c = parse("").expect("empty is default");
        assert_eq!(c, ShaperConfig::default());
        assert!(c.validate().is_ok());
        assert_eq!(c.nullspace_period_ticks(), 1);
        let c = parse("qa = [1, 0, 1, 0, 0, 0, 0]\nnullspace_period = 0.01\nsine_period = 2.0")
            .expect("valid");
        assert_eq!(c.qa, Qa::Values([1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(c.nullspace_period_ticks(), 10);
        assert!(c.validate().is_ok());
        let text = toml::to_string(&ShaperConfig::default()).expect("renders");
        assert!(text.contains("qa = \"auto\""), "{text}");
        assert_eq!(parse(&text).expect("round trip"), ShaperConfig::default());
    }

    #[test]
    fn errors_name_the_field() {
        assert!(parse("gain = 1")
            .unwrap_err()
            .contains("unknown field `gain`"));
        assert!(parse("qa = \"manual\"").unwrap_err().contains("qa"));
        assert!(parse("qa = [1, 2]")
            .unwrap_err()
            .contains("qa has 2 numbers"));
        let bad = |c: ShaperConfig, field: &str| {
            let e = c.validate().unwrap_err();
            assert!(e.contains(field), "{e}");
        };
        let d = ShaperConfig::default;
        bad(ShaperConfig { alpha: 6.0, ..d() }, "alpha");
        bad(
            ShaperConfig {
                alpha: f64::NAN,
                ..d()
            },
            "alpha",
        );
        bad(
            ShaperConfig {
                nullspace_period: 0.0015,
                ..d()
            },
            "nullspace_period",
        );
        bad(
            ShaperConfig {
                nullspace_period: 0.0,
                ..d()
            },
            "nullspace_period",
        );
        bad(
            ShaperConfig {
                sine_period: Some(-1.0),
                ..d()
            },
            "sine_period",
        );
        bad(
            ShaperConfig {
                qa: Qa::Values([0.0; NJ]),
                ..d()
            },
            "qa",
        );
        let mut v = [1.0; NJ];
        v[3] = f64::INFINITY;
        bad(
            ShaperConfig {
                qa: Qa::Values(v),
                ..d()
            },
            "qa[4]",
        );
        bad(
            ShaperConfig {
                min_speed: 0.0,
                ..d()
            },
            "min_speed = 0 rad/s is outside (0, 0.5]",
        );
        bad(
            ShaperConfig {
                movable_component: 1.0,
                ..d()
            },
            "movable_component = 1 is outside [0.01, 1)",
        );
        bad(
            ShaperConfig {
                excursion: f64::NAN,
                ..d()
            },
            "excursion",
        );
        bad(
            ShaperConfig {
                max_scale_rate: 51.0,
                ..d()
            },
            "max_scale_rate",
        );
        bad(
            ShaperConfig {
                max_scale_jerk: -1.0,
                ..d()
            },
            "max_scale_jerk",
        );
        bad(
            ShaperConfig {
                max_nullspace_accel: 0.0,
                ..d()
            },
            "max_nullspace_accel = 0 rad/s² is outside (0, 10] rad/s²",
        );
        bad(
            ShaperConfig {
                max_nullspace_jerk: f64::INFINITY,
                ..d()
            },
            "max_nullspace_jerk",
        );
        assert!(parse("nullspace_profile = \"sine\"")
            .unwrap_err()
            .contains("unknown variant `sine`"));
        assert_eq!(
            parse("nullspace_profile = \"paper\"")
                .expect("valid")
                .nullspace_profile,
            NullspaceProfile::Paper
        );
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack], [shaper] and, the shaper being a loop stage, [runtime], each
        // validated): never a panic, a refusal names the field or the line, and what is
        // accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, ConfigFile, StackSection};
        use unstuck_runtime::RuntimeSection;
        type Loaded = (StackSection, ShaperConfig, RuntimeSection);
        let render = |(stack, c, r): &Loaded| {
            format!(
                "{}{}{}",
                section_toml("stack", stack),
                section_toml("shaper", c),
                section_toml("runtime", r)
            )
        };
        let base = render(&Default::default());
        let parse = |t: &str| -> Result<Loaded, String> {
            let (stack, c) = parse_config::<ShaperConfig>(t, "shaper", ShaperConfig::validate)
                .map_err(|e| e.to_string())?;
            // What `unstuck_runtime::cli::load_runtime` does with the file.
            let file = ConfigFile::parse(t, None).map_err(|e| e.to_string())?;
            let r: RuntimeSection = file.section("runtime").map_err(|e| e.to_string())?;
            r.validate()
                .map_err(|d| file.invalid("runtime", d).to_string())?;
            Ok((stack, c, r))
        };
        let tally = unstuck_testkit::fuzz::check_parser("[shaper]", &base, 1, 3000, parse, render);
        eprintln!("shaper: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
