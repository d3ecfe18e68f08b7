//! The run's config file (`config.toml` in the run directory, ARCHITECTURE §2.3, §12): the
//! user's `--config` read into each section's own type, the scenario's and the command line's
//! values set on top, written whole so that every process reads the run from one file.
//!
//! The sections are the processes' own config types, read and written as the processes read
//! them (the same serde types, so nothing is lost or renamed on the way), except `[recorder]`:
//! its type lives in the recorder's crate, which brings Rerun, so the launcher keeps the
//! user's `[recorder]` as TOML and sets only the two sinks in it.

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use serde::Serialize;
use unstuck_bridge::{BackendKind, BridgeConfig, RealtimeSetting};
use unstuck_fci::FciConfig;
use unstuck_friction::FrictionConfig;
use unstuck_model::{Arm, Limits, NJ};
use unstuck_planner::{InitialStateMode, PlannerConfig};
use unstuck_runtime::config::ConfigFile;
use unstuck_runtime::realtime::RuntimeSection;
use unstuck_runtime::{ClockSetting, StackSection};
use unstuck_shaper::ShaperConfig;
use unstuck_supervisor::SupervisorConfig;

use crate::scenario::{LoopMode, Scenario};

/// `[planner] ddq_scale` of a realtime run on a robot (or the emulator): jerk_max · 1 ms is
/// half of q̈_max on every joint of the Panda and of the FR3; a little below it.
pub const GAP_TOLERANT_DDQ_SCALE: f64 = 0.49;

/// Clock mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// Deterministic, as fast as the processes allow.
    Lockstep,
    /// 1 kHz wall clock.
    Realtime,
}

impl Clock {
    /// From the config's or a scenario's `clock`.
    pub fn of(setting: ClockSetting) -> Clock {
        match setting {
            ClockSetting::Lockstep => Clock::Lockstep,
            ClockSetting::Realtime => Clock::Realtime,
        }
    }

    /// As `[stack] clock`.
    pub fn setting(self) -> ClockSetting {
        match self {
            Clock::Lockstep => ClockSetting::Lockstep,
            Clock::Realtime => ClockSetting::Realtime,
        }
    }

    /// The name in the summary and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

/// Which robot the bridge drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulator inside the bridge.
    Sim,
    /// A Franka robot at `--robot-ip`, a Panda or an FR3 (the arm it reports at connect),
    /// through the robot backend (realtime only); `panda` is its old name.
    #[value(alias = "panda")]
    Robot,
    /// `unstuck-fci`, a Franka robot on loopback that moves the simulator (the `--arm`), through
    /// the robot backend and the real FCI protocol.
    Emulator,
}

impl Backend {
    /// The name in the summary.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::Robot => "robot",
            Backend::Emulator => "emulator",
        }
    }
}

/// libfranka's `RealtimeConfig` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Realtime {
    /// Refuse to run without a realtime kernel (what a real Panda needs).
    Enforce,
    /// Run without realtime priority.
    Ignore,
}

/// The robot a run drives, resolved from the arguments.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Robot {
    pub backend: Backend,
    /// The Panda's (or the emulator's) address.
    pub ip: String,
    pub realtime: Realtime,
}

impl Robot {
    /// From `--backend`, `--robot-ip`, `--realtime-config`: a robot needs its address; the
    /// emulator binds 127.0.0.1 unless told otherwise (loopback only).
    pub fn resolve(
        backend: Backend,
        ip: Option<&str>,
        realtime: Option<Realtime>,
    ) -> Result<Robot> {
        let ip = match (backend, ip) {
            (Backend::Robot, None) => {
                anyhow::bail!(
                    "--backend robot needs --robot-ip IP (the robot's address, e.g. 172.16.0.2)"
                )
            }
            (Backend::Sim, Some(_)) => {
                anyhow::bail!("--robot-ip is for --backend robot or emulator, not sim")
            }
            (Backend::Emulator, Some(ip)) => {
                let a: std::net::Ipv4Addr = ip.parse().map_err(|_| {
                    anyhow!("--robot-ip {ip}: the emulator binds an IPv4 loopback address (127.0.0.0/8)")
                })?;
                if !a.is_loopback() {
                    anyhow::bail!(
                        "--robot-ip {ip}: the emulator binds a loopback address only (127.0.0.0/8)"
                    );
                }
                ip.to_string()
            }
            (Backend::Emulator, None) => "127.0.0.1".to_string(),
            (_, ip) => ip.unwrap_or_default().to_string(),
        };
        if backend == Backend::Sim && realtime.is_some() {
            anyhow::bail!("--realtime-config is for --backend robot or emulator, not sim");
        }
        let realtime = realtime.unwrap_or(match backend {
            Backend::Robot => Realtime::Enforce,
            _ => Realtime::Ignore,
        });
        Ok(Robot {
            backend,
            ip,
            realtime,
        })
    }

