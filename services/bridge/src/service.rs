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
        #[cfg(feature = "robot")]
        BackendKind::Robot => robot_loop::run(ipc, stack, config),
        #[cfg(not(feature = "robot"))]
        BackendKind::Robot => {
            bail!("backend = \"robot\": this bridge was built without the `robot` feature")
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

/// The robot backend's loop: the bridge reads the robot's states and writes its commands.
#[cfg(feature = "robot")]
mod robot_loop;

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
