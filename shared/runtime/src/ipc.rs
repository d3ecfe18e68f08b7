//! iceoryx2 plumbing: one node per process, typed topic ports paired with event services, and
//! the goal request/response ports.

use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Once;
use std::time::{Duration, Instant};

use crate::intake::Intake;
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeWaitFailure};
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::{FileName, NodeName, SemanticString, ServiceName, ZeroCopySend};
use iceoryx2::service::ipc;
use unstuck_msgs::{
    service, BridgeEvent, CommandMsg, FrictionMsg, FrictionStatsMsg, GoalRequest, GoalResponse,
    MarkMsg, ModeEvent, ModeRequest, PlanMsg, PlannerStatus, RunReport, StateMsg, TrajectoryMsg,
};

/// A failure of the shared-memory layer, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct IpcError {
    /// What was being done (`open service unstuck/state`, `send`, …).
    pub what: String,
    /// iceoryx2's error.
    pub detail: String,
}

fn err(what: impl Into<String>, e: impl Debug) -> IpcError {
    IpcError {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// The topics of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Robot state (bridge).
    State,
    /// MPC plans (planner).
    Plan,
    /// Planner status and lockstep acknowledgements (planner).
    PlannerStatus,
    /// 1 kHz reference (shaper).
    Trajectory,
    /// Robot command (supervisor).
    Command,
    /// Mode switches (supervisor).
    Mode,
    /// Bridge events.
    BridgeEvent,
    /// Operator mode requests (CLI).
    ModeRequest,
    /// Run statistics (bridge).
    RunReport,
    /// Friction estimate (friction).
    Friction,
    /// Friction statistics (friction).
    FrictionStats,
    /// Operator marks during a lead-through (CLI: `unstuck mark`, read by `unstuck teach`).
    Mark,
}

/// Quality of service of a topic; every opener asks for the same.
#[derive(Debug, Clone, Copy)]
pub struct Qos {
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// Samples a subscriber buffers; the oldest are overwritten when it falls behind.
    pub buffer: usize,
}

impl Topic {
    /// The service name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => service::STATE,
            Topic::Plan => service::PLAN,
            Topic::PlannerStatus => service::PLANNER_STATUS,
            Topic::Trajectory => service::TRAJECTORY,
            Topic::Command => service::COMMAND,
            Topic::Mode => service::MODE,
            Topic::BridgeEvent => service::BRIDGE_EVENT,
            Topic::ModeRequest => service::MODE_REQUEST,
            Topic::RunReport => service::RUN_REPORT,
            Topic::Friction => service::FRICTION,
            Topic::FrictionStats => service::FRICTION_STATS,
            Topic::Mark => service::MARK,
        }
    }

    /// Its quality of service.
    pub fn qos(self) -> Qos {
        match self {
            // Late joiners need the latest state, the plan in force, the planner's status and
            // the current mode.
            Topic::State => Qos {
                history: 1,
                buffer: 256,
            },
            // With a replan on every tick (`[planner] metaperiod = 0.001`) a plan comes with
            // every state: an observer draining every 10 ms (the recorder) must not lose any
            // between two drains. 128 plans of ~6 KB per subscriber.
            Topic::Plan => Qos {
                history: 1,
                buffer: 128,
            },
            Topic::PlannerStatus => Qos {
                history: 1,
                buffer: 64,
            },
            Topic::Mode => Qos {
                history: 1,
                buffer: 64,
            },
            // Every tick: an observer that stalls (the recorder starting Rerun's file sink) must
            // not lose any of a lockstep run, which nobody paces for it (~1 s of ticks).
            Topic::Trajectory | Topic::Command | Topic::Friction => Qos {
                history: 0,
                buffer: 1024,
            },
            Topic::BridgeEvent => Qos {
                history: 1,
                buffer: 64,
            },
            // Requests: for whoever listens now, not for a late joiner.
            Topic::ModeRequest | Topic::Mark => Qos {
                history: 0,
                buffer: 16,
            },
            Topic::RunReport => Qos {
                history: 1,
                buffer: 16,
            },
            Topic::FrictionStats => Qos {
                history: 1,
                buffer: 16,
            },
        }
    }
}

/// A message type and the one topic that carries it: `ipc.publisher::<StateMsg>()` opens the
/// state topic, and a publisher of one type on another type's topic does not compile.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {
    /// The topic of this type.
    const TOPIC: Topic;
    /// What one message is called in log lines ("state", "mode event", …).
    const NOUN: &'static str;
}

