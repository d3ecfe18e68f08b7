//! `[bridge]`: the bridge's config section, with a section per backend: the simulator's config
//! nested as `[bridge.sim]`, the robot's as `[bridge.robot]` (`[bridge.panda]`, its old name, is
//! read the same). Only the chosen backend's section
//! is validated (the other one must still parse: unknown fields are an error everywhere).

use serde::{Deserialize, Serialize};
use unstuck_model::{JointVec, Limits, NJ};
use unstuck_sim::{ControllerConfig, SimConfig};

/// Which robot the bridge drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The simulator (`unstuck-sim`), configured by `[bridge.sim]`.
    Sim,
    /// A Franka arm over the FCI through franka-rs (an FR3, protocol version 10, or a Panda,
    /// version 5, whichever answers), configured by `[bridge.robot]`: a real robot or
    /// `unstuck-fci`. `"panda"`, its old name, means the same.
    #[serde(alias = "panda")]
    Robot,
}

impl BackendKind {
    /// The name in the config.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Robot => "robot",
        }
    }
}

/// libfranka's `RealtimeConfig`: whether the control loop must get realtime priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RealtimeSetting {
    /// Refuse to run the control loop without a realtime kernel and SCHED_FIFO (libfranka's
    /// default, what a real Panda needs).
    Enforce,
    /// Run without realtime priority (a robot on loopback, a machine without a realtime
    /// kernel).
    Ignore,
}

/// How the bridge commands a robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InterfaceSetting {
    /// The robot's torque control (an external controller) for the whole run: a velocity
    /// command becomes a torque in the bridge (`[bridge.robot.impedance]`, the joint impedance
    /// law the simulator models for the robot's velocity interface), a torque command (the
    /// supervisor's admittance mode) goes through; the robot adds gravity. Trajectory and
    /// admittance mode can follow each other inside one motion.
    Torque,
    /// The robot's joint-velocity motion generator with its internal joint impedance
    /// controller: no torque commands.
    Velocity,
}

/// `[bridge.robot]`: a Franka arm (FR3 or Panda) behind the FCI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// The robot's (Control's) address; required with `backend = "robot"`. The FCI command
    /// port is 1337.
    pub robot_ip: String,
    /// libfranka's `RealtimeConfig`.
    pub realtime_config: RealtimeSetting,
    /// libfranka's own `limit_rate` in its control loop, applied after the bridge's (`[bridge]
    /// limit_rate`). Off by default: the bridge's limiter counts what it changes, libfranka's
    /// does not.
    pub libfranka_limit_rate: bool,
    /// libfranka's first-order low-pass filter on the commands (Hz), (0, 1000]; 1000 turns it
    /// off (libfranka's `MAX_CUTOFF_FREQUENCY`), the default: the supervisor's commands are
    /// already smooth and a filter would add lag.
    pub cutoff_frequency: f64,
    /// `set_collision_behavior`: contact thresholds per joint (Nm), used for the acceleration
    /// and the nominal phase alike.
    pub lower_torque_thresholds: [f64; NJ],
    /// Collision (reflex) thresholds per joint (Nm).
    pub upper_torque_thresholds: [f64; NJ],
    /// Contact thresholds of the end-effector wrench ([fx, fy, fz, mx, my, mz], N and Nm).
    pub lower_force_thresholds: [f64; 6],
    /// Collision (reflex) thresholds of the end-effector wrench.
    pub upper_force_thresholds: [f64; 6],
    /// `set_joint_impedance`: the internal joint impedance controller's stiffness (Nm/rad).
    pub joint_impedance: [f64; NJ],
    /// The robot waits for every command before its next state (`unstuck-fci --clock
    /// lockstep`), so the bridge may run in lockstep. A real Panda does not wait: keep `false`.
    pub lockstep_robot: bool,
    /// How long `Robot::new` may take before the robot counts as not answering (s), 0.1..=60.
    pub connect_timeout: f64,
    /// Realtime: how long the callback waits for command k after state k arrived (µs),
    /// 0..=900. The robot needs the command back before its next cycle (1 ms after it sent
    /// the state, less the network's two ways and libfranka's own work), so a wait that uses
    /// the whole millisecond makes every command late.
    pub command_wait_us: u32,
    /// Keep every velocity command's acceleration within 0.99 · jerk_max · 1 ms (joint 1: 7.4
    /// of its 15 rad/s²), so that a cycle the robot fills by repeating the last command (a
    /// late command: its acceleration drops to zero) never trips its jerk check. Needs
    /// `[bridge] limit_rate`. `false`: the full q̈_max, and a late command during a hard
    /// acceleration is a reflex.
    pub gap_tolerant: bool,
    /// How the robot is commanded: `"torque"` (default: torque control throughout, velocity
    /// commands tracked by the bridge's joint impedance law) or `"velocity"` (the robot's
    /// velocity interface; torque commands are refused).
    pub interface: InterfaceSetting,
    /// `[bridge.robot.impedance]`: the torque interface's joint impedance law (stiffness,
    /// damping, feed-forward scale); the simulator's robot controller by default.
    pub impedance: ControllerConfig,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            robot_ip: String::new(),
            realtime_config: RealtimeSetting::Enforce,
            libfranka_limit_rate: false,
            cutoff_frequency: 1000.0,
            lower_torque_thresholds: [20.0; NJ],
            upper_torque_thresholds: [40.0; NJ],
            lower_force_thresholds: [20.0; 6],
            upper_force_thresholds: [40.0; 6],
            joint_impedance: [3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0],
            lockstep_robot: false,
            connect_timeout: 5.0,
            command_wait_us: 500,
            gap_tolerant: true,
            interface: InterfaceSetting::Torque,
            impedance: ControllerConfig::default(),
        }
    }
}