    /// Whether the robot is a process of its own (a robot, unstuck-fci) that outlives its
    /// bridge; the simulator runs inside the bridge and ends with it.
    pub fn outlives_bridge(&self) -> bool {
        self.backend != Backend::Sim
    }
}

/// How a message names an arm: "a Panda (FCI protocol version 5)", "an FR3 (… 10)".
fn described(arm: Arm) -> String {
    let name = match arm {
        Arm::Panda => "a Panda",
        Arm::Fr3 => "an FR3",
    };
    format!("{name} (FCI protocol version {})", arm.fci_version())
}

/// The run's arm: `--arm` (`flag`), else the `--config`'s `[stack] arm` (`config`, when the
/// file sets it), else the Panda. On a robot it is the arm the robot reported at connect
/// (`robot`: the arm and the robot's address), and `--arm` or, without it, `[stack] arm` naming
/// another is refused in one line naming both.
pub fn resolve_arm(
    flag: Option<Arm>,
    config: Option<Arm>,
    robot: Option<(Arm, &str)>,
) -> Result<Arm> {
    let Some((found, ip)) = robot else {
        return Ok(flag.or(config).unwrap_or_default());
    };
    match (flag, config) {
        (Some(a), _) if a != found => anyhow::bail!(
            "--arm {a}: the robot at {ip} is {}; give --arm {found}, or leave --arm out to run \
             the arm the robot reports",
            described(found)
        ),
        (None, Some(a)) if a != found => anyhow::bail!(
            "--config: [stack] arm = \"{a}\", but the robot at {ip} is {}; set arm = \"{found}\" \
             or give --arm {found}",
            described(found)
        ),
        _ => Ok(found),
    }
}

/// The user's `--config`: its sections (checked against the sections a config may have) and
/// which fields it sets.
#[derive(Debug, Clone, Default)]
pub struct UserConfig {
    file: ConfigFile,
    table: toml::Table,
}

impl UserConfig {
    /// Reads `--config FILE`; none is the all-default config.
    pub fn read(path: Option<&Path>) -> Result<UserConfig> {
        let Some(path) = path else {
            return Ok(UserConfig::default());
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--config: config {}", path.display()))?;
        UserConfig::parse(&text, Some(path))
    }

    /// Config text (`path`: where it is from, for messages).
    pub fn parse(text: &str, path: Option<&Path>) -> Result<UserConfig> {
        let file = ConfigFile::parse(text, path.map(Path::to_path_buf))
            .map_err(|e| anyhow!("--config: {e}"))?;
        let table = toml::from_str(text).map_err(|e| anyhow!("--config: {e}"))?;
        Ok(UserConfig { file, table })
    }

    /// One section as its process reads it (absent: the defaults); a field that does not fit
    /// is named.
    pub fn section<T: serde::de::DeserializeOwned + Default>(
        &self,
        name: &'static str,
    ) -> Result<T> {
        self.file
            .section(name)
            .map_err(|e| anyhow!("--config: {e}"))
    }

    /// Whether the file has the section `name`.
    fn has(&self, name: &str) -> bool {
        self.table.contains_key(name)
    }

    /// Whether the file sets the field at `path` (`["bridge", "robot", "gap_tolerant"]`).
    pub fn sets(&self, path: &[&str]) -> bool {
        let Some((last, parents)) = path.split_last() else {
            return false;
        };
        let mut t = &self.table;
        for k in parents {
            match t.get(*k).and_then(|v| v.as_table()) {
                Some(inner) => t = inner,
                None => return false,
            }
        }
        t.contains_key(*last)
    }
}

/// The run's config: every section a process reads, as it reads it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunConfig {
    pub stack: StackSection,
    pub runtime: RuntimeSection,
    pub bridge: BridgeConfig,
    pub planner: PlannerConfig,
    pub shaper: ShaperConfig,
    pub supervisor: SupervisorConfig,
    pub friction: FrictionConfig,
    /// The user's `[recorder]`, as TOML (see the module's doc), with the run's sinks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorder: Option<toml::Table>,
    /// The emulated Panda's (`--backend emulator`), or the user's if given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fci: Option<FciConfig>,
}

