//! The iceoryx2 adapter: woken by `state`, drains every topic at every wake-up and hands each
//! message to the [`Recorder`]. An observer: nobody waits for it, and the topics' safe-overflow
//! buffers overwrite what it has not read when it falls behind (counted by tick gaps).

use std::fmt::Debug;
use std::time::{Duration, Instant};

use anyhow::Context;
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder};
use tracing::{debug, info, warn};
use unstuck_model::Panda;
use unstuck_msgs::{
    service, BridgeEvent, BridgeEventKind, CommandMsg, FrictionMsg, FrictionStatsMsg, ModeEvent,
    PlanMsg, PlannerStatus, RunReport, StateMsg, TrajectoryMsg,
};
use unstuck_runtime::{InputWatch, Ipc, Message, RateLimited, Subscriber, Topic, WAIT_SLICE};

use crate::recorder::{Outcome, Recorder, Stream};
use crate::{check_loopback_url, RecorderConfig, APPLICATION_ID};

/// How long the recorder lets messages gather after the first one wakes it. Its subscribers
/// have no listeners, so the publishers never notify or wake it: the control loop pays nothing
/// for being recorded but the copies into shared memory it makes anyway. 10 ms is 10 ticks,
/// well inside the topics' 256-sample buffers.
const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// States in one drain above which the recorder drains again at once.
const BUSY_DRAIN: usize = 64;

/// Messages queued for the viewer before the newest are dropped (a viewer that is not there or
/// too slow never holds up the file).
const VIEWER_QUEUE: usize = 4096;

enum Cmd {
    Msg(Box<rerun::log::LogMsg>),
    Flush(Duration, std::sync::mpsc::SyncSender<Result<(), String>>),
}

/// A sink run on its own thread behind a bounded queue that never blocks: Rerun's gRPC sink
/// blocks its caller while no viewer is connected, and the `MultiSink` feeds its sinks in turn,
/// so without this a missing viewer would stop the file too. When the queue is full the message
/// is dropped for this sink only (counted, logged at the end).
pub struct Detached {
    tx: std::sync::mpsc::SyncSender<Cmd>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl Detached {
    /// Runs `inner` on a thread of its own with a queue of `capacity` messages.
    pub fn new(inner: impl LogSink, capacity: usize) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Cmd>(capacity);
        std::thread::Builder::new()
            .name("viewer_sink".into())
            .spawn(move || {
                while let Ok(cmd) = rx.recv() {
                    match cmd {
                        Cmd::Msg(m) => inner.send(*m),
                        Cmd::Flush(timeout, done) => {
                            let _ =
                                done.send(inner.flush_blocking(timeout).map_err(|e| e.to_string()));
                        }
                    }
                }
            })
            .expect("spawn the viewer sink thread");
        Detached {
            tx,
            dropped: Default::default(),
        }
    }

    /// Messages dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Debug for Detached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detached")
            .field("dropped", &self.dropped())
            .finish()
    }
}

impl Drop for Detached {
    fn drop(&mut self) {
        let n = self.dropped();
        if n > 0 {
            warn!(
                messages = n,
                "viewer: {n} messages not delivered (queue full: no viewer, or too slow)"
            );
        }
    }
}

impl LogSink for Detached {
    fn send(&self, msg: rerun::log::LogMsg) {
        if self.tx.try_send(Cmd::Msg(Box::new(msg))).is_err() {
            self.dropped
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        let (done_tx, done_rx) = std::sync::mpsc::sync_channel(1);
        if self.tx.try_send(Cmd::Flush(timeout, done_tx)).is_err() {
            return Err(rerun::sink::SinkFlushError::Timeout);
        }
        match done_rx.recv_timeout(timeout + Duration::from_millis(100)) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(rerun::sink::SinkFlushError::failed(e)),
            Err(_) => Err(rerun::sink::SinkFlushError::Timeout),
        }
    }

    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        rerun::log::ChunkBatcherConfig::LOW_LATENCY
    }
}