macro_rules! topics {
    ($($msg:ty => $topic:ident, $noun:literal;)*) => {
        $(impl Message for $msg {
            const TOPIC: Topic = Topic::$topic;
            const NOUN: &'static str = $noun;
        })*
    };
}

topics! {
    StateMsg => State, "state";
    PlanMsg => Plan, "plan";
    PlannerStatus => PlannerStatus, "planner status";
    TrajectoryMsg => Trajectory, "trajectory";
    CommandMsg => Command, "command";
    ModeEvent => Mode, "mode event";
    BridgeEvent => BridgeEvent, "bridge event";
    ModeRequest => ModeRequest, "mode request";
    RunReport => RunReport, "run report";
    FrictionMsg => Friction, "friction estimate";
    FrictionStatsMsg => FrictionStats, "friction statistics";
    MarkMsg => Mark, "mark";
}

/// Most publishers per topic: one live publisher plus room for restarted ones whose dead
/// predecessors are not cleaned up yet.
const MAX_PUBLISHERS: usize = 4;
/// Most subscribers per topic.
const MAX_SUBSCRIBERS: usize = 16;
/// Most nodes per service.
const MAX_NODES: usize = 32;

/// One process's connection to a stack.
#[derive(Debug)]
pub struct Ipc {
    node: Node<ipc::Service>,
    /// The namespace's iceoryx2 config, for listing its nodes.
    config: Config,
    namespace: String,
    /// Latched once SIGINT/SIGTERM is seen (iceoryx2 reports a signal once).
    stop: AtomicBool,
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| err(format!("service name {name}"), e))
}

