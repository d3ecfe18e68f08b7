//! `unstuck run`: the launcher (ARCHITECTURE §2.3). It starts every process of the stack as its
//! own OS process, watches them, runs a scenario to its end, prints a human summary and writes the
//! JSON summary.
//!
//! Order of events: the run's config file is written (the user's `--config` with the scenario's
//! values on top) into the run directory; the planner, shaper and supervisor start and wait for
//! state; the scenario's goal is sent to the planner (accepted as pending: no state yet); then
//! the bridge starts the clock. That order makes lockstep runs deterministic from tick 0. The
//! bridge ends the run at the scenario's duration; the launcher then stops the others with
//! SIGTERM. A process that exits on its own is reported with its exit status and, with
//! `--restart on-failure`, started again. Scenario faults (`[[faults]]`) kill a process at a
//! given stack time and restart it after a delay, to see what the stack does.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use unstuck_model::{Panda, NJ};
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, FrictionStatsMsg, GoalRequest, GoalStatus, ModeEvent,
    PlannerStatus, RunReport, StateMsg, TrajectoryMsg,
};
use unstuck_runtime::{ConfigFile, Ipc};

use unstuck_dashboards::Series;

use crate::scenario::{Fault, LoopMode, Scenario, DEFAULT_SCENARIO};
use crate::summary::{Observed, ProcessReport, RunContext, Summary};

/// The processes, in start order (the bridge last: it starts the clock). The recorder runs
/// unless `--no-record` (and no `--connect`).
pub const PROCESSES: [&str; 6] = [
    "planner",
    "shaper",
    "supervisor",
    "friction",
    "recorder",
    "bridge",
];

/// Niceness of the recorder: an observer, it yields the CPU to the control loop's processes
/// (in realtime on two cores they compete for it).
const RECORDER_NICE: i32 = 10;

/// How long the launcher waits for every process to connect to `state` before it starts the
/// bridge (the recorder loads the arm's meshes first).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// How long the recorder may take to end after the bridge's `Finished`: its wait for the final
/// friction statistics (`final_wait`, 1 s) and its flush (`flush_timeout`, 10 s).
const RECORDER_END: Duration = Duration::from_secs(15);

/// Velocity (rad/s) below which friction statistics count as "near zero velocity" in the
/// summary (the friction estimator's default `near_zero`).
const FRICTION_NEAR_ZERO: f64 = 0.02;

/// Restart policy for processes that exit on their own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Restart {
    /// Report and go on without it.
    Never,
    /// Start it again when it exits with a failure (non-zero status or a signal).
    OnFailure,
}

/// Clock mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// Deterministic, as fast as the processes allow.
    Lockstep,
    /// 1 kHz wall clock.
    Realtime,
}

/// Which robot the bridge drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendArg {
    /// The simulator inside the bridge.
    Sim,
    /// A Franka Emika Panda at `--robot-ip`, through libfranka-rs (realtime only).
    Panda,
    /// `unstuck-fci`, a Panda on loopback that moves the simulator, through the Panda backend
    /// and the real FCI protocol.
    Emulator,
}

impl BackendArg {
    /// The name in the summary.
    pub fn name(self) -> &'static str {
        match self {
            BackendArg::Sim => "sim",
            BackendArg::Panda => "panda",
            BackendArg::Emulator => "emulator",
        }
    }
}

/// libfranka's `RealtimeConfig` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RealtimeArg {
    /// Refuse to run without a realtime kernel (what a real Panda needs).
    Enforce,
    /// Run without realtime priority.
    Ignore,
}

/// The robot a run drives, resolved from the arguments.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Robot {
    pub backend: BackendArg,
    /// The Panda's (or the emulator's) address.
    pub ip: String,
    pub realtime: RealtimeArg,
}

impl Robot {
    /// From `--backend`, `--robot-ip`, `--realtime-config`: a Panda needs its address; the
    /// emulator binds 127.0.0.1 unless told otherwise (loopback only).
    pub fn resolve(
        backend: BackendArg,
        ip: Option<&str>,
        realtime: Option<RealtimeArg>,
    ) -> Result<Robot> {
        let ip = match (backend, ip) {
            (BackendArg::Panda, None) => {
                bail!("--backend panda needs --robot-ip IP (the robot's address, e.g. 172.16.0.2)")
            }
            (BackendArg::Sim, Some(_)) => {
                bail!("--robot-ip is for --backend panda or emulator, not sim")
            }
            (BackendArg::Emulator, Some(ip)) => {
                let a: std::net::Ipv4Addr = ip.parse().map_err(|_| {
                    anyhow::anyhow!("--robot-ip {ip}: the emulator binds an IPv4 loopback address (127.0.0.0/8)")
                })?;
                if !a.is_loopback() {
                    bail!(
                        "--robot-ip {ip}: the emulator binds a loopback address only (127.0.0.0/8)"
                    );
                }
                ip.to_string()
            }
            (BackendArg::Emulator, None) => "127.0.0.1".to_string(),
            (_, ip) => ip.unwrap_or_default().to_string(),
        };
        if backend == BackendArg::Sim && realtime.is_some() {
            bail!("--realtime-config is for --backend panda or emulator, not sim");
        }
        let realtime = realtime.unwrap_or(match backend {
            BackendArg::Panda => RealtimeArg::Enforce,
            _ => RealtimeArg::Ignore,
        });
        Ok(Robot {
            backend,
            ip,
            realtime,
        })
    }
}

/// Arguments of `unstuck run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A shipped scenario's name or a scenario TOML file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    scenario: String,
    /// Clock mode (default: the scenario's, else the config's, else lockstep).
    #[arg(long, value_enum)]
    clock: Option<ClockArg>,
    /// The stack's config file (sections per process); the scenario's values go on top.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Write the JSON summary to this file (default: summary.json in the run directory).
    #[arg(long, value_name = "FILE.json")]
    summary: Option<PathBuf>,
    /// Directory for the run's config, logs and summary (default: runs/<scenario>-<unix time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Namespace of the stack's shared memory (default: the config's, else "unstuck").
    #[arg(long, value_name = "NAME")]
    namespace: Option<String>,
    /// What to do when a process exits on its own.
    #[arg(long, value_enum, default_value = "never")]
    restart: Restart,
    /// Record the run with Rerun to this file (default: recording.rrd in the run directory).
    #[arg(long, value_name = "FILE.rrd", conflicts_with = "no_record")]
    record: Option<PathBuf>,
    /// Do not write a recording (the recorder still runs with --connect).
    #[arg(long)]
    no_record: bool,
    /// Also stream the run to a Rerun viewer on this machine (loopback only), e.g.
    /// rerun+http://127.0.0.1:9876/proxy (start the viewer first: `rerun`).
    #[arg(long, value_name = "URL")]
    connect: Option<String>,
    /// Print the default config of every process (one file, a section each) and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Which robot the bridge drives: the simulator, a Panda (realtime only), or unstuck-fci
    /// (a Panda on loopback moving the simulator) through the Panda backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: BackendArg,
    /// The robot's address: required with --backend panda; with --backend emulator the
    /// loopback address unstuck-fci binds (default 127.0.0.1; port 1337).
    #[arg(long, value_name = "IP")]
    robot_ip: Option<String>,
    /// libfranka's realtime config (default: enforce for panda, ignore for emulator).
    #[arg(long, value_enum)]
    realtime_config: Option<RealtimeArg>,
    /// Realtime runs: do not ask for SCHED_FIFO and locked memory for the bridge, shaper and
    /// supervisor (sets `[runtime] realtime_priority = 0`; on by default where the system
    /// grants it).
    #[arg(long)]
    no_realtime_priority: bool,
}