/// Opens the recording with its sinks: the file, the viewer, or both (one `MultiSink`).
pub fn open_stream(config: &RecorderConfig) -> anyhow::Result<RecordingStream> {
    let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
    if !config.file.is_empty() {
        let sink = FileSink::new(&config.file)
            .map_err(|e| anyhow::anyhow!("recording file {}: {e}", config.file))?;
        sinks.push(Box::new(sink));
    }
    if !config.connect.is_empty() {
        check_loopback_url(&config.connect)
            .map_err(|e| anyhow::anyhow!("--connect {}: {e}", config.connect))?;
        let uri: rerun::external::re_uri::RedapUri = config
            .connect
            .parse()
            .map_err(|e| anyhow::anyhow!("--connect {}: {e}", config.connect))?;
        let rerun::external::re_uri::RedapUri::Proxy(proxy) = uri else {
            anyhow::bail!("--connect {}: not a viewer (proxy) URL", config.connect);
        };
        sinks.push(Box::new(Detached::new(GrpcSink::new(proxy), VIEWER_QUEUE)));
    }
    if sinks.is_empty() {
        anyhow::bail!("no sink: set [recorder] file or connect");
    }
    RecordingStreamBuilder::new(APPLICATION_ID)
        .batcher_config(rerun::log::ChunkBatcherConfig::DEFAULT)
        .set_sinks(sinks)
        .context("open the recording")
}

/// Warn about a refused message or lost ticks, at most once a second per topic.
#[derive(Debug, Default)]
struct Warnings {
    bad: [RateLimited; 10],
    gap: [RateLimited; 4],
}

/// After a drain of a per-tick stream: a warning when the recorder lost ticks (its buffer
/// overflowed), a debug line when the publisher skipped some.
fn gaps(w: &mut Warnings, r: &mut Recorder, s: Stream, topic: Topic, read: usize) {
    let Some((n, ours)) = r.end_drain(s, read, topic.qos().buffer) else {
        return;
    };
    let name = s.name();
    let i = s as usize;
    if ours {
        if let Some(sup) = w.gap[i].allow() {
            warn!(
                topic = name,
                lost = n,
                dropped = r.counters().dropped_total(),
                suppressed = sup,
                "fell behind: {n} ticks of {name} lost (overwritten before they were read)"
            );
        }
    } else {
        debug!(
            topic = name,
            missing = n,
            "{n} ticks of {name} never published"
        );
    }
}

fn drain<T: Message>(
    sub: &Subscriber<T>,
    mut f: impl FnMut(&T) -> anyhow::Result<()>,
) -> anyhow::Result<usize> {
    let mut n = 0;
    while let Some(m) = sub.receive()? {
        f(&m)?;
        n += 1;
    }
    Ok(n)
}

fn report(w: &mut Warnings, topic: usize, name: &str, outcome: Outcome) {
    match outcome {
        // Gaps are reported at the end of the drain (`gaps`), when it is known whose they are.
        Outcome::Logged | Outcome::Gap(_) => {}
        Outcome::Refused(e) => {
            if let Some(s) = w.bad[topic].allow() {
                warn!(topic = name, suppressed = s, "{name} dropped: {e}");
            }
        }
    }
}

