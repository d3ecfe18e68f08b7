//! The iceoryx2 adapter: woken by `state`, drains every topic at every wake-up and hands each
//! message to the [`Recorder`] (its intakes count and log what the recorder refuses). An
//! observer: nobody waits for it, and the topics' safe-overflow buffers overwrite what it has
//! not read when it falls behind (counted by tick gaps). When it ends is [`Ending`]'s.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use anyhow::Context;
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder};
use tracing::{debug, info, warn};
use unstuck_model::ArmModel;
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, CommandMsg, FrictionMsg, FrictionStatsMsg, ModeEvent, MsgError,
    PlanMsg, PlannerStatus, RunReport, StateMsg, TrajectoryMsg,
};
use unstuck_runtime::{Intake, Ipc, Message, RateLimited, WAIT_SLICE};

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

/// When the recorder ends: at the bridge's `Finished` it waits for the final friction
/// statistics (the estimator publishes them on the same event), at most `final_wait`.
#[derive(Debug, Clone, Copy)]
struct Ending {
    final_wait: Duration,
    /// When the bridge finished the run.
    finished: Option<Instant>,
    /// Friction statistics were logged since.
    final_stats: bool,
}

impl Ending {
    fn new(final_wait: Duration) -> Self {
        Ending {
            final_wait,
            finished: None,
            final_stats: false,
        }
    }

    /// A bridge event of `kind` at `now`: whether it is the end of the run (the first
    /// `Finished`).
    fn on_event(&mut self, kind: BridgeEventKind, now: Instant) -> bool {
        let end = kind == BridgeEventKind::Finished && self.finished.is_none();
        if end {
            self.finished = Some(now);
        }
        end
    }

    /// Friction statistics handled with `outcome`: logged after the end, they are the final
    /// ones.
    fn on_stats(&mut self, outcome: &Outcome) {
        if self.finished.is_some() && *outcome == Outcome::Logged {
            self.final_stats = true;
        }
    }

    /// Whether the bridge finished.
    fn finished(&self) -> bool {
        self.finished.is_some()
    }

    /// Whether the recording is complete at `now`: the final statistics are in, or waited for
    /// long enough.
    fn done(&self, now: Instant) -> bool {
        self.finished
            .is_some_and(|t| self.final_stats || now.duration_since(t) >= self.final_wait)
    }
}

