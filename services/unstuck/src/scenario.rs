//! Scenario files (ARCHITECTURE §12): a TOML file per experiment; the shipped ones are embedded and
//! found by name. Every field but the goal (`goal`, or `goal_pose`) and `tf` is optional; unknown
//! fields are an error, and every value is checked against its accepted range with a message that
//! names the field.
//!
//! The goal is either `goal`, a joint configuration (rad), or `goal_pose`, an end-effector pose:
//! `goal_pose = [x, y, z, rz, ry, rx]` or `goal_pose = { position = [x, y, z], euler_zyx = [rz,
//! ry, rx] }`, the flange position in the base frame (m) and its ZYX Euler angles (rad), R =
//! Rz(rz)·Ry(ry)·Rx(rx), the same angles `unstuck model` prints. A `goal_pose` becomes `goal`
//! by the run's arm's IK (eq. 1) started from `q0`: of the redundant configurations at that pose,
//! the one the iteration reaches from `q0`, close to the start, pulled away from the joint limits
//! ([`crate::pose`]). Exactly one of the two is given; a pose the IK does not reach within the
//! joint limits is refused with the residual.
//!
//! A sequence of goals (ARCHITECTURE §12) is `[[goals]]` tables, each with `goal` or `goal_pose`
//! and its `tf`: the goals are played one after the other, goal k sent when goal k−1's T_F is
//! reached, and each `tf` is the **duration** of its motion, from the previous goal's T_F (the
//! first goal's from stack time 0), so goal k's T_F, the absolute stack time the planner is given
//! (`GoalRequest.t_f`), is the sum of the first k `tf`s ([`Scenario::goal_list`]). A top-level
//! `goal`/`goal_pose` with `tf` is the first goal and `[[goals]]` the ones after it; without a
//! top-level goal the first `[[goals]]` entry is the first goal (the form a taught scenario has,
//! [`crate::teach`]). A `goal_pose` in `[[goals]]` is solved from the previous goal's
//! configuration: the configuration at that pose nearest where the arm will be.
//!
//! Scenarios are read for one arm ([`ArmModel`]): `q0` and `goal` are checked against its joint
//! limits, `goal_pose` is solved with its kinematics. `q0` is optional: the simulator starts
//! from eq. (22)'s configuration without it, a robot from where the arm is; on a robot a given
//! `q0` must be where the arm is ([`check_start`]) and the goal pose is solved again from the
//! measured configuration ([`Scenario::start_from`]).

use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use unstuck_model::{ArmModel, JointVec, LimitKind, NJ};
use unstuck_planner::GoalUpdate;
use unstuck_runtime::config::toml_error;
use unstuck_runtime::ClockSetting;
use unstuck_shaper::NullspaceProfile;
use unstuck_sim::{Guide, Push, SimConfig};

use crate::launch::Role;
use crate::pose::GoalPose;

/// A fault the launcher injects at a stack time: SIGKILL a process (`kill`), optionally
/// starting it again, or stall it (`stop`: SIGSTOP, then SIGCONT `stop_for` s of wall time
/// later — the stack's time stands still while the bridge is stopped).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Stack time (s) at which the fault starts.
    pub at: f64,
    /// The process to kill (any of the stack's, [`Role::STACK`]).
    #[serde(default)]
    pub kill: Option<String>,
    /// With `kill`: start it again this long after (s, stack time); never, when absent.
    #[serde(default)]
    pub restart_after: Option<f64>,
    /// The process to stall (any of the stack's, [`Role::STACK`]).
    #[serde(default)]
    pub stop: Option<String>,
    /// With `stop`: how long it stays stopped (s, wall time).
    #[serde(default)]
    pub stop_for: Option<f64>,
}

impl Fault {
    /// The process it hits.
    pub fn process(&self) -> &str {
        self.kill.as_deref().or(self.stop.as_deref()).unwrap_or("")
    }
}

/// The paper's eq. (22) start configuration.
pub const EQ22_Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

/// The scenarios that ship with unstuck, by name.
pub const EMBEDDED: &[(&str, &str)] = &[
    (
        "exp3-joint3-still",
        include_str!("../scenarios/exp3-joint3-still.toml"),
    ),
    (
        "exp3-no-nullspace",
        include_str!("../scenarios/exp3-no-nullspace.toml"),
    ),
    (
        "exp2-open-loop",
        include_str!("../scenarios/exp2-open-loop.toml"),
    ),
    (
        "exp2-open-loop-no-nullspace",
        include_str!("../scenarios/exp2-open-loop-no-nullspace.toml"),
    ),
    (
        "exp1-nullspace-only",
        include_str!("../scenarios/exp1-nullspace-only.toml"),
    ),
    (
        "push-during-motion",
        include_str!("../scenarios/push-during-motion.toml"),
    ),
    (
        "fault-shaper-kill",
        include_str!("../scenarios/fault-shaper-kill.toml"),
    ),
    ("bench-60s", include_str!("../scenarios/bench-60s.toml")),
    ("slow-25s", include_str!("../scenarios/slow-25s.toml")),
    ("slow-30s", include_str!("../scenarios/slow-30s.toml")),
    ("hold-pose", include_str!("../scenarios/hold-pose.toml")),
    ("reach-3s", include_str!("../scenarios/reach-3s.toml")),
    ("reach-pose", include_str!("../scenarios/reach-pose.toml")),
    ("soak", include_str!("../scenarios/soak.toml")),
    (
        "exp4-leadthrough",
        include_str!("../scenarios/exp4-leadthrough.toml"),
    ),
    (
        "leadthrough-gentle",
        include_str!("../scenarios/leadthrough-gentle.toml"),
    ),
    (
        "leadthrough-pause",
        include_str!("../scenarios/leadthrough-pause.toml"),
    ),
    ("teach-demo", include_str!("../scenarios/teach-demo.toml")),
];

/// A scenario's text, found by name or path but not yet read for an arm: a run finds it before
/// it knows the arm (a robot's is probed), and reads it once it does.
#[derive(Debug, Clone)]
pub struct ScenarioText {
    text: String,
    /// Where it is from, for messages: `embedded scenario NAME` or `scenario PATH`.
    origin: String,
}

