//! How a run ended: the [`RunStatus`] (ARCHITECTURE §11.3, the summary's `status`) from how the
//! bridge ended and whether the goal was reached, and the summary's `priority` line.

use std::path::Path;

use serde::{Serialize, Serializer};
use unstuck_friction::FrictionConfig;
use unstuck_msgs::{FrictionStatsMsg, NJ};

use super::proc::{tail, Role};

/// A control process that was not running when the run ended, with how it exited
/// (`planner (signal 9)`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lost {
    pub role: Role,
    /// Its exit as the summary gives it (`signal 9`, `1`, `not started`).
    pub exit: String,
}

impl std::fmt::Display for Lost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.role, self.exit)
    }
}

/// The run's status: `completed` only when the goal was reached; otherwise what happened. It is
/// written as its text ([`std::fmt::Display`]), the summary's `status` string.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum RunStatus {
    /// `completed`: the bridge finished and the end effector was within the tolerance of the
    /// goal at T_F. Before the goal is judged ([`RunStatus::judge`]): the bridge finished.
    #[default]
    Completed,
    /// `goal not reached`: the bridge finished, the goal was not reached, nothing else explains
    /// it.
    GoalNotReached,
    /// `safe stopped`: the goal was not reached after a safe stop.
    SafeStopped,
    /// `aborted: planner (signal 9)`: the goal was not reached, a control process was not
    /// running at the end.
    Aborted(Lost),
    /// `stopped: a participant did not answer in lockstep (see events)`: the bridge's exit 3.
    LockstepTimeout,
    /// `aborted: bridge (signal 9): killed by a fault[; the simulated robot ran inside it]`.
    BridgeKilled {
        /// Its exit status.
        exit: String,
        /// The simulator ran inside the bridge (and ended with it).
        robot_inside: bool,
    },
    /// `the bridge exited with status …; its log (…):` and the log's last lines.
    BridgeFailed {
        exit: String,
        log: String,
        tail: String,
    },
    /// `interrupted`: SIGINT or SIGTERM to the launcher.
    Interrupted,
    /// `the run took too long (launcher timeout)`.
    LauncherTimeout,
    /// `goals not reached: 1 of 4 (ids 3)`: a soak's goals not reached (of all its goals).
    GoalsNotReached { ids: Vec<u64>, of: usize },
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunStatus::Completed => f.write_str("completed"),
            RunStatus::GoalNotReached => f.write_str("goal not reached"),
            RunStatus::SafeStopped => f.write_str("safe stopped"),
            RunStatus::Aborted(lost) => write!(f, "aborted: {lost}"),
            RunStatus::LockstepTimeout => {
                f.write_str("stopped: a participant did not answer in lockstep (see events)")
            }
            RunStatus::BridgeKilled { exit, robot_inside } => write!(
                f,
                "aborted: bridge ({exit}): killed by a fault{}",
                if *robot_inside {
                    "; the simulated robot ran inside it"
                } else {
                    ""
                }
            ),
            RunStatus::BridgeFailed { exit, log, tail } => {
                write!(
                    f,
                    "the bridge exited with status {exit}; its log ({log}):\n{tail}"
                )
            }
            RunStatus::Interrupted => f.write_str("interrupted"),
            RunStatus::LauncherTimeout => f.write_str("the run took too long (launcher timeout)"),
            RunStatus::GoalsNotReached { ids, of } => {
                let ids: Vec<String> = ids.iter().map(u64::to_string).collect();
                write!(
                    f,
                    "goals not reached: {} of {of} (ids {})",
                    ids.len(),
                    ids.join(", ")
                )
            }
        }
    }
}

impl Serialize for RunStatus {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// How the bridge process ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeEnd {
    /// Its exit code (none: a signal).
    pub code: Option<i32>,
    /// Its exit as the summary gives it.
    pub exit: String,
    /// Its last run report said `finished`.
    pub finished: bool,
    /// A scenario fault killed it.
    pub killed_by_fault: bool,
}

impl RunStatus {
    /// The status once the bridge has ended: [`RunStatus::Completed`] (to be judged) when it
    /// finished its run; a lockstep timeout (exit 3); killed by a fault (`robot_inside`: the
    /// simulator went with it); else its failure, with the last lines of its `log`.
    pub fn of_bridge(end: &BridgeEnd, robot_inside: bool, log: &Path) -> RunStatus {
        match (end.code, end.finished) {
            (Some(0), true) => RunStatus::Completed,
            (Some(3), _) => RunStatus::LockstepTimeout,
            _ if end.killed_by_fault => RunStatus::BridgeKilled {
                exit: end.exit.clone(),
                robot_inside,
            },
            _ => RunStatus::BridgeFailed {
                exit: end.exit.clone(),
                log: log.display().to_string(),
                tail: tail(log, 10),
            },
        }
    }

