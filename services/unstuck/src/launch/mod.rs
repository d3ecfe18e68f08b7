//! The launcher (ARCHITECTURE §2.3): it starts every process of the stack as its own OS
//! process, watches them, runs a scenario to its end, prints a human summary and writes the
//! JSON summary. `unstuck run` is [`run`] with its arguments.
//!
//! Order of events: the run's config file is written ([`config`]: the user's `--config` with
//! the scenario's values on top) into the run directory and every process checks it; the
//! planner, shaper, supervisor, friction estimator and recorder start and wait for state
//! ([`proc`], by [`Role`]); the scenario's goal is sent to the planner (accepted as pending: no
//! state yet); then the bridge starts the clock. That order makes lockstep runs deterministic
//! from tick 0. While the run goes on the launcher reads the stack's topics ([`monitor`]) and
//! injects the scenario's faults ([`faults`]). The bridge ends the run at the scenario's
//! duration; the launcher then stops the others with SIGTERM. A process that exits on its own
//! is reported with its exit status and, with `--restart on-failure`, started again. The run's
//! [`RunStatus`] ([`report`]) says how it ended.

pub mod config;
pub mod faults;
pub mod measure;
pub mod monitor;
pub mod proc;
pub mod report;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use unstuck_model::{Arm, ArmModel};
use unstuck_msgs::{GoalRequest, GoalStatus, Mode, ModeRequest, StateMsg};
use unstuck_runtime::{GoalClient, Ipc, Publisher, StackSection};

pub use config::{resolve_arm, Backend, Clock, Realtime, Robot, RunConfig, Setup, UserConfig};
pub use proc::{bin_dir, Proc, Role, Stack};
pub use report::{priority_in_log, Lost, RunStatus};

use crate::scenario::{Scenario, ScenarioText};
use crate::soak::{Sampler, SoakGoal};
use crate::summary::{RunContext, SoakReport, Summary};
use faults::{Action, Schedule, Target};
use monitor::{Monitor, Observers};
use report::BridgeEnd;

/// How long the launcher waits for every process to connect to `state` before it starts the
/// bridge (the recorder loads the arm's meshes first).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// How long the probe of a robot's arm may take (one FCI `Connect` exchange).
const PROBE_TIMEOUT: Duration = Duration::from_secs(5);

/// What unstuck-fci logs once it listens.
const EMULATOR_READY: &str = "unstuck-fci ready";
/// How long the emulator may take to listen.
const EMULATOR_TIMEOUT: Duration = Duration::from_secs(20);

/// Restart policy for processes that exit on their own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Restart {
    /// Report and go on without it.
    Never,
    /// Start it again when it exits with a failure (non-zero status or a signal).
    OnFailure,
}

/// What a run is asked to do: `unstuck run`'s options.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// A shipped scenario's name or a scenario file.
    pub scenario: String,
    /// The clock (default: the scenario's, else the config's).
    pub clock: Option<Clock>,
    /// The user's config file.
    pub config: Option<PathBuf>,
    /// Where the JSON summary goes (default: `summary.json` in the run directory).
    pub summary: Option<PathBuf>,
    /// The run directory (default: [`out_dir`]).
    pub out: Option<PathBuf>,
    /// The namespace (default: the config's).
    pub namespace: Option<String>,
    pub restart: Restart,
    /// The recording's file (default: `recording.rrd` in the run directory).
    pub record: Option<PathBuf>,
    pub no_record: bool,
    /// A viewer to stream to.
    pub connect: Option<String>,
    pub backend: Backend,
    pub robot_ip: Option<String>,
    /// The arm (`--arm`): on a robot, the one it must report.
    pub arm: Option<Arm>,
    pub realtime_config: Option<Realtime>,
    pub no_realtime_priority: bool,
    /// Teach (`--teach FILE`): the run's marks and pauses make a scenario, written here
    /// ([`crate::teach`]).
    pub teach: Option<PathBuf>,
    /// With `teach`: a rest of this long in admittance also makes a waypoint (s).
    pub teach_pause: Option<f64>,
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
) -> Command {
    let mut cmd = Command::new(exe);
    cmd.arg("run")
        .arg("--scenario")
        .arg(scenario)
        .args(["--clock", clock, "--no-record", "--namespace", namespace])
        .arg("--out")
        .arg(run_dir);
    cmd
}

