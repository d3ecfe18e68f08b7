//! `unstuck goal (--qf Q | --pose X,Y,Z,RZ,RY,RX) (--tf S | --at S) [--namespace N]`: send a
//! goal to the running stack's planner and print its answer (ARCHITECTURE §11.2). `--tf S`
//! reaches it S seconds from now (the latest state's time); `--at S` at stack time S. Exit 0
//! accepted, 2 rejected (or bad arguments, or an unreachable pose), 1 when no planner answers.
//!
//! `--pose` is a Cartesian goal (eq. 1): the flange pose in the base frame (m) and ZYX Euler
//! angles (rad, as `unstuck model` prints them), solved by the IK from the latest measured q
//! ([`crate::pose`]) and sent as the joint goal `--qf` would send.
//!
//! Both are for the running stack's arm, which its planner's status names (`arm`): `--qf` is
//! checked against that arm's joint limits, `--pose` solved with its kinematics.

use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use unstuck_model::{Arm, ArmModel, JointVec, LimitKind, Limits, NJ};
use unstuck_msgs::{GoalRequest, GoalStatus, PlannerStatus, StateMsg};
use unstuck_runtime::Ipc;

use crate::args::parse_vec;
use crate::pose::GoalPose;

/// How long to wait for the planner's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// How long `--tf` and `--pose` wait for a state sample.
const STATE_TIMEOUT: Duration = Duration::from_secs(1);
/// How long to wait for the planner's status (the arm): an idle planner sends it every 2 s.
const ARM_TIMEOUT: Duration = Duration::from_millis(2500);