    /// A run the bridge finished, judged: `completed` only when the goal was `reached`, else
    /// what explains it best — a control process that was not running at the end, a safe
    /// stop, or simply the distance. Any other status (how the bridge ended) stands.
    pub fn judge(self, reached: bool, lost: &[Lost], safe_stops: u64) -> RunStatus {
        match self {
            RunStatus::Completed if reached => RunStatus::Completed,
            RunStatus::Completed => match lost.first() {
                Some(l) => RunStatus::Aborted(l.clone()),
                None if safe_stops > 0 => RunStatus::SafeStopped,
                None => RunStatus::GoalNotReached,
            },
            other => other,
        }
    }

    /// Whether the status is the goal's verdict alone (a soak judges its goals instead).
    pub fn is_goal_verdict(&self) -> bool {
        matches!(self, RunStatus::Completed | RunStatus::GoalNotReached)
    }
}

/// The summary's σ of the friction estimate per joint near zero velocity and elsewhere (eq. 24,
/// Fig. 8), from the estimator's final statistics, with the run's own `[friction] near_zero`:
/// the threshold the estimator and the recorder use.
pub fn friction_sigma(
    stats: &FrictionStatsMsg,
    friction: &FrictionConfig,
) -> ([Option<f64>; NJ], [Option<f64>; NJ]) {
    let d = unstuck_friction::dispersion(stats, friction.near_zero);
    (d.map(|x| x.near_zero), d.map(|x| x.elsewhere))
}

/// What a process's log says of its realtime priority: `Some(true)` granted, `Some(false)`
/// refused, `None` not asked (lockstep, or `realtime_priority = 0`). The last word counts (a
/// restarted process appends to its log).
pub fn priority_in_log(text: &str) -> Option<bool> {
    use unstuck_runtime::realtime::{GRANTED_LOG, REFUSED_LOG};
    text.lines().rev().find_map(|l| {
        if l.contains(GRANTED_LOG) {
            Some(true)
        } else if l.contains(REFUSED_LOG) {
            Some(false)
        } else {
            None
        }
    })
}

/// The summary's `priority` line of a realtime run: which loop processes the system granted
/// `SCHED_FIFO` (and locked memory), which it refused, from what each one's log says
/// ([`priority_in_log`]); `off` with `[runtime] realtime_priority = 0`.
pub fn priority_line(off: bool, said: &[(Role, Option<bool>)]) -> String {
    if off {
        return "off ([runtime] realtime_priority = 0)".into();
    }
    let names = |want: Option<bool>| -> Vec<&str> {
        said.iter()
            .filter(|(_, s)| *s == want)
            .map(|(r, _)| r.name())
            .collect()
    };
    let (granted, refused, unknown) = (names(Some(true)), names(Some(false)), names(None));
    let mut parts = vec![];
    if !granted.is_empty() {
        parts.push(format!("SCHED_FIFO granted: {}", granted.join(", ")));
    }
    if !refused.is_empty() {
        parts.push(format!(
            "refused: {} (their logs say why)",
            refused.join(", ")
        ));
    }
    if !unknown.is_empty() {
        parts.push(format!("not reported: {}", unknown.join(", ")));
    }
    parts.join("; ")
}

#[cfg(test)]
mod tests {
    use unstuck_testkit::build;

    use super::*;

    fn lost(role: Role, exit: &str) -> Lost {
        Lost {
            role,
            exit: exit.into(),
        }
    }

    #[test]
    fn statuses_read_as_the_summary_always_wrote_them() {
        let cases = [
            (RunStatus::Completed, "completed"),
            (RunStatus::GoalNotReached, "goal not reached"),
            (RunStatus::SafeStopped, "safe stopped"),
            (
                RunStatus::Aborted(lost(Role::Planner, "signal 9")),
                "aborted: planner (signal 9)",
            ),
            (
                RunStatus::LockstepTimeout,
                "stopped: a participant did not answer in lockstep (see events)",
            ),
            (
                RunStatus::BridgeKilled {
                    exit: "signal 9".into(),
                    robot_inside: true,
                },
                "aborted: bridge (signal 9): killed by a fault; the simulated robot ran inside it",
            ),
            (
                RunStatus::BridgeKilled {
                    exit: "signal 9".into(),
                    robot_inside: false,
                },
                "aborted: bridge (signal 9): killed by a fault",
            ),
            (
                RunStatus::BridgeFailed {
                    exit: "1".into(),
                    log: "runs/x/bridge.log".into(),
                    tail: "error: a\nerror: b".into(),
                },
                "the bridge exited with status 1; its log (runs/x/bridge.log):\nerror: a\nerror: b",
            ),
            (RunStatus::Interrupted, "interrupted"),
            (
                RunStatus::LauncherTimeout,
                "the run took too long (launcher timeout)",
            ),
            (
                RunStatus::GoalsNotReached {
                    ids: vec![3, 7],
                    of: 9,
                },
                "goals not reached: 2 of 9 (ids 3, 7)",
            ),
        ];
        for (status, text) in cases {
            assert_eq!(status.to_string(), text);
            assert_eq!(
                serde_json::to_value(&status).unwrap(),
                serde_json::Value::String(text.into()),
                "JSON: the same string"
            );
        }
    }