/// What the command line sets in the run's config besides the scenario.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Setup {
    pub namespace: String,
    pub clock: Clock,
    pub robot: Robot,
    /// The run's arm ([`resolve_arm`]): `[stack] arm` of every process.
    pub arm: Arm,
}

impl RunConfig {
    /// The user's config with the scenario's values and the run's `setup` on top.
    pub fn build(
        user: &UserConfig,
        scenario: &Scenario,
        limits: &Limits,
        setup: &Setup,
    ) -> Result<RunConfig> {
        let mut c = RunConfig {
            stack: user.section("stack")?,
            runtime: user.section("runtime")?,
            bridge: user.section("bridge")?,
            planner: user.section("planner")?,
            shaper: user.section("shaper")?,
            supervisor: user.section("supervisor")?,
            friction: user.section("friction")?,
            recorder: if user.has("recorder") {
                Some(user.section("recorder")?)
            } else {
                None
            },
            fci: if user.has("fci") {
                Some(user.section("fci")?)
            } else {
                None
            },
        };
        let Setup {
            namespace,
            clock,
            robot,
            arm,
        } = setup;
        c.stack.namespace = namespace.clone();
        c.stack.clock = clock.setting();
        c.stack.arm = *arm;

        let b = &mut c.bridge;
        b.max_ticks = (scenario.duration() / 1e-3).round() as u64;
        // The planner is started first; in lockstep the bridge waits for it before tick 1, so
        // the first plan answers state 0 in every run.
        b.wait_for_planner = true;
        b.exposure_window = [0.1 * scenario.tf, 0.9 * scenario.tf];
        b.sim.seed = scenario.seed;
        b.sim.q0 = scenario.start();
        b.sim.pushes = scenario.pushes.clone();
        b.sim.guides = scenario.guides.clone();
        b.backend = match robot.backend {
            Backend::Sim => BackendKind::Sim,
            Backend::Robot | Backend::Emulator => BackendKind::Robot,
        };
        if robot.backend != Backend::Sim {
            // A robot on its own clock fills a cycle whose command is late by repeating the
            // last one (its acceleration drops to zero): plan and command within 0.49 · q̈_max
            // = jerk_max · 1 ms on every joint (of either arm), so that no late command trips its jerk
            // check. In lockstep the emulator waits for every command: nothing is late, full
            // limits (and the same states as the simulator backend).
            let realtime = *clock == Clock::Realtime;
            if realtime && !user.sets(&["planner", "ddq_scale"]) {
                c.planner.ddq_scale = GAP_TOLERANT_DDQ_SCALE;
            }
            // `[bridge.robot]`, or `[bridge.panda]`, its old name.
            let gap_set = ["robot", "panda"]
                .iter()
                .any(|section| user.sets(&["bridge", section, "gap_tolerant"]));
            if !gap_set {
                b.robot.gap_tolerant = realtime;
            }
            b.robot.robot_ip = robot.ip.clone();
            b.robot.realtime_config = match robot.realtime {
                Realtime::Enforce => RealtimeSetting::Enforce,
                Realtime::Ignore => RealtimeSetting::Ignore,
            };
        }
        if robot.backend == Backend::Emulator {
            // The emulated robot is the simulator the sim backend would run: the same
            // `[bridge.sim]` (the user's, with the scenario's values on top) as `[fci.sim]`.
            let fci = c.fci.get_or_insert_with(FciConfig::default);
            if user.sets(&["fci", "arm"]) && fci.arm != *arm {
                anyhow::bail!(
                    "--config: [fci] arm = \"{}\", but the run's arm is {arm} (--arm, else \
                     [stack] arm); give --arm {} or leave [fci] arm out",
                    fci.arm,
                    fci.arm
                );
            }
            fci.sim = b.sim.clone();
            fci.arm = *arm;
            fci.address = robot.ip.clone();
            fci.clock = match clock {
                Clock::Lockstep => unstuck_fci::Clock::Lockstep,
                Clock::Realtime => unstuck_fci::Clock::Realtime,
            };
            // In lockstep the emulator waits for every command: the bridge may too.
            b.robot.lockstep_robot = *clock == Clock::Lockstep;
        }

        c.planner.initial_state = match scenario.loop_mode {
            LoopMode::Closed => InitialStateMode::Closed,
            LoopMode::Open => InitialStateMode::Open,
        };
        // The planner keeps room in the velocity bound for the null-space motion (Sec. II-B):
        // |q̇_NS,i| ≤ α because q̇_nsu is a unit vector; capped at half of q̇_max so that a large
        // α (the paper's Experiment 1 uses 3 rad/s) still leaves a plan; the supervisor's gate
        // holds the limit.
        c.planner.dq_margin = std::array::from_fn(|i| {
            if scenario.nullspace {
                scenario.alpha.min(0.5 * limits.dq_max[i])
            } else {
                0.0
            }
        });
        c.planner.goal_update = scenario.goal_update;
        c.shaper.nullspace = scenario.nullspace;
        c.shaper.alpha = scenario.alpha;
        c.shaper.nullspace_period = scenario.nullspace_period;
        c.shaper.nullspace_profile = scenario.nullspace_profile;
        if let Some(p) = scenario.nullspace_sine_period {
            c.shaper.sine_period = Some(p);
        }
        Ok(c)
    }

