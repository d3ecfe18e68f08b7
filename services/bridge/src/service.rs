//! The iceoryx2 adapter: moves messages between shared memory and [`Bridge`], and owns the
//! waiting (lockstep: for the answers; realtime: for the deadlines).

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use tracing::{debug, error, info, warn};
use unstuck_model::Panda;
use unstuck_msgs::{
    service as names, BridgeEvent, BridgeEventKind, ClockMode, CommandMsg, MsgError, PlannerStatus,
    RunReport, StateMsg,
};
use unstuck_runtime::{ClockSetting, Ipc, Publisher, StackSection, Subscriber, TickClock, Topic};
use unstuck_sim::Sim;

use crate::backend::{Backend, SimBackend};
use crate::bridge::Bridge;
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
/// At most one warning (and one `BadInput` event) per this period.
const BAD_INPUT_PERIOD: Duration = Duration::from_secs(1);
/// Ticks between signal checks while running.
const SIGNAL_CHECK_TICKS: u64 = 128;
/// Ticks between periodic run reports (also at least once a wall-clock second).
const REPORT_TICKS: u64 = 1000;
/// After the last messages, the bridge stays this long so that slow readers get them.
const LINGER: Duration = Duration::from_millis(100);

/// Builds the configured backend and runs the bridge until the end of the run.
pub fn run(ipc: &Ipc, stack: &StackSection, config: &BridgeConfig) -> Result<Outcome> {
    match config.backend {
        BackendKind::Sim => {
            let panda = Panda::from_embedded().context("robot model")?;
            let sim = Sim::new(panda, config.sim.clone()).context("[bridge.sim]")?;
            run_with(ipc, stack, config, SimBackend::new(sim))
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
    if caps.own_clock {
        bail!(
            "the {} backend drives its own clock; this bridge cannot pace it yet",
            backend.name()
        );
    }
    let mut io = Io::new(ipc)?;
    let name = backend.name();
    let mut b = Bridge::new(backend, config, clock);
    info!(
        backend = name,
        clock = ?clock,
        max_ticks = config.max_ticks,
        namespace = ipc.namespace(),
        "bridge ready"
    );
    let e = b.event(
        BridgeEventKind::Started,
        &format!("{name} backend, {clock:?} clock"),
    );
    io.events.send(&e)?;
    io.state.send(b.state())?;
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
    commands: Subscriber<CommandMsg>,
    statuses: Subscriber<PlannerStatus>,
    last_warn: Option<Instant>,
    suppressed: u64,
    last_report: Instant,
    last_report_tick: u64,
    /// Realtime: when the current state was published (for the latency).
    published_at: Option<Instant>,
    last_refusal: Option<String>,
}

impl Io {
    fn new(ipc: &Ipc) -> Result<Self> {
        Ok(Io {
            state: ipc.publisher(Topic::State)?,
            events: ipc.publisher(Topic::BridgeEvent)?,
            reports: ipc.publisher(Topic::RunReport)?,
            commands: ipc.subscriber(Topic::Command)?,
            statuses: ipc.subscriber(Topic::PlannerStatus)?,
            last_warn: None,
            suppressed: 0,
            last_report: Instant::now(),
            last_report_tick: 0,
            published_at: None,
            last_refusal: None,
        })
    }

    /// Reads every waiting command and planner status into the bridge.
    fn drain<B: Backend>(&mut self, b: &mut Bridge<B>) -> Result<()> {
        while let Some(c) = self.commands.receive()? {
            match b.offer_command(&c) {
                Ok(()) => {
                    if let Some(t) = self.published_at {
                        b.record_latency(t.elapsed().as_secs_f64() * 1e6);
                    }
                }
                Err(e) => self.bad_input(b, "command", &e)?,
            }
        }
        while let Some(s) = self.statuses.receive()? {
            if let Err(e) = b.offer_planner_status(&s) {
                self.bad_input(b, "planner_status", &e)?;
            }
        }
        Ok(())
    }

    /// A refused message: counted by the bridge; a warning and a `BadInput` event at most once a
    /// second.
    fn bad_input<B: Backend>(
        &mut self,
        b: &mut Bridge<B>,
        topic: &str,
        e: &MsgError,
    ) -> Result<()> {
        let now = Instant::now();
        if topic == "command" {
            self.last_refusal = Some(e.to_string());
        }
        if self.last_warn.is_some_and(|t| now - t < BAD_INPUT_PERIOD) {
            self.suppressed += 1;
            return Ok(());
        }
        let suppressed = std::mem::take(&mut self.suppressed);
        warn!(
            topic,
            tick = b.tick(),
            error = %e,
            refused_commands = b.stats().bad_commands(),
            suppressed,
            "refused a message from shared memory"
        );
        self.last_warn = Some(now);
        let ev = b.event(BridgeEventKind::BadInput, &e.to_string());
        self.events.send(&ev)?;
        Ok(())
    }

    /// After a step: state k+1, the step's events, and the periodic run report.
    fn after_step<B: Backend>(&mut self, b: &mut Bridge<B>) -> Result<()> {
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
        if report_now
            || k - self.last_report_tick >= REPORT_TICKS
            || self.last_report.elapsed() >= Duration::from_secs(1)
        {
            let r = b.report(false);
            debug!(
                tick = k,
                missed = r.missed_commands,
                bad = r.bad_commands,
                "run report"
            );
            self.reports.send(&r)?;
            self.last_report = Instant::now();
            self.last_report_tick = k;
        }
        Ok(())
    }

    /// The last report (`finished = 1`), then the closing event if any.
    fn finish<B: Backend>(
        &mut self,
        b: &mut Bridge<B>,
        event: Option<(BridgeEventKind, &str)>,
    ) -> Result<()> {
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

fn finished<B: Backend>(io: &mut Io, b: &mut Bridge<B>) -> Result<Outcome> {
    let detail = format!("reached max_ticks = {}", b.tick());
    io.finish(b, Some((BridgeEventKind::Finished, &detail)))?;
    info!(tick = b.tick(), "finished");
    Ok(Outcome::Finished)
}

fn shutdown<B: Backend>(io: &mut Io, b: &mut Bridge<B>) -> Result<Outcome> {
    info!(tick = b.tick(), "shutdown requested; stopping");
    io.finish(b, None)?;
    Ok(Outcome::Shutdown)
}

/// Lockstep (protocol step 4): wait for command k and the planner's acknowledgement of k, then
/// step. Nothing here that affects a state depends on wall time; wall time only bounds the wait.
fn lockstep<B: Backend>(
    ipc: &Ipc,
    stack: &StackSection,
    io: &mut Io,
    b: &mut Bridge<B>,
) -> Result<Outcome> {
    let timeout = Duration::from_secs_f64(stack.lockstep_timeout);
    let wait_for_planner = b.wait_for_planner();
    let mut last_log = Instant::now();
    loop {
        if b.finished() {
            return finished(io, b);
        }
        let mut since = Instant::now();
        loop {
            io.drain(b)?;
            let planner_known = !wait_for_planner || b.planner_announced();
            if b.has_command() && b.planner_ready() && planner_known {
                break;
            }
            let now = Instant::now();
            if !planner_known {
                // Start-up: wait (without limit) for the planner the launcher started.
                since = now;
                if now - last_log >= WAIT_LOG_PERIOD {
                    info!(
                        tick = b.tick(),
                        "waiting for the planner on {}",
                        names::PLANNER_STATUS
                    );
                    last_log = now;
                }
            } else if !b.first_command_seen() {
                // Start-up: the very first command is waited for without limit.
                since = now;
                if now - last_log >= WAIT_LOG_PERIOD {
                    info!(tick = b.tick(), "waiting for command on {}", names::COMMAND);
                    last_log = now;
                }
            } else if now - since >= timeout {
                let who = if b.has_command() {
                    "planner (planner_status)".to_string()
                } else {
                    match &io.last_refusal {
                        Some(r) => format!("supervisor (command); last command refused: {r}"),
                        None => "supervisor (command)".to_string(),
                    }
                };
                let detail = format!(
                    "{who} did not answer state {} within {} s",
                    b.tick(),
                    stack.lockstep_timeout
                );
                error!(tick = b.tick(), "lockstep timeout: {detail}");
                io.finish(b, Some((BridgeEventKind::LockstepTimeout, &detail)))?;
                return Ok(Outcome::LockstepTimeout);
            }
            let left = if b.first_command_seen() {
                timeout.saturating_sub(now - since).min(POLL)
            } else {
                POLL
            };
            let got = if b.has_command() || !planner_known {
                io.statuses.wait(left)?
            } else {
                io.commands.wait(left)?
            };
            if !got && ipc.shutdown_requested() {
                return shutdown(io, b);
            }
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
    let mut last_log = Instant::now();
    let mut overruns = 0u64;
    loop {
        if b.finished() {
            return finished(io, b);
        }
        let k = b.tick();
        let until = clock.deadline(k + 1) - margin;
        loop {
            io.drain(b)?;
            if b.has_command() {
                break;
            }
            let now = Instant::now();
            if now >= until {
                break;
            }
            io.commands.wait(until - now)?;
        }
        if !b.first_command_seen() && last_log.elapsed() >= WAIT_LOG_PERIOD {
            info!(tick = k, "waiting for command on {}", names::COMMAND);
            last_log = Instant::now();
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
