//! The stack's processes by role: which ones a run starts and in what order, how each is
//! started, stopped, signalled and started again, and what the summary reports of it.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use crate::summary::ProcessReport;

/// A process of the stack, by what it does (ARCHITECTURE §2.1), and the emulated Panda.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// The MPC; the scenario's goal goes to it before the clock starts.
    Planner,
    /// The 1 kHz reference.
    Shaper,
    /// Algorithm 1 and the safety gate.
    Supervisor,
    /// The friction estimator (an observer).
    Friction,
    /// The Rerun recorder (an observer; runs unless `--no-record` without `--connect`).
    Recorder,
    /// The robot and the clock: started last, it starts the run.
    Bridge,
    /// `unstuck-fci`, the emulated Panda (`--backend emulator`): started first, stopped last;
    /// not one of the stack's own processes.
    Emulator,
}

impl Role {
    /// The stack's processes in start order: the bridge last (it starts the clock).
    pub const STACK: [Role; 6] = [
        Role::Planner,
        Role::Shaper,
        Role::Supervisor,
        Role::Friction,
        Role::Recorder,
        Role::Bridge,
    ];

    /// The processes of the 1 kHz loop, which ask for `[runtime] realtime_priority` in realtime.
    pub const LOOP: [Role; 3] = [Role::Bridge, Role::Shaper, Role::Supervisor];