/// Records until the bridge finishes the run (then waits up to `final_wait` for the final
/// friction statistics) or SIGINT/SIGTERM, flushes and returns. Errors are failures of the
/// shared-memory layer or of the sinks.
pub fn run(ipc: &Ipc, config: RecorderConfig) -> anyhow::Result<()> {
    let panda = Panda::from_embedded().context("robot model")?;
    let rec = open_stream(&config)?;
    let final_wait = Duration::from_secs_f64(config.final_wait);
    let flush_timeout = Duration::from_secs_f64(config.flush_timeout);
    let c = config.clone();
    let mut r = Recorder::new(rec, panda, config)?;

    let trajectories = ipc.subscriber_polled::<TrajectoryMsg>()?;
    let commands = ipc.subscriber_polled::<CommandMsg>()?;
    let friction = ipc.subscriber_polled::<FrictionMsg>()?;
    let friction_stats = ipc.subscriber_polled::<FrictionStatsMsg>()?;
    let plans = ipc.subscriber_polled::<PlanMsg>()?;
    let planner_status = ipc.subscriber_polled::<PlannerStatus>()?;
    let modes = ipc.subscriber_polled::<ModeEvent>()?;
    let bridge_events = ipc.subscriber_polled::<BridgeEvent>()?;
    let run_reports = ipc.subscriber_polled::<RunReport>()?;
    // Last: a launcher counts `state` subscribers to see that the recorder is connected.
    let states = ipc.subscriber_polled::<StateMsg>()?;
    info!(
        namespace = ipc.namespace(),
        file = c.file,
        connect = c.connect,
        arm_period = c.arm_period,
        path_period = c.path_period,
        batch_period = c.batch_period,
        "recorder ready"
    );

    let mut w = Warnings::default();
    let mut watch = InputWatch::new();
    // Set at the bridge's `Finished`: when, and whether the final friction stats came since.
    let mut finished: Option<Instant> = None;
    let mut final_stats = false;

    loop {
        // A signal ends the wait early: SIGINT/SIGTERM stop after this pass's drain; any other
        // (SIGCONT after a SIGSTOP, SIGWINCH, …) just starts the next wait.
        let woke = !ipc.shutdown_requested() && states.wait(WAIT_SLICE)?;
        let stopping = ipc.shutdown_requested();
        if !stopping && !woke && finished.is_none() && watch.idle() {
            info!(
                topic = service::STATE,
                "waiting for state on {}",
                service::STATE
            );
        }

        // Every subscriber, every wake-up: one that is not read loses what is sent meanwhile.
        let n = drain(&states, |m| {
            let o = r.on_state(m)?;
            report(&mut w, 0, "state", o);
            Ok(())
        })?;
        gaps(&mut w, &mut r, Stream::State, Topic::State, n);
        if n > 0 {
            if watch.arrived() {
                info!(tick = r.last_tick(), "state arrived; recording");
            }
            debug!(states = n, tick = r.last_tick(), "drained");
        }
        let nt = drain(&trajectories, |m| {
            let o = r.on_trajectory(m)?;
            report(&mut w, 1, "trajectory", o);
            Ok(())
        })?;
        gaps(&mut w, &mut r, Stream::Trajectory, Topic::Trajectory, nt);
        let nc = drain(&commands, |m| {
            let o = r.on_command(m)?;
            report(&mut w, 2, "command", o);
            Ok(())
        })?;
        gaps(&mut w, &mut r, Stream::Command, Topic::Command, nc);
        let nf = drain(&friction, |m| {
            let o = r.on_friction(m)?;
            report(&mut w, 3, "friction", o);
            Ok(())
        })?;
        gaps(&mut w, &mut r, Stream::Friction, Topic::Friction, nf);
        drain(&friction_stats, |m| {
            let o = r.on_friction_stats(m)?;
            if finished.is_some() && o == Outcome::Logged {
                final_stats = true;
            }
            report(&mut w, 4, "friction_stats", o);
            Ok(())
        })?;
        drain(&plans, |m| {
            let o = r.on_plan(m)?;
            report(&mut w, 5, "plan", o);
            Ok(())
        })?;
        drain(&planner_status, |m| {
            let o = r.on_planner_status(m)?;
            report(&mut w, 6, "planner_status", o);
            Ok(())
        })?;
        drain(&modes, |m| {
            let o = r.on_mode(m)?;
            report(&mut w, 7, "mode", o);
            Ok(())
        })?;
        drain(&run_reports, |m| {
            if let Err(e) = r.on_run_report(m)? {
                report(&mut w, 9, "run_report", Outcome::Refused(e));
            }
            Ok(())
        })?;
        drain(&bridge_events, |m| {
            match r.on_bridge_event(m)? {
                Ok(BridgeEventKind::Finished) if finished.is_none() => {
                    info!(
                        tick = m.tick,
                        "bridge finished the run; waiting up to {:.1} s for the final friction \
                         statistics",
                        final_wait.as_secs_f64()
                    );
                    finished = Some(Instant::now());
                    r.send_buffers()?;
                }
                Ok(_) => {}
                Err(e) => report(&mut w, 8, "bridge_event", Outcome::Refused(e)),
            }
            Ok(())
        })?;

        let done = finished.is_some_and(|t| final_stats || t.elapsed() >= final_wait);
        if stopping || done {
            if stopping {
                info!("shutdown requested; flushing the recording");
            }
            let c = *r.counters();
            r.finish(flush_timeout)?;
            info!(
                dropped = c.dropped_total(),
                refused = c.bad,
                "recorder finished: {}",
                crate::summary(&c)
            );
            return Ok(());
        }
        // Let a batch gather: the recorder wakes DRAIN_PERIOD apart, not per tick; a fast
        // lockstep run that fills a quarter of a buffer per drain is drained without a pause.
        if n < BUSY_DRAIN {
            std::thread::sleep(DRAIN_PERIOD);
        }
    }
}
