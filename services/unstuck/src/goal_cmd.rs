//! `unstuck goal (--qf Q | --pose X,Y,Z,RZ,RY,RX) (--tf S | --at S) [--namespace N]`: send a
//! goal to the running stack's planner and print its answer (ARCHITECTURE §11.2). `--tf S`
//! reaches it S seconds from now (the latest state's time); `--at S` at stack time S. Exit 0
//! accepted, 2 rejected (or bad arguments, or an unreachable pose), 1 when no planner answers.
//!
//! `--pose` is a Cartesian goal (eq. 1): the flange pose in the base frame (m) and ZYX Euler
//! angles (rad, as `unstuck model` prints them), solved by the IK from the latest measured q
//! ([`crate::pose`]) and sent as the joint goal `--qf` would send.

use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use unstuck_model::{JointVec, LimitKind, Limits, Panda};
use unstuck_msgs::{GoalRequest, GoalStatus, StateMsg};
use unstuck_runtime::Ipc;

use crate::args::parse_joints;
use crate::pose::GoalPose;

/// How long to wait for the planner's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// How long `--tf` and `--pose` wait for a state sample.
const STATE_TIMEOUT: Duration = Duration::from_secs(1);

/// Arguments of `unstuck goal`.
#[derive(Debug, clap::Args)]
pub struct GoalArgs {
    /// Goal joint positions: 7 comma-separated numbers (rad), inside the URDF limits.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    qf: Option<String>,
    /// Goal end-effector pose instead of --qf: flange position x,y,z (m, base frame) and ZYX
    /// Euler angles rz,ry,rx (rad, R = Rz·Ry·Rx, as `unstuck model` prints them); solved by IK
    /// from the measured joint positions.
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,Z,RZ,RY,RX")]
    pose: Option<String>,
    /// Reach the goal S seconds from now (> 0; counted from the latest state's time).
    #[arg(
        long,
        allow_hyphen_values = true,
        value_name = "S",
        required_unless_present = "at",
        conflicts_with = "at"
    )]
    tf: Option<f64>,
    /// Reach the goal at stack time S instead (> 0, s on the bridge's clock).
    #[arg(long, allow_hyphen_values = true, value_name = "S")]
    at: Option<f64>,
    /// The stack's namespace.
    #[arg(long, value_name = "N", default_value = "unstuck")]
    namespace: String,
}

/// When the goal is to be reached.
#[derive(Debug, Clone, Copy)]
enum Deadline {
    /// S seconds from the latest state's time (`--tf`).
    In(f64),
    /// At stack time S (`--at`).
    At(f64),
}

