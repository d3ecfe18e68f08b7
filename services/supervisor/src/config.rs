//! `[supervisor]`: interaction detection (Algorithm 1, line 1), admittance damping, safety gate.

use serde::{Deserialize, Serialize};
use unstuck_msgs::NJ;

/// `[supervisor]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Enter admittance when some |τ_ext,i| exceeds this (Nm, per joint, (0, 87]) for
    /// `enter_dwell`.
    pub enter_threshold: [f64; NJ],
    /// Leave admittance when every |τ_ext,i| is below this (Nm, per joint, (0, enter]) for
    /// `exit_dwell` (hysteresis).
    pub exit_threshold: [f64; NJ],
    /// Leave admittance only with the arm at rest: every |q̇ᵢ| below this (rad/s, per joint,
    /// (0, 1]) together with the torque below `exit_threshold`, for `exit_dwell` (§6.1: a gently
    /// guided arm moves, a released one comes to rest).
    pub exit_velocity: [f64; NJ],
    /// s, [0, 10].
    pub enter_dwell: f64,
    /// s, [0, 60].
    pub exit_dwell: f64,
    /// Estimate the external-torque offset (an unmodelled payload, `offset.rs`, §6.1) while
    /// nobody touches the arm, and switch and command admittance on τ_ext less it. `false`:
    /// the paper's raw τ_ext.
    pub offset_estimate: bool,
    /// Forgetting time constant of the offset fit (s, [0.05, 600]).
    pub offset_time_constant: f64,
    /// The fit takes a sample in trajectory mode only while every |τ_h,i| is below this
    /// fraction of `enter_threshold[i]` ([0, 1]; 0: never, the prior stays).
    pub offset_update_fraction: f64,
    /// After a switch out of admittance the fit waits this long (s, [0, 60]): the hand may still
    /// be letting go.
    pub offset_holdoff: f64,
    /// Joint damping added in admittance mode, τ = τ_ext − D q̇ (Nm·s/rad per joint, [0, 10]);
    /// all 0 is the paper's pure eq. (21).
    pub admittance_damping: [f64; NJ],
    /// Release brake (§6.1): damping added in admittance while the person's torque is under
    /// `exit_threshold` and the arm is slow, D_r = release_damping · (1 − max|q̇ᵢ| /
    /// release_velocity)₊ (Nm·s/rad per joint, [0, 20]): a released arm stops within the exit
    /// dwell instead of coasting; the brake fades out as the arm moves faster, so a hand guiding
    /// it is not held back (at most D_r·q̇, a few 0.01 Nm). All 0: no brake.
    pub release_damping: [f64; NJ],
    /// The joint speed below which the release brake acts (rad/s, (0, 1]).
    pub release_velocity: f64,
    /// A coasting arm (§6.1): every |τ_h,i| below this (Nm per joint, (0, exit_threshold])
    /// for `coast_dwell` means nobody is moving the arm, whatever its speed (a person guiding
    /// it, however gently, pulls more than this within a stroke): the coast brake
    /// `coast_damping` then ramps in over 0.2 s at any speed, so an arm let go while it moves
    /// fast (a push) stops.
    pub coast_threshold: [f64; NJ],
    /// Damping of the coast brake (Nm·s/rad per joint, [0, 40]), in place of `release_damping`
    /// once the arm coasts.
    pub coast_damping: [f64; NJ],
    /// s, [0, 10].
    pub coast_dwell: f64,
    /// In admittance mode, joint speed (rad/s per joint, (0, q̇_max]) the gate keeps each joint
    /// under: its acceleration envelope approaches it and brakes a faster joint back; a moving
    /// arm is slowed to it in the velocity interface before torque commands take over.
    pub admittance_max_velocity: [f64; NJ],
    /// Every limit the gate enforces is scaled by (1 − margin), [0, 0.2].
    pub gate_margin: f64,
    /// Distance kept from the position limits (rad, [0, 0.2]): velocity commands are braked so
    /// that the joint stops this far from its limit.
    pub position_margin: f64,
    /// How long to wait for state k once trajectory k is there (s, [0.001, 1]).
    pub state_wait: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            enter_threshold: [1.5, 1.5, 1.5, 1.5, 0.75, 0.75, 0.75],
            exit_threshold: [0.75, 0.75, 0.75, 0.75, 0.4, 0.4, 0.4],
            exit_velocity: [0.01; NJ],
            enter_dwell: 0.02,
            exit_dwell: 0.4,
            offset_estimate: true,
            offset_time_constant: 2.0,
            offset_update_fraction: 0.1,
            offset_holdoff: 1.0,
            admittance_damping: [1.0, 1.0, 1.0, 1.0, 0.3, 0.3, 0.1],
            release_damping: [8.0, 8.0, 8.0, 8.0, 2.4, 2.4, 0.8],
            release_velocity: 0.1,
            coast_threshold: [0.2; NJ],
            coast_dwell: 0.3,
            coast_damping: [24.0, 24.0, 24.0, 24.0, 7.2, 7.2, 2.4],
            // Half of q̇_max: a guided arm has no business moving faster.
            admittance_max_velocity: [1.0875, 1.0875, 1.0875, 1.0875, 1.305, 1.305, 1.305],
            gate_margin: 0.01,
            position_margin: 0.02,
            state_wait: 0.02,
        }
    }
}

