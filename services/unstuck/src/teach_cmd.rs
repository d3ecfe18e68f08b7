//! `unstuck teach --out FILE [--pause S] [--until S] [--namespace N]` and `unstuck mark [--name
//! LABEL] [--namespace N]` (ARCHITECTURE §11.2): teaching on a running stack. `teach` watches
//! the stack's `state`, `mode` and `mark` topics and feeds them to the [`Teacher`]: each mark,
//! and with `--pause` each rest of the arm in admittance after it moved, is a waypoint. It ends
//! on SIGINT/SIGTERM (Ctrl-C), at stack time `--until`, or when the stack stops publishing state
//! for 2 s, and writes the taught scenario to FILE (exit 0; 2 when nothing was taught or an
//! argument is bad, 1 when no stack runs). `mark` publishes one [`MarkMsg`] on `mark` (exit 0
//! when a teacher received it, 1 when none listens).
//!
//! A mark is a topic of its own, not a goal-like request: it carries no answer the person needs
//! (the teacher prints each waypoint), nothing in the stack acts on it, and a publish that no
//! teacher receives is reported by the count iceoryx2 returns.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use unstuck_model::ArmModel;
use unstuck_msgs::{MarkMsg, ModeEvent, StateMsg, Text};
use unstuck_runtime::Ipc;

use crate::launch::teach_name;
use crate::teach::{Taken, Teacher, Waypoint};

/// With no state for this long after states came, the stack has stopped.
const SILENCE: Duration = Duration::from_secs(2);
/// How long `teach` waits for the first state.
const FIRST_STATE: Duration = Duration::from_secs(5);
/// How long `mark` keeps its publisher after the send (the sample lives in its memory until
/// the teacher copied it out; the teacher polls every 5 ms).
const MARK_LINGER: Duration = Duration::from_millis(300);

/// Arguments of `unstuck teach`.
#[derive(Debug, clap::Args)]
pub struct TeachArgs {
    /// The taught scenario's file (written at the end).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// A rest of S s in admittance (every joint below 0.02 rad/s) after the arm moved also makes
    /// a waypoint; S in [0.05, 60]. Without it, marks only (`unstuck mark`).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pause: Option<f64>,
    /// End at this stack time (s) instead of at Ctrl-C or the stack's end.
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    until: Option<f64>,
    /// The stack's namespace.
    #[arg(long, value_name = "N", default_value = "unstuck")]
    namespace: String,
}