impl Ipc {
    /// Joins the stack `namespace` as `process`. The iceoryx2 config is built here, with the
    /// namespace as the prefix of every shared-memory file.
    pub fn new(process: &str, namespace: &str) -> Result<Self, IpcError> {
        let mut config = Config::default();
        let prefix = format!("{namespace}_");
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| err(format!("namespace {namespace}"), e))?;
        let name = NodeName::new(process).map_err(|e| err(format!("node name {process}"), e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| err("create iceoryx2 node", e))?;
        let ipc = Ipc {
            node,
            config,
            namespace: namespace.to_string(),
            stop: AtomicBool::new(false),
        };
        // iceoryx2 installs its SIGINT/SIGTERM handlers on first use: until then the default
        // action kills the process. Use them now, so that a process whose waits are all short
        // (they do not block in iceoryx2) stops cleanly on a signal from its first moment;
        // then put the latch in front of them.
        let _ = ipc.shutdown_requested();
        termination::install();
        Ok(ipc)
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The live nodes of other processes in this namespace, as (node name, pid): a launcher
    /// sees that another stack already runs there. Dead nodes (a crashed run's) are not listed.
    pub fn alive_peers(&self) -> Vec<(String, i32)> {
        use iceoryx2::node::{NodeState, NodeView};
        use iceoryx2::prelude::CallbackProgression;
        let own = std::process::id();
        let mut peers = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state {
                if let Some(d) = view.details() {
                    let pid = d.process_id().value();
                    if u32::try_from(pid).ok() != Some(own) {
                        peers.push((d.name().as_str().to_string(), pid));
                    }
                }
            }
            CallbackProgression::Continue
        });
        peers.sort();
        peers
    }

    /// Whether SIGINT or SIGTERM asked this process to stop. Once true it stays true
    /// (iceoryx2 reports a signal once; this latches it). Other signals (SIGCONT after a
    /// SIGSTOP, SIGWINCH, …) are not a stop.
    pub fn shutdown_requested(&self) -> bool {
        if self.stop.load(Ordering::Relaxed) || termination::requested() {
            self.stop.store(true, Ordering::Relaxed);
            return true;
        }
        let stop = matches!(
            self.node.wait(Duration::ZERO),
            Err(NodeWaitFailure::TerminationRequest)
        );
        if stop {
            self.stop.store(true, Ordering::Relaxed);
        }
        stop
    }

    fn event_ports(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = format!("{topic}{}", service::EVENT_SUFFIX);
        self.node
            .service_builder(&service_name(&name)?)
            .event()
            .max_notifiers(MAX_PUBLISHERS * 2)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(format!("open event service {name}"), e))
    }

    fn pubsub<T: Message>(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let topic = T::TOPIC;
        let qos = topic.qos();
        self.node
            .service_builder(&service_name(topic.name())?)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(2)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(format!("open service {}", topic.name()), e))
    }

    /// A publisher of `T`'s topic.
    pub fn publisher<T: Message>(&self) -> Result<Publisher<T>, IpcError> {
        let topic = T::TOPIC;
        let publisher = self
            .pubsub::<T>()?
            .publisher_builder()
            .create()
            .map_err(|e| err(format!("create publisher {}", topic.name()), e))?;
        let notifier = self
            .event_ports(topic.name())?
            .notifier_builder()
            .create()
            .map_err(|e| err(format!("create notifier {}", topic.name()), e))?;
        Ok(Publisher {
            publisher,
            notifier,
        })
    }

    /// How many subscribers `T`'s topic has now (every process's, this one's included): lets a
    /// launcher see that the observers are connected before it starts the clock.
    pub fn subscriber_count<T: Message>(&self) -> Result<usize, IpcError> {
        use iceoryx2::service::port_factory::PortFactory;
        Ok(self.pubsub::<T>()?.dynamic_config().number_of_subscribers())
    }

    /// A subscriber of `T`'s topic with a wake-up listener: [`Subscriber::wait`] blocks until a
    /// publisher notifies. Every listener costs each publisher of the topic a syscall per
    /// message (and a wake-up of this process): use it for the topic a loop waits on.
    pub fn subscriber<T: Message>(&self) -> Result<Subscriber<T>, IpcError> {
        let topic = T::TOPIC;
        let mut s = self.subscriber_polled::<T>()?;
        s.listener = Some(
            self.event_ports(topic.name())?
                .listener_builder()
                .create()
                .map_err(|e| err(format!("create listener {}", topic.name()), e))?,
        );
        Ok(s)
    }

    /// A subscriber of `T`'s topic without a listener: publishers never notify it, so reading
    /// it costs them nothing. [`Subscriber::wait`] then polls (every [`POLL_PERIOD`]). For
    /// observers (the recorder, the launcher) that drain on their own schedule.
    pub fn subscriber_polled<T: Message>(&self) -> Result<Subscriber<T>, IpcError> {
        let topic = T::TOPIC;
        let qos = topic.qos();
        let subscriber = self
            .pubsub::<T>()?
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()
            .map_err(|e| err(format!("create subscriber {}", topic.name()), e))?;
        Ok(Subscriber {
            subscriber,
            listener: None,
        })
    }

    /// An [`Intake`] of `T`'s topic, woken by its publishers ([`Ipc::subscriber`]).
    pub fn intake<T: Message>(&self) -> Result<Intake<T>, IpcError> {
        Ok(Intake::new(self.subscriber::<T>()?))
    }

    /// An [`Intake`] of `T`'s topic that is polled ([`Ipc::subscriber_polled`]).
    pub fn intake_polled<T: Message>(&self) -> Result<Intake<T>, IpcError> {
        Ok(Intake::new(self.subscriber_polled::<T>()?))
    }

    fn goal_service(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::request_response::PortFactory<
            ipc::Service,
            GoalRequest,
            (),
            GoalResponse,
            (),
        >,
        IpcError,
    > {
        self.node
            .service_builder(&service_name(service::GOAL)?)
            .request_response::<GoalRequest, GoalResponse>()
            .max_clients(8)
            .max_servers(2)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(format!("open service {}", service::GOAL), e))
    }

    /// The planner's side of the goal service.
    pub fn goal_server(&self) -> Result<GoalServer, IpcError> {
        let server = self
            .goal_service()?
            .server_builder()
            .create()
            .map_err(|e| err("create goal server", e))?;
        Ok(GoalServer { server })
    }

    /// A client of the goal service.
    pub fn goal_client(&self) -> Result<GoalClient, IpcError> {
        let client = self
            .goal_service()?
            .client_builder()
            .create()
            .map_err(|e| err("create goal client", e))?;
        Ok(GoalClient { client })
    }
}

/// A typed publisher that wakes the topic's subscribers after each send.
#[derive(Debug)]
pub struct Publisher<T: Message> {
    publisher: IoxPublisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Message> Publisher<T> {
    /// Writes `value` into a loaned shared-memory sample, sends it and notifies. Returns how many
    /// subscribers received it.
    pub fn send(&self, value: &T) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err(format!("loan {}", T::TOPIC.name()), e))?;
        let sample = sample.write_payload(*value);
        let n = sample
            .send()
            .map_err(|e| err(format!("send {}", T::TOPIC.name()), e))?;
        self.notifier
            .notify()
            .map_err(|e| err(format!("notify {}", T::TOPIC.name()), e))?;
        Ok(n)
    }

    /// The topic.
    pub fn topic(&self) -> Topic {
        T::TOPIC
    }
}

