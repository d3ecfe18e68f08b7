//! The iceoryx2 adapter: moves messages between shared memory and [`Bridge`], and owns the
//! waiting (lockstep: for the answers; realtime: for the deadlines). What a message means, and
//! what lockstep waits for, is the [`Policy`]'s; the intakes count and log what it refuses.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use tracing::{debug, error, info, warn};
use unstuck_model::ArmModel;
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, ClockMode, CommandMsg, MsgError, PlannerStatus, RunReport,
    StateMsg,
};
use unstuck_runtime::{
    ClockSetting, Intake, Ipc, Message, Publisher, RateLimited, StackSection, TickClock,
};
use unstuck_sim::Sim;

use crate::backend::{Backend, SimBackend};
use crate::bridge::{session_tick, Bridge, LockstepWait, Policy};
use crate::config::{BackendKind, BridgeConfig};

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// `max_ticks` reached (exit 0).
    Finished,
    /// SIGINT/SIGTERM (exit 0).
    Shutdown,
    /// Lockstep: a participant did not answer within `[stack] lockstep_timeout` (exit 3).
    LockstepTimeout,
}

impl Outcome {
    /// The process exit status for this outcome.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Finished | Outcome::Shutdown => 0,
            Outcome::LockstepTimeout => 3,
        }
    }
}

/// How often a process that waits says what it waits for.
const WAIT_LOG_PERIOD: Duration = Duration::from_secs(5);
/// Lockstep: longest single wait before checking timeouts and signals.
const POLL: Duration = Duration::from_millis(100);
/// Ticks between signal checks while running.
const SIGNAL_CHECK_TICKS: u64 = 128;
/// Ticks between periodic run reports (also at least once a wall-clock second).
const REPORT_TICKS: u64 = 1000;
/// After the last messages, the bridge stays this long so that slow readers get them.
const LINGER: Duration = Duration::from_millis(100);
/// How long a starting bridge listens for the planner's status to learn whether the stack's
/// clock already runs (a bridge started again): the planner re-announces every 50 ms while no
/// state flows.
const CLOCK_WAIT: Duration = Duration::from_millis(300);

/// Builds the configured backend and runs the bridge until the end of the run.
pub fn run(ipc: &Ipc, stack: &StackSection, config: &BridgeConfig) -> Result<Outcome> {
    match config.backend {
        BackendKind::Sim => {
            let panda = ArmModel::new(stack.arm).context("robot model")?;
            let sim = Sim::new(panda, config.sim.clone()).context("[bridge.sim]")?;
            run_with(ipc, stack, config, SimBackend::new(sim))
        }
        #[cfg(feature = "panda")]
        BackendKind::Panda => panda_loop::run(ipc, stack, config),
        #[cfg(not(feature = "panda"))]
        BackendKind::Panda => {
            bail!("backend = \"panda\": this bridge was built without the `panda` feature")
        }
    }
}

/// Runs the bridge on `backend`.
pub fn run_with<B: Backend>(
    ipc: &Ipc,
    stack: &StackSection,
    config: &BridgeConfig,
    backend: B,
) -> Result<Outcome> {
    let caps = backend.capabilities();
    let clock = match stack.clock {
        ClockSetting::Lockstep => {
            if !caps.lockstep {
                bail!(
                    "the {} backend is realtime only: set [stack] clock = \"realtime\"",
                    backend.name()
                );
            }
            ClockMode::Lockstep
        }
        ClockSetting::Realtime => ClockMode::Realtime,
    };
    let mut io = Io::new(ipc)?;
    let name = backend.name();
    let mut b = Bridge::new(backend, config, clock);
    io.start_session(&mut b, None)?;
    io.start(ipc, config, &mut b, &format!("{name} backend"))?;
    let outcome = match clock {
        ClockMode::Lockstep => lockstep(ipc, stack, &mut io, &mut b)?,
        ClockMode::Realtime => realtime(ipc, config, &mut io, &mut b)?,
    };
    std::thread::sleep(LINGER);
    Ok(outcome)
}