impl RobotConfig {
    /// Checks every field; the message names the field (`robot.…`) and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        if self.robot_ip.trim().is_empty() {
            return Err(
                "robot.robot_ip is required with backend = \"robot\" (the robot's address, e.g. \"172.16.0.2\")"
                    .to_string(),
            );
        }
        if self.robot_ip.parse::<std::net::IpAddr>().is_err()
            && !self
                .robot_ip
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '-')
        {
            return Err(format!(
                "robot.robot_ip = {:?} is neither an IP address nor a host name",
                self.robot_ip
            ));
        }
        if !(self.cutoff_frequency > 0.0 && self.cutoff_frequency <= 1000.0) {
            return Err(format!(
                "robot.cutoff_frequency = {} Hz is outside (0, 1000] Hz",
                self.cutoff_frequency
            ));
        }
        if !(self.connect_timeout >= 0.1 && self.connect_timeout <= 60.0) {
            return Err(format!(
                "robot.connect_timeout = {} s is outside [0.1, 60] s",
                self.connect_timeout
            ));
        }
        if self.command_wait_us > 900 {
            return Err(format!(
                "robot.command_wait_us = {} is outside [0, 900] µs",
                self.command_wait_us
            ));
        }
        let positive = |name: &str, v: &[f64], max: f64| -> Result<(), String> {
            for (i, x) in v.iter().enumerate() {
                if !(*x > 0.0 && *x <= max) {
                    return Err(format!(
                        "robot.{name}[{}] = {x} is outside (0, {max}]",
                        i + 1
                    ));
                }
            }
            Ok(())
        };
        positive(
            "lower_torque_thresholds",
            &self.lower_torque_thresholds,
            1000.0,
        )?;
        positive(
            "upper_torque_thresholds",
            &self.upper_torque_thresholds,
            1000.0,
        )?;
        positive(
            "lower_force_thresholds",
            &self.lower_force_thresholds,
            1000.0,
        )?;
        positive(
            "upper_force_thresholds",
            &self.upper_force_thresholds,
            1000.0,
        )?;
        positive("joint_impedance", &self.joint_impedance, 14_250.0)?;
        let within = |name: &str, v: &[f64], max: f64| -> Result<(), String> {
            for (i, x) in v.iter().enumerate() {
                if !(*x >= 0.0 && *x <= max) {
                    return Err(format!(
                        "robot.impedance.{name}[{}] = {x} is outside [0, {max}]",
                        i + 1
                    ));
                }
            }
            Ok(())
        };
        within("stiffness", &self.impedance.stiffness, 5000.0)?;
        within("damping", &self.impedance.damping, 200.0)?;
        let s = self.impedance.feedforward_scale;
        if !(0.0..=1.5).contains(&s) {
            return Err(format!(
                "robot.impedance.feedforward_scale = {s} is outside [0, 1.5]"
            ));
        }
        for i in 0..NJ {
            if self.lower_torque_thresholds[i] > self.upper_torque_thresholds[i] {
                return Err(format!(
                    "robot.lower_torque_thresholds[{j}] = {} is above upper_torque_thresholds[{j}] = {}",
                    self.lower_torque_thresholds[i],
                    self.upper_torque_thresholds[i],
                    j = i + 1
                ));
            }
        }
        for i in 0..6 {
            if self.lower_force_thresholds[i] > self.upper_force_thresholds[i] {
                return Err(format!(
                    "robot.lower_force_thresholds[{j}] = {} is above upper_force_thresholds[{j}] = {}",
                    self.lower_force_thresholds[i],
                    self.upper_force_thresholds[i],
                    j = i + 1
                ));
            }
        }
        Ok(())
    }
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
    /// Realtime: commands missing in a row before the bridge stops the arm safely
    /// (ARCHITECTURE §3.3: 20, the Panda's `communication_constraints_violation`). 1..=10000.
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
    /// The robot (`backend = "robot"`); `[bridge.panda]`, its old name, is read the same.
    #[serde(alias = "panda")]
    pub robot: RobotConfig,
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
            robot: RobotConfig::default(),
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
        match self.backend {
            BackendKind::Sim => {
                self.sim.validate().map_err(|e| format!("sim: {e}"))?;
                Limits::panda()
                    .check_q(&JointVec::from(self.sim.q0))
                    .map_err(|v| format!("sim.q0: {v}"))?;
            }
            BackendKind::Robot => {
                if !cfg!(feature = "robot") {
                    return Err("backend = \"robot\": this bridge was built without the `robot` feature (franka-rs)".to_string());
                }
                self.robot.validate()?;
            }
        }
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
        let f =
            unstuck_runtime::ConfigFile::parse("[bridge]\nbackend = \"kuka\"\n", None).expect("ok");
        let e = f.section::<BridgeConfig>("bridge").unwrap_err().to_string();
        assert!(e.contains("unknown variant `kuka`"), "{e}");
        // The robot backend by its old name, and its section by its old name: the same.
        let f = unstuck_runtime::ConfigFile::parse(
            "[bridge]\nbackend = \"panda\"\n[bridge.panda]\nrobot_ip = \"127.0.2.1\"\n",
            None,
        )
        .expect("ok");
        let c: BridgeConfig = f.section("bridge").expect("parses");
        assert_eq!(c.backend, BackendKind::Robot);
        assert_eq!(c.robot.robot_ip, "127.0.2.1");
        // The robot's section is checked only when it is the backend.
        let f = unstuck_runtime::ConfigFile::parse("[bridge]\nbackend = \"robot\"\n", None)
            .expect("ok");
        let c: BridgeConfig = f.section("bridge").expect("parses");
        assert!(
            c.validate()
                .unwrap_err()
                .contains("robot.robot_ip is required"),
            "{:?}",
            c.validate()
        );
        let mut c = BridgeConfig {
            backend: BackendKind::Robot,
            ..BridgeConfig::default()
        };
        c.robot.robot_ip = "127.0.2.1".into();
        c.sim.substeps = 0; // not the backend: not checked
        assert_eq!(c.validate(), Ok(()));
        c.robot.cutoff_frequency = 0.0;
        assert_eq!(
            c.validate().unwrap_err(),
            "robot.cutoff_frequency = 0 Hz is outside (0, 1000] Hz"
        );
        c.robot.cutoff_frequency = 1000.0;
        c.robot.upper_torque_thresholds[2] = 10.0;
        assert!(
            c.validate()
                .unwrap_err()
                .starts_with("robot.lower_torque_thresholds[3] = 20 is above"),
            "{:?}",
            c.validate()
        );
        c.robot.upper_torque_thresholds[2] = 40.0;
        c.robot.impedance.damping[4] = -1.0;
        assert_eq!(
            c.validate().unwrap_err(),
            "robot.impedance.damping[5] = -1 is outside [0, 200]"
        );
        c.robot.impedance.damping[4] = 8.8;
        c.robot.impedance.feedforward_scale = f64::NAN;
        assert!(c
            .validate()
            .unwrap_err()
            .starts_with("robot.impedance.feedforward_scale = NaN"));
        c.robot.impedance.feedforward_scale = 0.8;
        c.robot.robot_ip = "not an address!".into();
        assert!(c.validate().unwrap_err().contains("robot.robot_ip"));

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

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack] and [bridge], each validated): never a panic, a refusal names the
        // field or the line, and what is accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, StackSection};
        let render = |(stack, c): &(StackSection, BridgeConfig)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("bridge", c)
            )
        };
        let base = render(&(StackSection::default(), BridgeConfig::default()));
        let parse = |t: &str| {
            parse_config::<BridgeConfig>(t, "bridge", BridgeConfig::validate)
                .map_err(|e| e.to_string())
        };
        let tally = unstuck_testkit::fuzz::check_parser("[bridge]", &base, 4, 3000, parse, render);
        eprintln!("bridge: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