/// The processes of the 1 kHz loop, which ask for `[runtime] realtime_priority` in realtime.
pub const LOOP_PROCESSES: [&str; 3] = ["bridge", "shaper", "supervisor"];

/// What a process's log says of its realtime priority: `Some(true)` granted, `Some(false)`
/// refused, `None` not asked (lockstep, or `realtime_priority = 0`). The last word counts (a
/// restarted process appends to its log).
pub fn priority_in_log(text: &str) -> Option<bool> {
    use unstuck_runtime::realtime::{GRANTED_LOG, REFUSED_LOG};
    text.lines().rev().find_map(|l| {
        if l.contains(GRANTED_LOG) {
            Some(true)
        } else if l.contains(REFUSED_LOG) {
            Some(false)
        } else {
            None
        }
    })
}

/// The summary's `priority` line of a realtime run: which loop processes the system granted
/// `SCHED_FIFO` (and locked memory), which it refused.
fn priority_line(procs: &[Proc], off: bool) -> String {
    if off {
        return "off ([runtime] realtime_priority = 0)".into();
    }
    let (mut granted, mut refused, mut unknown) = (vec![], vec![], vec![]);
    for p in procs.iter().filter(|p| LOOP_PROCESSES.contains(&p.name)) {
        let text = std::fs::read_to_string(&p.log).unwrap_or_default();
        match priority_in_log(&text) {
            Some(true) => granted.push(p.name),
            Some(false) => refused.push(p.name),
            None => unknown.push(p.name),
        }
    }
    let mut parts = vec![];
    if !granted.is_empty() {
        parts.push(format!("SCHED_FIFO granted: {}", granted.join(", ")));
    }
    if !refused.is_empty() {
        parts.push(format!(
            "refused: {} (their logs say why)",
            refused.join(", ")
        ));
    }
    if !unknown.is_empty() {
        parts.push(format!("not reported: {}", unknown.join(", ")));
    }
    parts.join("; ")
}

/// The directory a command writes to: `out` if given, else `runs/<name>-<unix time>`.
pub fn out_dir(out: Option<&Path>, name: &str) -> PathBuf {
    match out {
        Some(d) => d.to_path_buf(),
        None => {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0);
            PathBuf::from("runs").join(format!("{name}-{secs}"))
        }
    }
}

/// `unstuck run` as a child process, as the benches run it (every case a real stack): the
/// scenario file, the clock (`"lockstep"` or `"realtime"`), no recording, its own namespace and
/// run directory. Add arguments, then `output()`; the run's `summary.json` is in `run_dir`.
pub fn child_run(
    exe: &Path,
    scenario: &Path,
    clock: &str,
    namespace: &str,
    run_dir: &Path,
) -> std::process::Command {
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("run")
        .arg("--scenario")
        .arg(scenario)
        .args(["--clock", clock, "--no-record", "--namespace", namespace])
        .arg("--out")
        .arg(run_dir);
    cmd
}

/// Where the service binaries are: beside this executable (as cargo builds them), or in
/// `UNSTUCK_BIN_DIR`.
pub fn bin_dir() -> Result<PathBuf> {
    if let Ok(d) = std::env::var("UNSTUCK_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("locating the unstuck executable")?;
    Ok(exe
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".")))
}

fn binary(dir: &Path, process: &str) -> Result<PathBuf> {
    let p = dir.join(format!("unstuck-{process}{}", std::env::consts::EXE_SUFFIX));
    if !p.exists() {
        bail!(
            "{} is not built (build every binary with `cargo build --release`, or set UNSTUCK_BIN_DIR)",
            p.display()
        );
    }
    Ok(p)
}

fn set(table: &mut toml::Table, path: &[&str], value: toml::Value) {
    let (last, parents) = path.split_last().expect("non-empty path");
    let mut t = table;
    for key in parents {
        let entry = t
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if !entry.is_table() {
            *entry = toml::Value::Table(toml::Table::new());
        }
        t = entry.as_table_mut().expect("just made a table");
    }
    t.insert(last.to_string(), value);
}

fn floats(v: &[f64]) -> toml::Value {
    toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect())
}

/// The run's config: the user's file with the scenario's values on top.
pub fn run_config(
    base: &toml::Table,
    scenario: &Scenario,
    panda: &Panda,
    namespace: &str,
    clock: ClockArg,
    robot: &Robot,
) -> Result<toml::Table> {
    let mut t = base.clone();
    set(
        &mut t,
        &["stack", "namespace"],
        toml::Value::String(namespace.into()),
    );
    let clock_name = match clock {
        ClockArg::Lockstep => "lockstep",
        ClockArg::Realtime => "realtime",
    };
    set(
        &mut t,
        &["stack", "clock"],
        toml::Value::String(clock_name.into()),
    );
    let ticks = (scenario.duration() / 1e-3).round() as i64;
    set(
        &mut t,
        &["bridge", "max_ticks"],
        toml::Value::Integer(ticks),
    );
    // The planner is started first; in lockstep the bridge waits for it before tick 1, so the
    // first plan answers state 0 in every run.
    set(
        &mut t,
        &["bridge", "wait_for_planner"],
        toml::Value::Boolean(true),
    );
    set(
        &mut t,
        &["bridge", "exposure_window"],
        floats(&[0.1 * scenario.tf, 0.9 * scenario.tf]),
    );
    set(
        &mut t,
        &["bridge", "sim", "seed"],
        toml::Value::Integer(scenario.seed as i64),
    );
    set(&mut t, &["bridge", "sim", "q0"], floats(&scenario.q0));
    let pushes = toml::Value::try_from(&scenario.pushes).context("scenario pushes")?;
    set(&mut t, &["bridge", "sim", "pushes"], pushes);
    let guides = toml::Value::try_from(&scenario.guides).context("scenario guides")?;
    set(&mut t, &["bridge", "sim", "guides"], guides);
    let bridge_backend = match robot.backend {
        BackendArg::Sim => "sim",
        BackendArg::Panda | BackendArg::Emulator => "panda",
    };
    set(
        &mut t,
        &["bridge", "backend"],
        toml::Value::String(bridge_backend.into()),
    );
    if robot.backend != BackendArg::Sim {
        // Whether the user's config sets the value at `path`.
        let user_has = |path: &[&str]| {
            let Some((last, parents)) = path.split_last() else {
                return false;
            };
            let mut t = base;
            for k in parents {
                match t.get(*k).and_then(|v| v.as_table()) {
                    Some(inner) => t = inner,
                    None => return false,
                }
            }
            t.contains_key(*last)
        };
        // A robot on its own clock fills a cycle whose command is late by repeating the last
        // one (its acceleration drops to zero): plan and command within 0.49 · q̈_max = jerk_max
        // · 1 ms on every Panda joint, so that no late command trips its jerk check. In
        // lockstep the emulator waits for every command: nothing is late, full limits (and the
        // same states as the simulator backend).
        let realtime = clock == ClockArg::Realtime;
        if realtime && !user_has(&["planner", "ddq_scale"]) {
            set(
                &mut t,
                &["planner", "ddq_scale"],
                toml::Value::Float(GAP_TOLERANT_DDQ_SCALE),
            );
        }
        if !user_has(&["bridge", "panda", "gap_tolerant"]) {
            set(
                &mut t,
                &["bridge", "panda", "gap_tolerant"],
                toml::Value::Boolean(realtime),
            );
        }
        set(
            &mut t,
            &["bridge", "panda", "robot_ip"],
            toml::Value::String(robot.ip.clone()),
        );
        let rt = match robot.realtime {
            RealtimeArg::Enforce => "enforce",
            RealtimeArg::Ignore => "ignore",
        };
        set(
            &mut t,
            &["bridge", "panda", "realtime_config"],
            toml::Value::String(rt.into()),
        );
    }
    if robot.backend == BackendArg::Emulator {
        // The emulated robot is the simulator the sim backend would run: the same
        // `[bridge.sim]` (the user's, with the scenario's values on top) as `[fci.sim]`.
        let sim = t
            .get("bridge")
            .and_then(|b| b.get("sim"))
            .cloned()
            .unwrap_or_else(|| toml::Value::Table(toml::Table::new()));
        set(&mut t, &["fci", "sim"], sim);
        set(
            &mut t,
            &["fci", "address"],
            toml::Value::String(robot.ip.clone()),
        );
        set(
            &mut t,
            &["fci", "clock"],
            toml::Value::String(clock_name.into()),
        );
        // In lockstep the emulator waits for every command: the bridge may too.
        set(
            &mut t,
            &["bridge", "panda", "lockstep_robot"],
            toml::Value::Boolean(clock == ClockArg::Lockstep),
        );
    }
    let loop_name = match scenario.loop_mode {
        LoopMode::Closed => "closed",
        LoopMode::Open => "open",
    };
    set(
        &mut t,
        &["planner", "initial_state"],
        toml::Value::String(loop_name.into()),
    );
    // The planner keeps room in the velocity bound for the null-space motion (Sec. II-B): |q̇_NS,i|
    // ≤ α because q̇_nsu is a unit vector; capped at half of q̇_max so that a large α (the paper's
    // Experiment 1 uses 3 rad/s) still leaves a plan; the supervisor's gate holds the limit.
    let margin: Vec<f64> = (0..NJ)
        .map(|i| {
            if scenario.nullspace {
                scenario.alpha.min(0.5 * panda.limits().dq_max[i])
            } else {
                0.0
            }
        })
        .collect();
    set(&mut t, &["planner", "dq_margin"], floats(&margin));
    set(
        &mut t,
        &["shaper", "nullspace"],
        toml::Value::Boolean(scenario.nullspace),
    );
    set(
        &mut t,
        &["shaper", "alpha"],
        toml::Value::Float(scenario.alpha),
    );
    set(
        &mut t,
        &["shaper", "nullspace_period"],
        toml::Value::Float(scenario.nullspace_period),
    );
    set(
        &mut t,
        &["shaper", "nullspace_profile"],
        toml::Value::String(scenario.nullspace_profile.as_str().into()),
    );
    set(
        &mut t,
        &["planner", "goal_update"],
        toml::Value::String(scenario.goal_update.as_str().into()),
    );
    if let Some(p) = scenario.nullspace_sine_period {
        set(&mut t, &["shaper", "sine_period"], toml::Value::Float(p));
    }
    Ok(t)
}

