//! `unstuck goal --qf Q --tf S [--namespace N] [--relative]`: send a goal to the running stack's
//! planner and print its answer (DESIGN §4). Exit 0 accepted, 2 rejected (or bad arguments),
//! 1 when no planner answers.

use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use unstuck_model::{LimitKind, Limits};
use unstuck_msgs::{GoalRequest, GoalStatus, StateMsg};
use unstuck_runtime::{Ipc, Topic};

use crate::args::parse_joints;

/// How long to wait for the planner's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// How long `--relative` waits for a state sample.
const STATE_TIMEOUT: Duration = Duration::from_secs(1);

/// Arguments of `unstuck goal`.
#[derive(Debug, clap::Args)]
pub struct GoalArgs {
    /// Goal joint positions: 7 comma-separated numbers (rad), inside the URDF limits.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    qf: String,
    /// Final time T_F (s), > 0: absolute stack time (the bridge's clock), or from now with
    /// `--relative`.
    #[arg(long, allow_hyphen_values = true, value_name = "S")]
    tf: f64,
    /// The stack's namespace.
    #[arg(long, value_name = "N", default_value = "unstuck")]
    namespace: String,
    /// T_F counts from the latest state's time instead of stack time 0.
    #[arg(long)]
    relative: bool,
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// A non-zero id that differs between calls.
fn fresh_id() -> u64 {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    (nanos ^ ((std::process::id() as u64) << 40)).max(1)
}

/// Runs `unstuck goal`.
pub fn run(args: &GoalArgs) -> ExitCode {
    let q_f = match parse_joints("--qf", &args.qf, &Limits::panda(), LimitKind::Position) {
        Ok(q) => q,
        Err(e) => return fail(2, e),
    };
    if !(args.tf.is_finite() && args.tf > 0.0) {
        return fail(
            2,
            format!("--tf: {} s must be a finite number > 0", args.tf),
        );
    }
    let ipc = match Ipc::new("unstuck-goal", &args.namespace) {
        Ok(i) => i,
        Err(e) => return fail(1, e),
    };
    let mut now = 0.0;
    if args.relative {
        match latest_state(&ipc) {
            Ok(Some(s)) => now = s.time,
            Ok(None) => eprintln!(
                "note: no state in namespace {}: --relative counts from stack time 0",
                args.namespace
            ),
            Err(e) => return fail(1, e),
        }
    }
    let request = GoalRequest {
        id: fresh_id(),
        q_f: std::array::from_fn(|i| q_f[i]),
        t_f: now + args.tf,
    };
    let client = match ipc.goal_client() {
        Ok(c) => c,
        Err(e) => return fail(1, e),
    };
    match client.request(&request, ANSWER_TIMEOUT) {
        Err(e) => fail(1, e),
        Ok(None) => fail(
            1,
            format!("no planner is running in namespace {}", args.namespace),
        ),
        Ok(Some(r)) => {
            match r.goal_status() {
                Ok(GoalStatus::Accepted) => {
                    out!(
                    "goal {} accepted: q_f = {:?} rad at T_F = {:.3} s (stack time now {:.3} s)",
                    request.id, request.q_f, request.t_f, r.now
                );
                    ExitCode::SUCCESS
                }
                Ok(GoalStatus::Rejected) => {
                    out!("goal {} rejected: {}", request.id, r.reason);
                    ExitCode::from(2)
                }
                Err(e) => fail(1, format!("bad answer from the planner: {e}")),
            }
        }
    }
}

/// The latest valid state, waiting up to [`STATE_TIMEOUT`].
fn latest_state(ipc: &Ipc) -> anyhow::Result<Option<StateMsg>> {
    let sub = ipc.subscriber::<StateMsg>(Topic::State)?;
    let deadline = Instant::now() + STATE_TIMEOUT;
    let mut latest = None;
    loop {
        while let Some(s) = sub.receive()? {
            if s.validate().is_ok() {
                latest = Some(s);
            }
        }
        if latest.is_some() || Instant::now() >= deadline {
            return Ok(latest);
        }
        sub.wait(Duration::from_millis(20))?;
    }
}