/// Prints the default config of every process as one file (the emulated Panda's `[fci]` too:
/// `--backend emulator` reads it from the same file).
pub fn print_default_config() -> Result<()> {
    let dir = bin_dir()?;
    let mut merged = toml::Table::new();
    for role in Role::STACK.into_iter().chain([Role::Emulator]) {
        let out = Command::new(proc::binary(&dir, role)?)
            .arg("--print-default-config")
            .output()?;
        if !out.status.success() {
            bail!(
                "unstuck-{role} --print-default-config failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let t: toml::Table = toml::from_str(&String::from_utf8_lossy(&out.stdout))
            .with_context(|| format!("unstuck-{role} --print-default-config"))?;
        for (k, v) in t {
            merged.entry(k).or_insert(v);
        }
    }
    print!("{}", toml::to_string(&merged)?);
    Ok(())
}

/// A run's status and what was not in the monitor's tallies.
#[derive(Debug, Default)]
struct Outcome {
    status: RunStatus,
    /// The goals after the first (a sequence's, a soak's) the planner refused: (id, reason).
    refused: Vec<(u64, String)>,
    /// A soak's process samples.
    sampler: Sampler,
    /// Wall time from the bridge's start to its end (s).
    run_wall_s: f64,
}

/// The stack's processes as a fault's target; the event lines go to `events`.
struct Procs<'a> {
    stack: &'a mut Stack,
    events: &'a mut Vec<String>,
}

impl Target for Procs<'_> {
    fn running(&self, role: Role) -> bool {
        self.stack.get(role).is_some_and(Proc::running)
    }

    fn has(&self, role: Role) -> bool {
        self.stack.get(role).is_some()
    }

    fn apply(&mut self, action: Action, now: f64) -> Result<()> {
        use rustix::process::Signal;
        let mut file = None;
        let role = match action {
            Action::Kill(r) | Action::Stop(r, _) | Action::Restart(r) | Action::Continue(r) => r,
            Action::BridgeNotRestarted => Role::Bridge,
        };
        if let Some(p) = self.stack.get_mut(role) {
            match action {
                Action::Kill(_) => {
                    p.killed_by_fault = true;
                    p.signal(Signal::KILL);
                }
                Action::Stop(..) => p.signal(Signal::STOP),
                Action::Restart(_) => file = p.restart()?,
                Action::Continue(_) => p.signal(Signal::CONT),
                Action::BridgeNotRestarted => {}
            }
        }
        self.events.push(action.event(now, file.as_deref()));
        Ok(())
    }
}