struct Io {
    state: Publisher<StateMsg>,
    events: Publisher<BridgeEvent>,
    reports: Publisher<RunReport>,
    commands: Intake<CommandMsg>,
    statuses: Intake<PlannerStatus>,
    /// At most one `BadInput` event a second (as the intakes' warnings).
    bad_input_events: RateLimited,
    /// When a start-up wait last said what it waits for.
    last_wait_log: Instant,
    report_schedule: ReportSchedule,
    /// Realtime: when the current state was published (for the latency).
    published_at: Option<Instant>,
    last_refusal: Option<String>,
}

impl Io {
    fn new(ipc: &Ipc) -> Result<Self> {
        Ok(Io {
            state: ipc.publisher()?,
            events: ipc.publisher()?,
            reports: ipc.publisher()?,
            commands: ipc.intake()?,
            statuses: ipc.intake()?,
            bad_input_events: RateLimited::default(),
            last_wait_log: Instant::now(),
            report_schedule: ReportSchedule::new(Instant::now()),
            published_at: None,
            last_refusal: None,
        })
    }

    /// Starts this bridge's session: a fresh id, and the stack's clock where it is
    /// ([`session_tick`] of the planner statuses read for [`CLOCK_WAIT`] and `after`, the newest
    /// tick this process published in a session before: a Panda link made again). The statuses
    /// read here are offered to the bridge as usual.
    fn start_session(&mut self, b: &mut Policy, after: Option<u64>) -> Result<()> {
        let session = new_session_id();
        let deadline = Instant::now() + CLOCK_WAIT;
        let mut seen = vec![];
        while seen.is_empty() && Instant::now() < deadline {
            self.statuses.wait(Duration::from_millis(20))?;
            while let Some(st) = self.statuses.subscriber().receive()? {
                seen.push(st);
            }
        }
        let (tick, last) = session_tick(&seen, after);
        b.start_session(session, tick);
        if let Some(t) = after {
            info!(
                session,
                tick, "a new session after tick {t} of this bridge's last one: the stack's clock continues"
            );
        } else if let Some(t) = last {
            info!(
                session,
                tick, "a bridge ran before (the planner saw tick {t}): the stack's clock continues"
            );
        } else {
            info!(session, "session started at tick 0");
        }
        let mut refused = None;
        for st in &seen {
            if let Err(e) = b.offer_planner_status(st) {
                refused = Some(e.to_string());
                self.statuses.tally().refuse(e);
            }
        }
        self.bad_input(b, refused.as_deref())
    }

    /// The start of a run: `bridge ready` in the log, the `Started` event ("`robot`, `clock`
    /// clock") and state 0.
    fn start(
        &mut self,
        ipc: &Ipc,
        config: &BridgeConfig,
        b: &mut Policy,
        robot: &str,
    ) -> Result<()> {
        let clock = b.clock();
        info!(
            robot,
            clock = ?clock,
            max_ticks = config.max_ticks,
            namespace = ipc.namespace(),
            "bridge ready"
        );
        let e = b.event(
            BridgeEventKind::Started,
            &format!("{robot}, {clock:?} clock"),
        );
        self.events.send(&e)?;
        self.state.send(b.state())?;
        Ok(())
    }

    /// Reads every waiting command and planner status into the bridge (the intakes count and
    /// log the refused ones; the bridge counts refused commands for the run report).
    fn drain(&mut self, b: &mut Policy) -> Result<()> {
        let published_at = self.published_at;
        let mut refused = None;
        self.commands.drain(|c| {
            b.offer_command(c)
                .inspect_err(|e| refused = Some(e.to_string()))?;
            if let Some(t) = published_at {
                b.record_latency(t.elapsed().as_secs_f64() * 1e6);
            }
            Ok::<(), MsgError>(())
        })?;
        if refused.is_some() {
            self.last_refusal.clone_from(&refused);
        }
        self.statuses.drain(|s| {
            b.offer_planner_status(s)
                .inspect_err(|e| refused = Some(e.to_string()))
        })?;
        self.bad_input(b, refused.as_deref())
    }

    /// After a drain that refused messages (`refused`: why the last one was): a `BadInput`
    /// event, at most once a second.
    fn bad_input(&mut self, b: &mut Policy, refused: Option<&str>) -> Result<()> {
        let Some(why) = refused else { return Ok(()) };
        if self.bad_input_events.allow().is_some() {
            let ev = b.event(BridgeEventKind::BadInput, why);
            self.events.send(&ev)?;
        }
        Ok(())
    }