    /// The recorder's sinks: the file (`None`: none) and the viewer it streams to.
    pub fn record(&mut self, file: Option<&Path>, connect: Option<&str>) {
        let r = self.recorder.get_or_insert_with(toml::Table::new);
        let file = file.map(|f| f.display().to_string()).unwrap_or_default();
        r.insert("file".into(), toml::Value::String(file));
        r.insert(
            "connect".into(),
            toml::Value::String(connect.unwrap_or_default().to_string()),
        );
    }

    /// The loop processes' realtime priority off (`--no-realtime-priority`).
    pub fn no_realtime_priority(&mut self) {
        self.runtime.realtime_priority = 0;
    }

    /// Whether the loop processes run without realtime priority.
    pub fn realtime_priority_off(&self) -> bool {
        self.runtime.realtime_priority == 0
    }

    /// The file's text.
    pub fn to_toml(&self) -> Result<String> {
        let table = toml::Table::try_from(self).context("the run's config")?;
        Ok(toml::to_string(&table)?)
    }

    /// Writes the file.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_toml()?).with_context(|| format!("writing {}", path.display()))
    }
}

const _: () = assert!(NJ == unstuck_msgs::NJ);

#[cfg(test)]
mod tests {
    use serde::de::DeserializeOwned;
    use unstuck_model::ArmModel;

    use super::*;
    use crate::scenario::DEFAULT_SCENARIO;

    fn setup(clock: Clock, robot: &Robot) -> Setup {
        Setup {
            namespace: "ns".into(),
            clock,
            robot: robot.clone(),
            arm: Arm::Panda,
        }
    }

    fn build(user: &str, scenario: &Scenario, clock: Clock, robot: &Robot) -> RunConfig {
        let user = UserConfig::parse(user, None).expect("user config");
        RunConfig::build(&user, scenario, &Limits::panda(), &setup(clock, robot)).expect("config")
    }

    fn default_scenario() -> Scenario {
        let panda = ArmModel::panda().expect("model");
        Scenario::load(DEFAULT_SCENARIO, &panda).expect("scenario")
    }

