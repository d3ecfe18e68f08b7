//! `[bridge]`: the bridge's config section (with the simulator's config nested as
//! `[bridge.sim]`).

use serde::{Deserialize, Serialize};
use unstuck_model::{JointVec, Limits};
use unstuck_sim::SimConfig;

/// Which robot the bridge drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The simulator (`unstuck-sim`), configured by `[bridge.sim]`.
    Sim,
}

/// `[bridge]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// The robot backend.
    pub backend: BackendKind,
    /// Ticks to run; at `max_ticks` the bridge publishes its final run report and a `Finished`
    /// event and exits 0. 0: run until SIGTERM/SIGINT.
    pub max_ticks: u64,
    /// Realtime: commands missing in a row before the bridge stops the arm safely (DESIGN §2:
    /// 20, the Panda's `communication_constraints_violation`). 1..=10000.
    pub safe_stop_after: u32,
    /// Realtime: valid commands in a row, after a safe stop, before the bridge applies them
    /// again (until then the stop goes on). Keeps an overloaded stack from flapping between
    /// stopping and moving. 1..=10000.
    pub resume_after: u32,
    /// Pass every velocity command that continues a velocity motion through the rate limiter
    /// (next acceleration within q̈_max and within jerk_max·1 ms of the applied one), as
    /// libfranka's `limit_rate` (default on there too) does. A command already within the
    /// limits is applied bit for bit; changed ones are counted (`rate_limited_commands`).
    /// `false`: commands go to the robot as they are, and a jump is the robot's reflex.
    pub limit_rate: bool,
    /// Realtime: the bridge waits for command k until this long before deadline k+1 (µs), then
    /// steps (with the last command if k is missing). 0..=900.
    pub command_margin_us: u32,
    /// `[t0, t1]` (s, stack time): the run report counts the ticks inside it and, per joint, the
    /// ticks with |q̇ᵢ| < 0.01 rad/s (stiction exposure). `[0, 0]`: only tick 0.
    pub exposure_window: [f64; 2],
    /// After a reflex, call the robot's error recovery after `recover_delay` (libfranka's
    /// `automaticErrorRecovery`); `false`: the arm stays held in `Reflex` until the run ends.
    pub auto_recover: bool,
    /// Delay between a reflex and the automatic recovery (s), counted in ticks. 0..=60.
    pub recover_delay: f64,
    /// Lockstep: do not step past tick 0 before a planner has announced itself (a
    /// `planner_status` arrived), so that its first plan answers state 0 in every run. The
    /// launcher sets it; a bridge started alone leaves it off and runs without a planner.
    pub wait_for_planner: bool,
    /// The simulator (`backend = "sim"`).
    pub sim: SimConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            backend: BackendKind::Sim,
            max_ticks: 0,
            safe_stop_after: 20,
            resume_after: 10,
            limit_rate: true,
            command_margin_us: 100,
            exposure_window: [0.0, 0.0],
            auto_recover: false,
            recover_delay: 0.5,
            wait_for_planner: false,
            sim: SimConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// Checks every field; the message names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=10_000).contains(&self.safe_stop_after) {
            return Err(format!(
                "safe_stop_after = {} is outside [1, 10000] ticks",
                self.safe_stop_after
            ));
        }
        if !(1..=10_000).contains(&self.resume_after) {
            return Err(format!(
                "resume_after = {} is outside [1, 10000] ticks",
                self.resume_after
            ));
        }
        if self.command_margin_us > 900 {
            return Err(format!(
                "command_margin_us = {} is outside [0, 900] µs",
                self.command_margin_us
            ));
        }
        let [t0, t1] = self.exposure_window;
        if !(t0.is_finite() && t1.is_finite() && t0 >= 0.0 && t1 >= t0 && t1 <= 1e7) {
            return Err(format!(
                "exposure_window = [{t0}, {t1}] must be [t0, t1] s with 0 <= t0 <= t1 <= 1e7"
            ));
        }
        if !(self.recover_delay >= 0.0 && self.recover_delay <= 60.0) {
            return Err(format!(
                "recover_delay = {} s is outside [0, 60] s",
                self.recover_delay
            ));
        }
        self.sim.validate().map_err(|e| format!("sim: {e}"))?;
        Limits::panda()
            .check_q(&JointVec::from(self.sim.q0))
            .map_err(|v| format!("sim.q0: {v}"))?;
        Ok(())
    }

    /// `recover_delay` in ticks.
    pub fn recover_delay_ticks(&self) -> u64 {
        (self.recover_delay / unstuck_msgs::TICK).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = BridgeConfig::default();
        assert!(c.validate().is_ok());
        let text = unstuck_runtime::config::default_section_toml::<BridgeConfig>("bridge");
        assert!(text.contains("[bridge]"), "{text}");
        assert!(text.contains("[bridge.sim]"), "{text}");
        let f = unstuck_runtime::ConfigFile::parse(&text, None).expect("parses");
        assert_eq!(f.section::<BridgeConfig>("bridge").expect("bridge"), c);
    }

    #[test]
    fn the_launchers_fields_parse() {
        let text = "[bridge]\nmax_ticks = 6000\nexposure_window = [0.5, 4.5]\n\
                    [bridge.sim]\nseed = 7\nq0 = [0.1, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\n\
                    [[bridge.sim.pushes]]\nstart = 1.0\nduration = 0.5\nramp = 0.1\nforce = [0.0, 10.0, 0.0]\n";
        let f = unstuck_runtime::ConfigFile::parse(text, None).expect("parses");
        let c: BridgeConfig = f.section("bridge").expect("bridge");
        assert_eq!(c.max_ticks, 6000);
        assert_eq!(c.exposure_window, [0.5, 4.5]);
        assert_eq!(c.sim.seed, 7);
        assert_eq!(c.sim.pushes.len(), 1);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn errors_name_the_field() {
        let f = unstuck_runtime::ConfigFile::parse("[bridge]\nmax_tick = 3\n", None).expect("ok");
        let e = f.section::<BridgeConfig>("bridge").unwrap_err().to_string();
        assert!(e.contains("unknown field `max_tick`"), "{e}");
        let f = unstuck_runtime::ConfigFile::parse("[bridge]\nbackend = \"panda\"\n", None)
            .expect("ok");
        assert!(f.section::<BridgeConfig>("bridge").is_err());

        let c = BridgeConfig {
            safe_stop_after: 0,
            ..BridgeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("safe_stop_after"));
        let c = BridgeConfig {
            resume_after: 0,
            ..BridgeConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err(),
            "resume_after = 0 is outside [1, 10000] ticks"
        );
        let c = BridgeConfig {
            command_margin_us: 1000,
            ..BridgeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("command_margin_us"));
        let c = BridgeConfig {
            exposure_window: [2.0, 1.0],
            ..BridgeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("exposure_window"));
        let c = BridgeConfig {
            recover_delay: f64::NAN,
            ..BridgeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("recover_delay"));
        let mut c = BridgeConfig::default();
        c.sim.substeps = 0;
        assert!(c.validate().unwrap_err().starts_with("sim: "));
        let mut c = BridgeConfig::default();
        c.sim.q0[0] = 5.0;
        let e = c.validate().unwrap_err();
        assert!(e.starts_with("sim.q0"), "{e}");
    }
}