impl Deadline {
    fn parse(tf: Option<f64>, at: Option<f64>) -> Result<Deadline, String> {
        let (flag, s, d) = match (tf, at) {
            (Some(s), _) => ("--tf", s, Deadline::In(s)),
            (None, Some(s)) => ("--at", s, Deadline::At(s)),
            (None, None) => return Err("give --tf S (from now) or --at S (stack time)".into()),
        };
        if s.is_finite() && s > 0.0 {
            Ok(d)
        } else {
            Err(format!("{flag}: {s} s must be a finite number > 0"))
        }
    }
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
    let target = match Target::parse(args.qf.as_deref(), args.pose.as_deref()) {
        Ok(t) => t,
        Err(e) => return fail(2, e),
    };
    let deadline = match Deadline::parse(args.tf, args.at) {
        Ok(d) => d,
        Err(e) => return fail(2, e),
    };
    let ipc = match Ipc::new("unstuck-goal", &args.namespace) {
        Ok(i) => i,
        Err(e) => return fail(1, e),
    };
    let state = if matches!(deadline, Deadline::In(_)) || matches!(target, Target::Pose(_)) {
        match latest_state(&ipc) {
            Ok(s) => s,
            Err(e) => return fail(1, e),
        }
    } else {
        None
    };
    let q_f = match target {
        Target::Joints(q) => q,
        Target::Pose(pose) => {
            let Some(s) = &state else {
                return fail(
                    1,
                    format!(
                        "no state in namespace {}: --pose solves from the measured joint \
                         positions (is the stack running?)",
                        args.namespace
                    ),
                );
            };
            match solve(&pose, &JointVec::from(s.q)) {
                Ok(q) => q,
                Err(e) => return fail(2, format!("{e:#}")),
            }
        }
    };
    // Without a state (a planner alone, no bridge yet) --tf counts from stack time 0; said
    // once a planner answers (with nothing running, the error says enough).
    let (t_f, counted_from_zero) = match (deadline, &state) {
        (Deadline::At(s), _) => (s, false),
        (Deadline::In(s), Some(st)) => (st.time + s, false),
        (Deadline::In(s), None) => (s, true),
    };
    let request = GoalRequest {
        id: fresh_id(),
        q_f: std::array::from_fn(|i| q_f[i]),
        t_f,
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
            if counted_from_zero {
                eprintln!(
                    "note: no state in namespace {}: --tf counted from stack time 0",
                    args.namespace
                );
            }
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

/// What the command line asked for.
#[derive(Debug, PartialEq)]
enum Target {
    Joints(JointVec),
    Pose(GoalPose),
}

impl Target {
    /// `--qf` or `--pose`, exactly one.
    fn parse(qf: Option<&str>, pose: Option<&str>) -> anyhow::Result<Self> {
        match (qf, pose) {
            (Some(t), None) => Ok(Target::Joints(parse_joints(
                "--qf",
                t,
                &Limits::panda(),
                LimitKind::Position,
            )?)),
            (None, Some(t)) => Ok(Target::Pose(GoalPose::parse_cli("--pose", t)?)),
            (Some(_), Some(_)) => anyhow::bail!(
                "--qf and --pose are both given; give exactly one: --qf Q (rad) or --pose \
                 X,Y,Z,RZ,RY,RX (m, rad)"
            ),
            (None, None) => anyhow::bail!(
                "no goal: give exactly one of --qf Q (rad) or --pose X,Y,Z,RZ,RY,RX (m, rad)"
            ),
        }
    }
}

/// The joint goal at `pose` from the measured `q`, printed with its IK residual.
fn solve(pose: &GoalPose, q: &JointVec) -> anyhow::Result<JointVec> {
    let panda = Panda::from_embedded()?;
    let s = pose.solve(&panda, q, "--pose")?;
    let q_f: Vec<String> = s.q.iter().map(|x| format!("{x:.4}")).collect();
    out!(
        "--pose {pose}: q_f = [{}] rad (IK from the measured q, residual {:.1e} mm, {:.1e} deg)",
        q_f.join(", "),
        s.position_error * 1e3,
        s.orientation_error.to_degrees()
    );
    Ok(s.q)
}

/// The latest valid state, waiting up to [`STATE_TIMEOUT`].
fn latest_state(ipc: &Ipc) -> anyhow::Result<Option<StateMsg>> {
    let sub = ipc.subscriber::<StateMsg>()?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tf_counts_from_now_and_at_is_stack_time() {
        assert!(matches!(Deadline::parse(Some(3.0), None), Ok(Deadline::In(s)) if s == 3.0));
        assert!(matches!(Deadline::parse(None, Some(7.5)), Ok(Deadline::At(s)) if s == 7.5));
        assert_eq!(
            Deadline::parse(Some(0.0), None).unwrap_err(),
            "--tf: 0 s must be a finite number > 0"
        );
        assert_eq!(
            Deadline::parse(None, Some(f64::NAN)).unwrap_err(),
            "--at: NaN s must be a finite number > 0"
        );
    }

    #[test]
    fn exactly_one_of_qf_and_pose() {
        let err = |qf, pose| Target::parse(qf, pose).unwrap_err().to_string();
        let q = "0,-0.79,0,-2.36,0,1.57,0";
        assert!(err(Some(q), Some("0.3,0,0.5,0,0,3")).starts_with("--qf and --pose are both"));
        assert!(err(None, None).starts_with("no goal: give exactly one of --qf"));
        assert!(err(None, Some("0.3,0,0.5,0,0")).starts_with("--pose: expected 6"));
        assert!(err(None, Some("0.3,0,inf,0,0,3")).starts_with("--pose: entry 3 is inf"));
        assert!(matches!(
            Target::parse(Some(q), None),
            Ok(Target::Joints(_))
        ));
        let Ok(Target::Pose(p)) = Target::parse(None, Some("0.3,0,0.5,0,0,3")) else {
            panic!("a pose")
        };
        // What the IK makes of it from the eq. (22) start, as `unstuck goal --pose` sends it.
        let panda = Panda::from_embedded().expect("model");
        let s = p
            .solve(&panda, &JointVec::from(crate::scenario::EQ22_Q0), "--pose")
            .expect("reachable");
        let e = unstuck_model::pose_error(&p.isometry(), &panda.ee_pose(&s.q));
        assert!(e.norm() < 2e-6, "{e}");
    }
}