    #[test]
    fn the_goal_is_judged_only_when_the_bridge_finished() {
        let planner = [lost(Role::Planner, "signal 9")];
        let c = RunStatus::Completed;
        assert_eq!(c.clone().judge(true, &planner, 1), RunStatus::Completed);
        assert_eq!(
            c.clone().judge(false, &planner, 1),
            RunStatus::Aborted(planner[0].clone()),
            "a lost control process explains it first"
        );
        assert_eq!(c.clone().judge(false, &[], 1), RunStatus::SafeStopped);
        assert_eq!(c.judge(false, &[], 0), RunStatus::GoalNotReached);
        assert_eq!(
            RunStatus::Interrupted.judge(true, &[], 0),
            RunStatus::Interrupted,
            "how the bridge ended stands"
        );
        assert!(RunStatus::GoalNotReached.is_goal_verdict());
        assert!(!RunStatus::SafeStopped.is_goal_verdict());
    }

    #[test]
    fn how_the_bridge_ended() {
        let log = Path::new("/nonexistent/bridge.log");
        let end = |code, finished, killed| BridgeEnd {
            code,
            exit: code.map_or("signal 9".into(), |c: i32| c.to_string()),
            finished,
            killed_by_fault: killed,
        };
        assert_eq!(
            RunStatus::of_bridge(&end(Some(0), true, false), true, log),
            RunStatus::Completed
        );
        assert_eq!(
            RunStatus::of_bridge(&end(Some(3), false, true), true, log),
            RunStatus::LockstepTimeout
        );
        assert_eq!(
            RunStatus::of_bridge(&end(None, false, true), true, log),
            RunStatus::BridgeKilled {
                exit: "signal 9".into(),
                robot_inside: true
            }
        );
        // Exit 0 without the final report is no finished run.
        assert_eq!(
            RunStatus::of_bridge(&end(Some(0), false, false), false, log),
            RunStatus::BridgeFailed {
                exit: "0".into(),
                log: log.display().to_string(),
                tail: String::new()
            }
        );
    }

    #[test]
    fn sigma_near_zero_is_the_runs_threshold() {
        // Four bins, σ 1, 2, 4, 8 Nm: within the run's near_zero = 0.05 rad/s the middle two
        // (3 Nm), the outer two elsewhere (4.5 Nm); the default 0.02 leaves no bin near zero.
        let mut b = build::friction_stats(500).edges(&[-0.1, -0.04, 0.0, 0.04, 0.1]);
        for (k, std) in [1.0, 2.0, 4.0, 8.0].into_iter().enumerate() {
            b = b.bin(0, k, 10, 0.0, std);
        }
        let m = b.build();
        let run = FrictionConfig {
            near_zero: 0.05,
            ..FrictionConfig::default()
        };
        let (near, elsewhere) = friction_sigma(&m, &run);
        assert_eq!((near[0], elsewhere[0]), (Some(3.0), Some(4.5)));
        let (near, elsewhere) = friction_sigma(&m, &FrictionConfig::default());
        assert_eq!((near[0], elsewhere[0]), (None, Some(3.75)));
    }

    #[test]
    fn the_priority_a_log_reports_and_the_line() {
        use unstuck_runtime::realtime::{GRANTED_LOG, REFUSED_LOG};
        assert_eq!(priority_in_log(""), None);
        let granted = format!("t  INFO {GRANTED_LOG}: SCHED_FIFO 80 on CPU 1, memory locked");
        let refused = format!("t  WARN {REFUSED_LOG}: SCHED_FIFO 80: Operation not permitted");
        assert_eq!(priority_in_log(&granted), Some(true));
        assert_eq!(priority_in_log(&refused), Some(false));
        // A restarted process appends to its log: its last word counts.
        assert_eq!(
            priority_in_log(&format!("{refused}\nx\n{granted}\ny")),
            Some(true)
        );
        assert_eq!(
            priority_in_log("t  INFO realtime priority off ([runtime] realtime_priority = 0)"),
            None
        );
        let said = [
            (Role::Shaper, Some(true)),
            (Role::Supervisor, Some(false)),
            (Role::Bridge, Some(true)),
        ];
        assert_eq!(
            priority_line(false, &said),
            "SCHED_FIFO granted: shaper, bridge; refused: supervisor (their logs say why)"
        );
        assert_eq!(
            priority_line(false, &[(Role::Bridge, None)]),
            "not reported: bridge"
        );
        assert_eq!(
            priority_line(true, &said),
            "off ([runtime] realtime_priority = 0)"
        );
    }
}