    fn sim() -> Robot {
        Robot::resolve(Backend::Sim, None, None).expect("sim")
    }

    /// The file's section `name` read back as its process reads it.
    fn read_back<T: DeserializeOwned + Default>(text: &str, name: &'static str) -> T {
        ConfigFile::parse(text, None)
            .expect("the file")
            .section(name)
            .unwrap_or_else(|e| panic!("[{name}]: {e}"))
    }

    #[test]
    fn the_robot_arguments_are_checked_before_anything_starts() {
        let r = |b, ip, rt| Robot::resolve(b, ip, rt).map_err(|e| e.to_string());
        assert_eq!(
            r(Backend::Robot, None, None).unwrap_err(),
            "--backend robot needs --robot-ip IP (the robot's address, e.g. 172.16.0.2)"
        );
        assert!(r(Backend::Sim, Some("127.0.0.1"), None)
            .unwrap_err()
            .contains("not sim"));
        assert!(r(Backend::Sim, None, Some(Realtime::Ignore))
            .unwrap_err()
            .contains("--realtime-config"));
        assert!(r(Backend::Emulator, Some("10.0.0.1"), None)
            .unwrap_err()
            .contains("loopback address only"));
        assert!(r(Backend::Emulator, Some("localhost"), None)
            .unwrap_err()
            .contains("IPv4 loopback"));
        let p = r(Backend::Robot, Some("172.16.0.2"), None).expect("robot");
        assert_eq!(
            p.realtime,
            Realtime::Enforce,
            "a real robot enforces by default"
        );
        let e = r(Backend::Emulator, None, None).expect("emulator");
        assert_eq!((e.ip.as_str(), e.realtime), ("127.0.0.1", Realtime::Ignore));
        assert!(e.outlives_bridge() && !sim().outlives_bridge());
    }