/// Waits until every process started before the clock (and the launcher) subscribes to
/// `state`, so that none misses the first states; fails with the log of a process that exits
/// meanwhile.
fn wait_connected(ipc: &Ipc, stack: &mut Stack) -> Result<()> {
    let want = stack.before_clock().count() + 1;
    let deadline = Instant::now() + CONNECT_TIMEOUT;
    loop {
        if ipc.subscriber_count::<StateMsg>()? >= want {
            return Ok(());
        }
        for p in stack.before_clock() {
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

/// A run in progress: what it runs, and its processes.
struct Drive<'a> {
    scenario: &'a Scenario,
    /// The goals after the first, each sent at its `send_at`: a sequence's (each when the one
    /// before reaches its T_F), then a soak's.
    next_goals: &'a [SoakGoal],
    restart: Restart,
    robot: &'a Robot,
    stack: &'a mut Stack,
    ipc: &'a Ipc,
    goals: &'a GoalClient,
    obs: &'a Observers,
}

impl Drive<'_> {
    /// Starts the processes, sends the goal, starts the bridge and watches the run to its end.
    fn run(&mut self, m: &mut Monitor) -> Result<Outcome> {
        let mut out = Outcome::default();
        for p in self.stack.before_clock() {
            p.start()?;
        }
        wait_connected(self.ipc, self.stack)?;
        // The goal, before the clock starts.
        let request = GoalRequest {
            id: 1,
            q_f: self.scenario.goal,
            t_f: self.scenario.tf,
        };
        match self.goals.request(&request, Duration::from_secs(20))? {
            None => {
                let log = self
                    .stack
                    .get(Role::Planner)
                    .map(|p| p.log.clone())
                    .unwrap_or_default();
                bail!(
                    "the planner did not answer the goal within 20 s; its log ({}):\n{}",
                    log.display(),
                    proc::tail(&log, 10)
                )
            }
            Some(r) if r.goal_status()? == GoalStatus::Rejected => {
                bail!("the planner rejected the scenario's goal: {}", r.reason)
            }
            Some(_) => {}
        }
        // The publisher lives as long as the run: its sample is in its memory until the
        // supervisor has read it.
        let _admittance = match self.scenario.admittance {
            true => Some(self.request_admittance()?),
            false => None,
        };
        self.bridge()?.start()?;
        let run_start = Instant::now();

        let mut faults = Schedule::new(&self.scenario.faults, self.robot.outlives_bridge())?;
        let mut next_goal = 0;
        let limit =
            Instant::now() + Duration::from_secs_f64(self.scenario.duration() * 20.0 + 120.0);
        loop {
            let now = m.now;
            // The next goal (a sequence's or a soak's), when its time has come.
            if let Some(g) = self.next_goals.get(next_goal).filter(|g| now >= g.send_at) {
                next_goal += 1;
                let req = GoalRequest {
                    id: g.id,
                    q_f: g.q_f,
                    t_f: g.t_f,
                };
                match self.goals.request(&req, Duration::from_secs(5))? {
                    Some(r) if r.goal_status()? == GoalStatus::Accepted => {}
                    Some(r) => out.refused.push((g.id, r.reason.as_str().to_string())),
                    None => out
                        .refused
                        .push((g.id, "the planner did not answer within 5 s".into())),
                }
            }
            if self.scenario.soak.is_some() {
                let running: Vec<(&str, u32, Option<f64>)> = self
                    .stack
                    .iter()
                    .filter(|p| p.running())
                    .map(|p| (p.role.name(), p.pid, proc::cpu_seconds(p.pid)))
                    .collect();
                out.sampler.maybe_sample(now, &running);
            }
            self.obs.reports.wait(Duration::from_millis(10))?;
            self.obs.drain(m)?;
            let now = m.now;

            // Scenario faults: kill at a stack time (restart after a delay), or stall (SIGSTOP,
            // then SIGCONT after a wall-clock delay: the stack's time stands still while the
            // bridge is stopped).
            faults.step(
                now,
                Instant::now(),
                &mut Procs {
                    stack: self.stack,
                    events: &mut m.events,
                },
            )?;
            for p in self.stack.before_clock() {
                if let Some(status) = p.poll() {
                    if p.killed_by_fault {
                        continue;
                    }
                    m.events.push(format!(
                        "t={now:.3} s {} exited with status {}",
                        p.role,
                        proc::describe(status)
                    ));
                    if self.restart == Restart::OnFailure && !status.success() && p.restarts < 5 {
                        let file = p.restart()?;
                        m.events.push(format!(
                            "t={now:.3} s restarted {} (on-failure){}",
                            p.role,
                            proc::recording_note(file.as_deref())
                        ));
                    }
                }
            }
            let bridge_restart_due = faults.bridge_restart_due();
            let robot_inside = !self.robot.outlives_bridge();
            let bridge = self.bridge()?;
            if bridge_restart_due && bridge.running() {
                // Reap the killed bridge; it starts again when its restart is due.
                let _ = bridge.poll();
            }
            if let Some(status) = bridge.poll().filter(|_| !bridge_restart_due) {
                out.run_wall_s = run_start.elapsed().as_secs_f64();
                let end = BridgeEnd {
                    code: status.code(),
                    exit: proc::describe(status),
                    finished: false,
                    killed_by_fault: bridge.killed_by_fault,
                };
                let log = bridge.log.clone();
                // Last reports and events.
                std::thread::sleep(Duration::from_millis(20));
                self.obs.drain_end(m)?;
                let end = BridgeEnd {
                    finished: m.report.is_some_and(|r| r.finished == 1),
                    ..end
                };
                out.status = RunStatus::of_bridge(&end, robot_inside, &log);
                return Ok(out);
            }
            if self.ipc.shutdown_requested() {
                out.status = RunStatus::Interrupted;
                return Ok(out);
            }
            if Instant::now() > limit {
                out.status = RunStatus::LauncherTimeout;
                return Ok(out);
            }
        }
    }

    /// A scenario that starts in admittance (`admittance = true`): the request, before the
    /// clock starts, once the supervisor listens (`mode_request` keeps no history); it switches
    /// at the first command and stays until trajectory is requested (§6.1).
    fn request_admittance(&mut self) -> Result<Publisher<ModeRequest>> {
        let deadline = Instant::now() + CONNECT_TIMEOUT;
        while self.ipc.subscriber_count::<ModeRequest>()? == 0 {
            if Instant::now() >= deadline {
                bail!(
                    "admittance: the supervisor did not subscribe to mode_request within {} s",
                    CONNECT_TIMEOUT.as_secs()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let request = ModeRequest {
            id: 1,
            mode: Mode::Admittance as u32,
            reserved: 0,
        };
        let publisher = self.ipc.publisher::<ModeRequest>()?;
        if publisher.send(&request)? == 0 {
            bail!("admittance: the supervisor did not receive the mode request");
        }
        Ok(publisher)
    }

    fn bridge(&mut self) -> Result<&mut Proc> {
        self.stack
            .get_mut(Role::Bridge)
            .context("the run has no bridge")
    }
}

/// A taught scenario's name: its file's stem (letters, digits, `-`, `_`), else `taught`.
pub fn teach_name(file: &Path) -> String {
    let stem: String = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .collect();
    if stem.is_empty() {
        "taught".into()
    } else {
        stem
    }
}

/// Runs a scenario on a stack of its own ([`RunOptions`]) and returns its summary, printed and
/// written (with the time series and the figures) into the run directory. A run that did not
/// complete is a summary too; an error is a run that could not start or be watched.
pub fn run(o: &RunOptions) -> Result<Summary> {
    let dir = bin_dir()?;
    let text = ScenarioText::find(&o.scenario)?;
    let user = UserConfig::read(o.config.as_deref())?;
    let stack_section: StackSection = user.section("stack")?;
    let namespace = o
        .namespace
        .clone()
        .unwrap_or(stack_section.namespace.clone());
    let robot = Robot::resolve(o.backend, o.robot_ip.as_deref(), o.realtime_config)?;
    // A real robot does not wait for commands: an explicit lockstep is an error.
    if (robot.backend, o.clock) == (Backend::Robot, Some(Clock::Lockstep)) {
        bail!(
            "--clock lockstep: a real robot does not wait for commands; use --clock realtime (or --backend emulator)"
        );
    }
    // The arm: a robot says which it is before anything starts.
    let probed = match robot.backend {
        Backend::Robot => Some((
            unstuck_bridge::probe_arm(&robot.ip, PROBE_TIMEOUT)
                .map_err(|e| anyhow::anyhow!("--robot-ip {}: {e}", robot.ip))?,
            robot.ip.as_str(),
        )),
        _ => None,
    };
    let config_arm = user.sets(&["stack", "arm"]).then_some(stack_section.arm);
    let arm = resolve_arm(o.arm, config_arm, probed)?;
    let model = ArmModel::new(arm)?;
    let mut scenario = text.parse(&model)?;
    // On a robot realtime whatever the scenario says.
    let clock = match robot.backend {
        Backend::Robot => Clock::Realtime,
        _ => o
            .clock
            .or(scenario.clock.map(Clock::of))
            .unwrap_or(Clock::of(stack_section.clock)),
    };
    // A sequence's goals after the first, each sent when the one before reaches its T_F
    // (ARCHITECTURE §12); then a soak's goals, pushes and faults, drawn once from the seed.
    let sequence = scenario.goal_list();
    let mut next_goals: Vec<SoakGoal> = scenario.next_goals();
    if let Some(soak) = &scenario.soak {
        let plan = crate::soak::schedule(
            soak,
            scenario.last_tf(),
            model.limits(),
            scenario.seed,
            clock == Clock::Lockstep,
        );
        scenario.pushes.extend(plan.pushes);
        scenario.faults.extend(plan.faults);
        // The soak numbers its goals from 2: after a sequence, from the sequence's end.
        let after = sequence.len() as u64 - 1;
        next_goals.extend(plan.goals.into_iter().map(|g| SoakGoal {
            id: g.id + after,
            ..g
        }));
    }
    let recorder = !o.no_record || o.connect.is_some();
    let roles = Stack::roles(recorder);
    let binaries: Vec<PathBuf> = roles
        .iter()
        .map(|r| proc::binary(&dir, *r))
        .collect::<Result<_>>()?;

    let setup = Setup {
        namespace: namespace.clone(),
        clock,
        robot: robot.clone(),
        arm,
    };
    let mut config = RunConfig::build(&user, &scenario, model.limits(), &setup)?;
    if o.no_realtime_priority {
        config.no_realtime_priority();
    }
    let run_dir = out_dir(o.out.as_deref(), &scenario.name);
    let new_dir = !run_dir.exists();
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("run directory {}", run_dir.display()))?;
    let record = match (&o.record, o.no_record) {
        (_, true) => None,
        (Some(f), false) => Some(f.clone()),
        (None, false) => Some(run_dir.join("recording.rrd")),
    };
    if recorder {
        config.record(record.as_deref(), o.connect.as_deref());
    }
    let config_path = run_dir.join("config.toml");
    config.write(&config_path)?;
    // The emulated Panda, when there is one: started (and checked) first, stopped last.
    let emulator_bin = match robot.backend {
        Backend::Emulator => Some(proc::binary(&dir, Role::Emulator)?),
        _ => None,
    };
    // Every process checks its section before any starts: a bad value stops the run here,
    // with the process's own message, and nothing has moved.
    let checks = emulator_bin.as_ref().map(|b| (Role::Emulator, b));
    for (role, bin) in checks
        .into_iter()
        .chain(roles.iter().copied().zip(&binaries))
    {
        if let Err(e) = proc::check_config(role, bin, &config_path) {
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
        .filter(|(name, _)| name == "launcher" || Role::of_stack(name).is_some())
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
    if robot.backend == Backend::Robot {
        // On a robot the run starts where the arm is: the bridge reads it, and the scenario's
        // q0 (if any) must be there, before anything else starts.
        let bridge = binaries[roles.iter().position(|r| *r == Role::Bridge).unwrap_or(0)].clone();
        let started = measure::measured_configuration(&ipc, &bridge, &config, &run_dir)
            .and_then(|q| scenario.start_from(&q, &model));
        if let Err(e) = started {
            if new_dir {
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            return Err(e);
        }
    }
    let obs = Observers::new(&ipc)?;
    let goals = ipc.goal_client()?;

    let mut stack = Stack::new(&roles, binaries, &config_path, &run_dir);
    let wall = Instant::now();
    out!(
        "unstuck run: {} ({:?} clock, namespace {}, {} backend, {}), files in {}",
        scenario.name,
        clock,
        namespace,
        robot.backend.name(),
        arm,
        run_dir.display()
    );
    let mut emulator = match emulator_bin {
        Some(binary) => {
            let mut p = Proc::new(Role::Emulator, binary, &config_path, &run_dir);
            p.start()?;
            if let Err(e) = p.wait_ready(EMULATOR_READY, EMULATOR_TIMEOUT) {
                p.stop();
                return Err(e);
            }
            Some(p)
        }
        None => None,
    };

    let mut m = Monitor::new((scenario.duration() / 1e-3) as usize + 16, &model)?;
    if o.teach.is_some() {
        m.teacher = Some(
            crate::teach::Teacher::new(model.clone(), o.teach_pause)?
                .with_marks_at(&scenario.marks),
        );
    }
    let outcome = Drive {
        scenario: &scenario,
        next_goals: &next_goals,
        restart: o.restart,
        robot: &robot,
        stack: &mut stack,
        ipc: &ipc,
        goals: &goals,
        obs: &obs,
    }
    .run(&mut m);
    let lost = stack.lost_control();
    // After the bridge's `Finished` the recorder ends by itself (once the final friction
    // statistics are in and its file is flushed); otherwise, and for the others, SIGTERM (the
    // recorder then flushes what it has).
    let finished = outcome.is_ok() && m.report.is_some_and(|r| r.finished == 1);
    if let (true, Some(r)) = (finished, stack.get_mut(Role::Recorder)) {
        r.wait_exit(proc::RECORDER_END);
    }
    for p in stack.iter_mut() {
        p.stop();
    }
    // The robot outlives the stack: the emulator stops last.
    if let Some(e) = emulator.as_mut() {
        e.stop();
    }
    let outcome = outcome?;
    // The friction estimator publishes its final statistics on the bridge's `Finished` and on
    // SIGTERM.
    obs.drain_friction_end(&mut m)?;
    let sigma = m
        .friction
        .map(|f| report::friction_sigma(&f, &config.friction));
    // A sequence's or a soak's final pose is judged against its last goal (each goal is judged
    // in its report).
    let (final_goal, final_tf) = next_goals
        .last()
        .map_or((scenario.goal, scenario.tf), |g| (g.q_f, g.t_f));
    let delay_ticks = m.planner.map_or(0, |s| u64::from(s.delay_ticks));
    let ctx = RunContext {
        scenario: scenario.name.clone(),
        clock: clock.name().to_string(),
        namespace,
        status: outcome.status.clone(),
        goal: final_goal,
        state_at_tf: m.observed.q_at_or_after((final_tf / 1e-3).round() as u64),
        tolerance: (scenario.goal_tolerance_mm, scenario.goal_tolerance_deg),
        lost,
        plan_misses: m.plan_misses,
        mode_switches: m.mode_switches,
        replans: m.planner.map(|s| s.replans).unwrap_or(0),
        replan_failures: m.planner.map(|s| s.failures).unwrap_or(0),
        metaperiod_ticks: m.planner.map(|s| s.metaperiod_ticks),
        delay_ticks: m.planner.map(|s| s.delay_ticks),
        run_wall_s: outcome.run_wall_s,
        nullspace_drift: m
            .observed
            .drift(&model, scenario.tf, &scenario.pushes, delay_ticks),
        pushes: m.observed.push_recoveries(&scenario.pushes, delay_ticks),
        leadthrough: m.observed.leadthrough(&model, &scenario.guides),
        wall_s: wall.elapsed().as_secs_f64(),
        events: m.events.clone(),
        processes: stack
            .iter()
            .chain(emulator.as_ref())
            .map(Proc::report)
            .collect(),
        backend: robot.backend.name().to_string(),
        arm: arm.name().to_string(),
        robot_ip: robot.outlives_bridge().then(|| robot.ip.clone()),
        run_dir: run_dir.display().to_string(),
        recording: record.as_ref().map(|f| f.display().to_string()),
        viewer: o.connect.clone(),
        friction_near_zero: sigma.map(|s| s.0),
        friction_elsewhere: sigma.map(|s| s.1),
    };
    let Some(report) = m.report else {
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
    let mut summary = Summary::new(&model, &report, ctx);
    let tolerance = (scenario.goal_tolerance_mm, scenario.goal_tolerance_deg);
    if sequence.len() > 1 {
        // Every goal of the sequence at its own T_F; `completed` only when each was reached.
        let seq = SoakReport::new(
            &model,
            &m.observed,
            &sequence,
            &outcome.refused,
            &m.replan_failures,
            tolerance,
            vec![],
        );
        if summary.status.is_goal_verdict() {
            summary.status = seq.sequence_status();
        }
        summary.sequence = Some(seq);
    }
    if scenario.soak.is_some() {
        let mut goals = sequence.clone();
        goals.extend(
            next_goals[sequence.len() - 1..]
                .iter()
                .map(|g| (g.id, g.q_f, g.t_f)),
        );
        let soak = SoakReport::new(
            &model,
            &m.observed,
            &goals,
            &outcome.refused,
            &m.replan_failures,
            (scenario.goal_tolerance_mm, scenario.goal_tolerance_deg),
            outcome.sampler.summary(),
        );
        outcome.sampler.write(&run_dir.join("resources.csv"))?;
        // The run's own status (a process lost, the bridge's end) stands, and a sequence's
        // goals not reached (no goal verdict either); otherwise the soak's goals.
        if summary.status.is_goal_verdict() {
            summary.status = soak.status();
        }
        summary.soak = Some(soak);
    }
    summary.print_human();
    if let Some(seq) = &summary.sequence {
        seq.print_sequence();
    }
    if let (Some(file), Some(teacher)) = (&o.teach, &m.teacher) {
        let text = teacher.scenario_toml(
            &teach_name(file),
            &format!("`unstuck run --scenario {} --teach`", o.scenario),
        )?;
        std::fs::write(file, text).with_context(|| format!("--teach {}", file.display()))?;
        out!(
            "taught          {} waypoints: {}",
            teacher.waypoints().len(),
            file.display()
        );
    }
    if clock == Clock::Realtime {
        let said: Vec<(Role, Option<bool>)> = stack
            .iter()
            .filter(|p| Role::LOOP.contains(&p.role))
            .map(|p| {
                let text = std::fs::read_to_string(&p.log).unwrap_or_default();
                (p.role, priority_in_log(&text))
            })
            .collect();
        out!(
            "priority        {}",
            report::priority_line(config.realtime_priority_off(), &said)
        );
    }
    // The time series of the run and the paper-style figures drawn from it.
    if let Some(f) = m.friction {
        m.series.on_friction_stats(&f);
    }
    match m.series.save(&run_dir) {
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
    let summary_path = o
        .summary
        .clone()
        .unwrap_or_else(|| run_dir.join("summary.json"));
    std::fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| format!("--summary {}", summary_path.display()))?;
    out!("summary         {}", summary_path.display());
    Ok(summary)
}