impl ScenarioText {
    /// A shipped scenario by name, or a file.
    pub fn find(name_or_path: &str) -> Result<Self> {
        if let Some((_, text)) = EMBEDDED.iter().find(|(n, _)| *n == name_or_path) {
            return Ok(ScenarioText {
                text: (*text).to_string(),
                origin: format!("embedded scenario {name_or_path}"),
            });
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<&str> = EMBEDDED.iter().map(|(n, _)| *n).collect();
            bail!(
                "--scenario: '{name_or_path}' is neither a shipped scenario ({}) nor a file",
                names.join(", ")
            );
        }
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--scenario {}", path.display()))?;
        Ok(ScenarioText {
            text,
            origin: format!("scenario {}", path.display()),
        })
    }

    /// The scenario, read for the arm of `model` ([`Scenario::parse`]).
    pub fn parse(&self, model: &ArmModel) -> Result<Scenario> {
        Scenario::parse(&self.text, model).with_context(|| self.origin.clone())
    }
}

/// The scenario `unstuck run` runs with no arguments.
pub const DEFAULT_SCENARIO: &str = "exp3-joint3-still";

/// How the planner estimates the initial state of each replan (ARCHITECTURE §4.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LoopMode {
    /// Measured joint positions carried to the deployment time (the paper's closed loop).
    Closed,
    /// The plan in force evaluated at the deployment time (the paper's open loop).
    Open,
}

/// One goal of a sequence after the first (`[[goals]]`, ARCHITECTURE §12).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeqGoal {
    /// Goal configuration (rad): as given, or solved from `goal_pose` from the previous goal's.
    pub goal: [f64; NJ],
    /// The goal as an end-effector pose, when the file gave one. Not rendered (as
    /// [`Scenario::goal_pose`]).
    #[serde(skip)]
    pub goal_pose: Option<GoalPose>,
    /// The motion's duration (s): its T_F is the previous goal's plus this.
    pub tf: f64,
}

/// Shortest accepted `tf` of a goal after the first (s): it is sent when the previous goal's
/// T_F is reached, and the planner refuses a T_F closer than its delay and `min_remaining`
/// (§4.7); a motion to a taught waypoint takes longer anyway.
pub const MIN_SEQ_TF: f64 = 0.5;

/// One scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name shown in summaries.
    #[serde(default = "default_name")]
    pub name: String,
    /// Start configuration (rad); none: eq. (22)'s in the simulator ([`EQ22_Q0`]), where the
    /// arm is on a robot. Use [`Scenario::start`] for the configuration a run starts from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q0: Option<[f64; NJ]>,
    /// Goal configuration (rad): as given, or solved from `goal_pose` ([`Scenario::parse`]
    /// requires exactly one of the two).
    #[serde(default)]
    pub goal: [f64; NJ],
    /// The goal as an end-effector pose, when the file gave one; `goal` is its IK solution from
    /// `q0`. Not rendered: a rendered scenario gives the solved `goal`, which runs the same.
    #[serde(skip)]
    pub goal_pose: Option<GoalPose>,
    /// Fixed final time T_F (s) of the first goal.
    pub tf: f64,
    /// The goals after the first, `[[goals]]` (read by [`Scenario::parse`], not by serde: each
    /// entry's fields are checked by name, `goals[2].tf`).
    #[serde(default, skip_deserializing, skip_serializing_if = "Vec::is_empty")]
    pub goals: Vec<SeqGoal>,
    /// The file index of `goals[0]`: 1 when the file's first `[[goals]]` entry is the first
    /// goal (no top-level goal), else 0; for messages only.
    #[serde(skip)]
    goals_offset: usize,
    /// The run starts in admittance, latched: the launcher requests it (`mode_request`) before
    /// the clock starts, so a person leads the arm from tick 0 and the planner stays suspended
    /// (§4.7, §6.1). For teaching (`unstuck run --teach`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub admittance: bool,
    /// Stack times (s) at which the simulated person marks a waypoint, increasing, within the
    /// run: what `unstuck mark` does on a running stack, for `unstuck run --teach`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub marks: Vec<f64>,
    /// Closed or open loop replanning.
    #[serde(default = "default_loop", rename = "loop")]
    pub loop_mode: LoopMode,
    /// Add null-space motion.
    #[serde(default = "default_true")]
    pub nullspace: bool,
    /// Amplitude α of eq. (18) (rad/s).
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// Period of the null-space scaling sine of eq. (18) (s); default T_F.
    #[serde(default)]
    pub nullspace_sine_period: Option<f64>,
    /// How the null-space vector is scaled over the motion: `"sustained"` (default, keeps
    /// every movable joint moving) or `"paper"` (eq. 18's sine).
    #[serde(default)]
    pub nullspace_profile: NullspaceProfile,
    /// What a closed-loop replan does with the goal: `"self-motion"` (default, the goal follows
    /// the null-space displacement along its pose's self-motion manifold) or `"fixed"` (the
    /// paper: the MPC undoes the displacement).
    #[serde(default)]
    pub goal_update: GoalUpdate,
    /// Sampling period of the null-space vector (s), a whole number of 1 ms ticks.
    #[serde(default = "default_ns_period")]
    pub nullspace_period: f64,
    /// Seed of every random source.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How long to run after T_F (s), to see the arm settle.
    #[serde(default = "default_settle")]
    pub settle: f64,
    /// Operator pushes on the end effector, `[[pushes]]` tables (see `unstuck_sim::Push`).
    #[serde(default)]
    pub pushes: Vec<Push>,
    /// Operator hands guiding the end effector (lead-through), `[[guides]]` tables (see
    /// `unstuck_sim::Guide`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub guides: Vec<Guide>,
    /// Clock mode this scenario is meant for (`unstuck run --clock` overrides it).
    #[serde(default)]
    pub clock: Option<ClockSetting>,
    /// Faults to inject, `[[faults]]` tables.
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// The run is `completed` only when the end effector is within this distance of the goal
    /// pose at T_F (mm).
    #[serde(default = "default_tolerance_mm")]
    pub goal_tolerance_mm: f64,
    /// … and within this rotation of it (deg).
    #[serde(default = "default_tolerance_deg")]
    pub goal_tolerance_deg: f64,
    /// A soak: random goals, pushes and faults after `goal` for a given stack time
    /// ([`crate::soak`]).
    #[serde(default)]
    pub soak: Option<crate::soak::Soak>,
}