    /// Its name: the binary's suffix (`unstuck-<name>`), its log file, its iceoryx2 node, its
    /// name in scenario faults and in the summary.
    pub fn name(self) -> &'static str {
        match self {
            Role::Planner => "planner",
            Role::Shaper => "shaper",
            Role::Supervisor => "supervisor",
            Role::Friction => "friction",
            Role::Recorder => "recorder",
            Role::Bridge => "bridge",
            Role::Emulator => "fci",
        }
    }

    /// The stack's process of that name ([`Role::STACK`]; the emulator is not one).
    pub fn of_stack(name: &str) -> Option<Role> {
        Role::STACK.into_iter().find(|r| r.name() == name)
    }

    /// The stack's process names, for messages: `planner, shaper, …, bridge`.
    pub fn stack_names() -> String {
        Role::STACK.map(Role::name).join(", ")
    }

    /// Between the plan and the robot: without one of them the arm cannot reach its goal (a
    /// goal not reached is put down to it). The observers cannot keep the arm from its goal.
    pub fn is_control(self) -> bool {
        matches!(self, Role::Planner | Role::Shaper | Role::Supervisor)
    }

    /// Niceness it runs at: the recorder, an observer, yields the CPU to the control loop's
    /// processes (in realtime on two cores they compete for it).
    pub fn nice(self) -> i32 {
        match self {
            Role::Recorder => 10,
            _ => 0,
        }
    }

    /// How long it may take to end on SIGTERM before it is killed: the recorder's flush
    /// ([`RECORDER_END`]), 3 s for the others.
    pub fn grace(self) -> Duration {
        match self {
            Role::Recorder => RECORDER_END,
            _ => Duration::from_secs(3),
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How long the recorder may take to end after the bridge's `Finished`: its wait for the final
/// friction statistics (`final_wait`, 1 s) and its flush (`flush_timeout`, 10 s).
pub const RECORDER_END: Duration = Duration::from_secs(15);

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

/// `DIR/unstuck-<role>`, which must exist.
pub fn binary(dir: &Path, role: Role) -> Result<PathBuf> {
    let p = dir.join(format!("unstuck-{role}{}", std::env::consts::EXE_SUFFIX));
    if !p.exists() {
        bail!(
            "{} is not built (build every binary with `cargo build --release`, or set UNSTUCK_BIN_DIR)",
            p.display()
        );
    }
    Ok(p)
}

/// Runs `unstuck-<role> --config FILE --check-config`: the process's own checks of its section.
pub fn check_config(role: Role, binary: &Path, config: &Path) -> Result<()> {
    let out = Command::new(binary)
        .arg("--config")
        .arg(config)
        .arg("--check-config")
        .output()
        .with_context(|| format!("starting {}", binary.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let err = err.trim().trim_start_matches("error: ");
        bail!("unstuck-{role} refuses the run's config: {err}");
    }
    Ok(())
}

/// An exit status as the summary gives it: the code (`"0"`, `"3"`) or `"signal 9"`.
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => c.to_string(),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

/// The last lines of a log file, for error messages.
pub fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// CPU time (user + system, s) of a running process, from `/proc/PID/stat` (fields 14 and 15,
/// in USER_HZ = 100 ticks per second on Linux).
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    cpu_seconds_of_stat(&text)
}

fn cpu_seconds_of_stat(text: &str) -> Option<f64> {
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// The recording file of a recorder's `n`-th restart: `DIR/recording.rrd` → `DIR/recording.n.rrd`
/// (from a previous restart's `recording.1.rrd` too: the number is replaced, not added).
pub fn restart_recording(file: &Path, n: u32) -> PathBuf {
    let stem = file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording");
    let stem = match stem.rsplit_once('.') {
        Some((base, k)) if k.parse::<u32>().is_ok() => base,
        _ => stem,
    };
    file.with_file_name(format!("{stem}.{n}.rrd"))
}

/// `"; recording goes on in FILE"` for a restarted recorder's event line.
pub fn recording_note(file: Option<&Path>) -> String {
    file.map(|f| format!("; recording goes on in {}", f.display()))
        .unwrap_or_default()
}

/// One process of the stack, as the launcher runs it.
#[derive(Debug)]
pub struct Proc {
    pub role: Role,
    binary: PathBuf,
    config: PathBuf,
    pub log: PathBuf,
    child: Option<Child>,
    pub pid: u32,
    pub restarts: u32,
    exit: Option<String>,
    /// Killed on purpose (a scenario fault): its exit is expected.
    pub killed_by_fault: bool,
    /// CPU time (s) read just before it was stopped.
    cpu_s: Option<f64>,
}

impl Proc {
    /// `unstuck-<role>` with the run's config, logging to `RUN_DIR/<role>.log`, not started.
    pub fn new(role: Role, binary: PathBuf, config: &Path, run_dir: &Path) -> Proc {
        Proc {
            role,
            binary,
            config: config.to_path_buf(),
            log: run_dir.join(format!("{role}.log")),
            child: None,
            pid: 0,
            restarts: 0,
            exit: None,
            killed_by_fault: false,
            cpu_s: None,
        }
    }

    /// The same process logging to `log` instead of `RUN_DIR/<role>.log`.
    pub fn logging_to(mut self, log: &Path) -> Proc {
        self.log = log.to_path_buf();
        self
    }

    /// Whether it runs (started and not seen to exit).
    pub fn running(&self) -> bool {
        self.child.is_some()
    }

    /// How it exited (`"0"`, `"signal 9"`, `"terminated"`, …), if it did.
    pub fn exit(&self) -> Option<&str> {
        self.exit.as_deref()
    }

    /// The error for a process that exited (`status`) before `when`, with its log's last lines.
    pub fn exited_early(&self, status: ExitStatus, when: &str) -> anyhow::Error {
        anyhow::anyhow!(
            "unstuck-{} exited with status {} before {when}; its log ({}):\n{}",
            self.role,
            describe(status),
            self.log.display(),
            tail(&self.log, 10)
        )
    }

    /// Starts it, its output appended to its log, at its role's niceness.
    pub fn start(&mut self) -> Result<()> {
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
        let nice = self.role.nice();
        if nice != 0 {
            let pid = rustix::process::Pid::from_raw(self.pid as i32);
            if let Err(e) = rustix::process::setpriority_process(pid, nice) {
                eprintln!(
                    "warning: could not lower the priority of {} (nice {nice}): {e}",
                    self.role
                );
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for the process to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while self.child.is_some() && Instant::now() < deadline {
            if self.poll().is_none() {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }

    /// The exit status if it has exited since the last call.
    pub fn poll(&mut self) -> Option<ExitStatus> {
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

    /// Sends `sig` if it runs.
    pub fn signal(&self, sig: rustix::process::Signal) {
        if self.child.is_some() {
            if let Some(pid) = rustix::process::Pid::from_raw(self.pid as i32) {
                let _ = rustix::process::kill_process(pid, sig);
            }
        }
    }

    /// SIGTERM, then SIGKILL after its role's grace time.
    pub fn stop(&mut self) {
        if self.child.is_none() {
            return;
        }
        self.cpu_s = cpu_seconds(self.pid);
        // A process a fault left stopped gets SIGTERM only once it runs again.
        self.signal(rustix::process::Signal::CONT);
        self.signal(rustix::process::Signal::TERM);
        let deadline = Instant::now() + self.role.grace();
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
    pub fn restart(&mut self) -> Result<Option<PathBuf>> {
        self.restarts += 1;
        let mut file = None;
        if self.role == Role::Recorder {
            let text = std::fs::read_to_string(&self.config)
                .with_context(|| format!("reading {}", self.config.display()))?;
            let mut table: toml::Table = text
                .parse()
                .with_context(|| format!("parsing {}", self.config.display()))?;
            let recorder = table
                .entry("recorder")
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            let old = recorder
                .get("file")
                .and_then(|f| f.as_str())
                .unwrap_or_default()
                .to_string();
            if let (false, Some(recorder)) = (old.is_empty(), recorder.as_table_mut()) {
                let new = restart_recording(Path::new(&old), self.restarts);
                recorder.insert(
                    "file".into(),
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

    /// What the summary says of it.
    pub fn report(&self) -> ProcessReport {
        ProcessReport {
            name: self.role.name().to_string(),
            pid: self.pid,
            restarts: self.restarts,
            exit: self.exit.clone().unwrap_or_else(|| "running".into()),
            log: self.log.display().to_string(),
            cpu_s: self.cpu_s,
        }
    }

    /// Waits until its log has a line containing `ready`; fails with its log when it exits or
    /// does not say so within `timeout`.
    pub fn wait_ready(&mut self, ready: &str, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            if std::fs::read_to_string(&self.log).is_ok_and(|t| t.contains(ready)) {
                return Ok(());
            }
            if let Some(status) = self.poll() {
                return Err(self.exited_early(status, "it was ready"));
            }
            if Instant::now() >= deadline {
                bail!(
                    "unstuck-{} did not say `{ready}` within {} s; its log ({}):\n{}",
                    self.role,
                    timeout.as_secs(),
                    self.log.display(),
                    tail(&self.log, 10)
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// The processes a run starts, each by its role ([`Role::STACK`] order; the recorder only when
/// the run records).
#[derive(Debug)]
pub struct Stack {
    procs: Vec<Proc>,
}

impl Stack {
    /// The roles a run starts: every one of [`Role::STACK`], the recorder only if `recorder`.
    pub fn roles(recorder: bool) -> Vec<Role> {
        Role::STACK
            .into_iter()
            .filter(|r| *r != Role::Recorder || recorder)
            .collect()
    }

    /// The processes of `roles` (binaries from `dir`; every one must be built), not started.
    pub fn new(roles: &[Role], binaries: Vec<PathBuf>, config: &Path, run_dir: &Path) -> Stack {
        let procs = roles
            .iter()
            .zip(binaries)
            .map(|(&role, binary)| Proc::new(role, binary, config, run_dir))
            .collect();
        Stack { procs }
    }

    /// The process of `role`, if the run has one.
    pub fn get(&self, role: Role) -> Option<&Proc> {
        self.procs.iter().find(|p| p.role == role)
    }

    /// The process of `role`, if the run has one.
    pub fn get_mut(&mut self, role: Role) -> Option<&mut Proc> {
        self.procs.iter_mut().find(|p| p.role == role)
    }

    /// Every process, in start order.
    pub fn iter(&self) -> impl Iterator<Item = &Proc> {
        self.procs.iter()
    }

    /// Every process, in start order.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.procs.iter_mut()
    }

    /// Every process but the bridge, in start order: the ones that wait for the clock.
    pub fn before_clock(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.procs.iter_mut().filter(|p| p.role != Role::Bridge)
    }

    /// The control processes not running at the end (a crash, or a fault without a restart),
    /// as `planner (signal 9)`: a goal not reached is put down to them.
    pub fn lost_control(&mut self) -> Vec<super::report::Lost> {
        self.procs
            .iter_mut()
            .filter(|p| p.role.is_control())
            .filter_map(|p| {
                p.poll();
                (!p.running()).then(|| super::report::Lost {
                    role: p.role,
                    exit: p.exit().unwrap_or("not started").to_string(),
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stack_starts_by_role_with_the_bridge_last() {
        assert_eq!(Role::STACK.last(), Some(&Role::Bridge));
        assert_eq!(Role::STACK[0], Role::Planner);
        assert_eq!(
            Stack::roles(false),
            [
                Role::Planner,
                Role::Shaper,
                Role::Supervisor,
                Role::Friction,
                Role::Bridge
            ]
        );
        assert_eq!(Stack::roles(true).len(), 6);
        let dir = Path::new("/nonexistent");
        let roles = Stack::roles(true);
        let bins = roles.iter().map(|r| dir.join(r.name())).collect();
        let mut s = Stack::new(&roles, bins, &dir.join("config.toml"), dir);
        assert_eq!(s.get(Role::Planner).map(|p| p.role), Some(Role::Planner));
        assert_eq!(
            s.get(Role::Recorder).map(|p| p.log.clone()),
            Some(dir.join("recorder.log"))
        );
        assert!(s.get(Role::Emulator).is_none());
        let waiting: Vec<Role> = s.before_clock().map(|p| p.role).collect();
        assert_eq!(waiting, &Role::STACK[..5]);
        // None started: every control process counts as lost, the observers never.
        let lost: Vec<String> = s.lost_control().iter().map(|l| l.to_string()).collect();
        assert_eq!(
            lost,
            [
                "planner (not started)",
                "shaper (not started)",
                "supervisor (not started)"
            ]
        );
    }

    #[test]
    fn roles_by_name() {
        for r in Role::STACK {
            assert_eq!(Role::of_stack(r.name()), Some(r));
        }
        assert_eq!(Role::of_stack("fci"), None, "not one of the stack's own");
        assert_eq!(Role::of_stack("planer"), None);
        assert_eq!(
            Role::stack_names(),
            "planner, shaper, supervisor, friction, recorder, bridge"
        );
        assert_eq!(Role::Emulator.to_string(), "fci");
        assert!(Role::LOOP.iter().all(|r| !matches!(r, Role::Planner)));
        assert_eq!(Role::Recorder.nice(), 10);
        assert_eq!(Role::Recorder.grace(), RECORDER_END);
        assert_eq!(Role::Shaper.grace(), Duration::from_secs(3));
    }

    #[test]
    fn a_restarted_recorder_writes_a_file_of_its_own() {
        let f = Path::new("/run/recording.rrd");
        assert_eq!(
            restart_recording(f, 1),
            PathBuf::from("/run/recording.1.rrd")
        );
        assert_eq!(
            restart_recording(&restart_recording(f, 1), 2),
            PathBuf::from("/run/recording.2.rrd")
        );
        assert_eq!(
            restart_recording(Path::new("/x/my.run.rrd"), 3),
            PathBuf::from("/x/my.run.3.rrd")
        );
        assert_eq!(
            recording_note(Some(Path::new("/run/recording.1.rrd"))),
            "; recording goes on in /run/recording.1.rrd"
        );
        assert_eq!(recording_note(None), "");
    }

    #[test]
    fn cpu_time_from_a_stat_line_with_spaces_in_the_name() {
        let stat = "1234 (unstuck planner) S 1 2 3 4 5 6 7 8 9 10 250 50 0 0 20 0";
        assert_eq!(cpu_seconds_of_stat(stat), Some(3.0));
        assert_eq!(cpu_seconds_of_stat("garbage"), None);
    }
}