    #[test]
    fn the_arm_is_the_flags_the_configs_or_the_robots() {
        use Arm::{Fr3, Panda};
        assert_eq!(resolve_arm(None, None, None).unwrap(), Panda);
        assert_eq!(resolve_arm(None, Some(Fr3), None).unwrap(), Fr3);
        assert_eq!(resolve_arm(Some(Panda), Some(Fr3), None).unwrap(), Panda);
        // A robot: the arm it reports; --arm overrides the config's, neither may name another.
        assert_eq!(resolve_arm(None, None, Some((Fr3, "ip"))).unwrap(), Fr3);
        assert_eq!(
            resolve_arm(Some(Fr3), Some(Panda), Some((Fr3, "ip"))).unwrap(),
            Fr3
        );
        let e = resolve_arm(Some(Panda), None, Some((Fr3, "127.0.3.20")))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "--arm panda: the robot at 127.0.3.20 is an FR3 (FCI protocol version 10); give \
             --arm fr3, or leave --arm out to run the arm the robot reports"
        );
        let e = resolve_arm(None, Some(Fr3), Some((Panda, "172.16.0.2")))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "--config: [stack] arm = \"fr3\", but the robot at 172.16.0.2 is a Panda (FCI \
             protocol version 5); set arm = \"panda\" or give --arm panda"
        );
    }

    #[test]
    fn the_scenario_goes_into_the_sections_over_the_users_file() {
        let s = default_scenario();
        let user = "[stack]\nlockstep_timeout = 9.0\n[shaper]\nmin_speed = 0.05\n\
                    [bridge.sim]\nsubsteps = 8\n[supervisor]\nexit_dwell = 2.0\n";
        let c = build(user, &s, Clock::Lockstep, &sim());
        // The user's values stay where the scenario sets nothing.
        assert_eq!(c.stack.lockstep_timeout, 9.0);
        assert_eq!(c.shaper.min_speed, 0.05);
        assert_eq!(c.bridge.sim.substeps, 8);
        assert_eq!(c.supervisor.exit_dwell, 2.0);
        // The run's and the scenario's on top.
        assert_eq!(c.stack.namespace, "ns");
        assert_eq!(c.stack.clock, ClockSetting::Lockstep);
        assert_eq!(c.bridge.max_ticks, 5500);
        assert!(c.bridge.wait_for_planner);
        assert_eq!(c.bridge.exposure_window, [0.1 * s.tf, 0.9 * s.tf]);
        assert_eq!((c.bridge.sim.seed, c.bridge.sim.q0), (s.seed, s.start()));
        assert_eq!(c.stack.arm, Arm::Panda);
        assert_eq!(c.planner.initial_state, InitialStateMode::Closed);
        assert_eq!(c.planner.goal_update, s.goal_update);
        assert_eq!(
            c.planner.dq_margin, [s.alpha; NJ],
            "α = 0.5 is below half of q̇_max"
        );
        assert_eq!(
            (
                c.shaper.nullspace,
                c.shaper.alpha,
                c.shaper.nullspace_profile
            ),
            (s.nullspace, s.alpha, s.nullspace_profile)
        );
        assert_eq!(c.shaper.sine_period, None);
        // The defaults in effect where neither sets a value: the processes' own.
        assert_eq!(c.planner.delay, PlannerConfig::default().delay);
        assert_eq!(c.friction, FrictionConfig::default());
        assert!(c.recorder.is_none() && c.fci.is_none());

        // Without null-space motion no margin; an open loop; α capped at half of q̇_max.
        let mut s2 = s.clone();
        s2.nullspace = false;
        s2.loop_mode = LoopMode::Open;
        s2.nullspace_sine_period = Some(3.0);
        let c = build("", &s2, Clock::Lockstep, &sim());
        assert_eq!(c.planner.dq_margin, [0.0; NJ]);
        assert_eq!(c.planner.initial_state, InitialStateMode::Open);
        assert_eq!(c.shaper.sine_period, Some(3.0));
        s2.nullspace = true;
        s2.alpha = 3.0;
        let c = build("", &s2, Clock::Lockstep, &sim());
        let half = Limits::panda().dq_max.map(|v| 0.5 * v);
        assert_eq!(c.planner.dq_margin, half);
    }

    #[test]
    fn the_file_reads_back_as_every_process_reads_it() {
        let s = default_scenario();
        let emu = Robot::resolve(Backend::Emulator, None, None).expect("emu");
        let user = "[friction]\nnear_zero = 0.05\n[recorder]\narm_period = 0.05\n";
        let user = UserConfig::parse(user, None).expect("user config");
        let setup = Setup {
            arm: Arm::Fr3,
            ..setup(Clock::Lockstep, &emu)
        };
        let mut c = RunConfig::build(&user, &s, &Limits::panda(), &setup).expect("config");
        assert_eq!(c.stack.arm, Arm::Fr3, "the run's arm, for every process");
        assert_eq!(
            c.fci.as_ref().map(|f| f.arm),
            Some(Arm::Fr3),
            "and the emulator"
        );
        c.record(Some(Path::new("/r/recording.rrd")), None);
        let text = c.to_toml().expect("renders");
        assert_eq!(read_back::<StackSection>(&text, "stack"), c.stack);
        assert_eq!(read_back::<RuntimeSection>(&text, "runtime"), c.runtime);
        assert_eq!(read_back::<BridgeConfig>(&text, "bridge"), c.bridge);
        assert_eq!(read_back::<PlannerConfig>(&text, "planner"), c.planner);
        assert_eq!(read_back::<ShaperConfig>(&text, "shaper"), c.shaper);
        assert_eq!(
            read_back::<SupervisorConfig>(&text, "supervisor"),
            c.supervisor
        );
        assert_eq!(read_back::<FrictionConfig>(&text, "friction"), c.friction);
        assert_eq!(Some(read_back::<FciConfig>(&text, "fci")), c.fci);
        let rec: toml::Table = read_back(&text, "recorder");
        assert_eq!(rec["arm_period"].as_float(), Some(0.05), "the user's stays");
        assert_eq!(rec["file"].as_str(), Some("/r/recording.rrd"));
        assert_eq!(rec["connect"].as_str(), Some(""));
        // The run's own friction threshold, for the summary's σ as for the estimator.
        assert_eq!(c.friction.near_zero, 0.05);
    }

    #[test]
    fn a_field_the_process_would_refuse_is_named_before_anything_is_written() {
        let user = UserConfig::parse("[planner]\ndelai = 0.01\n", None).expect("top level");
        let e = RunConfig::build(
            &user,
            &default_scenario(),
            &Limits::panda(),
            &setup(Clock::Lockstep, &sim()),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("--config: ") && e.contains("[planner]") && e.contains("delai"),
            "{e}"
        );
        let e = UserConfig::parse("[planer]\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown section [planer]"), "{e}");
    }

    #[test]
    fn the_run_config_of_each_backend() {
        let s = default_scenario();
        let c = build("", &s, Clock::Lockstep, &sim());
        assert_eq!(c.bridge.backend, BackendKind::Sim);
        assert!(c.fci.is_none());

        // The emulator: the same simulator (the user's [bridge.sim] with the scenario's values)
        // as [fci.sim], the Panda backend pointed at it; lockstep on both sides, full limits.
        let emu = Robot::resolve(Backend::Emulator, Some("127.0.3.50"), None).expect("emu");
        let c = build("[bridge.sim]\nsubsteps = 8\n", &s, Clock::Lockstep, &emu);
        assert_eq!(c.bridge.backend, BackendKind::Robot);
        let fci = c.fci.as_ref().expect("[fci]");
        assert_eq!(fci.sim, c.bridge.sim);
        assert_eq!(fci.sim.substeps, 8);
        assert_eq!(fci.address, "127.0.3.50");
        assert_eq!(fci.arm, Arm::Panda, "the run's arm");
        assert_eq!(fci.clock, unstuck_fci::Clock::Lockstep);
        assert!(c.bridge.robot.lockstep_robot);
        assert!(!c.bridge.robot.gap_tolerant);
        assert_eq!(c.planner.ddq_scale, 1.0);

        // The emulator is the run's arm; a config's [fci] arm naming another is refused.
        let user = UserConfig::parse("[fci]\narm = \"fr3\"\n", None).expect("user config");
        let e = RunConfig::build(&user, &s, &Limits::panda(), &setup(Clock::Lockstep, &emu))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "--config: [fci] arm = \"fr3\", but the run's arm is panda (--arm, else [stack] arm); \
             give --arm fr3 or leave [fci] arm out"
        );

        // Realtime on a robot: plan and command within jerk_max · 1 ms, unless the user says.
        let real = Robot::resolve(Backend::Robot, Some("172.16.0.2"), None).expect("robot");
        let c = build("", &s, Clock::Realtime, &real);
        assert_eq!(c.planner.ddq_scale, GAP_TOLERANT_DDQ_SCALE);
        assert!(c.bridge.robot.gap_tolerant);
        assert_eq!(c.bridge.robot.realtime_config, RealtimeSetting::Enforce);
        assert_eq!(c.bridge.robot.robot_ip, "172.16.0.2");
        assert!(c.fci.is_none());
        let c = build(
            "[planner]\nddq_scale = 0.8\n[bridge.panda]\ngap_tolerant = false\n",
            &s,
            Clock::Realtime,
            &real,
        );
        assert_eq!(c.planner.ddq_scale, 0.8);
        assert!(!c.bridge.robot.gap_tolerant);
    }

    #[test]
    fn the_users_planner_solver_and_priority_go_through() {
        let s = default_scenario();
        for name in ["clarabel", "active-set"] {
            let c = build(
                &format!("[planner]\nsolver = \"{name}\"\n"),
                &s,
                Clock::Lockstep,
                &sim(),
            );
            assert_eq!(c.planner.solver.as_str(), name);
            let back: PlannerConfig = read_back(&c.to_toml().unwrap(), "planner");
            assert_eq!(back.solver.as_str(), name);
        }
        let mut c = build("", &s, Clock::Realtime, &sim());
        assert!(!c.realtime_priority_off());
        c.no_realtime_priority();
        assert!(c.realtime_priority_off());
        let c = build(
            "[runtime]\nrealtime_priority = 0\n",
            &s,
            Clock::Realtime,
            &sim(),
        );
        assert!(c.realtime_priority_off());
    }
}
