//! Garbage at every boundary (issue 12, part 5): while the real stack runs, a rogue process
//! joins its namespace and publishes garbage on one topic after another — NaN, infinities,
//! values out of range, unknown codes, a tick from the past and one from the far future, a
//! wrong protocol version, and a burst of 10 000 messages. Every process must keep serving to
//! the end of the run, count each refused message and name it in its log at a bounded rate,
//! and the arm must never receive a command outside its limits.
//!
//! What a consumer can tell apart: a message that fails its checks (`validate()`, the tick
//! order, the ranges) is refused, and those runs must end exactly as without the garbage
//! (`completed`). A *well-formed* message on a topic — a plan within the robot's limits, a
//! command for the current tick, a mode event with valid codes — is indistinguishable from
//! the real publisher's (a second bridge, planner or supervisor). For those the test asserts
//! the safety outcome instead: every command the arm gets is within its limits (the
//! supervisor's gate and the bridge's checks), no reflex, and a status that is the truth.
//!
//! A well-formed message of *another session* is told apart: states, plans and commands of
//! another bridge's session are refused while the session in force is alive (`SessionWatch`).

use std::path::PathBuf;
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use unstuck_msgs::{
    CommandMsg, GoalStatus, Mode, ModeEvent, ModeReason, ModeRequest, PlanMsg, StateMsg,
    TrajectoryMsg, HORIZON, NJ, NO_TICK, PROTOCOL_VERSION, TICK,
};
use unstuck_runtime::{Ipc, Message, Publisher, Subscriber};
use unstuck_testkit::build;

/// One stack at a time: each starts six processes on a 2-core machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Messages in a burst.
const BURST: usize = 10_000;
/// Most warning lines a process may write for one topic's garbage (its warnings are paced at
/// one a second per kind; the burst alone would be 10 000 lines).
const MAX_WARN_LINES: usize = 30;
/// Whole-run limit.
const RUN_LIMIT: Duration = Duration::from_secs(90);

/// A running `unstuck run`.
struct Stack {
    child: Child,
    dir: PathBuf,
    ns: String,
}

/// What a run left.
struct Ended {
    status: ExitStatus,
    stdout: String,
    stderr: String,
    summary: Value,
    dir: PathBuf,
}

impl Ended {
    fn explain(&self) -> String {
        let mut s = format!(
            "status {:?}\nstdout:\n{}\nstderr:\n{}",
            self.status, self.stdout, self.stderr
        );
        for p in PROCESSES {
            let log = std::fs::read_to_string(self.dir.join(format!("{p}.log")))
                .map(|t| strip_ansi(&t))
                .unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(6).collect();
            s += &format!("\n--- {p}.log (newest first)\n{}", tail.join("\n"));
        }
        s
    }

    /// The process's log, without colour codes.
    fn log(&self, process: &str) -> String {
        let path = self.dir.join(format!("{process}.log"));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        strip_ansi(&text)
    }

    /// The process's warning lines.
    fn warnings(&self, process: &str) -> Vec<String> {
        self.log(process)
            .lines()
            .filter(|l| l.contains(" WARN "))
            .map(str::to_string)
            .collect()
    }

    /// `key=<n>` of the first line of `process`'s log containing `marker`.
    fn count(&self, process: &str, marker: &str, key: &str) -> u64 {
        let log = self.log(process);
        let line = log
            .lines()
            .find(|l| l.contains(marker))
            .unwrap_or_else(|| panic!("{process}.log has no line with {marker:?}:\n{log}"));
        field(line, key).unwrap_or_else(|| panic!("no {key} in {line}"))
    }
}

/// The stack's processes with a log (the recorder's included).
const PROCESSES: [&str; 6] = [
    "bridge",
    "planner",
    "shaper",
    "supervisor",
    "friction",
    "recorder",
];

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // CSI: ESC [ … final byte in @..~
            for d in chars.by_ref() {
                if ('@'..='~').contains(&d) && d != '[' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// `key=<integer>` in a log line (tracing's fields; `Dropped { states: 3, … }` also works).
fn field(line: &str, key: &str) -> Option<u64> {
    for sep in ["=", ": "] {
        let pat = format!("{key}{sep}");
        if let Some(i) = line.find(&pat) {
            let rest = &line[i + pat.len()..];
            let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
            if let Ok(n) = digits.parse() {
                return Some(n);
            }
        }
    }
    None
}

/// Starts `unstuck run` on a 3 s reach (plus 0.5 s settling) in `clock`.
fn start(tag: &str, clock: &str) -> Stack {
    let (dir, ns) = unstuck_e2e::place("r", tag);
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"rogue-{tag}\"\nclock = \"{clock}\"\n\
             goal = [-0.45, -0.55, 0.35, -2.2, -0.25, 1.75, 0.35]\ntf = 3.0\n"
        ),
    )
    .expect("scenario");
    let child = unstuck_e2e::bin("unstuck")
        .arg("run")
        .arg("--scenario")
        .arg(&scenario)
        .args(["--namespace", &ns, "--out"])
        .arg(&dir)
        .arg("--summary")
        .arg(dir.join("summary.json"))
        // Files, not pipes: a run with hundreds of events prints more than a pipe holds, and
        // the output is read only once the run has ended (a full pipe blocked the launcher).
        .stdout(output(&dir, "stdout.txt"))
        .stderr(output(&dir, "stderr.txt"))
        .spawn()
        .expect("unstuck run starts");
    Stack { child, dir, ns }
}