    /// At a start-up wait (without a limit) for `what`: "waiting for <what> on <topic>", at
    /// most every [`WAIT_LOG_PERIOD`].
    fn log_waiting<T: Message>(&mut self, b: &Policy) {
        if self.last_wait_log.elapsed() >= WAIT_LOG_PERIOD {
            let topic = T::TOPIC.name();
            let what = if T::TOPIC == PlannerStatus::TOPIC {
                "the planner"
            } else {
                T::NOUN
            };
            info!(tick = b.tick(), "waiting for {what} on {topic}");
            self.last_wait_log = Instant::now();
        }
    }

    /// After a step: state k+1, the step's events, and the periodic run report.
    fn after_step(&mut self, b: &mut Policy) -> Result<()> {
        self.state.send(b.state())?;
        let mut report_now = false;
        while let Some(e) = b.pop_event() {
            match e.event_kind() {
                Ok(BridgeEventKind::SafeStop) => {
                    warn!(tick = e.tick, detail = %e.detail, "safe stop");
                    report_now = true;
                }
                Ok(BridgeEventKind::Reflex) => warn!(tick = e.tick, detail = %e.detail, "reflex"),
                Ok(BridgeEventKind::Resumed) => info!(tick = e.tick, detail = %e.detail, "resumed"),
                _ => info!(tick = e.tick, detail = %e.detail, "bridge event"),
            }
            self.events.send(&e)?;
        }
        let k = b.tick();
        if self.report_schedule.due(k, Instant::now(), report_now) {
            let r = b.report(false);
            debug!(
                tick = k,
                missed = r.missed_commands,
                bad = r.bad_commands,
                "run report"
            );
            self.reports.send(&r)?;
        }
        Ok(())
    }

    /// The last report (`finished = 1`), then the closing event if any.
    fn finish(&mut self, b: &mut Policy, event: Option<(BridgeEventKind, &str)>) -> Result<()> {
        let r = b.report(true);
        self.reports.send(&r)?;
        if let Some((kind, detail)) = event {
            let e = b.event(kind, detail);
            self.events.send(&e)?;
        }
        info!(
            ticks = r.ticks,
            missed_commands = r.missed_commands,
            bad_commands = r.bad_commands,
            safe_stops = r.safe_stops,
            reflexes = r.reflexes,
            limit_violations = r.limit_violations,
            latency_p50_us = r.latency_p50_us,
            latency_p99_us = r.latency_p99_us,
            latency_max_us = r.latency_max_us,
            "final run report"
        );
        Ok(())
    }
}

/// When the bridge publishes a periodic run report: every [`REPORT_TICKS`] ticks, at least once a
/// wall-clock second, and at once after a step that started a safe stop.
#[derive(Debug, Clone, Copy)]
struct ReportSchedule {
    last_tick: u64,
    last_at: Instant,
}

impl ReportSchedule {
    /// The first report counts from tick 0 and `now`.
    fn new(now: Instant) -> Self {
        ReportSchedule {
            last_tick: 0,
            last_at: now,
        }
    }

    /// After the step to `tick` at `now` (`safe_stop`: it started one): whether a report is
    /// due; if so it counts as sent.
    fn due(&mut self, tick: u64, now: Instant, safe_stop: bool) -> bool {
        let due = safe_stop
            || tick.saturating_sub(self.last_tick) >= REPORT_TICKS
            || now.duration_since(self.last_at) >= Duration::from_secs(1);
        if due {
            self.last_tick = tick;
            self.last_at = now;
        }
        due
    }
}

/// A session id: non-zero, different for every bridge started (wall-clock nanoseconds and the
/// process id, mixed by splitmix64).
fn new_session_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut z = nanos ^ (u64::from(std::process::id()) << 32);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)).max(1)
}

fn finished(io: &mut Io, b: &mut Policy) -> Result<Outcome> {
    let detail = format!("reached max_ticks = {}", b.tick());
    io.finish(b, Some((BridgeEventKind::Finished, &detail)))?;
    info!(tick = b.tick(), "finished");
    Ok(Outcome::Finished)
}

fn shutdown(io: &mut Io, b: &mut Policy) -> Result<Outcome> {
    info!(tick = b.tick(), "shutdown requested; stopping");
    io.finish(b, None)?;
    Ok(Outcome::Shutdown)
}