/// How often [`Subscriber::wait`] looks for samples on a subscriber without a listener.
pub const POLL_PERIOD: Duration = Duration::from_millis(1);

/// Below this much time left, [`Subscriber::wait`] does not block in the kernel (a socket
/// timeout is rounded up to whole scheduler ticks: a 100 µs `SO_RCVTIMEO` lasts 8 ms on this
/// kernel) but looks for a sample every [`SHORT_WAIT_SLICE`].
pub const BLOCKING_WAIT_MIN: Duration = Duration::from_millis(20);

/// How often a short wait looks for a sample (a sleep of this length lasts about 60–80 µs with
/// Linux's default timer slack).
pub const SHORT_WAIT_SLICE: Duration = Duration::from_micros(20);

/// A typed subscriber, with the topic's wake-up listener or polled
/// ([`Ipc::subscriber_polled`]).
#[derive(Debug)]
pub struct Subscriber<T: Message> {
    subscriber: IoxSubscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
}

impl<T: Message> Subscriber<T> {
    /// The next sample, copied out of shared memory, if there is one.
    pub fn receive(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(*s)),
            Ok(None) => Ok(None),
            Err(e) => Err(err(format!("receive {}", T::TOPIC.name()), e)),
        }
    }

    /// Whether a sample is waiting.
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// Blocks until a sample is waiting, `timeout` passes or a signal arrives; returns whether
    /// a sample is waiting. A signal ends the wait early without an error: check
    /// [`Ipc::shutdown_requested`] after it (any other signal just ends this wait).
    /// Notifications coalesce: after it returns, drain with [`Subscriber::receive`] until `None`.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let deadline = Instant::now() + timeout;
        let failed = |e| err(format!("wait {}", T::TOPIC.name()), e);
        let Some(listener) = &self.listener else {
            return Ok(self.poll_until(deadline));
        };
        loop {
            // Consume pending notifications first so that a stale one does not end the next wait.
            match listener.try_wait(|_| {}) {
                Ok(_) => {}
                Err(ListenerWaitError::InterruptSignal) => return Ok(self.has_samples()),
                Err(e) => return Err(failed(e)),
            }
            if self.has_samples() {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let left = deadline - now;
            if left < BLOCKING_WAIT_MIN {
                // The kernel rounds a socket timeout up to whole scheduler ticks (SO_RCVTIMEO:
                // 8 ms measured here for any timeout below that): a short wait looks for a
                // sample every SHORT_WAIT_SLICE instead, so it ends on time.
                std::thread::sleep(SHORT_WAIT_SLICE.min(left));
                continue;
            }
            // iceoryx2 waits with SO_RCVTIMEO: leave the last part of the wait to the slices
            // above so that the rounding cannot overshoot the deadline.
            let left = left - BLOCKING_WAIT_MIN / 2;
            match listener.timed_wait(|_| {}, left) {
                Ok(_) => {}
                Err(ListenerWaitError::InterruptSignal) => return Ok(self.has_samples()),
                Err(e) => return Err(failed(e)),
            }
            if self.has_samples() {
                return Ok(true);
            }
        }
    }

    /// Without a listener: looks every [`POLL_PERIOD`] until a sample waits or `deadline`.
    fn poll_until(&self, deadline: Instant) -> bool {
        loop {
            if self.has_samples() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            std::thread::sleep(POLL_PERIOD.min(deadline - now));
        }
    }

    /// The topic.
    pub fn topic(&self) -> Topic {
        T::TOPIC
    }
}

/// The planner's goal server.
#[derive(Debug)]
pub struct GoalServer {
    server: Server<ipc::Service, GoalRequest, (), GoalResponse, ()>,
}