/// Default `goal_tolerance_mm`: the shipped closed-loop scenarios end 0.1–0.3 mm from the goal.
pub const DEFAULT_TOLERANCE_MM: f64 = 1.0;
/// Default `goal_tolerance_deg`: they end 0.1–0.2° from it.
pub const DEFAULT_TOLERANCE_DEG: f64 = 0.5;

fn default_tolerance_mm() -> f64 {
    DEFAULT_TOLERANCE_MM
}
fn default_tolerance_deg() -> f64 {
    DEFAULT_TOLERANCE_DEG
}

fn default_name() -> String {
    "unnamed".into()
}
fn default_loop() -> LoopMode {
    LoopMode::Closed
}
fn default_true() -> bool {
    true
}
fn default_alpha() -> f64 {
    0.5
}
fn default_ns_period() -> f64 {
    0.001
}
fn default_seed() -> u64 {
    1
}
fn default_settle() -> f64 {
    0.5
}

/// Largest accepted null-space amplitude α (rad/s).
pub const MAX_ALPHA: f64 = 5.0;

/// Longest accepted T_F (s).
pub const MAX_TF: f64 = 600.0;

/// How far (rad) a robot's measured joint position may be from a scenario's `q0` for the run to
/// start ([`check_start`]).
pub const START_TOLERANCE: f64 = 0.05;

/// Checks a scenario's `q0` against the configuration the robot measured before the run: every
/// joint within [`START_TOLERANCE`]; else one line naming each joint beyond it with both values.
pub fn check_start(q0: &[f64; NJ], measured: &[f64; NJ]) -> Result<()> {
    let off: Vec<String> = (0..NJ)
        .filter(|&i| !((q0[i] - measured[i]).abs() <= START_TOLERANCE))
        .map(|i| {
            format!(
                "joint {} q0 = {:.4} rad, measured {:.4} rad",
                i + 1,
                q0[i],
                measured[i]
            )
        })
        .collect();
    if !off.is_empty() {
        bail!(
            "q0: the arm is not where the scenario starts (beyond {START_TOLERANCE} rad): {}; \
             move the arm to q0, or leave q0 out of the scenario to start from where the arm is",
            off.join("; ")
        );
    }
    Ok(())
}

/// Reads `[[goals]]`: an array of tables, each with exactly one of `goal` and `goal_pose`, and
/// `tf`; every error names the entry and its field (`goals[2].tf`). Poses are solved later, from
/// the goal before ([`Scenario::parse`]).
fn read_goals(v: &toml::Value) -> Result<Vec<SeqGoal>> {
    let Some(items) = v.as_array() else {
        bail!("goals: expected [[goals]] tables (goal or goal_pose, and tf), got {v}");
    };
    if items.is_empty() {
        bail!("goals: an empty sequence; give at least one [[goals]] table or leave goals out");
    }
    items
        .iter()
        .enumerate()
        .map(|(i, item)| {
            let Some(t) = item.as_table() else {
                bail!("goals[{i}]: expected a table (goal or goal_pose, and tf), got {item}");
            };
            if let Some(k) = t
                .keys()
                .find(|k| !["goal", "goal_pose", "tf"].contains(&k.as_str()))
            {
                bail!("goals[{i}]: unknown field `{k}`, expected `goal`, `goal_pose` or `tf`");
            }
            let tf = match t.get("tf") {
                Some(toml::Value::Float(f)) => *f,
                Some(toml::Value::Integer(n)) => *n as f64,
                Some(other) => bail!("goals[{i}].tf: {other} is not a number (s)"),
                None => bail!("goals[{i}]: missing field `tf` (the motion's duration, s)"),
            };
            let (goal, goal_pose) = match (t.get("goal"), t.get("goal_pose")) {
                (Some(g), None) => {
                    let goal = <[f64; NJ]>::deserialize(g.clone()).map_err(|e| {
                        anyhow::anyhow!("goals[{i}].goal: {} (7 joint positions, rad)", e.message())
                    })?;
                    (goal, None)
                }
                (None, Some(p)) => (
                    [0.0; NJ],
                    Some(GoalPose::from_toml(&format!("goals[{i}].goal_pose"), p)?),
                ),
                (Some(_), Some(_)) => {
                    bail!("goals[{i}]: goal and goal_pose are both given; give exactly one")
                }
                (None, None) => bail!(
                    "goals[{i}]: no goal: give exactly one of goal (joint positions, rad) or \
                     goal_pose (end-effector pose, m and ZYX rad)"
                ),
            };
            Ok(SeqGoal {
                goal,
                goal_pose,
                tf,
            })
        })
        .collect()
}