/// One process of the stack, as the launcher runs it.
#[derive(Debug)]
struct Proc {
    name: &'static str,
    binary: PathBuf,
    config: PathBuf,
    log: PathBuf,
    child: Option<Child>,
    pid: u32,
    restarts: u32,
    exit: Option<String>,
    /// Killed on purpose (a scenario fault): its exit is expected.
    killed_by_fault: bool,
    /// Niceness the process runs at (0: the launcher's).
    nice: i32,
    /// CPU time (s) read just before it was stopped.
    cpu_s: Option<f64>,
}

/// CPU time (user + system, s) of a running process, from `/proc/PID/stat` (fields 14 and 15,
/// in USER_HZ = 100 ticks per second on Linux).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => c.to_string(),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

impl Proc {
    /// `unstuck-<name>` with the run's config, logging to `RUN_DIR/<name>.log`, not started.
    fn new(name: &'static str, binary: PathBuf, config: &Path, run_dir: &Path, nice: i32) -> Proc {
        Proc {
            name,
            binary,
            config: config.to_path_buf(),
            log: run_dir.join(format!("{name}.log")),
            child: None,
            pid: 0,
            restarts: 0,
            exit: None,
            killed_by_fault: false,
            nice,
            cpu_s: None,
        }
    }

    /// The error for a process that exited (`status`) before `when`, with its log's last lines.
    fn exited_early(&self, status: ExitStatus, when: &str) -> anyhow::Error {
        anyhow::anyhow!(
            "unstuck-{} exited with status {} before {when}; its log ({}):\n{}",
            self.name,
            describe(status),
            self.log.display(),
            tail(&self.log, 10)
        )
    }