fn in_range(name: &str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if (lo..=hi).contains(&x) {
        return Ok(());
    }
    let u = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(format!("{name} = {x}{u} is outside [{lo}, {hi}]{u}"))
}

impl SupervisorConfig {
    /// Checks every field; the error names the field (joints 1-based) and its range.
    pub fn validate(&self) -> Result<(), String> {
        for i in 0..NJ {
            let e = self.enter_threshold[i];
            if !(e > 0.0 && e <= 87.0) {
                return Err(format!(
                    "enter_threshold[{}] = {e} Nm is outside (0, 87] Nm",
                    i + 1
                ));
            }
            let x = self.exit_threshold[i];
            if !(x > 0.0 && x <= e) {
                return Err(format!(
                    "exit_threshold[{}] = {x} Nm is outside (0, enter_threshold[{}] = {e}] Nm",
                    i + 1,
                    i + 1
                ));
            }
            in_range(
                &format!("admittance_max_velocity[{}]", i + 1),
                self.admittance_max_velocity[i],
                1e-3,
                unstuck_model::Limits::panda().dq_max[i],
                "rad/s",
            )?;
            let v = self.exit_velocity[i];
            if !(v > 0.0 && v <= 1.0) {
                return Err(format!(
                    "exit_velocity[{}] = {v} rad/s is outside (0, 1] rad/s",
                    i + 1
                ));
            }
            let ct = self.coast_threshold[i];
            if !(ct > 0.0 && ct <= x) {
                return Err(format!(
                    "coast_threshold[{}] = {ct} Nm is outside (0, exit_threshold[{}] = {x}] Nm",
                    i + 1,
                    i + 1
                ));
            }
            in_range(
                &format!("coast_damping[{}]", i + 1),
                self.coast_damping[i],
                0.0,
                40.0,
                "Nm*s/rad",
            )?;
            in_range(
                &format!("release_damping[{}]", i + 1),
                self.release_damping[i],
                0.0,
                20.0,
                "Nm*s/rad",
            )?;
            in_range(
                &format!("admittance_damping[{}]", i + 1),
                self.admittance_damping[i],
                0.0,
                10.0,
                "Nm*s/rad",
            )?;
        }
        in_range("enter_dwell", self.enter_dwell, 0.0, 10.0, "s")?;
        in_range("exit_dwell", self.exit_dwell, 0.0, 60.0, "s")?;
        in_range("coast_dwell", self.coast_dwell, 0.0, 10.0, "s")?;
        let v = self.release_velocity;
        if !(v > 0.0 && v <= 1.0) {
            return Err(format!(
                "release_velocity = {v} rad/s is outside (0, 1] rad/s"
            ));
        }
        in_range(
            "offset_time_constant",
            self.offset_time_constant,
            0.05,
            600.0,
            "s",
        )?;
        in_range(
            "offset_update_fraction",
            self.offset_update_fraction,
            0.0,
            1.0,
            "",
        )?;
        in_range("offset_holdoff", self.offset_holdoff, 0.0, 60.0, "s")?;
        in_range("gate_margin", self.gate_margin, 0.0, 0.2, "")?;
        in_range("position_margin", self.position_margin, 0.0, 0.2, "rad")?;
        in_range("state_wait", self.state_wait, 0.001, 1.0, "s")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_errors_name_the_field() {
        let c: SupervisorConfig = toml::from_str("").expect("default");
        assert_eq!(c, SupervisorConfig::default());
        assert!(c.validate().is_ok());
        let text = toml::to_string(&c).expect("renders");
        assert_eq!(
            toml::from_str::<SupervisorConfig>(&text).expect("parses"),
            c
        );
        let e = toml::from_str::<SupervisorConfig>("enter_dwel = 1.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `enter_dwel`"), "{e}");
        let bad = |c: SupervisorConfig, field: &str| {
            let e = c.validate().unwrap_err();
            assert!(e.contains(field), "{e}");
        };
        let d = SupervisorConfig::default;
        let mut t = d();
        t.exit_threshold[2] = 5.0;
        bad(t, "exit_threshold[3]");
        let mut t = d();
        t.enter_threshold[0] = f64::NAN;
        bad(t, "enter_threshold[1]");
        let mut t = d();
        t.admittance_damping[6] = -1.0;
        bad(t, "admittance_damping[7]");
        bad(
            SupervisorConfig {
                gate_margin: 0.5,
                ..d()
            },
            "gate_margin",
        );
        bad(
            SupervisorConfig {
                exit_dwell: f64::INFINITY,
                ..d()
            },
            "exit_dwell",
        );
        let mut t = d();
        t.coast_threshold[3] = 1.0;
        bad(t, "coast_threshold[4]");
        bad(
            SupervisorConfig {
                coast_dwell: -0.1,
                ..d()
            },
            "coast_dwell",
        );
        let mut t = d();
        t.coast_damping[6] = 41.0;
        bad(t, "coast_damping[7]");
        let mut t = d();
        t.release_damping[0] = 21.0;
        bad(t, "release_damping[1]");
        bad(
            SupervisorConfig {
                release_velocity: 0.0,
                ..d()
            },
            "release_velocity",
        );
        let mut t = d();
        t.exit_velocity[4] = 0.0;
        bad(t, "exit_velocity[5]");
        bad(
            SupervisorConfig {
                offset_time_constant: 0.0,
                ..d()
            },
            "offset_time_constant",
        );
        bad(
            SupervisorConfig {
                offset_update_fraction: f64::NAN,
                ..d()
            },
            "offset_update_fraction",
        );
        bad(
            SupervisorConfig {
                offset_holdoff: -1.0,
                ..d()
            },
            "offset_holdoff",
        );
        bad(
            SupervisorConfig {
                state_wait: 0.0,
                ..d()
            },
            "state_wait",
        );
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack] and [supervisor], each validated): never a panic, a refusal names the
        // field or the line, and what is accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, StackSection};
        let render = |(stack, c): &(StackSection, SupervisorConfig)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("supervisor", c)
            )
        };
        let base = render(&(StackSection::default(), SupervisorConfig::default()));
        let parse = |t: &str| {
            parse_config::<SupervisorConfig>(t, "supervisor", SupervisorConfig::validate)
                .map_err(|e| e.to_string())
        };
        let tally =
            unstuck_testkit::fuzz::check_parser("[supervisor]", &base, 2, 3000, parse, render);
        eprintln!("supervisor: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