/// What a lockstep wait ended with.
enum Wait {
    /// Command k (and the planner's acknowledgement of k) are in: step.
    Go,
    /// A participant did not answer: the final report and the `LockstepTimeout` event are out.
    Timeout,
    /// SIGINT/SIGTERM.
    Shutdown,
}

/// Lockstep's wait (protocol step 4) for what [`Policy::lockstep_wait`] names: the planner
/// and the first command without limit, then the answers to each state at most
/// `[stack] lockstep_timeout`. Nothing here that affects a state depends on wall time; wall
/// time only bounds the wait.
fn lockstep_wait(ipc: &Ipc, stack: &StackSection, io: &mut Io, b: &mut Policy) -> Result<Wait> {
    let timeout = Duration::from_secs_f64(stack.lockstep_timeout);
    let mut since = Instant::now();
    loop {
        io.drain(b)?;
        let wait = b.lockstep_wait();
        let now = Instant::now();
        match wait {
            LockstepWait::Go => return Ok(Wait::Go),
            LockstepWait::Planner => {
                since = now;
                io.log_waiting::<PlannerStatus>(b);
            }
            LockstepWait::FirstCommand => {
                since = now;
                io.log_waiting::<CommandMsg>(b);
            }
            LockstepWait::Answers if now - since >= timeout => {
                let detail = b.unanswered(stack.lockstep_timeout, io.last_refusal.as_deref());
                error!(tick = b.tick(), "lockstep timeout: {detail}");
                io.finish(b, Some((BridgeEventKind::LockstepTimeout, &detail)))?;
                return Ok(Wait::Timeout);
            }
            LockstepWait::Answers => {}
        }
        let left = if b.first_command_seen() {
            timeout.saturating_sub(now - since).min(POLL)
        } else {
            POLL
        };
        let got = if b.has_command() || wait == LockstepWait::Planner {
            io.statuses.wait(left)?
        } else {
            io.commands.wait(left)?
        };
        if !got && ipc.shutdown_requested() {
            return Ok(Wait::Shutdown);
        }
    }
}

/// Realtime's wait: for command k until `until` (then the step goes on without it).
fn realtime_wait(io: &mut Io, b: &mut Policy, until: Instant) -> Result<()> {
    loop {
        io.drain(b)?;
        if b.has_command() {
            return Ok(());
        }
        let now = Instant::now();
        if now >= until {
            return Ok(());
        }
        io.commands.wait(until - now)?;
    }
}

/// Lockstep: wait for command k and the planner's acknowledgement of k, then step.
fn lockstep<B: Backend>(
    ipc: &Ipc,
    stack: &StackSection,
    io: &mut Io,
    b: &mut Bridge<B>,
) -> Result<Outcome> {
    loop {
        if b.finished() {
            return finished(io, b);
        }
        match lockstep_wait(ipc, stack, io, b)? {
            Wait::Go => {}
            Wait::Timeout => return Ok(Outcome::LockstepTimeout),
            Wait::Shutdown => return shutdown(io, b),
        }
        b.step()?;
        io.after_step(b)?;
        if b.tick().is_multiple_of(SIGNAL_CHECK_TICKS) && ipc.shutdown_requested() {
            return shutdown(io, b);
        }
    }
}

/// Realtime: state k at deadline k; command k until just before deadline k+1; step with it or
/// with the last command.
fn realtime<B: Backend>(
    ipc: &Ipc,
    config: &BridgeConfig,
    io: &mut Io,
    b: &mut Bridge<B>,
) -> Result<Outcome> {
    let period = Duration::from_millis(1);
    let margin = Duration::from_micros(u64::from(config.command_margin_us));
    let clock = TickClock::start(period);
    io.published_at = Some(Instant::now());
    let mut overruns = 0u64;
    loop {
        if b.finished() {
            return finished(io, b);
        }
        let k = b.tick();
        realtime_wait(io, b, clock.deadline(k + 1) - margin)?;
        if !b.first_command_seen() {
            io.log_waiting::<CommandMsg>(b);
        }
        b.step()?;
        let late = clock.wait_for(k + 1);
        if late > period / 2 {
            overruns += 1;
            debug!(
                tick = k + 1,
                late_us = late.as_micros() as u64,
                overruns,
                "state published late"
            );
        }
        io.published_at = Some(Instant::now());
        io.after_step(b)?;
        if b.tick().is_multiple_of(SIGNAL_CHECK_TICKS) && ipc.shutdown_requested() {
            return shutdown(io, b);
        }
    }
}