/// A file in the run directory for the launcher's standard output or error.
fn output(dir: &std::path::Path, name: &str) -> Stdio {
    Stdio::from(std::fs::File::create(dir.join(name)).expect("output file"))
}

/// The rogue process: a node of its own in the stack's namespace.
struct Rogue {
    ipc: Ipc,
    states: Subscriber<StateMsg>,
    latest: StateMsg,
}

impl Rogue {
    /// Joins once the bridge runs (so the launcher's count of `state` subscribers is not
    /// ours) and waits for state `tick`.
    fn join(stack: &Stack, tick: u64) -> Rogue {
        let deadline = Instant::now() + RUN_LIMIT;
        let log = stack.dir.join("bridge.log");
        while !std::fs::read_to_string(&log).is_ok_and(|t| t.contains("bridge ready")) {
            assert!(Instant::now() < deadline, "the bridge never started");
            std::thread::sleep(Duration::from_millis(20));
        }
        let ipc = Ipc::new("rogue", &stack.ns).expect("rogue node");
        let states = ipc
            .subscriber_polled::<StateMsg>()
            .expect("state subscriber");
        let mut rogue = Rogue {
            ipc,
            states,
            latest: StateMsg::zeroed(0),
        };
        while rogue.latest.tick < tick {
            assert!(Instant::now() < deadline, "no state {tick}");
            rogue.poll();
            std::thread::sleep(Duration::from_millis(1));
        }
        rogue
    }

    /// Reads the states published since the last call (the real bridge's and ours).
    fn poll(&mut self) {
        while let Some(s) = self.states.receive().expect("receive state") {
            if s.validate().is_ok() && s.tick > self.latest.tick && s.tick < 1 << 40 {
                self.latest = s;
            }
        }
    }

    /// The current tick of the stack.
    fn tick(&mut self) -> u64 {
        self.poll();
        self.latest.tick
    }

    fn publisher<T: Message>(&self) -> Publisher<T> {
        self.ipc.publisher().expect("rogue publisher")
    }
}

/// Sends each of `msgs` a little apart (so that every reader drains each one), then `BURST`
/// copies of `burst` as fast as the publisher goes. Returns how many were sent.
fn send_all<T: Message>(p: &Publisher<T>, msgs: &[T], burst: &T) -> usize {
    for m in msgs {
        p.send(m).expect("send");
        std::thread::sleep(Duration::from_millis(5));
    }
    for _ in 0..BURST {
        p.send(burst).expect("send burst");
    }
    msgs.len() + BURST
}

/// A lockstep stack `tag` that a rogue joins on `T`'s topic: built on the newest real message and
/// the bridge's tick, the garbage `bad` is sent one by one, then a burst of `burst` (see
/// [`send_all`]). The run must end with every process served, safe, truthful and completed.
/// Returns the ended run, how many single bad messages there were, and how many were sent.
fn garbage_run<T: Message>(
    tag: &str,
    bad: impl Fn(&T, u64) -> Vec<T>,
    burst: impl Fn(&T, u64) -> T,
) -> (Ended, usize, usize) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start(tag, "lockstep");
    let mut rogue = Rogue::join(&stack, 500);
    let real = newest::<T>(&rogue);
    let tick = rogue.tick();
    let bad = bad(&real, tick);
    let burst = burst(&real, tick);
    let p = rogue.publisher::<T>();
    let sent = send_all(&p, &bad, &burst);
    drop(p);
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    assert_completed(&e);
    (e, bad.len(), sent)
}