/// Arguments of `unstuck mark`.
#[derive(Debug, clap::Args)]
pub struct MarkArgs {
    /// The waypoint's label: one line, up to 192 bytes (a comment in the taught scenario).
    #[arg(long, value_name = "LABEL", default_value = "")]
    name: String,
    /// The stack's namespace.
    #[arg(long, value_name = "N", default_value = "unstuck")]
    namespace: String,
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

fn say(w: &Waypoint, n: usize) {
    let how = match &w.taken {
        Taken::Mark(l) if l.is_empty() => "mark".to_string(),
        Taken::Mark(l) => format!("mark {l:?}"),
        Taken::Pause => "pause".to_string(),
    };
    let [x, y, z] = w.position;
    out!(
        "waypoint {n} ({how}) at t = {:.3} s: flange at [{x:.4}, {y:.4}, {z:.4}] m, {:.3} s after the last",
        w.tick as f64 * 1e-3,
        w.taught_s
    );
}

/// Runs `unstuck teach`.
pub fn run_teach(args: &TeachArgs) -> ExitCode {
    if let Some(u) = args.until {
        if !(u.is_finite() && u > 0.0) {
            return fail(2, format!("--until: {u} s must be a finite stack time > 0"));
        }
    }
    let ipc = match Ipc::new("unstuck-teach", &args.namespace) {
        Ok(i) => i,
        Err(e) => return fail(1, e),
    };
    let arm = match crate::goal_cmd::running_arm(&ipc) {
        Ok(Some(a)) => a,
        Ok(None) => {
            return fail(
                1,
                format!("no planner is running in namespace {}", args.namespace),
            )
        }
        Err(e) => return fail(1, format!("{e:#}")),
    };
    let teacher = ArmModel::new(arm)
        .map_err(anyhow::Error::from)
        .and_then(|m| Teacher::new(m, args.pause));
    let mut teacher = match teacher {
        Ok(t) => t,
        Err(e) => return fail(2, format!("{e:#}")),
    };
    match watch(&ipc, &mut teacher, args) {
        Ok(()) => {}
        Err(e) => return fail(1, format!("{e:#}")),
    }
    let text = match teacher.scenario_toml(
        &teach_name(&args.out),
        &format!("`unstuck teach` in namespace {}", args.namespace),
    ) {
        Ok(t) => t,
        Err(e) => return fail(2, format!("{e:#}")),
    };
    if let Err(e) = std::fs::write(&args.out, text) {
        return fail(2, format!("--out {}: {e}", args.out.display()));
    }
    out!(
        "taught {} waypoints: {}",
        teacher.waypoints().len(),
        args.out.display()
    );
    ExitCode::SUCCESS
}

/// Feeds the teacher until the end (Ctrl-C, `--until`, the stack's silence).
fn watch(ipc: &Ipc, teacher: &mut Teacher, args: &TeachArgs) -> anyhow::Result<()> {
    let states = ipc.subscriber_polled::<StateMsg>()?;
    let modes = ipc.subscriber_polled::<ModeEvent>()?;
    let marks = ipc.subscriber_polled::<MarkMsg>()?;
    let started = Instant::now();
    let mut last_state: Option<Instant> = None;
    out!(
        "teaching in namespace {}: `unstuck mark` keeps a waypoint{}; Ctrl-C ends",
        args.namespace,
        args.pause
            .map_or(String::new(), |p| format!(", and so does a rest of {p} s"))
    );
    loop {
        // Modes first: a switch applies from its tick on.
        while let Some(m) = modes.receive()? {
            if let Ok((mode, _, _)) = m.validate() {
                teacher.on_mode(m.tick, mode);
            }
        }
        let mut now = None;
        while let Some(s) = states.receive()? {
            if s.validate().is_err() {
                continue;
            }
            last_state = Some(Instant::now());
            now = Some(s.time);
            let n = teacher.waypoints().len() + 1;
            if let Some(w) = teacher.on_state(s.tick, &s.q, &s.dq) {
                say(w, n);
            }
        }
        while let Some(mark) = marks.receive()? {
            if let Err(e) = mark.validate() {
                eprintln!("mark dropped: {e}");
                continue;
            }
            let n = teacher.waypoints().len() + 1;
            match teacher.on_mark(mark.label.as_str()) {
                Ok(w) => say(w, n),
                Err(e) => eprintln!("mark dropped: {e}"),
            }
        }
        if ipc.shutdown_requested() {
            return Ok(());
        }
        if let (Some(u), Some(t)) = (args.until, now) {
            if t >= u {
                return Ok(());
            }
        }
        match last_state {
            Some(at) if at.elapsed() > SILENCE => {
                out!("the stack stopped publishing state");
                return Ok(());
            }
            None if started.elapsed() > FIRST_STATE => anyhow::bail!(
                "no state in namespace {} within {} s (is the stack running?)",
                args.namespace,
                FIRST_STATE.as_secs()
            ),
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs `unstuck mark`.
pub fn run_mark(args: &MarkArgs) -> ExitCode {
    let mark = MarkMsg {
        id: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64)
            .max(1),
        label: Text::new(&args.name),
    };
    if args.name.len() > Text::CAPACITY || mark.validate().is_err() {
        return fail(
            2,
            format!(
                "--name: {:?} must be one line of at most {} bytes, without control characters",
                args.name,
                Text::CAPACITY
            ),
        );
    }
    let result = (|| -> anyhow::Result<usize> {
        let ipc = Ipc::new("unstuck-mark", &args.namespace)?;
        let publisher = ipc.publisher::<MarkMsg>()?;
        if ipc.subscriber_count::<MarkMsg>()? == 0 {
            return Ok(0);
        }
        let n = publisher.send(&mark)?;
        std::thread::sleep(MARK_LINGER);
        Ok(n)
    })();
    match result {
        Err(e) => fail(1, format!("{e:#}")),
        Ok(0) => fail(
            1,
            format!(
                "no `unstuck teach` (or `unstuck run --teach`) listens in namespace {}",
                args.namespace
            ),
        ),
        Ok(_) => {
            out!("mark {} sent", mark.id);
            ExitCode::SUCCESS
        }
    }
}