/// The Panda backend's loop: the robot's 1 kHz callback drives it (`crate::panda`).
#[cfg(feature = "panda")]
mod panda_loop {
    use super::*;
    use crate::backend::{BackendCommand, BackendError, BackendMode, BackendState};
    use crate::bridge::Advance;
    use crate::panda::{MotionEnd, PandaRobot, Reply, StateMap};
    use crate::safe_stop::{SafeStop, MOTION_START_SCALE};
    use unstuck_model::JointVec;

    /// Longer than this without the callback running (the process was stopped, or starved),
    /// and the robot's own communication reflex is this bridge's absence: the robot stops
    /// after 20 cycles without a command.
    const AWAY: Duration = Duration::from_millis(20);

    /// Why the run ends.
    #[derive(Debug)]
    enum End {
        Finished,
        Shutdown,
        LockstepTimeout,
        Failed(anyhow::Error),
        /// A libfranka call was interrupted (the bridge was stopped and continued): connect
        /// again, in a new session.
        Interrupted(String),
    }

    /// Everything one cycle needs, inside the callback and outside it.
    struct Cycle<'a> {
        ipc: &'a Ipc,
        stack: &'a StackSection,
        /// Realtime: how long to wait for a command after a state arrived.
        command_wait: Duration,
        io: Io,
        p: Policy,
        end: Option<End>,
        /// The end was decided: the callback stops the arm to rest, then finishes the motion
        /// (a run never ends with the arm moving).
        winding_down: bool,
        /// The command the robot applies until its next state.
        applied: BackendCommand,
        /// Decided but not yet sent (the first callback of a motion sends it).
        decided: Option<BackendCommand>,
        /// Cycles prepared (signals are looked at every [`SIGNAL_CHECK_TICKS`]; the ticks
        /// themselves may skip on a robot's clock).
        cycles: u64,
        /// When the callback last ran (a stop of the process shows as a long gap).
        last_callback: Instant,
    }

    /// The first command of a motion within [`MOTION_START_SCALE`]·q̈_max·Δ of `dq`, the
    /// velocity the robot measured as the motion started: its motion generator starts from the
    /// measured velocity (zero acceleration) and refuses a first command more than q̈_max·Δ from
    /// it, and the command was decided for the state before (after a recovery the arm may still
    /// settle: a command at the edge of that window for the state before was refused once in ten
    /// 50 ms stalls, joint 1 at −15.8 rad/s² against 15).
    fn motion_start(dq: &JointVec, v: &JointVec, limits: &unstuck_model::Limits) -> JointVec {
        let mut out = *v;
        for i in 0..out.len() {
            let step = MOTION_START_SCALE * limits.ddq_max[i] * 1e-3;
            out[i] = v[i].clamp(dq[i] - step, dq[i] + step);
        }
        out
    }

    fn velocity(c: &BackendCommand) -> JointVec {
        match c {
            BackendCommand::Velocity(v) => *v,
            // Torque commands are refused (no torque interface); holding is zero velocity.
            BackendCommand::Torque(_) | BackendCommand::Idle => JointVec::zeros(),
        }
    }

    impl Cycle<'_> {
        fn fail(&mut self, e: anyhow::Error) {
            if self.end.is_none() {
                self.end = Some(End::Failed(e));
            }
        }

        /// The link to the robot failed: an interrupted one is made again, anything else ends
        /// the run.
        fn lost(&mut self, e: BackendError) {
            match e {
                BackendError::Interrupted(why) if self.end.is_none() => {
                    self.end = Some(End::Interrupted(why));
                }
                e => self.fail(e.into()),
            }
        }

        /// The state the robot measured after `applied`: state k+1, its events, the report.
        /// `Advance::Recover` when the automatic recovery is due.
        fn observe(&mut self, s: &BackendState) -> Advance {
            let applied = self.applied;
            let r = self.p.advance(&applied, s);
            if r == Advance::Done {
                self.publish();
            }
            r
        }

        fn publish(&mut self) {
            if self.p.clock() == ClockMode::Realtime {
                self.io.published_at = Some(Instant::now());
            }
            if let Err(e) = self.io.after_step(&mut self.p) {
                self.fail(e);
            }
        }

        /// Waits for command k (lockstep: without a deadline; realtime: `command_wait` after
        /// the state arrived) and decides the command, unless the run ends.
        fn prepare(&mut self, entered: Instant) -> BackendCommand {
            self.cycles += 1;
            if self.end.is_none() {
                if self.p.finished() {
                    self.end = Some(End::Finished);
                } else if self.cycles.is_multiple_of(SIGNAL_CHECK_TICKS)
                    && self.ipc.shutdown_requested()
                {
                    self.end = Some(End::Shutdown);
                }
            }
            if self.end.is_none() {
                let waited = match self.p.clock() {
                    ClockMode::Lockstep => {
                        lockstep_wait(self.ipc, self.stack, &mut self.io, &mut self.p)
                    }
                    ClockMode::Realtime => {
                        let until = entered + self.command_wait;
                        realtime_wait(&mut self.io, &mut self.p, until).map(|()| Wait::Go)
                    }
                };
                match waited {
                    Ok(Wait::Go) => {}
                    Ok(Wait::Timeout) => self.end = Some(End::LockstepTimeout),
                    Ok(Wait::Shutdown) => self.end = Some(End::Shutdown),
                    Err(e) => self.fail(e),
                }
                if self.p.clock() == ClockMode::Realtime && !self.p.first_command_seen() {
                    self.io.log_waiting::<CommandMsg>(&self.p);
                }
            }
            self.p.decide()
        }

        /// Inside the motion's callback.
        fn callback(&mut self, map: &mut StateMap, rs: &franka::RobotState) -> Reply {
            let entered = Instant::now();
            self.last_callback = entered;
            if let Some(c) = self.decided.take() {
                // The first state of a motion: the command decided for the last published
                // state goes out now. The state is not a tick of its own: a robot in lockstep
                // sends the one it held while the motion started.
                let c = match c {
                    BackendCommand::Velocity(v) => BackendCommand::Velocity(motion_start(
                        &JointVec::from(rs.dq),
                        &v,
                        &self.p.limits(),
                    )),
                    other => other,
                };
                self.applied = c;
                return Reply::Velocity(velocity(&c));
            }
            let s = &map.map(rs);
            if !self.winding_down {
                // In a motion the robot is in Move: a recovery is never due here.
                let _ = self.observe(s);
                let c = self.prepare(entered);
                if self.end.is_none() {
                    self.applied = c;
                    return Reply::Velocity(velocity(&c));
                }
                self.winding_down = true;
            }
            // The run ends: to rest first, from what the robot applied, every cycle anew
            // (closed loop, as the safe stop), then `motion_finished`.
            if s.at_rest() {
                return Reply::Finish(JointVec::zeros());
            }
            let limits = self.p.limits();
            Reply::Velocity(SafeStop::gap_tolerant(&s.dq_d, &s.ddq_d, &limits).next_command())
        }
    }

    /// libfranka-rs unwraps its `poll` calls, so a signal that interrupts one (EINTR) panics
    /// it: SIGINT and SIGTERM go to a thread of their own, which runs the process's signal
    /// handlers (iceoryx2's set the shutdown flag the loop checks), and are blocked on this one.
    fn divert_signals() -> Result<()> {
        use nix::sys::signal::{pthread_sigmask, SigSet, SigmaskHow, Signal};
        std::thread::Builder::new()
            .name("signals".into())
            .spawn(|| loop {
                std::thread::park();
            })
            .context("starting the signal thread")?;
        let mut set = SigSet::empty();
        set.add(Signal::SIGINT);
        set.add(Signal::SIGTERM);
        pthread_sigmask(SigmaskHow::SIG_BLOCK, Some(&set), None)
            .context("blocking SIGINT/SIGTERM on the control thread")?;
        Ok(())
    }

    /// How one connection to the robot ended.
    enum Session {
        /// The run is over.
        Ended(Outcome),
        /// Its link was interrupted: what the next session carries on from.
        Interrupted(Box<Carried>),
    }

    /// What a session whose link was interrupted leaves to the next one.
    struct Carried {
        /// The process's iceoryx2 ports.
        io: Io,
        /// The session's policy (its statistics go on).
        p: Policy,
        /// What interrupted it.
        why: String,
    }

    pub(super) fn run(ipc: &Ipc, stack: &StackSection, config: &BridgeConfig) -> Result<Outcome> {
        let pc = &config.panda;
        divert_signals()?;
        let clock = match stack.clock {
            ClockSetting::Lockstep if !pc.lockstep_robot => bail!(
                "the panda backend is realtime only (a real Panda does not wait for commands): set [stack] clock = \"realtime\", or [bridge.panda] lockstep_robot = true for a robot that waits (unstuck-fci --clock lockstep)"
            ),
            ClockSetting::Lockstep => ClockMode::Lockstep,
            ClockSetting::Realtime => ClockMode::Realtime,
        };
        let model = ArmModel::panda().context("robot model")?;
        let mut io = Io::new(ipc)?;
        let mut before = None;
        loop {
            match session(ipc, stack, config, clock, &model, io, before)? {
                Session::Ended(outcome) => return Ok(outcome),
                Session::Interrupted(c) => {
                    let Carried { io: i, p, why } = *c;
                    // Stopped and continued (SIGSTOP, SIGCONT): libfranka-rs gave up inside its
                    // wait for the robot, which is still there. What this bridge does when
                    // started again, in this process: drop the connection (its motion state
                    // ended with the panic), connect again, recover the reflex the missing
                    // commands left, and go on in a new session; the run's statistics go on.
                    warn!(
                        tick = p.tick(),
                        session = p.session(),
                        "the link to the robot was interrupted ({why}): connecting again, in a new session"
                    );
                    io = i;
                    before = Some(p);
                }
            }
        }
    }

    /// One connection to the robot: connect, read its state, start a session (after `before`'s,
    /// the session of the connection before, if any), and run motions until the run ends or the
    /// link is interrupted.
    fn session(
        ipc: &Ipc,
        stack: &StackSection,
        config: &BridgeConfig,
        clock: ClockMode,
        model: &ArmModel,
        mut io: Io,
        before: Option<Policy>,
    ) -> Result<Session> {
        let pc = &config.panda;
        let interrupted = |e: BackendError, io: Io, before: Option<Policy>| match (e, before) {
            // Stopped again before the new session started: try again.
            (BackendError::Interrupted(why), Some(p)) => {
                Ok(Session::Interrupted(Box::new(Carried { io, p, why })))
            }
            (e, _) => Err(anyhow::Error::from(e)),
        };
        let mut robot = match PandaRobot::connect(pc) {
            Ok(r) => r,
            Err(e) => return interrupted(e, io, before),
        };
        let mut map = StateMap::new(model.clone(), clock == ClockMode::Lockstep);
        let s0 = match robot.read(&mut map) {
            Ok(s) => s,
            Err(e) => return interrupted(e, io, before),
        };
        let mut p = Policy::new(*robot.limits(), &s0, config, clock)
            .without_torque_interface()
            .on_robot_clock();
        if pc.gap_tolerant {
            p = p.gap_tolerant_commands();
        }
        let after = before.as_ref().map(Policy::tick);
        if let Some(b) = before {
            p = p.continuing(b);
        }
        io.start_session(&mut p, after)?;
        map.continue_at(p.tick());
        let robot_name = format!(
            "panda backend (robot {}, libfranka-rs 0.9, FCI protocol 5)",
            pc.robot_ip
        );
        io.start(ipc, config, &mut p, &robot_name)?;
        let mut cy = Cycle {
            ipc,
            stack,
            command_wait: Duration::from_micros(u64::from(pc.command_wait_us)),
            io,
            p,
            end: None,
            winding_down: false,
            applied: BackendCommand::Idle,
            decided: None,
            cycles: 0,
            last_callback: Instant::now(),
        };
        if clock == ClockMode::Realtime {
            cy.io.published_at = Some(Instant::now());
        }
        let mut entered = Instant::now();
        loop {
            // Between motions (at the start; after a reflex, once recovered): the command for
            // the last published state, sent by the next motion's first callback.
            let c = cy.prepare(entered);
            if cy.end.is_some() {
                break;
            }
            if cy.p.robot().mode == BackendMode::Reflex {
                // In a reflex (found so at the start, or left in it by a refused recovery): no
                // motion can start; the robot holds.
                cy.applied = c;
            } else {
                cy.decided = Some(c);
                cy.applied = BackendCommand::Idle;
                match robot.control(&mut map, |map, rs| cy.callback(map, rs)) {
                    MotionEnd::Finished => break,
                    MotionEnd::Lost(e) => {
                        cy.lost(e);
                        break;
                    }
                    MotionEnd::Aborted(why) => {
                        if cy.end.is_some() {
                            // Aborted while stopping at the end of the run: nothing to resume.
                            warn!(detail = %why, "the robot aborted the final stop");
                            break;
                        }
                        let away = cy.last_callback.elapsed();
                        if away >= AWAY && why.contains("CommunicationConstraintsViolation") {
                            // The stop caught the bridge in its own callback, not in
                            // libfranka-rs's wait: no EINTR, but the robot stopped itself on
                            // the commands missing meanwhile. Taken up as an interrupted link
                            // is, so a stall ends the same way wherever it caught the bridge.
                            cy.end = Some(End::Interrupted(format!(
                                "the robot stopped itself while this bridge was away for {} ms",
                                away.as_millis()
                            )));
                            break;
                        }
                        map.abort(&why);
                    }
                }
            }
            // The robot holds in a reflex: states go on until the recovery (or the end).
            loop {
                let s = match robot.read(&mut map) {
                    Ok(s) => s,
                    Err(e) => {
                        cy.lost(e);
                        break;
                    }
                };
                entered = Instant::now();
                match cy.observe(&s) {
                    Advance::Done => {}
                    Advance::Recover => match robot.recover(&mut map) {
                        Ok(r) if r.mode == BackendMode::Reflex => {
                            // E.g. the user stop is still pressed: no recovery yet.
                            let why = r.error.unwrap_or_default();
                            cy.p.recovery_failed(&r, &format!("the robot is still held: {why}"));
                            cy.publish();
                        }
                        Ok(r) => {
                            cy.p.recovered(&r);
                            cy.publish();
                            entered = Instant::now();
                            break;
                        }
                        Err(e @ BackendError::Interrupted(_)) => {
                            cy.lost(e);
                            break;
                        }
                        Err(e) => {
                            cy.p.recovery_failed(&s, &e.to_string());
                            cy.publish();
                        }
                    },
                }
                if s.mode != BackendMode::Reflex {
                    // Recovered from outside (Desk) or never in a reflex.
                    break;
                }
                let c = cy.prepare(entered);
                cy.applied = c;
                if cy.end.is_some() {
                    break;
                }
            }
            if cy.end.is_some() {
                break;
            }
        }
        let Cycle {
            mut io, mut p, end, ..
        } = cy;
        let outcome = match end {
            Some(End::Finished) | None => finished(&mut io, &mut p)?,
            Some(End::Shutdown) => shutdown(&mut io, &mut p)?,
            Some(End::LockstepTimeout) => Outcome::LockstepTimeout,
            Some(End::Failed(e)) => {
                io.finish(&mut p, None)?;
                return Err(e);
            }
            Some(End::Interrupted(why)) => {
                let e = p.event(
                    BridgeEventKind::Resumed,
                    &format!("the link to the robot was interrupted ({why}): connecting again, in a new session"),
                );
                drop(robot);
                io.events.send(&e)?;
                return Ok(Session::Interrupted(Box::new(Carried { io, p, why })));
            }
        };
        std::thread::sleep(LINGER);
        Ok(Session::Ended(outcome))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_report_every_1000_ticks_every_second_and_at_a_safe_stop() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut r = ReportSchedule::new(t0);
        assert!(!r.due(1, ms(1), false));
        assert!(r.due(2, ms(2), true), "a safe stop began");
        assert!(!r.due(1001, ms(3), false));
        assert!(r.due(1002, ms(4), false), "1000 ticks since the last");
        assert!(!r.due(1500, ms(1003), false));
        assert!(r.due(1501, ms(1004), false), "a second since the last");
        assert!(!r.due(1502, ms(1005), false));
    }
}