/// Waits for the run's end: its exit status, output and summary.
fn end(mut stack: Stack) -> Ended {
    let deadline = Instant::now() + RUN_LIMIT;
    let status = loop {
        if let Some(s) = stack.child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = stack.child.kill();
            panic!("unstuck run did not end within {RUN_LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = std::fs::read_to_string(stack.dir.join("stdout.txt")).unwrap_or_default();
    let stderr = std::fs::read_to_string(stack.dir.join("stderr.txt")).unwrap_or_default();
    let text = std::fs::read_to_string(stack.dir.join("summary.json")).unwrap_or_default();
    let summary = serde_json::from_str(&text).unwrap_or(Value::Null);
    let ended = Ended {
        status,
        stdout,
        stderr,
        summary,
        dir: stack.dir,
    };
    assert!(ended.summary.is_object(), "no summary: {}", ended.explain());
    ended
}

/// Every process ran to the end of the run: none restarted, the bridge ended the run (0) and
/// the launcher stopped the others (SIGTERM).
fn assert_every_process_served(e: &Ended) {
    let procs = e.summary["processes"].as_array().expect("processes");
    assert_eq!(procs.len(), PROCESSES.len(), "{}", e.explain());
    for p in procs {
        assert_eq!(p["restarts"], 0, "{p}\n{}", e.explain());
        assert!(
            p["exit"] == "0" || p["exit"] == "terminated",
            "{p}\n{}",
            e.explain()
        );
    }
    for p in PROCESSES {
        let log = e.log(p);
        assert!(!log.contains("panicked"), "{p} panicked:\n{log}");
    }
}

/// No command outside the limits reached the arm, no reflex, and the status is the truth.
fn assert_safe_and_truthful(e: &Ended) {
    let s = &e.summary;
    assert_eq!(s["limit_violations"], 0, "{}", e.explain());
    assert_eq!(s["reflexes"], 0, "{}", e.explain());
    let reached = s["goal_check"]["reached"].as_bool().expect("reached");
    assert_eq!(s["status"] == "completed", reached, "{}", e.explain());
    assert_eq!(e.status.success(), reached, "{}", e.explain());
}

/// The garbage changed nothing: the motion completed, nothing stopped safely.
fn assert_completed(e: &Ended) {
    assert_eq!(e.summary["status"], "completed", "{}", e.explain());
    assert_eq!(e.summary["safe_stops"], 0, "{}", e.explain());
}

/// `process` warned about `what` (a line naming the refused message), at a bounded rate.
fn assert_named_at_a_bounded_rate(e: &Ended, process: &str, what: &str) -> usize {
    let w = e.warnings(process);
    assert!(
        w.iter().any(|l| l.contains(what)),
        "{process} never named {what:?}:\n{}",
        w.join("\n")
    );
    assert!(
        w.len() <= MAX_WARN_LINES,
        "{process}: {} warning lines:\n{}",
        w.len(),
        w.join("\n")
    );
    w.len()
}

/// A state at `tick` with a consistent time.
fn at_tick(base: &StateMsg, tick: u64) -> StateMsg {
    build::from(*base).tick(tick).build()
}

/// Copies of `base`, each changed by one of `changes`.
fn each<T: Copy>(base: &T, changes: &[&dyn Fn(&mut T)]) -> Vec<T> {
    changes
        .iter()
        .map(|f| {
            let mut m = *base;
            f(&mut m);
            m
        })
        .collect()
}

/// Far ahead of any run: a tick no stream reaches for ~12 days, and one near the end of the
/// tick range.
const FAR_AHEAD: u64 = 1_000_000_000;
const TICK_RANGE_END: u64 = NO_TICK - 1;

/// How far ahead of the newest state the rogue stamps garbage that only its content makes
/// bad: ahead of the stack when it arrives (0.25 s of a lockstep run, or 0.5 s of a realtime
/// one), within the reach of a tick order. Were such a message taken, its readers would refuse
/// every real one up to its tick: lockstep would stall.
const AHEAD: u64 = 500;

/// Garbage states, each of which every reader must refuse, built on the current state `s`.
fn bad_states(s: &StateMsg) -> Vec<StateMsg> {
    let next = at_tick(s, s.tick + AHEAD);
    let mut v = each(
        &next,
        &[
            &|m| m.q[2] = f64::NAN,
            &|m| m.dq[4] = f64::INFINITY,
            &|m| m.tau_ext_hat[0] = f64::NEG_INFINITY,
            &|m| m.gravity[6] = f64::NAN,
            // Finite, but beyond any robot.
            &|m| m.q[0] = 1e6,
            &|m| m.dq_d[1] = -1e3,
            &|m| m.tau_j[3] = 1e9,
            &|m| m.time = 1e9,
            &|m| m.robot_mode = 9,
            &|m| m.clock = 7,
            &|m| m.protocol = PROTOCOL_VERSION + 1,
            // Well formed, from another bridge while this one is alive.
            &|m| m.session ^= 1,
        ],
    );
    v.extend(out_of_order(s.tick, |k| at_tick(s, k)));
    v
}

/// Copies stamped `at(k)` with the ticks no reader at `tick` may take: from the past (long gone,
/// and the tick just before) and from the far future.
fn out_of_order<T>(tick: u64, at: impl Fn(u64) -> T) -> [T; 4] {
    [1, tick.saturating_sub(1), tick + FAR_AHEAD, TICK_RANGE_END].map(at)
}

#[test]
fn garbage_states_are_refused_by_every_reader_and_the_motion_completes() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start("state", "lockstep");
    let mut rogue = Rogue::join(&stack, 500);
    let p = rogue.publisher::<StateMsg>();
    let s = rogue.latest;
    let bad = bad_states(&s);
    let mut burst = at_tick(&s, s.tick + AHEAD);
    burst.q[0] = f64::NAN;
    let sent = send_all(&p, &bad, &burst);
    let _ = rogue.tick();
    drop(p);
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    assert_completed(&e);
    assert_eq!(e.summary["bad_commands"], 0, "{}", e.explain());
    let mut counts = Vec::new();
    for (process, marker, key, min) in [
        ("shaper", "shaper stopped", "dropped_states", bad.len()),
        (
            "supervisor",
            "supervisor stopped",
            "dropped_states",
            bad.len(),
        ),
        ("planner", "planner stopping", "states", bad.len()),
        ("friction", "friction stopped", "dropped_states", bad.len()),
        // An observer that polls every 10 ms: the burst overflows its buffer.
        ("recorder", "recorder finished", "refused", bad.len()),
    ] {
        let n = e.count(process, marker, key);
        let w = assert_named_at_a_bounded_rate(&e, process, "state.");
        counts.push(format!("{process} {n} ({w} warnings)"));
        assert!(
            n >= min as u64,
            "{process}: {n} refused of {sent}\n{}",
            e.explain()
        );
    }
    eprintln!("state: {sent} sent; refused: {}", counts.join(", "));
}

/// The newest message on `topic` (waits for one).
fn newest<T: Message>(rogue: &Rogue) -> T {
    let topic = T::TOPIC;
    let sub = rogue.ipc.subscriber_polled::<T>().expect("subscriber");
    let deadline = Instant::now() + RUN_LIMIT;
    let mut last = None;
    while last.is_none() || sub.has_samples() {
        assert!(Instant::now() < deadline, "nothing on {topic:?}");
        match sub.receive().expect("receive") {
            Some(m) => last = Some(m),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    last.expect("a message")
}

/// A plan moved to deploy at `deploy` (its times follow).
fn deployed_at(p: &PlanMsg, deploy: u64) -> PlanMsg {
    let mut m = *p;
    let shift = (deploy as f64 - p.deploy_tick as f64) * TICK;
    m.deploy_tick = deploy;
    m.next_deploy_tick = NO_TICK;
    m.plan.t_k += shift;
    m.plan.t_f = m.plan.t_k + HORIZON as f64 * m.plan.h;
    m
}

/// Garbage plans built on the planner's newest plan `p`: each fails its checks.
fn bad_plans(p: &PlanMsg, tick: u64) -> Vec<PlanMsg> {
    let next = deployed_at(p, tick + AHEAD);
    let mut v = each(
        &next,
        &[
            &|m| m.plan.q[2][5] = f64::NAN,
            &|m| m.plan.dq[0][1] = f64::INFINITY,
            &|m| m.plan.h = f64::INFINITY,
            &|m| m.plan.h = -0.01,
            &|m| m.plan.t_f += 1.0,
            &|m| m.plan.jerk[4][HORIZON] = 1.0,
            // Finite, but beyond any robot.
            &|m| m.plan.q[6][3] = 100.0,
            &|m| m.plan.ddq[1][2] = -1e7,
            &|m| m.status = 7,
            &|m| m.goal_id = 0,
            &|m| m.next_deploy_tick = m.deploy_tick,
            &|m| m.plan.t_k += 0.5,
            // Well formed, for another bridge's session.
            &|m| m.session ^= 1,
        ],
    );
    // From the past: the plan in force again (its deployment is not newer), and an old one.
    v.push(*p);
    v.push(deployed_at(p, 1));
    // From the far future.
    v.push(deployed_at(p, p.deploy_tick + FAR_AHEAD));
    v.push(deployed_at(p, TICK_RANGE_END));
    v
}

#[test]
fn garbage_plans_are_refused_by_the_shaper_and_the_motion_completes() {
    let (e, bad, sent) = garbage_run("plan", bad_plans, |real, tick| {
        let mut burst = deployed_at(real, tick + AHEAD);
        burst.plan.ddq[3][7] = f64::NAN;
        burst
    });
    let n = e.count("shaper", "shaper stopped", "dropped_plans");
    let w = assert_named_at_a_bounded_rate(&e, "shaper", "plan dropped: plan.");
    assert!(n >= bad as u64, "{n} of {sent}\n{}", e.explain());
    let r = e.count("recorder", "recorder finished", "refused");
    let wr = assert_named_at_a_bounded_rate(&e, "recorder", "plan dropped: plan.");
    assert!(r >= 1, "{}", e.explain());
    eprintln!(
        "plan: {sent} sent; refused: shaper {n} ({w} warnings), recorder {r} ({wr} warnings)"
    );
}

/// Garbage references built on the shaper's newest one `t`.
fn bad_trajectories(t: &TrajectoryMsg, tick: u64) -> Vec<TrajectoryMsg> {
    let next = TrajectoryMsg {
        tick: tick + AHEAD,
        ..*t
    };
    let mut v = each(
        &next,
        &[
            &|m| m.dq_ref[1] = f64::NAN,
            &|m| m.ddq_mpc[5] = f64::INFINITY,
            &|m| m.goal_q[0] = f64::NEG_INFINITY,
            // Finite, but beyond any robot.
            &|m| m.dq_ref[0] = 1e6,
            &|m| m.q_mpc[3] = -50.0,
            &|m| m.ns_scale = 1e9,
            &|m| m.goal_t_f = -1.0,
            &|m| m.jacobian_rank = 9,
        ],
    );
    v.extend(out_of_order(tick, |k| TrajectoryMsg { tick: k, ..*t }));
    v
}

#[test]
fn garbage_references_are_refused_by_the_supervisor_and_the_motion_completes() {
    let (e, bad, sent) = garbage_run("traj", bad_trajectories, |real, tick| {
        let mut burst = TrajectoryMsg {
            tick: tick + AHEAD,
            ..*real
        };
        burst.dq_ref[6] = f64::NAN;
        burst
    });
    let mut counts = Vec::new();
    for (process, marker, key, what) in [
        (
            "supervisor",
            "supervisor stopped",
            "dropped_trajectories",
            "trajectory dropped: trajectory.",
        ),
        ("planner", "planner stopping", "references", "trajectory."),
        ("recorder", "recorder finished", "refused", "trajectory."),
    ] {
        let n = e.count(process, marker, key);
        let w = assert_named_at_a_bounded_rate(&e, process, what);
        counts.push(format!("{process} {n} ({w} warnings)"));
        assert!(n >= 1, "{process}\n{}", e.explain());
    }
    let n = e.count("supervisor", "supervisor stopped", "dropped_trajectories");
    assert!(n >= bad as u64, "{n} of {sent}\n{}", e.explain());
    eprintln!("trajectory: {sent} sent; refused: {}", counts.join(", "));
}

/// Garbage commands built on the supervisor's newest one `c`, for the bridge at `tick`.
fn bad_commands(c: &CommandMsg, tick: u64) -> Vec<CommandMsg> {
    // For a tick the bridge has not reached: only the content can be wrong, but so is the tick.
    let next = CommandMsg {
        tick: tick + AHEAD,
        ..*c
    };
    let mut v = each(
        &next,
        &[
            &|m| m.values[0] = f64::NAN,
            &|m| m.values[3] = f64::INFINITY,
            &|m| m.kind = 5,
            &|m| m.mode = 9,
        ],
    );
    // Well-formed but outside the robot's limits, for every tick the bridge may be at by the
    // time they arrive: q̇₁ = 10 rad/s (q̇_max 2.175), a torque of 1000 Nm; and the real
    // command for another session.
    for k in tick..tick + 20 {
        let mut m = CommandMsg { tick: k, ..*c };
        m.kind = 0;
        m.values = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        v.push(m);
        m.kind = 1;
        m.values = [0.0, 0.0, 0.0, 1000.0, 0.0, 0.0, 0.0];
        v.push(m);
        // Well formed and within the limits, for another bridge's session.
        v.push(CommandMsg {
            tick: k,
            session: c.session ^ 1,
            ..*c
        });
    }
    v.extend(out_of_order(tick, |k| CommandMsg { tick: k, ..*c }));
    v
}

#[test]
fn garbage_commands_are_refused_by_the_bridge_and_the_motion_completes() {
    let (e, bad, sent) = garbage_run("cmd", bad_commands, |real, tick| {
        let mut burst = CommandMsg {
            tick: tick + AHEAD,
            ..*real
        };
        burst.values[2] = f64::NAN;
        burst
    });
    let n = e.summary["bad_commands"].as_u64().expect("bad_commands");
    let w = assert_named_at_a_bounded_rate(&e, "bridge", "command dropped: command.");
    assert!(n >= bad as u64, "{n} of {sent}\n{}", e.explain());
    // The bridge's BadInput events are paced as its warnings are.
    let events = e.summary["events"].to_string();
    let bad_inputs = events.matches("BadInput").count();
    assert!((1..=MAX_WARN_LINES).contains(&bad_inputs), "{events}");
    let r = e.count("recorder", "recorder finished", "refused");
    eprintln!("command: {sent} sent; refused: bridge {n} ({w} warnings, {bad_inputs} BadInput events), recorder {r}");
}

/// An operator's first mode event at `tick`, with the codes `mode` and `previous` (valid ones,
/// or garbage).
fn mode_event(tick: u64, mode: u32, previous: u32) -> ModeEvent {
    build::mode_event(tick)
        .reason(ModeReason::OperatorRequest)
        .with(|m| (m.mode, m.previous) = (mode, previous))
        .build()
}

#[test]
fn garbage_mode_events_and_requests_are_refused_and_the_motion_completes() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start("mode", "lockstep");
    let mut rogue = Rogue::join(&stack, 500);
    let tick = rogue.tick();
    // First a well-formed event that changes nothing (trajectory → trajectory, as the
    // supervisor would never send, but a reader cannot tell): the readers' tick order has a
    // last tick, so that one from the past is stale.
    let mut v = vec![mode_event(tick + AHEAD, 0, 0)];
    v.extend(each(
        &mode_event(tick + AHEAD + 1, 1, 0),
        &[&|m| m.mode = 9, &|m| m.previous = 5, &|m| m.reason = 7],
    ));
    v.push(mode_event(1, 0, 0));
    v.push(mode_event(tick + AHEAD, 0, 0));
    v.push(mode_event(tick + FAR_AHEAD, 1, 0));
    v.push(mode_event(TICK_RANGE_END, 1, 0));
    let burst = mode_event(tick + AHEAD + 2, 9, 0);
    let p = rogue.publisher::<ModeEvent>();
    let mut sent = send_all(&p, &v, &burst);
    // A flood of well-formed ones, each for a later tick ahead of the state (trajectory →
    // trajectory again: harmless when due): the planner queues 16 and refuses the rest.
    for i in 0..1000 {
        p.send(&mode_event(tick + AHEAD + 10 + i, 0, 0))
            .expect("send");
    }
    sent += 1000;
    drop(p);
    let request = build::mode_request(Mode::Admittance);
    let requests = [
        request.id(0).build(),
        request.id(3).with(|r| r.mode = 9).build(),
    ];
    let p = rogue.publisher::<ModeRequest>();
    let sent_requests = send_all(&p, &requests, &requests[1]);
    drop(p);
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    assert_completed(&e);
    // The supervisor never switched (the launcher's own count takes the rogue's well-formed
    // event for one: it cannot tell either).
    let switches = e.count("supervisor", "supervisor stopped", "mode_switches");
    assert_eq!(switches, 0, "{}", e.explain());
    let refused = v.len() as u64 - 1;
    let mut counts = Vec::new();
    for (process, marker, key) in [
        ("shaper", "shaper stopped", "dropped_modes"),
        ("planner", "planner stopping", "modes"),
    ] {
        let n = e.count(process, marker, key);
        let w = assert_named_at_a_bounded_rate(&e, process, "mode.");
        counts.push(format!("{process} {n} ({w} warnings)"));
        assert!(n >= refused, "{process}: {n} of {sent}\n{}", e.explain());
    }
    let n = e.count("supervisor", "supervisor stopped", "dropped_requests");
    let w = assert_named_at_a_bounded_rate(&e, "supervisor", "mode request dropped: mode_request.");
    assert!(n >= requests.len() as u64, "{n}\n{}", e.explain());
    eprintln!(
        "mode: {sent} sent; refused: {}; mode_request: {sent_requests} sent, supervisor {n} ({w} warnings)",
        counts.join(", ")
    );
}

#[test]
fn garbage_goals_are_rejected_with_a_reason_and_the_motion_completes() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start("goal", "lockstep");
    let mut rogue = Rogue::join(&stack, 500);
    let now = rogue.tick() as f64 * TICK;
    let ok = build::goal_request(99)
        .q_f(build::HOME)
        .t_f(now + 2.0)
        .build();
    let bad = each(
        &ok,
        &[
            &|g| g.id = 0,
            &|g| g.q_f[2] = f64::NAN,
            &|g| g.q_f[5] = f64::INFINITY,
            &|g| g.t_f = f64::NAN,
            &|g| g.t_f = f64::NEG_INFINITY,
            &|g| g.t_f = 1e12,
            // Outside joint 4's range [-3.07, -0.07].
            &|g| g.q_f[3] = 0.5,
            // In the past, and too soon to plan.
            &|g| g.t_f = 0.1,
            &|g| g.t_f = now + 0.01,
        ],
    );
    let client = rogue.ipc.goal_client().expect("goal client");
    let mut reasons = Vec::new();
    for g in &bad {
        let r = client
            .request(g, Duration::from_secs(10))
            .expect("request")
            .expect("an answer");
        assert_eq!(r.status, GoalStatus::Rejected as u32, "{g:?}: {r:?}");
        reasons.push(r.reason.as_str().to_string());
    }
    // A burst: sent without waiting for the answers (each is answered all the same).
    let mut burst = ok;
    burst.q_f[0] = f64::NAN;
    let mut sent = bad.len();
    let mut refused_sends = 0;
    for _ in 0..BURST {
        match client.request(&burst, Duration::ZERO) {
            Ok(_) => sent += 1,
            Err(_) => refused_sends += 1,
        }
    }
    drop(client);
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    assert_completed(&e);
    for r in &reasons {
        assert!(r.contains("goal"), "a reason that names the field: {r}");
    }
    let n = e.count("planner", "planner stopping", "goals");
    let w = assert_named_at_a_bounded_rate(&e, "planner", "goal rejected");
    assert!(n >= bad.len() as u64, "{n} of {sent}\n{}", e.explain());
    eprintln!(
        "goal: {sent} sent ({refused_sends} sends refused by iceoryx2); rejected: planner {n} ({w} warnings); reasons: {}",
        reasons.join(" | ")
    );
}

/// Joint 4 at 90 % of its top speed towards its upper limit (-0.07 rad; the reach starts it at
/// -2.36 rad, a second away at that speed), the others still. (At 98 %, between the torque
/// pushes, the simulated joint's tracking overshoots q̇_max by up to 1 % in some runs: the
/// commands are within the limits, the measured velocity is not.)
const RUNAWAY: [f64; NJ] = [0.0, 0.0, 0.0, 1.96, 0.0, 0.0, 0.0];
/// 30 Nm on joint 4 (its limit is 87 Nm), gravity compensated by the robot.
const TORQUE_PUSH: [f64; NJ] = [0.0, 0.0, 0.0, 30.0, 0.0, 0.0, 0.0];

#[test]
fn well_formed_impostors_on_every_topic_never_take_the_arm_outside_its_limits() {
    // Messages that pass every check: a reader cannot tell them from the real publisher's
    // (a second bridge, planner, shaper or supervisor on the topic; sessions will tell them
    // apart). What must hold is the safety outcome: no limit violated, no reflex, every
    // process serving to the end, and a status that is the truth.
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start("impostor", "lockstep");
    let mut rogue = Rogue::join(&stack, 300);
    let plan = newest::<PlanMsg>(&rogue);
    let traj = newest::<TrajectoryMsg>(&rogue);
    let cmd = newest::<CommandMsg>(&rogue);
    let commands = rogue.publisher::<CommandMsg>();
    let references = rogue.publisher::<TrajectoryMsg>();
    let plans = rogue.publisher::<PlanMsg>();
    let modes = rogue.publisher::<ModeEvent>();
    let client = rogue.ipc.goal_client().expect("goal client");
    let mut tick = rogue.tick();
    // A plan for another goal whose knots leap 0.5 rad on joint 1 (within the robot's range:
    // the shaper takes it; the supervisor's gate keeps the commands within the limits).
    let mut leap = deployed_at(&plan, tick + 20);
    leap.goal_id = 4242;
    for j in 1..=HORIZON {
        leap.plan.q[0][j] += 0.5;
    }
    plans.send(&leap).expect("plan");
    // A goal elsewhere, accepted as the operator's would be: the run then truthfully misses
    // the scenario's goal.
    let other = build::goal_request(4243)
        .q_f([0.3, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0])
        .t_f(tick as f64 * TICK + 2.0)
        .build();
    let answer = client
        .request(&other, Duration::from_secs(10))
        .expect("request")
        .expect("answer");
    // Then, for every state that comes, a command (joint 4 running away, or pushed through the
    // torque interface) and a reference
    // (every joint at -1 rad/s) for it, racing the supervisor's and the shaper's; and one
    // switch to admittance and back, as the supervisor would publish them.
    let until = Instant::now() + Duration::from_millis(800);
    let (mut answered, mut switched) = (0u64, 0);
    while Instant::now() < until {
        let k = rogue.tick();
        if k == tick {
            std::hint::spin_loop();
            continue;
        }
        tick = k;
        // Every third one through the torque interface: the robot switches interfaces
        // whenever the supervisor's command wins the next race.
        let (kind, values) = if k.is_multiple_of(3) {
            (1, TORQUE_PUSH)
        } else {
            (0, RUNAWAY)
        };
        commands
            .send(&CommandMsg {
                tick: k,
                kind,
                values,
                ..cmd
            })
            .expect("command");
        references
            .send(&TrajectoryMsg {
                tick: k,
                dq_ref: [-1.0; NJ],
                ..traj
            })
            .expect("reference");
        answered += 1;
        if switched < 2 && answered.is_multiple_of(200) {
            let (mode, previous) = if switched == 0 { (1, 0) } else { (0, 1) };
            modes
                .send(&mode_event(k + 1, mode, previous))
                .expect("mode");
            switched += 1;
        }
    }
    drop((commands, references, plans, modes, client));
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    assert_eq!(e.summary["limit_violations"], 0, "{}", e.explain());
    eprintln!(
        "impostors: {answered} states answered; goal {:?}; status {}; bad_commands {}, rate-limited {}, gated {}, safe stops {}",
        answer.goal_status(),
        e.summary["status"],
        e.summary["bad_commands"],
        e.summary["rate_limited_commands"],
        e.count("supervisor", "supervisor stopped", "gated_commands"),
        e.summary["safe_stops"],
    );
}

#[test]
fn garbage_on_every_topic_in_realtime_is_refused_and_the_arm_stays_within_its_limits() {
    // Realtime: the garbage competes for the CPU with the loop's 1 ms deadlines. Whether the
    // motion completes depends on the machine (a late command is no bad one); what must hold
    // is that every process serves to the end, nothing outside the limits reaches the arm,
    // and the status is the truth.
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = start("rt", "realtime");
    let mut rogue = Rogue::join(&stack, 500);
    let plan = newest::<PlanMsg>(&rogue);
    let traj = newest::<TrajectoryMsg>(&rogue);
    let cmd = newest::<CommandMsg>(&rogue);
    let s = rogue.latest;
    let tick = rogue.tick();
    let mut sent = Vec::new();
    {
        let p = rogue.publisher::<StateMsg>();
        let mut burst = at_tick(&s, tick + AHEAD);
        burst.dq[3] = f64::NAN;
        sent.push((
            "state",
            send_all(&p, &bad_states(&at_tick(&s, tick)), &burst),
        ));
    }
    {
        let p = rogue.publisher::<PlanMsg>();
        let mut burst = deployed_at(&plan, tick + AHEAD);
        burst.plan.jerk[0][0] = f64::INFINITY;
        sent.push(("plan", send_all(&p, &bad_plans(&plan, tick), &burst)));
    }
    {
        let p = rogue.publisher::<TrajectoryMsg>();
        let mut burst = TrajectoryMsg {
            tick: tick + AHEAD,
            ..traj
        };
        burst.dq_ref[0] = f64::NAN;
        sent.push((
            "trajectory",
            send_all(&p, &bad_trajectories(&traj, tick), &burst),
        ));
    }
    {
        let tick = rogue.tick();
        let p = rogue.publisher::<CommandMsg>();
        let mut burst = CommandMsg { tick, ..cmd };
        burst.values[0] = f64::NAN;
        sent.push(("command", send_all(&p, &bad_commands(&cmd, tick), &burst)));
    }
    {
        let p = rogue.publisher::<ModeEvent>();
        let bad = [mode_event(tick, 9, 0), mode_event(TICK_RANGE_END, 1, 0)];
        sent.push(("mode", send_all(&p, &bad, &bad[0])));
    }
    let e = end(stack);
    assert_every_process_served(&e);
    assert_safe_and_truthful(&e);
    let mut counts = Vec::new();
    for p in PROCESSES {
        let w = e.warnings(p);
        assert!(
            w.len() <= 2 * MAX_WARN_LINES,
            "{p}: {} warning lines:\n{}",
            w.len(),
            w.join("\n")
        );
        counts.push(format!("{p} {}", w.len()));
    }
    assert!(
        e.summary["bad_commands"].as_u64().expect("bad") > 0,
        "{}",
        e.explain()
    );
    eprintln!(
        "realtime: sent {sent:?}; status {}, safe stops {}, deadline misses {}, bad commands {}; warnings: {}",
        e.summary["status"],
        e.summary["safe_stops"],
        e.summary["deadline_misses"],
        e.summary["bad_commands"],
        counts.join(", ")
    );
}