impl Scenario {
    /// Parses scenario TOML for the arm of `model` and checks every field. An error says where:
    /// the line of a TOML syntax error, the field a value does not fit, the field out of its
    /// range. A `goal_pose` is solved for `goal` here, with `model`, from [`Scenario::start`].
    pub fn parse(text: &str, model: &ArmModel) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", toml_error(&e, Some(text))))?;
        let mut goals = match table.remove("goals") {
            Some(v) => read_goals(&v)?,
            None => vec![],
        };
        let mut goals_offset = 0;
        if !goals.is_empty() && !table.contains_key("goal") && !table.contains_key("goal_pose") {
            // The first `[[goals]]` entry is the first goal.
            if table.contains_key("tf") {
                bail!(
                    "tf: with [[goals]] and no top-level goal every goal has its own tf \
                     (goals[0].tf, …); leave the top-level tf out"
                );
            }
            let first = goals.remove(0);
            goals_offset = 1;
            table.insert("tf".into(), toml::Value::Float(first.tf));
            match first.goal_pose {
                Some(p) => {
                    let v = p.position.iter().chain(&p.euler_zyx);
                    table.insert(
                        "goal_pose".into(),
                        toml::Value::Array(v.map(|x| toml::Value::Float(*x)).collect()),
                    );
                }
                None => {
                    let v = first.goal.iter().map(|x| toml::Value::Float(*x));
                    table.insert("goal".into(), toml::Value::Array(v.collect()));
                }
            }
        }
        let pose = match (table.contains_key("goal"), table.remove("goal_pose")) {
            (true, None) => None,
            (false, Some(v)) => Some(GoalPose::from_toml("goal_pose", &v)?),
            (true, Some(_)) => bail!(
                "goal and goal_pose are both given; give exactly one: goal (joint positions, \
                 rad) or goal_pose (end-effector pose, m and ZYX rad)"
            ),
            (false, None) => bail!(
                "no goal: give exactly one of goal (joint positions, rad) or goal_pose \
                 (end-effector pose, m and ZYX rad), with tf, or a sequence of [[goals]]"
            ),
        };
        let mut s = Scenario::deserialize(toml::Value::Table(table))
            .map_err(|e| anyhow::anyhow!("{}", toml_error(&e, None)))?;
        s.goals = goals;
        s.goals_offset = goals_offset;
        s.goal_pose = pose;
        s.solve_goal_pose(model)?;
        s.validate(model)?;
        Ok(s)
    }

    /// The configuration the run starts from: `q0`, else eq. (22)'s.
    pub fn start(&self) -> [f64; NJ] {
        self.q0.unwrap_or(EQ22_Q0)
    }

    /// The run starts where a robot measured the arm (`measured`, rad): a given `q0` must be
    /// there ([`check_start`]); `q0` becomes the measured configuration, and a `goal_pose` is
    /// solved again from it (the configuration at the pose nearest where the arm is).
    pub fn start_from(&mut self, measured: &[f64; NJ], model: &ArmModel) -> Result<()> {
        if let Some(q0) = &self.q0 {
            check_start(q0, measured)?;
        }
        model
            .limits()
            .check(LimitKind::Position, &JointVec::from(*measured), 0.0)
            .map_err(|e| anyhow::anyhow!("the measured configuration: {e}"))?;
        self.q0 = Some(*measured);
        self.solve_goal_pose(model)?;
        self.validate(model)
    }

    /// `goal` from `goal_pose` (if given) by `model`'s IK from [`Scenario::start`], and each
    /// `[[goals]]` pose from the goal before it.
    fn solve_goal_pose(&mut self, model: &ArmModel) -> Result<()> {
        let any_pose = self.goal_pose.is_some() || self.goals.iter().any(|g| g.goal_pose.is_some());
        if !any_pose {
            return Ok(());
        }
        let q0 = JointVec::from(self.start());
        model
            .limits()
            .check(LimitKind::Position, &q0, 0.0)
            .map_err(|e| anyhow::anyhow!("q0: {e}"))?;
        if let Some(pose) = self.goal_pose {
            let field = if self.goals_offset == 1 {
                "goals[0].goal_pose"
            } else {
                "goal_pose"
            };
            self.goal = pose.solve(model, &q0, field)?.q.into();
        }
        let mut previous = self.goal;
        for (j, g) in self.goals.iter_mut().enumerate() {
            if let Some(pose) = g.goal_pose {
                // The previous goal must be a configuration the IK can start from.
                let seed = JointVec::from(previous);
                model
                    .limits()
                    .check(LimitKind::Position, &seed, 0.0)
                    .map_err(|e| {
                        anyhow::anyhow!("the goal before goals[{}]: {e}", j + self.goals_offset)
                    })?;
                let field = format!("goals[{}].goal_pose", j + self.goals_offset);
                g.goal = pose.solve(model, &seed, &field)?.q.into();
            }
            previous = g.goal;
        }
        Ok(())
    }

    /// Every goal of the run in order: (id, q_f, T_F as absolute stack time, s). Goal 1 is the
    /// scenario's `goal` at `tf`; goal k + 1 is `goals[k − 1]` at the previous T_F plus its `tf`.
    pub fn goal_list(&self) -> Vec<(u64, [f64; NJ], f64)> {
        let mut t = self.tf;
        let mut list = vec![(1, self.goal, t)];
        for (k, g) in self.goals.iter().enumerate() {
            t += g.tf;
            list.push((k as u64 + 2, g.goal, t));
        }
        list
    }

    /// The goals after the first as the launcher sends them: goal k at goal k−1's T_F (the
    /// soak's schedule, [`crate::soak::SoakGoal`], so that one loop sends both).
    pub fn next_goals(&self) -> Vec<crate::soak::SoakGoal> {
        self.goal_list()
            .windows(2)
            .map(|w| crate::soak::SoakGoal {
                id: w[1].0,
                send_at: w[0].2,
                q_f: w[1].1,
                t_f: w[1].2,
            })
            .collect()
    }

    /// The last goal's T_F (s, stack time): where the sequence ends.
    pub fn last_tf(&self) -> f64 {
        self.tf + self.goals.iter().map(|g| g.tf).sum::<f64>()
    }

    /// Finds a scenario by embedded name, or reads it from a file, for the arm of `model`.
    pub fn load(name_or_path: &str, model: &ArmModel) -> Result<Self> {
        ScenarioText::find(name_or_path)?.parse(model)
    }

    /// Checks every value against its accepted range (`q0` and `goal` against `model`'s joint
    /// limits).
    pub fn validate(&self, model: &ArmModel) -> Result<()> {
        let limits = model.limits();
        let q = |field: &str, v: &[f64; NJ]| -> Result<()> {
            limits
                .check(LimitKind::Position, &JointVec::from(*v), 0.0)
                .map_err(|e| anyhow::anyhow!("{field}: {e}"))
        };
        if let Some(q0) = &self.q0 {
            q("q0", q0)?;
        }
        let (goal, tf) = if self.goals_offset == 1 {
            ("goals[0].goal", "goals[0].tf")
        } else {
            ("goal", "tf")
        };
        q(goal, &self.goal)?;
        if !(self.tf > 0.0 && self.tf <= MAX_TF) {
            bail!("{tf} = {} s is outside (0, {MAX_TF}] s", self.tf);
        }
        for (j, g) in self.goals.iter().enumerate() {
            let i = j + self.goals_offset;
            q(&format!("goals[{i}].goal"), &g.goal)?;
            if !(g.tf >= MIN_SEQ_TF && g.tf <= MAX_TF) {
                bail!(
                    "goals[{i}].tf = {} s is outside [{MIN_SEQ_TF}, {MAX_TF}] s (the motion's \
                     duration from the previous goal's T_F)",
                    g.tf
                );
            }
        }
        let mut previous_mark = 0.0;
        for (i, &t) in self.marks.iter().enumerate() {
            if !(t >= previous_mark && t <= self.duration()) {
                bail!(
                    "marks[{i}] = {t} s is outside [{previous_mark}, {}] s (stack times, \
                     increasing, within the run)",
                    self.duration()
                );
            }
            previous_mark = t;
        }
        // α scales a unit vector whose components are each below 1 in magnitude (the paper's
        // Experiment 1 uses α = 3); the supervisor's gate keeps every command in the limits.
        if !(self.alpha >= 0.0 && self.alpha <= MAX_ALPHA) {
            bail!(
                "alpha = {} rad/s is outside [0, {MAX_ALPHA}] rad/s",
                self.alpha
            );
        }
        if let Some(p) = self.nullspace_sine_period {
            if !(p > 0.0 && p <= MAX_TF) {
                bail!("nullspace_sine_period = {p} s is outside (0, {MAX_TF}] s");
            }
        }
        let ticks = self.nullspace_period / 1e-3;
        if !(self.nullspace_period >= 1e-3
            && self.nullspace_period <= 1.0
            && (ticks - ticks.round()).abs() < 1e-9)
        {
            bail!(
                "nullspace_period = {} s must be a whole number of 1 ms ticks in [0.001, 1] s",
                self.nullspace_period
            );
        }
        if !(self.settle >= 0.0 && self.settle <= 60.0) {
            bail!("settle = {} s is outside [0, 60] s", self.settle);
        }
        if !(self.goal_tolerance_mm > 0.0 && self.goal_tolerance_mm <= 1000.0) {
            bail!(
                "goal_tolerance_mm = {} mm is outside (0, 1000] mm",
                self.goal_tolerance_mm
            );
        }
        if let Some(soak) = &self.soak {
            soak.validate()?;
        }
        if !(self.goal_tolerance_deg > 0.0 && self.goal_tolerance_deg <= 180.0) {
            bail!(
                "goal_tolerance_deg = {} deg is outside (0, 180] deg",
                self.goal_tolerance_deg
            );
        }
        for (i, f) in self.faults.iter().enumerate() {
            let (field, name) = match (&f.kill, &f.stop) {
                (Some(k), None) => ("kill", k),
                (None, Some(k)) => ("stop", k),
                _ => bail!(
                    "faults[{i}] needs exactly one of kill = \"<process>\" or stop = \"<process>\""
                ),
            };
            if Role::of_stack(name).is_none() {
                bail!(
                    "faults[{i}].{field} = {name:?} must be one of {}",
                    Role::stack_names()
                );
            }
            match (f.stop.is_some(), f.stop_for, f.restart_after) {
                (true, Some(d), None) if d > 0.0 && d <= 60.0 => {}
                (true, Some(d), None) => {
                    bail!("faults[{i}].stop_for = {d} s is outside (0, 60] s")
                }
                (true, None, _) => bail!("faults[{i}].stop needs stop_for = <s> in (0, 60] s"),
                (true, _, Some(_)) => {
                    bail!("faults[{i}].restart_after goes with kill, not with stop")
                }
                (false, Some(_), _) => bail!("faults[{i}].stop_for goes with stop, not with kill"),
                _ => {}
            }
            if !(f.at >= 0.0 && f.at <= self.duration()) {
                bail!(
                    "faults[{i}].at = {} s is outside [0, {}] s (the run)",
                    f.at,
                    self.duration()
                );
            }
            if let Some(d) = f.restart_after {
                if !(d > 0.0 && d <= 60.0) {
                    bail!("faults[{i}].restart_after = {d} s is outside (0, 60] s");
                }
            }
        }
        let sim = SimConfig {
            pushes: self.pushes.clone(),
            guides: self.guides.clone(),
            ..SimConfig::default()
        };
        sim.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }

    /// Total simulated time of a run (s): the last goal's T_F plus the settling time.
    pub fn duration(&self) -> f64 {
        match &self.soak {
            Some(s) => s.duration.max(self.last_tf()) + self.settle,
            None => self.last_tf() + self.settle,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda() -> ArmModel {
        ArmModel::panda().expect("model")
    }

    /// A scenario with the pose `ee` as its goal (position and ZYX Euler angles), tf = 5 s.
    fn goal_pose_text(ee: &nalgebra::Isometry3<f64>) -> String {
        let (p, r) = (
            ee.translation.vector,
            unstuck_model::euler_zyx(&ee.rotation),
        );
        format!(
            "goal_pose = [{}, {}, {}, {}, {}, {}]\ntf = 5.0",
            p.x, p.y, p.z, r[0], r[1], r[2]
        )
    }

    #[test]
    fn every_shipped_scenario_parses() {
        let l = panda();
        let files = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios"))
            .expect("scenarios dir")
            .count();
        assert_eq!(
            files,
            EMBEDDED.len(),
            "every file in scenarios/ is embedded"
        );
        for (name, text) in EMBEDDED {
            let s = Scenario::parse(text, &l).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            assert_eq!(&s.name, name);
        }
    }

    #[test]
    fn minimal_scenario_gets_defaults() {
        let s = Scenario::parse(
            "goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 5.0",
            &panda(),
        )
        .expect("valid");
        assert_eq!((s.q0, s.start()), (None, EQ22_Q0));
        assert_eq!(s.loop_mode, LoopMode::Closed);
        assert!(s.nullspace);
    }

    #[test]
    fn bad_fields_are_named() {
        let l = panda();
        let base = "goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\n";
        let err = |extra: &str| {
            format!(
                "{:#}",
                Scenario::parse(&format!("{base}{extra}"), &l).unwrap_err()
            )
        };
        assert!(err("tf = -1.0").contains("tf = -1 s is outside"));
        assert!(err("tf = 5.0\nalfa = 1.0").contains("unknown field `alfa`"));
        assert!(err("tf = 5.0\nq0 = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]").contains("q0: joint 4"));
        assert!(err("tf = 5.0\nnullspace_period = 0.0015").contains("nullspace_period"));
        assert!(err("tf = 5.0\nloop = \"sideways\"").contains("loop: unknown variant `sideways`"));
        assert!(err("tf = \"5\"").contains("tf: invalid type: string \"5\", expected f64"));
        assert!(err("tf = 5.0\n[[pushes]]\nstart = []").contains("pushes.start: invalid type"));
        assert!(
            err("tf = 5.0\n[[guides]]\nwaypoints = [[0.1, 0.0, 0.0]]\ndurations = []")
                .contains("guides[0].durations")
        );
        assert!(err("tf = 5.0\nalpha =").contains("line 3, column 8: "));
        let fault = |body: &str| err(&format!("tf = 5.0\n[[faults]]\nat = 1.0\n{body}"));
        assert!(fault("kill = \"planer\"").contains("faults[0].kill = \"planer\" must be one of"));
        assert!(fault("stop = \"shaper\"").contains("faults[0].stop needs stop_for"));
        assert!(fault("stop = \"shaper\"\nstop_for = 0.0").contains("stop_for = 0 s is outside"));
        assert!(fault("kill = \"shaper\"\nstop = \"planner\"").contains("exactly one of"));
        assert!(fault("kill = \"shaper\"\nstop_for = 1.0").contains("goes with stop"));
        assert!(
            fault("stop = \"shaper\"\nstop_for = 1.0\nrestart_after = 1.0")
                .contains("goes with kill")
        );
        let ok =
            format!("{base}tf = 5.0\n[[faults]]\nat = 1.0\nstop = \"recorder\"\nstop_for = 2.0");
        assert_eq!(
            Scenario::parse(&ok, &l).expect("a stall").faults[0].process(),
            "recorder"
        );
        assert!(err("tf = 5.0\ngoal_tolerance_mm = 0.0")
            .contains("goal_tolerance_mm = 0 mm is outside (0, 1000] mm"));
        assert!(err("tf = 5.0\ngoal_tolerance_deg = nan")
            .contains("goal_tolerance_deg = NaN deg is outside (0, 180] deg"));
        assert!(Scenario::parse("tf = 5.0", &l).is_err(), "goal is required");
    }

    #[test]
    fn goal_pose_is_solved_from_q0_and_reaches_the_pose() {
        let panda = panda();
        let l = panda.clone();
        // The pose `unstuck model` reports at the default scenario's goal, as both forms.
        let q_goal = JointVec::from([0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]);
        let ee = panda.ee_pose(&q_goal);
        let (p, r) = (
            ee.translation.vector,
            unstuck_model::euler_zyx(&ee.rotation),
        );
        let forms = [
            format!(
                "goal_pose = [{}, {}, {}, {}, {}, {}]",
                p.x, p.y, p.z, r[0], r[1], r[2]
            ),
            format!(
                "goal_pose = {{ position = [{}, {}, {}], euler_zyx = [{}, {}, {}] }}",
                p.x, p.y, p.z, r[0], r[1], r[2]
            ),
        ];
        for form in forms {
            let s = Scenario::parse(&format!("{form}\ntf = 5.0"), &l).expect("reachable");
            let pose = s.goal_pose.expect("kept");
            assert_eq!(pose.position, <[f64; 3]>::from(p));
            // Forward kinematics of the solved goal, against the pose as given.
            let reached = panda.ee_pose(&JointVec::from(s.goal));
            let e = unstuck_model::pose_error(&pose.isometry(), &reached);
            assert!(e.fixed_rows::<3>(3).norm() <= 1e-6, "position {e}");
            assert!(e.fixed_rows::<3>(0).norm() <= 1e-6, "orientation {e}");
            // Rendered, it is a joint goal that reads back the same.
            let back = Scenario::parse(&toml::to_string(&s).expect("renders"), &l).expect("ok");
            assert_eq!((back.goal, back.goal_pose), (s.goal, None));
        }
    }

    #[test]
    fn q0_and_goal_are_checked_against_the_runs_arm() {
        let (p, f) = (panda(), ArmModel::fr3().expect("model"));
        let err = |t: &str, m: &ArmModel| format!("{:#}", Scenario::parse(t, m).unwrap_err());
        // Joint 6 at 0.2 rad: inside the Panda's range, below the FR3's.
        let low6 = "q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 0.2, 0.0]\n\
                    goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 5.0";
        assert!(Scenario::parse(low6, &p).is_ok());
        let e = err(low6, &f);
        assert!(
            e.starts_with("q0: joint 6 q = 0.2 rad is outside [0.5445"),
            "{e}"
        );
        // Joint 6 at 4.0 rad: inside the FR3's range, above the Panda's.
        let high6 = "goal = [0.5, -0.4, 0.0, -2.0, 0.3, 4.0, 0.6]\ntf = 5.0";
        assert!(Scenario::parse(high6, &f).is_ok());
        let e = err(high6, &p);
        assert!(
            e.starts_with("goal: joint 6 q = 4 rad is outside [-0.0175"),
            "{e}"
        );
        // A pose goal is solved with the arm's own kinematics: FK of the FR3's answer is the pose.
        let q = JointVec::from([0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]);
        let ee = f.ee_pose(&q);
        let text = goal_pose_text(&ee);
        let s = Scenario::parse(&text, &f).expect("reachable");
        let e = unstuck_model::pose_error(&ee, &f.ee_pose(&JointVec::from(s.goal)));
        assert!(e.norm() < 2e-6, "{e}");
    }

    #[test]
    fn a_given_q0_must_be_where_the_robot_measured_the_arm() {
        let m = panda();
        let mut measured = EQ22_Q0;
        measured[1] += 0.04;
        check_start(&EQ22_Q0, &measured).expect("within 0.05 rad");
        measured[1] = -0.70;
        measured[3] = -2.2;
        measured[6] = f64::NAN;
        let e = check_start(&EQ22_Q0, &measured).unwrap_err().to_string();
        assert_eq!(
            e,
            "q0: the arm is not where the scenario starts (beyond 0.05 rad): joint 2 q0 = \
             -0.7900 rad, measured -0.7000 rad; joint 4 q0 = -2.3600 rad, measured -2.2000 rad; \
             joint 7 q0 = 0.0000 rad, measured NaN rad; move the arm to q0, or leave q0 out of \
             the scenario to start from where the arm is"
        );
        // A scenario with q0 refuses a robot elsewhere and changes nothing; one without starts
        // where the arm is.
        let text = "q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]\n\
                    goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 5.0";
        let mut s = Scenario::parse(text, &m).expect("valid");
        let there = [0.1, -0.5, 0.0, -2.0, 0.0, 1.6, 0.0];
        assert!(s.start_from(&there, &m).is_err());
        assert_eq!(s.q0, Some(EQ22_Q0));
        let mut s = Scenario::parse("goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 5.0", &m)
            .expect("valid");
        s.start_from(&there, &m).expect("from where the arm is");
        assert_eq!(s.start(), there);
        // A measured configuration outside the arm's limits is named as such.
        s.q0 = None;
        let e = s
            .start_from(&[0.0, 0.0, 0.0, 0.5, 0.0, 1.6, 0.0], &m)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("the measured configuration: joint 4"), "{e}");
    }

    #[test]
    fn a_goal_pose_is_solved_again_from_where_the_arm_is() {
        let m = panda();
        let ee = m.ee_pose(&JointVec::from([0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]));
        let text = goal_pose_text(&ee);
        let mut s = Scenario::parse(&text, &m).expect("reachable");
        let from_eq22 = s.goal;
        let there = [0.3, -0.6, 0.4, -2.1, 0.2, 1.7, 0.9];
        s.start_from(&there, &m).expect("reachable from there too");
        let expected = s
            .goal_pose
            .expect("kept")
            .solve(&m, &JointVec::from(there), "goal_pose")
            .expect("reachable")
            .q;
        assert_eq!(
            JointVec::from(s.goal),
            expected,
            "the IK from the measured q"
        );
        let e = unstuck_model::pose_error(&ee, &m.ee_pose(&JointVec::from(s.goal)));
        assert!(e.norm() < 2e-6, "{e}");
        assert_ne!(
            s.goal, from_eq22,
            "another seed, another of the redundant solutions"
        );
    }

    #[test]
    fn a_sequence_of_goals_is_read_with_each_entry_named() {
        let m = panda();
        let (a, b) = (
            "[0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]",
            "[0.2, -0.6, 0.1, -2.2, 0.1, 1.7, 0.2]",
        );
        // [[goals]] alone: the first entry is the first goal; the T_Fs add up.
        let text = format!(
            "[[goals]]\ngoal = {a}\ntf = 3.0\n[[goals]]\ngoal = {b}\ntf = 2\n\
             [[goals]]\ngoal = {a}\ntf = 2.5\n"
        );
        let s = Scenario::parse(&text, &m).expect("a sequence");
        let list = s.goal_list();
        let ids: Vec<u64> = list.iter().map(|g| g.0).collect();
        let tfs: Vec<f64> = list.iter().map(|g| g.2).collect();
        assert_eq!((ids, tfs), (vec![1, 2, 3], vec![3.0, 5.0, 7.5]));
        assert_eq!((s.tf, s.goals.len(), s.duration()), (3.0, 2, 8.0));
        // Sent as the launcher sends a soak's: goal k at goal k−1's T_F.
        let sent: Vec<(u64, f64, f64)> = s
            .next_goals()
            .iter()
            .map(|g| (g.id, g.send_at, g.t_f))
            .collect();
        assert_eq!(sent, vec![(2, 3.0, 5.0), (3, 5.0, 7.5)]);
        // Rendered, it reads back as the same run (top-level first goal, [[goals]] the rest).
        let back = Scenario::parse(&toml::to_string(&s).expect("renders"), &m).expect("reads");
        assert_eq!(back.goal_list(), list);
        // A top-level goal, then [[goals]].
        let top = format!("goal = {a}\ntf = 3.0\n[[goals]]\ngoal = {b}\ntf = 2.0\n");
        assert_eq!(
            Scenario::parse(&top, &m).expect("ok").goal_list(),
            list[..2]
        );
        // A pose in the sequence is solved from the goal before it and reaches the pose.
        let ee = m.ee_pose(&JointVec::from([0.2, -0.6, 0.1, -2.2, 0.1, 1.7, 0.2]));
        let (p, r) = (
            ee.translation.vector,
            unstuck_model::euler_zyx(&ee.rotation),
        );
        let posed = format!(
            "goal = {a}\ntf = 3.0\n[[goals]]\ngoal_pose = [{}, {}, {}, {}, {}, {}]\ntf = 2.0\n",
            p.x, p.y, p.z, r[0], r[1], r[2]
        );
        let s = Scenario::parse(&posed, &m).expect("reachable");
        let e = unstuck_model::pose_error(&ee, &m.ee_pose(&JointVec::from(s.goals[0].goal)));
        assert!(e.norm() < 2e-6, "{e}");
        let from_prev = s.goals[0]
            .goal_pose
            .expect("kept")
            .solve(&m, &JointVec::from(s.goal), "x")
            .expect("reachable")
            .q;
        assert_eq!(
            JointVec::from(s.goals[0].goal),
            from_prev,
            "the IK from goal 1"
        );

        let err = |t: &str| format!("{:#}", Scenario::parse(t, &m).unwrap_err());
        let two = |second: &str| {
            err(&format!(
                "[[goals]]\ngoal = {a}\ntf = 3.0\n[[goals]]\n{second}"
            ))
        };
        assert!(two(&format!("goal = {b}\ntf = 0.2"))
            .contains("goals[1].tf = 0.2 s is outside [0.5, 600] s"));
        assert!(two(&format!("goal = {b}")).contains("goals[1]: missing field `tf`"));
        assert!(two("tf = 2.0").contains("goals[1]: no goal"));
        assert!(two(&format!(
            "goal = {b}\ngoal_pose = [0.5, 0, 0.4, 0, 0, 3]\ntf = 2.0"
        ))
        .contains("goals[1]: goal and goal_pose are both given"));
        assert!(two(&format!("goal = {b}\ntf = 2.0\nspeed = 1"))
            .contains("goals[1]: unknown field `speed`"));
        assert!(two("goal = [0.0, 0.0]\ntf = 2.0").contains("goals[1].goal: "));
        assert!(
            two("goal = [0.0, -0.79, 0.0, 0.5, 0.0, 1.57, 0.0]\ntf = 2.0")
                .contains("goals[1].goal: joint 4")
        );
        assert!(two("goal_pose = [1.5, 0, 0.5, 0, 0, 0]\ntf = 2.0")
            .starts_with("goals[1].goal_pose = "));
        assert!(
            two(&format!("goal = {b}\ntf = \"2\"")).contains("goals[1].tf: \"2\" is not a number")
        );
        assert!(err(&format!("[[goals]]\ngoal = {a}\ntf = 0.0")).contains("goals[0].tf = 0 s"));
        assert!(err(&format!("tf = 3.0\n[[goals]]\ngoal = {a}\ntf = 2.0"))
            .starts_with("tf: with [[goals]] and no top-level goal"));
        assert!(err("goals = 3").starts_with("goals: expected [[goals]] tables"));
        assert!(err("goals = []").starts_with("goals: an empty sequence"));
        // Marks: increasing stack times within the run; admittance is a bool.
        let base = format!("goal = {a}\ntf = 3.0\n");
        assert!(err(&format!("{base}marks = [1.0, 0.5]"))
            .contains("marks[1] = 0.5 s is outside [1, 3.5] s"));
        assert!(err(&format!("{base}marks = [4.0]")).contains("marks[0] = 4 s is outside"));
        assert!(err(&format!("{base}admittance = 1")).contains("admittance: invalid type"));
        let s = Scenario::parse(&format!("{base}marks = [1.0, 2.0]\nadmittance = true"), &m)
            .expect("ok");
        assert!(s.admittance && s.marks == [1.0, 2.0]);
    }

    #[test]
    fn goal_and_goal_pose_exactly_one() {
        let l = panda();
        let err = |t: &str| format!("{:#}", Scenario::parse(t, &l).unwrap_err());
        let both = err("goal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\n\
                        goal_pose = [0.5, 0.0, 0.4, 0.0, 0.0, 3.1]\ntf = 5.0");
        assert!(
            both.starts_with("goal and goal_pose are both given"),
            "{both}"
        );
        let neither = err("tf = 5.0");
        assert!(neither.contains("exactly one of goal ") && neither.contains("goal_pose"));
        let far = err("goal_pose = [1.5, 0.0, 0.5, 0.0, 0.0, 0.0]\ntf = 5.0");
        assert!(
            far.starts_with("goal_pose = [1.5, 0, 0.5, 0, 0, 0] is unreachable"),
            "{far}"
        );
        assert!(
            far.contains("best IK residual ") && far.ends_with(" deg"),
            "{far}"
        );
        let pose = |v: &str| err(&format!("goal_pose = {v}\ntf = 5.0"));
        assert!(pose("[0.5, 0.0, 0.4]").contains("goal_pose: expected 6 numbers"));
        assert!(pose("[0.5, 0.0, 0.4, 0.0, nan, 0.0]").contains("goal_pose: ry = NaN rad"));
        assert!(pose("[0.5, 0.0, 0.4, 0.0, 90, 0.0]")
            .contains("goal_pose: ry = 90 rad is outside [-6.2832, 6.2832] rad"));
        assert!(
            pose("{ position = [0.5, 0.0, 0.4] }").contains("goal_pose: missing field `euler_zyx`")
        );
        assert!(pose("{ position = [0.5, 0.0, 0.4], rpy = [0, 0, 0] }")
            .contains("goal_pose: unknown field `rpy`"));
        assert!(
            pose("{ position = [0.5, \"a\", 0.4], euler_zyx = [0, 0, 0] }")
                .contains("goal_pose.position: \"a\" is not a number")
        );
        assert!(pose("\"home\"").contains("goal_pose: expected [x, y, z, rz, ry, rx]"));
    }

    #[test]
    fn fuzzed_scenario_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish scenario files (a push, both kinds of fault and a
        // second goal):
        // never a panic, a refusal names the field or the line, and what is accepted reads
        // back the same from its rendering.
        let l = panda();
        let (_, shipped) = EMBEDDED
            .iter()
            .find(|(n, _)| *n == "push-during-motion")
            .expect("shipped");
        let text = format!(
            "{shipped}\n[[faults]]\nat = 2.0\nkill = \"shaper\"\nrestart_after = 0.5\n\
             [[faults]]\nat = 3.0\nstop = \"recorder\"\nstop_for = 1.0\n\
             [[goals]]\ngoal = [0.2, -0.6, 0.1, -2.2, 0.1, 1.7, 0.2]\ntf = 2.0\n"
        );
        let render = |s: &Scenario| toml::to_string(s).expect("renders");
        let base = render(&Scenario::parse(&text, &l).expect("valid"));
        let parse = |t: &str| Scenario::parse(t, &l).map_err(|e| format!("{e:#}"));
        let tally = unstuck_testkit::fuzz::check_parser("scenario", &base, 7, 3000, parse, render);
        eprintln!("scenario: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