/// After a drain of a per-tick stream: a warning when the recorder lost ticks (its buffer
/// overflowed; at most one a second per stream), a debug line when the publisher skipped some.
fn gaps<T: Message>(log: &mut [RateLimited; 4], r: &mut Recorder, s: Stream, read: usize) {
    let Some((n, ours)) = r.end_drain(s, read, T::TOPIC.qos().buffer) else {
        return;
    };
    let name = s.name();
    if ours {
        if let Some(sup) = log[s as usize].allow() {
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

/// The recorder's answer as the intake reads it: a refusal, or taken.
fn refusal(outcome: Outcome) -> Result<(), MsgError> {
    match outcome {
        // Gaps are reported at the end of the drain (`gaps`), when it is known whose they are.
        Outcome::Logged | Outcome::Gap(_) => Ok(()),
        Outcome::Refused(e) => Err(e),
    }
}

/// Every waiting message of `intake` to `take`; a failure of the recording (a sink) ends the
/// run. Returns how many messages were read.
fn drain<T: Message>(
    intake: &mut Intake<T>,
    mut take: impl FnMut(&T) -> anyhow::Result<Outcome>,
) -> anyhow::Result<usize> {
    intake.try_drain(|m| take(m).map(refusal))
}

/// Records until the bridge finishes the run (then waits up to `final_wait` for the final
/// friction statistics) or SIGINT/SIGTERM, flushes and returns. Errors are failures of the
/// shared-memory layer or of the sinks.
///
/// The arm drawn and the model for the derived series are `arm`'s (`[stack] arm`).
pub fn run(ipc: &Ipc, arm: unstuck_model::Arm, config: RecorderConfig) -> anyhow::Result<()> {
    let panda = ArmModel::new(arm).context("robot model")?;
    let rec = open_stream(&config)?;
    let final_wait = Duration::from_secs_f64(config.final_wait);
    let flush_timeout = Duration::from_secs_f64(config.flush_timeout);
    let c = config.clone();
    let mut r = Recorder::new(rec, panda, config)?;

    let mut trajectories = ipc.intake_polled::<TrajectoryMsg>()?;
    let mut commands = ipc.intake_polled::<CommandMsg>()?;
    let mut friction = ipc.intake_polled::<FrictionMsg>()?;
    let mut friction_stats = ipc.intake_polled::<FrictionStatsMsg>()?;
    let mut plans = ipc.intake_polled::<PlanMsg>()?;
    let mut planner_status = ipc.intake_polled::<PlannerStatus>()?;
    let mut modes = ipc.intake_polled::<ModeEvent>()?;
    let mut bridge_events = ipc.intake_polled::<BridgeEvent>()?;
    let mut run_reports = ipc.intake_polled::<RunReport>()?;
    // Last: a launcher counts `state` subscribers to see that the recorder is connected.
    let mut states = ipc.intake_polled::<StateMsg>()?;
    info!(
        namespace = ipc.namespace(),
        file = c.file,
        connect = c.connect,
        arm_period = c.arm_period,
        path_period = c.path_period,
        batch_period = c.batch_period,
        "recorder ready"
    );

    let mut gap_log = [RateLimited::default(); 4];
    let mut ending = Ending::new(final_wait);

    loop {
        // A signal ends the wait early: SIGINT/SIGTERM stop after this pass's drain; any other
        // (SIGCONT after a SIGSTOP, SIGWINCH, …) just starts the next wait. After the run's end
        // no more states come: nothing to say about waiting for them.
        if !ipc.shutdown_requested() {
            if ending.finished() {
                states.wait(WAIT_SLICE)?;
            } else {
                states.wait_logged(WAIT_SLICE)?;
            }
        }
        let stopping = ipc.shutdown_requested();

        // Every subscriber, every wake-up: one that is not read loses what is sent meanwhile.
        let n = drain(&mut states, |m| r.on_state(m))?;
        gaps::<StateMsg>(&mut gap_log, &mut r, Stream::State, n);
        if n > 0 {
            if states.arrived() {
                info!(tick = r.last_tick(), "state arrived; recording");
            }
            debug!(states = n, tick = r.last_tick(), "drained");
        }
        let nt = drain(&mut trajectories, |m| r.on_trajectory(m))?;
        gaps::<TrajectoryMsg>(&mut gap_log, &mut r, Stream::Trajectory, nt);
        let nc = drain(&mut commands, |m| r.on_command(m))?;
        gaps::<CommandMsg>(&mut gap_log, &mut r, Stream::Command, nc);
        let nf = drain(&mut friction, |m| r.on_friction(m))?;
        gaps::<FrictionMsg>(&mut gap_log, &mut r, Stream::Friction, nf);
        drain(&mut friction_stats, |m| {
            let o = r.on_friction_stats(m)?;
            ending.on_stats(&o);
            Ok(o)
        })?;
        drain(&mut plans, |m| r.on_plan(m))?;
        drain(&mut planner_status, |m| r.on_planner_status(m))?;
        drain(&mut modes, |m| r.on_mode(m))?;
        run_reports.try_drain(|m| Ok::<_, anyhow::Error>(r.on_run_report(m)?.map(|_| ())))?;
        bridge_events.try_drain(|m| {
            let kind = match r.on_bridge_event(m)? {
                Ok(kind) => kind,
                Err(e) => return Ok(Err(e)),
            };
            if ending.on_event(kind, Instant::now()) {
                info!(
                    tick = m.tick,
                    "bridge finished the run; waiting up to {:.1} s for the final friction \
                     statistics",
                    final_wait.as_secs_f64()
                );
                r.send_buffers()?;
            }
            Ok::<_, anyhow::Error>(Ok(()))
        })?;

        if stopping || ending.done(Instant::now()) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recording_ends_at_the_final_statistics_or_after_final_wait() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut e = Ending::new(Duration::from_secs(1));
        e.on_stats(&Outcome::Logged);
        assert!(
            !e.done(ms(10_000)),
            "the run goes on: statistics are not the final ones"
        );
        assert!(!e.on_event(BridgeEventKind::SafeStop, t0));
        assert!(e.on_event(BridgeEventKind::Finished, t0));
        assert!(
            !e.on_event(BridgeEventKind::Finished, ms(500)),
            "the first Finished ends the run"
        );
        assert!(e.finished() && !e.done(ms(999)));
        assert!(e.done(ms(1000)), "waited final_wait");
        let refused = MsgError::Invalid {
            msg: "friction_stats",
            field: "tick",
            detail: "stale".to_string(),
        };
        e.on_stats(&Outcome::Refused(refused));
        assert!(
            !e.done(ms(500)),
            "refused statistics are not the final ones"
        );
        e.on_stats(&Outcome::Logged);
        assert!(e.done(t0), "the final statistics are in");
    }
}
