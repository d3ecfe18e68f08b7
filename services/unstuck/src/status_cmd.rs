//! `unstuck status [--namespace N] [--json]`: the latest state, planner status (with the arm the
//! stack runs, which the planner's status names), mode and run report of a running stack
//! (ARCHITECTURE §11.2). Exit 1 when nothing answers.
//!
//! iceoryx2 hands a late subscriber the history sample when the publisher next sends: the
//! bridge's state and the planner's status arrive at once while a run goes on (the idle planner
//! re-sends its status every 2 s); the mode and run report of a stack that stopped publishing may
//! not.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use unstuck_model::Arm;
use unstuck_msgs::{
    Mode, ModeEvent, PlannerState, PlannerStatus, RobotModeCode, RunReport, StateMsg, NO_TICK,
};
use unstuck_runtime::Ipc;

/// Longest wait for the topics.
const WAIT: Duration = Duration::from_millis(2500);

/// Arguments of `unstuck status`.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// The stack's namespace.
    #[arg(long, value_name = "N", default_value = "unstuck")]
    namespace: String,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Keeps the newest sample of a subscriber.
macro_rules! drain {
    ($sub:expr, $slot:expr) => {
        while let Some(v) = $sub.receive()? {
            $slot = Some(v);
        }
    };
}

fn tick(t: u64) -> Value {
    if t == NO_TICK {
        Value::Null
    } else {
        json!(t)
    }
}

/// Runs `unstuck status`.
pub fn run(args: &StatusArgs) -> ExitCode {
    match collect(&args.namespace) {
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
        Ok(v) if v.iter().all(Value::is_null) => {
            eprintln!("nothing is running in namespace {}", args.namespace);
            ExitCode::from(1)
        }
        Ok([state, planner, mode, report]) => {
            if args.json {
                let out = json!({
                    "namespace": args.namespace,
                    "state": state,
                    "planner": planner,
                    "mode": mode,
                    "run_report": report,
                });
                out!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
            } else {
                print_text(&args.namespace, &state, &planner, &mode, &report);
            }
            ExitCode::SUCCESS
        }
    }
}

fn collect(ns: &str) -> anyhow::Result<[Value; 4]> {
    let ipc = Ipc::new("unstuck-status", ns)?;
    let states = ipc.subscriber::<StateMsg>()?;
    let statuses = ipc.subscriber::<PlannerStatus>()?;
    let modes = ipc.subscriber::<ModeEvent>()?;
    let reports = ipc.subscriber::<RunReport>()?;
    let (mut s, mut p, mut m, mut r) = (None, None, None, None);
    let deadline = Instant::now() + WAIT;
    loop {
        drain!(states, s);
        drain!(statuses, p);
        drain!(modes, m);
        drain!(reports, r);
        if (s.is_some() && p.is_some() && m.is_some() && r.is_some()) || Instant::now() >= deadline
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let state = s.filter(|s| s.validate().is_ok()).map_or(Value::Null, |s| {
        json!({
            "tick": s.tick, "time": s.time,
            "robot_mode": s.mode().map_or("unknown", RobotModeCode::name),
            "q": s.q, "dq": s.dq, "missed_total": s.missed_total,
        })
    });
    let planner = p.map_or(Value::Null, |p| {
        json!({
            "tick": tick(p.tick),
            "arm": crate::goal_cmd::status_arm(&p).map_or("unknown", Arm::name),
            "state": p.planner_state().map_or("unknown", PlannerState::name),
            "goal_id": p.goal_id, "goal_q": p.goal_q, "t_f": p.t_f,
            "replans": p.replans, "failures": p.failures,
            "next_slot_tick": tick(p.next_slot_tick),
            "metaperiod_ticks": p.metaperiod_ticks, "delay_ticks": p.delay_ticks,
            "last_error": p.last_error.as_str(),
        })
    });
    let mode = m.map_or(Value::Null, |m| {
        json!({
            "tick": m.tick,
            "mode": Mode::from_code(m.mode).map_or("unknown", Mode::name),
            "switches": m.switches,
        })
    });
    let report = r.map_or(Value::Null, |r| {
        json!({
            "tick": r.tick, "ticks": r.ticks, "finished": r.finished == 1,
            "final_q": r.final_q, "max_abs_dq": r.max_abs_dq,
            "limit_violations": r.limit_violations, "missed_commands": r.missed_commands,
            "safe_stops": r.safe_stops, "reflexes": r.reflexes,
        })
    });
    Ok([state, planner, mode, report])
}

/// A JSON value as text, strings without quotes.
fn txt(v: &Value) -> String {
    v.as_str().map_or_else(|| v.to_string(), str::to_string)
}

/// A JSON array of numbers as `[a, b, …]` with `decimals` decimals; other values as they are.
fn nums(v: &Value, decimals: usize) -> String {
    match v.as_array() {
        Some(a) if a.iter().all(Value::is_number) => {
            let items: Vec<String> = a
                .iter()
                .map(|x| format!("{:.decimals$}", x.as_f64().unwrap_or(f64::NAN)))
                .collect();
            format!("[{}]", items.join(", "))
        }
        _ => txt(v),
    }
}

/// A JSON number with `decimals` decimals; other values as they are.
fn num(v: &Value, decimals: usize) -> String {
    v.as_f64()
        .map_or_else(|| txt(v), |x| format!("{x:.decimals$}"))
}

fn print_text(ns: &str, state: &Value, planner: &Value, mode: &Value, report: &Value) {
    out!("namespace {ns}");
    match state {
        Value::Null => out!("state:      none (no bridge publishing)"),
        s => out!(
            "state:      tick {} t = {} s, robot {}, q = {} rad",
            s["tick"],
            num(&s["time"], 3),
            txt(&s["robot_mode"]),
            nums(&s["q"], 4)
        ),
    }
    match planner {
        Value::Null => out!("planner:    none"),
        p => {
            out!(
                "planner:    {} ({}) goal {} q_f = {} rad T_F = {} s, replans {}, failures {}, next slot {}",
                txt(&p["state"]),
                txt(&p["arm"]),
                p["goal_id"],
                nums(&p["goal_q"], 4),
                num(&p["t_f"], 3),
                p["replans"],
                p["failures"],
                p["next_slot_tick"]
            );
            if let Some(e) = p["last_error"].as_str().filter(|e| !e.is_empty()) {
                out!("            last error: {e}");
            }
        }
    }
    match mode {
        Value::Null => out!("mode:       no mode event"),
        m => out!(
            "mode:       {} since tick {} ({} switches)",
            txt(&m["mode"]),
            m["tick"],
            m["switches"]
        ),
    }
    match report {
        Value::Null => out!("run report: none"),
        r => out!(
            "run report: {} ticks, finished {}, limit violations {}, missed commands {}, safe stops {}",
            r["ticks"], r["finished"], r["limit_violations"], r["missed_commands"], r["safe_stops"]
        ),
    }
}