/// Arguments of `unstuck goal`.
#[derive(Debug, clap::Args)]
pub struct GoalArgs {
    /// Goal joint positions: 7 comma-separated numbers (rad), inside the running arm's joint
    /// limits.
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
    let arm = match running_arm(&ipc) {
        Ok(Some(a)) => a,
        Ok(None) => {
            return fail(
                1,
                format!("no planner is running in namespace {}", args.namespace),
            )
        }
        Err(e) => return fail(1, format!("{e:#}")),
    };
    let model = match ArmModel::new(arm) {
        Ok(m) => m,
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
        Target::Joints(q) => match check_joints(&q, &model) {
            Ok(q) => q,
            Err(e) => return fail(2, format!("{e:#}")),
        },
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
            match solve(&pose, &model, &JointVec::from(s.q)) {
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

/// What the command line asked for (checked against the arm's limits once the arm is known).
#[derive(Debug, PartialEq)]
enum Target {
    Joints(JointVec),
    Pose(GoalPose),
}

impl Target {
    /// `--qf` or `--pose`, exactly one.
    fn parse(qf: Option<&str>, pose: Option<&str>) -> anyhow::Result<Self> {
        match (qf, pose) {
            (Some(t), None) => {
                let q = JointVec::from(parse_vec::<NJ>("--qf", t, LimitKind::Position.unit())?);
                // Outside the joint limits of every arm: wrong whichever stack runs.
                let refused: Vec<_> = Arm::ALL
                    .into_iter()
                    .filter_map(|a| Limits::for_arm(a).check(LimitKind::Position, &q, 0.0).err())
                    .collect();
                if refused.len() == Arm::ALL.len() {
                    anyhow::bail!(
                        "--qf: {} (outside the joint limits of every arm)",
                        refused[0]
                    );
                }
                Ok(Target::Joints(q))
            }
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

/// `--qf` inside the joint limits of the running arm (`model`'s).
fn check_joints(q: &JointVec, model: &ArmModel) -> anyhow::Result<JointVec> {
    model
        .limits()
        .check(LimitKind::Position, q, 0.0)
        .map_err(|e| anyhow::anyhow!("--qf: {e} (the running stack's arm, {})", model.arm()))?;
    Ok(*q)
}

/// The joint goal at `pose` from the measured `q` by `model`'s IK, printed with its residual.
fn solve(pose: &GoalPose, model: &ArmModel, q: &JointVec) -> anyhow::Result<JointVec> {
    let s = pose.solve(model, q, "--pose")?;
    let q_f: Vec<String> = s.q.iter().map(|x| format!("{x:.4}")).collect();
    out!(
        "--pose {pose}: q_f = [{}] rad ({} IK from the measured q, residual {:.1e} mm, {:.1e} \
         deg)",
        q_f.join(", "),
        model.arm(),
        s.position_error * 1e3,
        s.orientation_error.to_degrees()
    );
    Ok(s.q)
}

/// The arm a planner status names.
pub fn status_arm(s: &PlannerStatus) -> anyhow::Result<Arm> {
    let code = s.arm_code()?;
    u16::try_from(code)
        .ok()
        .and_then(Arm::from_fci_version)
        .ok_or_else(|| anyhow::anyhow!("planner_status.arm: {code} names no arm this CLI knows"))
}

/// The running stack's arm, from its planner's status (waiting up to [`ARM_TIMEOUT`]); none
/// when no planner publishes.
pub(crate) fn running_arm(ipc: &Ipc) -> anyhow::Result<Option<Arm>> {
    let sub = ipc.subscriber::<PlannerStatus>()?;
    let deadline = Instant::now() + ARM_TIMEOUT;
    loop {
        let mut latest = None;
        while let Some(s) = sub.receive()? {
            latest = Some(s);
        }
        if let Some(s) = latest {
            return status_arm(&s).map(Some);
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
        sub.wait(Duration::from_millis(20))?;
    }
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
    fn qf_is_checked_against_the_running_arms_limits() {
        let (p, f) = (
            ArmModel::panda().expect("model"),
            ArmModel::fr3().expect("model"),
        );
        // Joint 6 at 4.0 rad: an FR3 reaches it, a Panda does not.
        let Ok(Target::Joints(q)) = Target::parse(Some("0,-0.79,0,-2.36,0,4.0,0"), None) else {
            panic!("within some arm's limits")
        };
        assert_eq!(check_joints(&q, &f).expect("an FR3's"), q);
        let e = check_joints(&q, &p).unwrap_err().to_string();
        assert!(
            e.starts_with("--qf: joint 6 q = 4 rad is outside [-0.0175")
                && e.ends_with("(the running stack's arm, panda)"),
            "{e}"
        );
        // Outside every arm's limits: refused before any stack is asked.
        let e = Target::parse(Some("0,0,0,1,0,1,0"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--qf: joint 4 q = 1 rad is outside")
                && e.ends_with("(outside the joint limits of every arm)"),
            "{e}"
        );
    }

    #[test]
    fn a_pose_is_solved_with_the_running_arms_kinematics() {
        // The FR3's flange pose at a configuration, solved back from eq. (22)'s start with
        // the FR3's IK: forward kinematics of the answer is the pose, within the FR3's limits.
        let f = ArmModel::fr3().expect("model");
        let q = JointVec::from([0.4, -0.3, 0.2, -2.1, 0.1, 2.2, 0.5]);
        let ee = f.ee_pose(&q);
        let r = unstuck_model::euler_zyx(&ee.rotation);
        let t = ee.translation.vector;
        let pose = GoalPose::new("--pose", [t.x, t.y, t.z, r[0], r[1], r[2]]).expect("in range");
        let q_f = solve(&pose, &f, &JointVec::from(crate::scenario::EQ22_Q0)).expect("reachable");
        let e = unstuck_model::pose_error(&pose.isometry(), &f.ee_pose(&q_f));
        assert!(e.norm() < 2e-6, "{e}");
        assert!(check_joints(&q_f, &f).is_ok());
    }

    #[test]
    fn the_arm_is_the_planner_status_s() {
        let status = |arm| unstuck_testkit::build::planner_status(0).arm(arm).build();
        assert_eq!(
            status_arm(&status(unstuck_msgs::ARM_PANDA)).unwrap(),
            Arm::Panda
        );
        assert_eq!(
            status_arm(&status(unstuck_msgs::ARM_FR3)).unwrap(),
            Arm::Fr3
        );
        let e = status_arm(&status(0)).unwrap_err().to_string();
        assert!(
            e.contains("arm") && e.contains("0 is neither 5 (Panda) nor 10 (FR3)"),
            "{e}"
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
        let panda = ArmModel::panda().expect("model");
        let s = p
            .solve(&panda, &JointVec::from(crate::scenario::EQ22_Q0), "--pose")
            .expect("reachable");
        let e = unstuck_model::pose_error(&p.isometry(), &panda.ee_pose(&s.q));
        assert!(e.norm() < 2e-6, "{e}");
    }
}