    fn start(&mut self) -> Result<()> {
        let log = File::options()
            .create(true)
            .append(true)
            .open(&self.log)
            .with_context(|| format!("log file {}", self.log.display()))?;
        let child = Command::new(&self.binary)
            .arg("--config")
            .arg(&self.config)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", self.binary.display()))?;
        self.pid = child.id();
        self.child = Some(child);
        self.exit = None;
        self.killed_by_fault = false;
        if self.nice != 0 {
            let pid = rustix::process::Pid::from_raw(self.pid as i32);
            if let Err(e) = rustix::process::setpriority_process(pid, self.nice) {
                eprintln!(
                    "warning: could not lower the priority of {} (nice {}): {e}",
                    self.name, self.nice
                );
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for the process to exit by itself.
    fn wait_exit(&mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while self.child.is_some() && Instant::now() < deadline {
            if self.poll().is_none() {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }

    /// The exit status if it has exited since the last call.
    fn poll(&mut self) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(s)) => {
                self.child = None;
                self.exit = Some(describe(s));
                Some(s)
            }
            _ => None,
        }
    }

    fn signal(&self, sig: rustix::process::Signal) {
        if self.child.is_some() {
            if let Some(pid) = rustix::process::Pid::from_raw(self.pid as i32) {
                let _ = rustix::process::kill_process(pid, sig);
            }
        }
    }

    /// SIGTERM, then SIGKILL after `grace`.
    fn stop(&mut self, grace: Duration) {
        if self.child.is_none() {
            return;
        }
        self.cpu_s = cpu_seconds(self.pid);
        // A process a fault left stopped gets SIGTERM only once it runs again.
        self.signal(rustix::process::Signal::CONT);
        self.signal(rustix::process::Signal::TERM);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if self.poll().is_some() {
                if self.exit.as_deref() == Some("0") {
                    self.exit = Some("terminated".into());
                }
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.child = None;
        self.exit = Some("killed after SIGTERM timeout".into());
    }

    /// Starts it again after it died (a fault's restart, or `--restart on-failure`). The
    /// recorder gets a file of its own for each incarnation (`recording.1.rrd`, …: a new
    /// recorder would overwrite what the one before wrote), through a copy of the run's config
    /// with `[recorder] file` changed. Returns that file.
    fn restart(&mut self) -> Result<Option<PathBuf>> {
        self.restarts += 1;
        let mut file = None;
        if self.name == "recorder" {
            let text = std::fs::read_to_string(&self.config)
                .with_context(|| format!("reading {}", self.config.display()))?;
            let mut table: toml::Table = text
                .parse()
                .with_context(|| format!("parsing {}", self.config.display()))?;
            let old = table
                .get("recorder")
                .and_then(|r| r.get("file"))
                .and_then(|f| f.as_str())
                .unwrap_or_default()
                .to_string();
            if !old.is_empty() {
                let path = PathBuf::from(&old);
                let stem = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("recording");
                // `recording.1` (the previous restart's) → `recording`.
                let stem = match stem.rsplit_once('.') {
                    Some((base, n)) if n.parse::<u32>().is_ok() => base,
                    _ => stem,
                };
                let new = path.with_file_name(format!("{stem}.{}.rrd", self.restarts));
                set(
                    &mut table,
                    &["recorder", "file"],
                    toml::Value::String(new.display().to_string()),
                );
                let config = self
                    .config
                    .with_file_name(format!("config.recorder.{}.toml", self.restarts));
                std::fs::write(&config, toml::to_string(&table)?)
                    .with_context(|| format!("writing {}", config.display()))?;
                self.config = config;
                file = Some(new);
            }
        }
        self.start()?;
        Ok(file)
    }

    fn report(&self) -> ProcessReport {
        ProcessReport {
            name: self.name.to_string(),
            pid: self.pid,
            restarts: self.restarts,
            exit: self.exit.clone().unwrap_or_else(|| "running".into()),
            log: self.log.display().to_string(),
            cpu_s: self.cpu_s,
        }
    }
}

/// The last lines of a log file, for error messages.
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// `"; recording goes on in FILE"` for a restarted recorder's event line.
fn recording_note(file: Option<&Path>) -> String {
    file.map(|f| format!("; recording goes on in {}", f.display()))
        .unwrap_or_default()
}

/// A scenario fault and how far it got.
struct FaultState {
    fault: Fault,
    started: bool,
    /// Stack time at which a killed process starts again.
    restart_at: Option<f64>,
    /// Wall time at which a stopped process continues.
    cont_at: Option<Instant>,
    /// Wall time at which a killed bridge starts again (the stack's time stands still without
    /// a bridge).
    bridge_restart_at: Option<Instant>,
}

/// The processes between the plan and the robot: without one of them the arm cannot reach its
/// goal.
const CONTROL: [&str; 3] = ["planner", "shaper", "supervisor"];

/// `[planner] ddq_scale` of a realtime run on a Panda (or the emulator): jerk_max · 1 ms is
/// half of q̈_max on every Panda joint; a little below it.
const GAP_TOLERANT_DDQ_SCALE: f64 = 0.49;

/// What unstuck-fci logs once it listens.
const EMULATOR_READY: &str = "unstuck-fci ready";
/// How long the emulator may take to listen.
const EMULATOR_TIMEOUT: Duration = Duration::from_secs(20);

/// Waits until `p`'s log has a line containing `ready`; fails with its log when it exits or
/// does not say so within `timeout`.
fn wait_ready(p: &mut Proc, ready: &str, timeout: Duration) -> Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        if std::fs::read_to_string(&p.log).is_ok_and(|t| t.contains(ready)) {
            return Ok(());
        }
        if let Some(status) = p.poll() {
            return Err(p.exited_early(status, "it was ready"));
        }
        if Instant::now() >= deadline {
            bail!(
                "unstuck-{} did not say `{ready}` within {} s; its log ({}):\n{}",
                p.name,
                timeout.as_secs(),
                p.log.display(),
                tail(&p.log, 10)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Runs `unstuck-<name> --config FILE --check-config`: the process's own checks of its section.
fn check_config(name: &str, binary: &Path, config: &Path) -> Result<()> {
    let out = Command::new(binary)
        .arg("--config")
        .arg(config)
        .arg("--check-config")
        .output()
        .with_context(|| format!("starting {}", binary.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let err = err.trim().trim_start_matches("error: ");
        bail!("unstuck-{name} refuses the run's config: {err}");
    }
    Ok(())
}

/// Waits until every started process (and the launcher) subscribes to `state`, so that none
/// misses the first states; fails with the log of a process that exits meanwhile.
fn wait_connected(ipc: &Ipc, procs: &mut [Proc]) -> Result<()> {
    let want = procs.len() + 1;
    let deadline = Instant::now() + CONNECT_TIMEOUT;
    loop {
        if ipc.subscriber_count::<StateMsg>()? >= want {
            return Ok(());
        }
        for p in procs.iter_mut() {
            if let Some(status) = p.poll() {
                return Err(p.exited_early(status, "the run started"));
            }
        }
        if Instant::now() >= deadline {
            bail!(
                "the stack's processes did not all connect to state within {} s",
                CONNECT_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Prints the default config of every process as one file.
fn print_default_config(dir: &Path) -> Result<()> {
    let mut merged = toml::Table::new();
    // The emulated Panda's `[fci]` too: `--backend emulator` reads it from the same file.
    for p in PROCESSES.into_iter().chain(["fci"]) {
        let out = Command::new(binary(dir, p)?)
            .arg("--print-default-config")
            .output()?;
        if !out.status.success() {
            bail!(
                "unstuck-{p} --print-default-config failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let t: toml::Table = toml::from_str(&String::from_utf8_lossy(&out.stdout))
            .with_context(|| format!("unstuck-{p} --print-default-config"))?;
        for (k, v) in t {
            merged.entry(k).or_insert(v);
        }
    }
    print!("{}", toml::to_string(&merged)?);
    Ok(())
}

/// Runs `unstuck run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let dir = bin_dir()?;
    if args.print_default_config {
        return print_default_config(&dir);
    }
    let panda = Panda::from_embedded()?;
    let mut scenario = Scenario::load(&args.scenario, panda.limits())?;
    let user =
        ConfigFile::read(args.config.as_deref()).map_err(|e| anyhow::anyhow!("--config: {e}"))?;
    let user_table: toml::Table = match &args.config {
        Some(p) => toml::from_str(&std::fs::read_to_string(p)?)?,
        None => toml::Table::new(),
    };
    let stack: unstuck_runtime::StackSection = user
        .section("stack")
        .map_err(|e| anyhow::anyhow!("--config: {e}"))?;
    let namespace = args.namespace.clone().unwrap_or(stack.namespace.clone());
    let from_setting = |c: unstuck_runtime::ClockSetting| match c {
        unstuck_runtime::ClockSetting::Lockstep => ClockArg::Lockstep,
        unstuck_runtime::ClockSetting::Realtime => ClockArg::Realtime,
    };
    let robot = Robot::resolve(args.backend, args.robot_ip.as_deref(), args.realtime_config)?;
    // A real Panda does not wait for commands: realtime whatever the scenario says, and an
    // explicit lockstep is an error.
    let clock = match (robot.backend, args.clock) {
        (BackendArg::Panda, Some(ClockArg::Lockstep)) => bail!(
            "--clock lockstep: a real Panda does not wait for commands; use --clock realtime (or --backend emulator)"
        ),
        (BackendArg::Panda, _) => ClockArg::Realtime,
        _ => args
            .clock
            .or(scenario.clock.map(from_setting))
            .unwrap_or(from_setting(stack.clock)),
    };
    // A soak's goals, pushes and faults, drawn once from the seed.
    let soak_goals = match &scenario.soak {
        Some(soak) => {
            let plan = crate::soak::schedule(
                soak,
                scenario.tf,
                panda.limits(),
                scenario.seed,
                clock == ClockArg::Lockstep,
            );
            scenario.pushes.extend(plan.pushes);
            scenario.faults.extend(plan.faults);
            plan.goals
        }
        None => vec![],
    };
    let recorder = !args.no_record || args.connect.is_some();
    let names: Vec<&'static str> = PROCESSES
        .into_iter()
        .filter(|p| *p != "recorder" || recorder)
        .collect();
    let binaries: Vec<PathBuf> = names
        .iter()
        .map(|p| binary(&dir, p))
        .collect::<Result<_>>()?;

    let run_dir = out_dir(args.out.as_deref(), &scenario.name);
    let new_dir = !run_dir.exists();
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("run directory {}", run_dir.display()))?;
    let config_path = run_dir.join("config.toml");
    let mut table = run_config(&user_table, &scenario, &panda, &namespace, clock, &robot)?;
    if args.no_realtime_priority {
        set(
            &mut table,
            &["runtime", "realtime_priority"],
            toml::Value::Integer(0),
        );
    }
    let priority_off = table
        .get("runtime")
        .and_then(|r| r.get("realtime_priority"))
        .and_then(toml::Value::as_integer)
        == Some(0);
    let record = match (&args.record, args.no_record) {
        (_, true) => None,
        (Some(f), false) => Some(f.clone()),
        (None, false) => Some(run_dir.join("recording.rrd")),
    };
    if recorder {
        let file = record.as_ref().map(|f| f.display().to_string());
        set(
            &mut table,
            &["recorder", "file"],
            toml::Value::String(file.unwrap_or_default()),
        );
        set(
            &mut table,
            &["recorder", "connect"],
            toml::Value::String(args.connect.clone().unwrap_or_default()),
        );
    }
    std::fs::write(&config_path, toml::to_string(&table)?)
        .with_context(|| format!("writing {}", config_path.display()))?;
    // The emulated Panda, when there is one: started (and checked) first, stopped last.
    let emulator_bin = match robot.backend {
        BackendArg::Emulator => Some(binary(&dir, "fci")?),
        _ => None,
    };
    // Every process checks its section before any starts: a bad value stops the run here,
    // with the process's own message, and nothing has moved.
    let checks = emulator_bin.as_ref().map(|b| ("fci", b));
    for (name, bin) in checks
        .into_iter()
        .chain(names.iter().copied().zip(&binaries))
    {
        if let Err(e) = check_config(name, bin, &config_path) {
            if new_dir {
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            return Err(e);
        }
    }

    let ipc = Ipc::new("launcher", &namespace)?;
    // A second stack on a namespace in use would mix its messages with the first's (which
    // refuses them: another session, stale ticks), and neither run would mean anything.
    // (`unstuck status`, `unstuck goal` and other tools may be there: only a stack's own
    // processes count.)
    let peers: Vec<String> = ipc
        .alive_peers()
        .into_iter()
        .filter(|(name, _)| name == "launcher" || PROCESSES.contains(&name.as_str()))
        .map(|(name, pid)| format!("{name} (pid {pid})"))
        .collect();
    if !peers.is_empty() {
        if new_dir {
            let _ = std::fs::remove_dir_all(&run_dir);
        }
        bail!(
            "namespace {namespace} is in use by a running stack ({}): stop it, or give this run \
             another namespace (--namespace NAME)",
            peers.join(", ")
        );
    }
    // Polled subscribers (no listeners): the launcher watches without costing the control loop
    // a notification per message.
    let reports = ipc.subscriber_polled::<RunReport>()?;
    let events = ipc.subscriber_polled::<BridgeEvent>()?;
    let modes = ipc.subscriber_polled::<ModeEvent>()?;
    let statuses = ipc.subscriber_polled::<PlannerStatus>()?;
    let states = ipc.subscriber_polled::<StateMsg>()?;
    let trajectories = ipc.subscriber_polled::<TrajectoryMsg>()?;
    let friction = ipc.subscriber_polled::<FrictionStatsMsg>()?;
    let goals = ipc.goal_client()?;

    let mut procs: Vec<Proc> = names
        .iter()
        .zip(binaries)
        .map(|(name, binary)| {
            let nice = if *name == "recorder" {
                RECORDER_NICE
            } else {
                0
            };
            Proc::new(name, binary, &config_path, &run_dir, nice)
        })
        .collect();
    let wall = Instant::now();
    out!(
        "unstuck run: {} ({:?} clock, namespace {}, {} backend), files in {}",
        scenario.name,
        clock,
        namespace,
        robot.backend.name(),
        run_dir.display()
    );
    let mut emulator = match emulator_bin {
        Some(binary) => {
            let mut p = Proc::new("fci", binary, &config_path, &run_dir, 0);
            p.start()?;
            if let Err(e) = wait_ready(&mut p, EMULATOR_READY, EMULATOR_TIMEOUT) {
                p.stop(Duration::from_secs(3));
                return Err(e);
            }
            Some(p)
        }
        None => None,
    };

    let mut series = Series::new((scenario.duration() / 1e-3) as usize + 16)?;
    let mut observed = Observed::with_capacity((scenario.duration() / 1e-3) as usize + 16);
    let outcome = drive(
        &scenario,
        &soak_goals,
        args.restart,
        robot.backend != BackendArg::Sim,
        &mut procs,
        &ipc,
        &goals,
        Observers {
            reports: &reports,
            events: &events,
            modes: &modes,
            statuses: &statuses,
            states: &states,
            trajectories: &trajectories,
            friction: &friction,
        },
        Tally {
            series: &mut series,
            observed: &mut observed,
        },
    );
    // The control processes not running when the bridge ended (a crash, or a fault without a
    // restart): a goal not reached is put down to them. The observers (recorder, friction
    // estimator) cannot keep the arm from its goal.
    let lost: Vec<String> = procs
        .iter_mut()
        .filter(|p| CONTROL.contains(&p.name))
        .filter_map(|p| {
            p.poll();
            p.child.is_none().then(|| {
                format!(
                    "{} ({})",
                    p.name,
                    p.exit.as_deref().unwrap_or("not started")
                )
            })
        })
        .collect();
    // After the bridge's `Finished` the recorder ends by itself (once the final friction
    // statistics are in and its file is flushed); otherwise, and for the others, SIGTERM (the
    // recorder then flushes what it has).
    let finished = outcome
        .as_ref()
        .is_ok_and(|o| o.report.is_some_and(|r| r.finished == 1));
    if let (true, Some(r)) = (finished, procs.iter_mut().find(|p| p.name == "recorder")) {
        r.wait_exit(RECORDER_END);
    }
    for p in procs.iter_mut() {
        let grace = if p.name == "recorder" {
            RECORDER_END
        } else {
            Duration::from_secs(3)
        };
        p.stop(grace);
    }
    // The robot outlives the stack: the emulator stops last.
    if let Some(e) = emulator.as_mut() {
        e.stop(Duration::from_secs(3));
    }
    let mut outcome = outcome?;
    // The friction estimator publishes its final statistics on the bridge's `Finished` and on
    // SIGTERM.
    drain(&friction, |f| {
        if unstuck_friction::validate_stats(&f).is_ok() {
            outcome.friction = Some(f);
        }
    })?;
    let dispersion = outcome
        .friction
        .map(|f| unstuck_friction::dispersion(&f, FRICTION_NEAR_ZERO));
    // A soak's final pose is judged against its last goal (each goal is judged in its report).
    let (final_goal, final_tf) = soak_goals
        .last()
        .map_or((scenario.goal, scenario.tf), |g| (g.q_f, g.t_f));
    let ctx = RunContext {
        scenario: scenario.name.clone(),
        clock: format!("{clock:?}").to_lowercase(),
        namespace,
        status: outcome.status.clone(),
        goal: final_goal,
        state_at_tf: observed.q_at_or_after((final_tf / 1e-3).round() as u64),
        tolerance: (scenario.goal_tolerance_mm, scenario.goal_tolerance_deg),
        lost,
        plan_misses: outcome.plan_misses,
        mode_switches: outcome.mode_switches,
        replans: outcome.planner.map(|s| s.replans).unwrap_or(0),
        replan_failures: outcome.planner.map(|s| s.failures).unwrap_or(0),
        metaperiod_ticks: outcome.planner.map(|s| s.metaperiod_ticks),
        delay_ticks: outcome.planner.map(|s| s.delay_ticks),
        run_wall_s: outcome.run_wall_s,
        nullspace_drift: observed.drift(
            &panda,
            scenario.tf,
            &scenario.pushes,
            outcome.planner.map_or(0, |s| u64::from(s.delay_ticks)),
        ),
        pushes: observed.push_recoveries(
            &scenario.pushes,
            outcome.planner.map_or(0, |s| u64::from(s.delay_ticks)),
        ),
        wall_s: wall.elapsed().as_secs_f64(),
        events: outcome.events.clone(),
        processes: procs
            .iter()
            .chain(emulator.as_ref())
            .map(Proc::report)
            .collect(),
        backend: robot.backend.name().to_string(),
        robot_ip: (robot.backend != BackendArg::Sim).then(|| robot.ip.clone()),
        run_dir: run_dir.display().to_string(),
        recording: record.as_ref().map(|f| f.display().to_string()),
        viewer: args.connect.clone(),
        friction_near_zero: dispersion.map(|d| d.map(|x| x.near_zero)),
        friction_elsewhere: dispersion.map(|d| d.map(|x| x.elsewhere)),
    };
    let Some(report) = outcome.report else {
        // The bridge ended before its first report: its own error line says why (a robot
        // that cannot be reached, a refused config).
        let log = run_dir.join("bridge.log");
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        match text.lines().rev().find(|l| l.starts_with("error: ")) {
            Some(line) => bail!(
                "the bridge stopped before the run started: {} (log: {})",
                line.trim_start_matches("error: "),
                log.display()
            ),
            None => bail!(
                "{}: the bridge published no run report (see {})",
                outcome.status,
                run_dir.display()
            ),
        }
    };
    let mut summary = Summary::new(&panda, &report, ctx);
    if scenario.soak.is_some() {
        let mut goals = vec![(1, scenario.goal, scenario.tf)];
        goals.extend(soak_goals.iter().map(|g| (g.id, g.q_f, g.t_f)));
        let soak = crate::summary::SoakReport::new(
            &panda,
            &observed,
            &goals,
            &outcome.soak_refused,
            &outcome.replan_failures,
            (scenario.goal_tolerance_mm, scenario.goal_tolerance_deg),
            outcome.sampler.summary(),
        );
        outcome.sampler.write(&run_dir.join("resources.csv"))?;
        // The run's own status (a process lost, the bridge's end) stands; otherwise the goals.
        if summary.status == "completed" || summary.status == "goal not reached" {
            summary.status = soak.status();
        }
        summary.soak = Some(soak);
    }
    summary.print_human();
    if clock == ClockArg::Realtime {
        out!("priority        {}", priority_line(&procs, priority_off));
    }
    // The time series of the run and the paper-style figures drawn from it.
    if let Some(f) = outcome.friction {
        series.on_friction_stats(&f);
    }
    match series.save(&run_dir) {
        Ok(files) => match unstuck_dashboards::render(&run_dir, &run_dir.join("figures")) {
            Ok(r) => out!(
                "figures         {} PNGs in {} (data: {})",
                r.written.len(),
                run_dir.join("figures").display(),
                files.series.display()
            ),
            Err(e) => eprintln!("warning: figures not drawn: {e}"),
        },
        Err(e) => eprintln!("warning: time series not saved: {e}"),
    }
    let summary_path = args
        .summary
        .clone()
        .unwrap_or_else(|| run_dir.join("summary.json"));
    std::fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| format!("--summary {}", summary_path.display()))?;
    out!("summary         {}", summary_path.display());
    if summary.status != "completed" {
        let g = &summary.goal_check;
        bail!(
            "run did not complete: {} (at T_F the end effector was {:.3} mm, {:.3} deg from the \
             goal; tolerance {} mm, {} deg)",
            summary.status,
            g.position_error_mm,
            g.orientation_error_deg,
            g.tolerance_mm,
            g.tolerance_deg
        );
    }
    Ok(())
}

struct Observers<'a> {
    reports: &'a unstuck_runtime::Subscriber<RunReport>,
    events: &'a unstuck_runtime::Subscriber<BridgeEvent>,
    modes: &'a unstuck_runtime::Subscriber<ModeEvent>,
    statuses: &'a unstuck_runtime::Subscriber<PlannerStatus>,
    states: &'a unstuck_runtime::Subscriber<StateMsg>,
    trajectories: &'a unstuck_runtime::Subscriber<TrajectoryMsg>,
    friction: &'a unstuck_runtime::Subscriber<FrictionStatsMsg>,
}

/// What the launcher keeps of the stack's messages: the per-tick series (`series.csv`) and what
/// the summary's measures are computed from. Both see every message.
struct Tally<'a> {
    series: &'a mut Series,
    observed: &'a mut Observed,
}

impl Tally<'_> {
    fn on_mode(&mut self, m: &ModeEvent) {
        self.series.on_mode(m);
        self.observed.on_mode(m);
    }

    fn on_state(&mut self, s: &StateMsg) {
        self.series.on_state(s);
        self.observed.on_state(s);
    }

    fn on_trajectory(&mut self, t: &TrajectoryMsg) {
        self.series.on_trajectory(t);
        self.observed.on_trajectory(t);
    }
}

#[derive(Debug, Default)]
struct Outcome {
    status: String,
    /// A soak's goals the planner refused: (id, reason).
    soak_refused: Vec<(u64, String)>,
    /// A soak's process samples.
    sampler: crate::soak::Sampler,
    report: Option<RunReport>,
    planner: Option<PlannerStatus>,
    /// The planner's first failed replan of each goal: (goal id, its error).
    replan_failures: Vec<(u64, String)>,
    plan_misses: u64,
    mode_switches: u64,
    events: Vec<String>,
    friction: Option<FrictionStatsMsg>,
    /// Wall time from the bridge's start to its end (s).
    run_wall_s: f64,
}

impl Outcome {
    /// The planner's newest status, and the reason of a goal's first failed replan.
    fn on_planner_status(&mut self, s: PlannerStatus) {
        if s.failures > 0
            && s.goal_id != 0
            && !s.last_error.as_str().is_empty()
            && !self.replan_failures.iter().any(|(id, _)| *id == s.goal_id)
        {
            let why = s.last_error.as_str().to_string();
            self.replan_failures.push((s.goal_id, why));
        }
        self.planner = Some(s);
    }
}

fn drain<T: unstuck_runtime::Message>(
    sub: &unstuck_runtime::Subscriber<T>,
    mut f: impl FnMut(T),
) -> Result<()> {
    while let Some(m) = sub.receive()? {
        f(m);
    }
    Ok(())
}

/// `robot_outlives_bridge`: the robot is a process of its own (a Panda, unstuck-fci), so a bridge
/// killed by a fault can be started again and reconnect; with the simulator inside the bridge
/// the robot goes with it.
#[allow(clippy::too_many_arguments)]
fn drive(
    scenario: &Scenario,
    soak_goals: &[crate::soak::SoakGoal],
    restart: Restart,
    robot_outlives_bridge: bool,
    procs: &mut [Proc],
    ipc: &Ipc,
    goals: &unstuck_runtime::GoalClient,
    obs: Observers<'_>,
    mut tally: Tally<'_>,
) -> Result<Outcome> {
    let mut out = Outcome::default();
    let (bridge, others) = procs.split_last_mut().expect("the bridge is last");
    for p in others.iter_mut() {
        p.start()?;
    }
    wait_connected(ipc, others)?;
    // The goal, before the clock starts.
    let request = GoalRequest {
        id: 1,
        q_f: scenario.goal,
        t_f: scenario.tf,
    };
    match goals.request(&request, Duration::from_secs(20))? {
        None => bail!(
            "the planner did not answer the goal within 20 s; its log ({}):\n{}",
            others[0].log.display(),
            tail(&others[0].log, 10)
        ),
        Some(r) if r.goal_status()? == GoalStatus::Rejected => {
            bail!("the planner rejected the scenario's goal: {}", r.reason)
        }
        Some(_) => {}
    }
    bridge.start()?;
    let run_start = Instant::now();

    let mut faults: Vec<FaultState> = scenario
        .faults
        .iter()
        .map(|f| FaultState {
            fault: f.clone(),
            started: false,
            restart_at: None,
            cont_at: None,
            bridge_restart_at: None,
        })
        .collect();
    let mut now = 0.0f64;
    let mut next_goal = 0;
    let limit = Instant::now() + Duration::from_secs_f64(scenario.duration() * 20.0 + 120.0);
    loop {
        // A soak's next goal, when its time has come.
        if let Some(g) = soak_goals.get(next_goal).filter(|g| now >= g.send_at) {
            next_goal += 1;
            let req = GoalRequest {
                id: g.id,
                q_f: g.q_f,
                t_f: g.t_f,
            };
            match goals.request(&req, Duration::from_secs(5))? {
                Some(r) if r.goal_status()? == GoalStatus::Accepted => {}
                Some(r) => out.soak_refused.push((g.id, r.reason.as_str().to_string())),
                None => out
                    .soak_refused
                    .push((g.id, "the planner did not answer within 5 s".into())),
            }
        }
        if scenario.soak.is_some() {
            let running: Vec<(&str, u32, Option<f64>)> = others
                .iter()
                .chain(std::iter::once(&*bridge))
                .filter(|p| p.child.is_some())
                .map(|p| (p.name, p.pid, cpu_seconds(p.pid)))
                .collect();
            out.sampler.maybe_sample(now, &running);
        }
        obs.reports.wait(Duration::from_millis(10))?;
        drain(obs.reports, |r| out.report = Some(r))?;
        drain(obs.events, |e| {
            let kind = e
                .event_kind()
                .map(|k| format!("{k:?}"))
                .unwrap_or_else(|_| "unknown".into());
            if !matches!(
                e.event_kind(),
                Ok(BridgeEventKind::Started | BridgeEventKind::Finished)
            ) {
                out.events.push(format!(
                    "t={:.3} s {kind}: {}",
                    e.tick as f64 * 1e-3,
                    e.detail
                ));
            }
        })?;
        drain(obs.modes, |m| {
            tally.on_mode(&m);
            out.mode_switches = out.mode_switches.max(m.switches);
            if let Ok((mode, prev, reason)) = m.validate() {
                out.events.push(format!(
                    "t={:.3} s mode {} → {} ({reason:?}, max |τ_ext| {:.2} Nm)",
                    m.tick as f64 * 1e-3,
                    prev.name(),
                    mode.name(),
                    m.tau_ext_max
                ));
            }
        })?;
        drain(obs.statuses, |s| out.on_planner_status(s))?;
        drain(obs.states, |s| {
            now = now.max(s.time);
            tally.on_state(&s);
        })?;
        drain(obs.trajectories, |t| {
            tally.on_trajectory(&t);
            out.plan_misses = out.plan_misses.max(t.plan_misses)
        })?;
        // Read every topic all along: an iceoryx2 subscriber that never reads has no open
        // connection, and what is sent to it meanwhile is lost.
        drain(obs.friction, |f| {
            tally.series.on_friction_stats(&f);
            if unstuck_friction::validate_stats(&f).is_ok() {
                out.friction = Some(f);
            }
        })?;

        // Scenario faults: kill at a stack time (restart after a delay), or stall (SIGSTOP, then
        // SIGCONT after a wall-clock delay: the stack's time stands still while the bridge is
        // stopped).
        for fs in faults.iter_mut() {
            let f = &fs.fault;
            let Some(p) = others
                .iter_mut()
                .chain(std::iter::once(&mut *bridge))
                .find(|p| p.name == f.process())
            else {
                continue;
            };
            if !fs.started && now >= f.at {
                fs.started = true;
                if f.kill.is_some() {
                    p.killed_by_fault = true;
                    p.signal(rustix::process::Signal::KILL);
                    out.events
                        .push(format!("t={now:.3} s fault: killed {} (SIGKILL)", p.name));
                    if p.name == "bridge" {
                        match f.restart_after {
                            Some(d) if robot_outlives_bridge => {
                                fs.bridge_restart_at =
                                    Some(Instant::now() + Duration::from_secs_f64(d));
                            }
                            Some(_) => out.events.push(format!(
                                "t={now:.3} s fault: the bridge is not started again: the \
                                 simulated robot ran inside it (a new bridge would start a new \
                                 robot); run with --backend emulator for a robot that outlives \
                                 its bridge"
                            )),
                            None => {}
                        }
                    } else {
                        fs.restart_at = f.restart_after.map(|d| now + d);
                    }
                } else if let Some(d) = f.stop_for {
                    p.signal(rustix::process::Signal::STOP);
                    fs.cont_at = Some(Instant::now() + Duration::from_secs_f64(d));
                    out.events.push(format!(
                        "t={now:.3} s fault: stopped {} (SIGSTOP for {d} s)",
                        p.name
                    ));
                }
            }
            if fs.restart_at.is_some_and(|at| now >= at) && p.child.is_none() {
                let file = p.restart()?;
                fs.restart_at = None;
                out.events.push(format!(
                    "t={now:.3} s fault: restarted {}{}",
                    p.name,
                    recording_note(file.as_deref())
                ));
            }
            if fs.bridge_restart_at.is_some_and(|at| Instant::now() >= at) && p.child.is_none() {
                p.restart()?;
                fs.bridge_restart_at = None;
                out.events.push(format!(
                    "t={now:.3} s fault: restarted the bridge (a new session; the clock continues)"
                ));
            }
            if fs.cont_at.is_some_and(|at| Instant::now() >= at) {
                p.signal(rustix::process::Signal::CONT);
                fs.cont_at = None;
                out.events.push(format!(
                    "t={now:.3} s fault: continued {} (SIGCONT)",
                    p.name
                ));
            }
        }
        for p in others.iter_mut() {
            if let Some(status) = p.poll() {
                if p.killed_by_fault {
                    continue;
                }
                out.events.push(format!(
                    "t={now:.3} s {} exited with status {}",
                    p.name,
                    describe(status)
                ));
                if restart == Restart::OnFailure && !status.success() && p.restarts < 5 {
                    let file = p.restart()?;
                    out.events.push(format!(
                        "t={now:.3} s restarted {} (on-failure){}",
                        p.name,
                        recording_note(file.as_deref())
                    ));
                }
            }
        }
        let bridge_restart_due = faults.iter().any(|f| f.bridge_restart_at.is_some());
        if bridge_restart_due && bridge.child.is_some() {
            // Reap the killed bridge; it starts again when its restart is due.
            let _ = bridge.poll();
        }
        if let Some(status) = bridge.poll().filter(|_| !bridge_restart_due) {
            out.run_wall_s = run_start.elapsed().as_secs_f64();
            // Last reports and events.
            std::thread::sleep(Duration::from_millis(20));
            drain(obs.reports, |r| out.report = Some(r))?;
            drain(obs.events, |e| {
                if let Ok(BridgeEventKind::LockstepTimeout | BridgeEventKind::SafeStop) =
                    e.event_kind()
                {
                    out.events.push(format!(
                        "t={:.3} s {:?}: {}",
                        e.tick as f64 * 1e-3,
                        e.event_kind(),
                        e.detail
                    ));
                }
            })?;
            drain(obs.statuses, |s| out.on_planner_status(s))?;
            drain(obs.trajectories, |t| {
                out.plan_misses = out.plan_misses.max(t.plan_misses)
            })?;
            out.status = match (status.code(), out.report.map(|r| r.finished)) {
                (Some(0), Some(1)) => "completed".into(),
                (Some(3), _) => {
                    "stopped: a participant did not answer in lockstep (see events)".into()
                }
                _ if bridge.killed_by_fault => format!(
                    "aborted: bridge ({}): killed by a fault{}",
                    describe(status),
                    if robot_outlives_bridge {
                        ""
                    } else {
                        "; the simulated robot ran inside it"
                    }
                ),
                _ => format!(
                    "the bridge exited with status {}; its log ({}):\n{}",
                    describe(status),
                    bridge.log.display(),
                    tail(&bridge.log, 10)
                ),
            };
            return Ok(out);
        }
        if ipc.shutdown_requested() {
            out.status = "interrupted".into();
            return Ok(out);
        }
        if Instant::now() > limit {
            out.status = "the run took too long (launcher timeout)".into();
            return Ok(out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_robot_arguments_are_checked_before_anything_starts() {
        let r = |b, ip, rt| Robot::resolve(b, ip, rt).map_err(|e| e.to_string());
        assert_eq!(
            r(BackendArg::Panda, None, None).unwrap_err(),
            "--backend panda needs --robot-ip IP (the robot's address, e.g. 172.16.0.2)"
        );
        assert!(r(BackendArg::Sim, Some("127.0.0.1"), None)
            .unwrap_err()
            .contains("not sim"));
        assert!(r(BackendArg::Sim, None, Some(RealtimeArg::Ignore))
            .unwrap_err()
            .contains("--realtime-config"));
        assert!(r(BackendArg::Emulator, Some("10.0.0.1"), None)
            .unwrap_err()
            .contains("loopback address only"));
        assert!(r(BackendArg::Emulator, Some("localhost"), None)
            .unwrap_err()
            .contains("IPv4 loopback"));
        let p = r(BackendArg::Panda, Some("172.16.0.2"), None).expect("panda");
        assert_eq!(
            p.realtime,
            RealtimeArg::Enforce,
            "a real Panda enforces by default"
        );
        let e = r(BackendArg::Emulator, None, None).expect("emulator");
        assert_eq!(
            (e.ip.as_str(), e.realtime),
            ("127.0.0.1", RealtimeArg::Ignore)
        );
    }

    fn config(user: &str, robot: &Robot, clock: ClockArg) -> toml::Table {
        let panda = Panda::from_embedded().expect("model");
        let scenario = Scenario::load(DEFAULT_SCENARIO, panda.limits()).expect("scenario");
        let base: toml::Table = toml::from_str(user).expect("user config");
        run_config(&base, &scenario, &panda, "ns", clock, robot).expect("run config")
    }

    fn get<'a>(t: &'a toml::Table, path: &[&str]) -> Option<&'a toml::Value> {
        let (last, parents) = path.split_last()?;
        let mut t = t;
        for p in parents {
            t = t.get(*p)?.as_table()?;
        }
        t.get(*last)
    }

    #[test]
    fn the_run_config_of_each_backend() {
        let sim = Robot::resolve(BackendArg::Sim, None, None).expect("sim");
        let t = config("", &sim, ClockArg::Lockstep);
        assert_eq!(
            get(&t, &["bridge", "backend"]).and_then(|v| v.as_str()),
            Some("sim")
        );
        assert!(get(&t, &["fci"]).is_none());
        assert!(get(&t, &["bridge", "panda"]).is_none());

        // The emulator: the same simulator (the user's [bridge.sim] with the scenario's values)
        // as [fci.sim], the Panda backend pointed at it; lockstep on both sides, full limits.
        let emu = Robot::resolve(BackendArg::Emulator, Some("127.0.3.50"), None).expect("emu");
        let t = config("[bridge.sim]\nsubsteps = 8\n", &emu, ClockArg::Lockstep);
        assert_eq!(
            get(&t, &["bridge", "backend"]).and_then(|v| v.as_str()),
            Some("panda")
        );
        assert_eq!(get(&t, &["fci", "sim"]), get(&t, &["bridge", "sim"]));
        assert_eq!(
            get(&t, &["fci", "sim", "substeps"]).and_then(|v| v.as_integer()),
            Some(8)
        );
        assert_eq!(
            get(&t, &["fci", "address"]).and_then(|v| v.as_str()),
            Some("127.0.3.50")
        );
        assert_eq!(
            get(&t, &["fci", "clock"]).and_then(|v| v.as_str()),
            Some("lockstep")
        );
        let panda = |t: &toml::Table, k: &str| get(t, &["bridge", "panda", k]).cloned();
        assert_eq!(
            panda(&t, "lockstep_robot"),
            Some(toml::Value::Boolean(true))
        );
        assert_eq!(panda(&t, "gap_tolerant"), Some(toml::Value::Boolean(false)));
        assert!(get(&t, &["planner", "ddq_scale"]).is_none());

        // Realtime on a Panda: plan and command within jerk_max · 1 ms, unless the user says.
        let real = Robot::resolve(BackendArg::Panda, Some("172.16.0.2"), None).expect("panda");
        let t = config("", &real, ClockArg::Realtime);
        assert_eq!(
            get(&t, &["planner", "ddq_scale"]).and_then(|v| v.as_float()),
            Some(GAP_TOLERANT_DDQ_SCALE)
        );
        assert_eq!(panda(&t, "gap_tolerant"), Some(toml::Value::Boolean(true)));
        assert_eq!(
            panda(&t, "realtime_config").and_then(|v| v.as_str().map(String::from)),
            Some("enforce".into())
        );
        assert!(get(&t, &["fci"]).is_none());
        let t = config(
            "[planner]\nddq_scale = 0.8\n[bridge.panda]\ngap_tolerant = false\n",
            &real,
            ClockArg::Realtime,
        );
        assert_eq!(
            get(&t, &["planner", "ddq_scale"]).and_then(|v| v.as_float()),
            Some(0.8)
        );
        assert_eq!(panda(&t, "gap_tolerant"), Some(toml::Value::Boolean(false)));
    }

    #[test]
    fn the_priority_a_log_reports() {
        use unstuck_runtime::realtime::{GRANTED_LOG, REFUSED_LOG};
        assert_eq!(priority_in_log(""), None);
        let granted = format!("t  INFO {GRANTED_LOG}: SCHED_FIFO 80 on CPU 1, memory locked");
        let refused = format!("t  WARN {REFUSED_LOG}: SCHED_FIFO 80: Operation not permitted");
        assert_eq!(priority_in_log(&granted), Some(true));
        assert_eq!(priority_in_log(&refused), Some(false));
        // A restarted process appends to its log: its last word counts.
        assert_eq!(
            priority_in_log(&format!("{refused}\nx\n{granted}\ny")),
            Some(true)
        );
        assert_eq!(
            priority_in_log("t  INFO realtime priority off ([runtime] realtime_priority = 0)"),
            None
        );
    }

    #[test]
    fn the_users_planner_solver_goes_through() {
        let sim = Robot::resolve(BackendArg::Sim, None, None).expect("sim");
        let t = config("", &sim, ClockArg::Lockstep);
        assert!(get(&t, &["planner", "solver"]).is_none());
        for name in ["clarabel", "active-set"] {
            let t = config(
                &format!("[planner]\nsolver = \"{name}\"\n"),
                &sim,
                ClockArg::Lockstep,
            );
            assert_eq!(
                get(&t, &["planner", "solver"]).and_then(|v| v.as_str()),
                Some(name)
            );
            // What the planner process reads from the run's config.
            let section: unstuck_planner::PlannerSection =
                t["planner"].clone().try_into().expect("[planner] section");
            assert_eq!(section.planner_config().solver.as_str(), name);
        }
    }
}