impl GoalServer {
    /// Answers every waiting request with `answer`; returns how many were answered.
    pub fn serve(
        &self,
        mut answer: impl FnMut(&GoalRequest) -> GoalResponse,
    ) -> Result<usize, IpcError> {
        let mut n = 0;
        loop {
            match self.server.receive() {
                Ok(Some(active)) => {
                    let resp = answer(active.payload());
                    active
                        .send_copy(resp)
                        .map_err(|e| err("send goal response", e))?;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(err("receive goal request", e)),
            }
        }
    }
}

/// A goal client (the CLI, the launcher).
#[derive(Debug)]
pub struct GoalClient {
    client: Client<ipc::Service, GoalRequest, (), GoalResponse, ()>,
}

impl GoalClient {
    /// Sends `request` and waits up to `timeout` for the planner's answer. A request that reached
    /// no planner (connections form lazily) is sent again until one is connected.
    pub fn request(
        &self,
        request: &GoalRequest,
        timeout: Duration,
    ) -> Result<Option<GoalResponse>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            let pending = self
                .client
                .send_copy(*request)
                .map_err(|e| err("send goal request", e))?;
            let resend_at = Instant::now() + Duration::from_millis(200);
            while Instant::now() < deadline {
                match pending.receive() {
                    Ok(Some(r)) => return Ok(Some(*r)),
                    Ok(None) => {}
                    Err(e) => return Err(err("receive goal response", e)),
                }
                if pending.number_of_server_connections() == 0 && Instant::now() >= resend_at {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

/// A latch for SIGINT/SIGTERM in front of iceoryx2's handlers.
///
/// iceoryx2 keeps only the *last* signal it caught, and it catches SIGCONT too. Signals pending
/// together are delivered lowest number first, so a process asleep when the launcher sends
/// SIGCONT and then SIGTERM (to stop a process a fault may have left stopped) runs the SIGTERM
/// handler, then the SIGCONT one: iceoryx2 then reports "continue", never "terminate", and the
/// process serves on until it is killed. The latch keeps the request whatever comes after it,
/// and chains to the handler it replaced so that iceoryx2 still sees the signal.
#[allow(unsafe_code)] // sigaction and a chained handler: the only way to see a signal first
mod termination {
    use super::*;

    static REQUESTED: AtomicBool = AtomicBool::new(false);
    /// The handlers this one replaced (`sighandler_t` values), for SIGINT and SIGTERM.
    static PREVIOUS_INT: AtomicUsize = AtomicUsize::new(libc::SIG_DFL);
    static PREVIOUS_TERM: AtomicUsize = AtomicUsize::new(libc::SIG_DFL);

    /// Whether SIGINT or SIGTERM arrived since the latch was installed.
    pub(super) fn requested() -> bool {
        REQUESTED.load(Ordering::Relaxed)
    }

    /// Only async-signal-safe work: an atomic store, then the replaced handler.
    extern "C" fn on_signal(signal: libc::c_int) {
        REQUESTED.store(true, Ordering::Relaxed);
        let previous = if signal == libc::SIGINT {
            PREVIOUS_INT.load(Ordering::Relaxed)
        } else {
            PREVIOUS_TERM.load(Ordering::Relaxed)
        };
        if previous != libc::SIG_DFL && previous != libc::SIG_IGN && previous != libc::SIG_ERR {
            // SAFETY: `install` stores only plain (not SA_SIGINFO) handlers, which have this
            // signature.
            let handler: extern "C" fn(libc::c_int) = unsafe { std::mem::transmute(previous) };
            handler(signal);
        }
    }

    /// Installs the latch once per process, after iceoryx2's handlers.
    pub(super) fn install() {
        static ONCE: Once = Once::new();
        ONCE.call_once(|| {
            for (signal, previous) in [
                (libc::SIGINT, &PREVIOUS_INT),
                (libc::SIGTERM, &PREVIOUS_TERM),
            ] {
                // SAFETY: sigaction with a zeroed, then filled, action; the handler does only
                // async-signal-safe work.
                unsafe {
                    let mut old: libc::sigaction = std::mem::zeroed();
                    if libc::sigaction(signal, std::ptr::null(), &mut old) != 0 {
                        continue;
                    }
                    let mut action: libc::sigaction = std::mem::zeroed();
                    action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
                    // The same flags as the handler replaced (iceoryx2 sets no SA_RESTART: a
                    // signal must end a blocking wait).
                    action.sa_flags = old.sa_flags & !libc::SA_SIGINFO;
                    libc::sigemptyset(&mut action.sa_mask);
                    let chained = if old.sa_flags & libc::SA_SIGINFO == 0 {
                        old.sa_sigaction
                    } else {
                        libc::SIG_DFL
                    };
                    previous.store(chained, Ordering::Relaxed);
                    libc::sigaction(signal, &action, std::ptr::null_mut());
                }
            }
        });
    }
}
