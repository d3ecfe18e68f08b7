//! Soak runs (`[soak]` in a scenario, `unstuck run --scenario soak`): a stream of random goals,
//! operator pushes and faults for a given stack time, with every process's memory and CPU
//! sampled into `resources.csv`.
//!
//! The schedule is drawn once, before the run, from the scenario's seed (so a lockstep soak is
//! repeatable): after the scenario's own goal, goal i+1 is sent `pause` s after goal i's T_F,
//! its joint positions uniform in the middle 60 % of every joint's range and its duration
//! uniform in `goal_time`. Pushes (15–25 N sideways, 0.6 s) land at 45 % of one motion in
//! `push_every` on average; faults (a control process or an observer killed and started again
//! 0.5 s later, or stalled for 50 ms) at 25 % of one motion in `fault_every`. Each goal is judged
//! at its own T_F (the first state the launcher saw at or after it) within the scenario's
//! tolerance, or reported with the planner's reason when it was refused, or when the operator
//! held the arm until the planner could no longer make T_F (`interrupted`).

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use unstuck_model::{Limits, NJ};
use unstuck_sim::Push;

use crate::rng::{seeded, Draw};
use crate::scenario::Fault;

/// `[soak]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Soak {
    /// Stack time the soak runs for (s), (0, 86400].
    pub duration: f64,
    /// Range of each goal's duration T_F − t_send (s), within [1, 60].
    #[serde(default = "default_goal_time")]
    pub goal_time: [f64; 2],
    /// Time between a goal's T_F and the next goal (s), [0.1, 10].
    #[serde(default = "default_pause")]
    pub pause: f64,
    /// Mean time between operator pushes (s), 0 for none, else [5, 3600].
    #[serde(default = "default_push_every")]
    pub push_every: f64,
    /// Mean time between faults (s), 0 for none, else [10, 3600].
    #[serde(default = "default_fault_every")]
    pub fault_every: f64,
}

fn default_goal_time() -> [f64; 2] {
    [4.0, 7.0]
}
fn default_pause() -> f64 {
    0.5
}
fn default_push_every() -> f64 {
    30.0
}
fn default_fault_every() -> f64 {
    60.0
}

/// Where in its motion a push lands: late enough that the motion is under way, early enough
/// that the goal stays reachable in the time left after it (at least 55 % of a 4 s motion,
/// less the push's 0.6 s and the hand-over back, ≈ 1.4 s). At 60 % of the shortest motions the
/// time left (≈ 0.8 s) was too short for the arm to get back from where the push left it.
const PUSH_AT: f64 = 0.45;

/// Processes the soak's faults hit (the bridge holds the simulated robot: not killed).
const FAULT_TARGETS: [&str; 5] = ["planner", "shaper", "supervisor", "friction", "recorder"];

impl Soak {
    /// Checks every field; the error names it and its range.
    pub fn validate(&self) -> Result<()> {
        let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 86400.0) {
            bail!(
                "soak.duration = {} s is outside (0, 86400] s",
                self.duration
            );
        }
        let [a, b] = self.goal_time;
        if !(in_range(a, 1.0, 60.0) && in_range(b, a, 60.0)) {
            bail!("soak.goal_time = [{a}, {b}] s must be an increasing pair within [1, 60] s");
        }
        if !in_range(self.pause, 0.1, 10.0) {
            bail!("soak.pause = {} s is outside [0.1, 10] s", self.pause);
        }
        for (field, v, lo) in [
            ("push_every", self.push_every, 5.0),
            ("fault_every", self.fault_every, 10.0),
        ] {
            if !(v == 0.0 || in_range(v, lo, 3600.0)) {
                bail!("soak.{field} = {v} s must be 0 (none) or within [{lo}, 3600] s");
            }
        }
        Ok(())
    }
}

/// One goal of the soak after the scenario's own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoakGoal {
    /// Goal id (2, 3, …; the scenario's goal is 1).
    pub id: u64,
    /// Stack time at which the launcher sends it (s).
    pub send_at: f64,
    pub q_f: [f64; NJ],
    pub t_f: f64,
}

/// The drawn schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    pub goals: Vec<SoakGoal>,
    pub pushes: Vec<Push>,
    pub faults: Vec<Fault>,
}

/// Draws the soak's goals, pushes and faults after the first goal (ending at `first_tf`). In
/// `lockstep` the faults are stalls only: a killed control process stops the clock, and a
/// restart counted in stack time would never come.
pub fn schedule(
    soak: &Soak,
    first_tf: f64,
    limits: &Limits,
    seed: u64,
    lockstep: bool,
) -> Schedule {
    let mut rng = seeded(seed ^ 0x5eed_50a4);
    let mut s = Schedule {
        goals: vec![],
        pushes: vec![],
        faults: vec![],
    };
    let mut motions = vec![(0.0, first_tf)];
    let mut t = first_tf;
    loop {
        let send_at = t + soak.pause;
        let t_f = send_at + rng.uniform(soak.goal_time[0], soak.goal_time[1]);
        if t_f > soak.duration {
            break;
        }
        let q_f = std::array::from_fn(|i| {
            let (lo, hi) = (limits.q_min[i], limits.q_max[i]);
            let m = 0.2 * (hi - lo);
            rng.uniform(lo + m, hi - m)
        });
        s.goals.push(SoakGoal {
            id: s.goals.len() as u64 + 2,
            send_at,
            q_f,
            t_f,
        });
        motions.push((send_at, t_f));
        t = t_f;
    }
    // A push or a fault lands in one motion in `every` s on average: each motion draws one
    // with probability (its length)/every.
    for &(a, b) in &motions[1..] {
        if soak.push_every > 0.0 && rng.uniform(0.0, 1.0) < (b - a) / soak.push_every {
            let side = if rng.uniform(0.0, 1.0) < 0.5 {
                -1.0
            } else {
                1.0
            };
            s.pushes.push(Push {
                start: a + PUSH_AT * (b - a),
                duration: 0.6,
                ramp: 0.1,
                force: [0.0, side * rng.uniform(15.0, 25.0), 0.0],
                moment: [0.0; 3],
            });
        }
        if soak.fault_every > 0.0 && rng.uniform(0.0, 1.0) < (b - a) / soak.fault_every {
            let p =
                FAULT_TARGETS[(rng.uniform(0.0, 1.0) * FAULT_TARGETS.len() as f64) as usize % 5];
            let at = a + 0.25 * (b - a);
            s.faults.push(if rng.uniform(0.0, 1.0) < 0.5 && !lockstep {
                Fault {
                    at,
                    kill: Some(p.into()),
                    restart_after: Some(0.5),
                    stop: None,
                    stop_for: None,
                }
            } else {
                Fault {
                    at,
                    kill: None,
                    restart_after: None,
                    stop: Some(p.into()),
                    stop_for: Some(0.05),
                }
            });
        }
    }
    s
}

/// How one goal of a soak ended.
#[derive(Debug, Clone, Serialize)]
pub struct GoalOutcome {
    pub id: u64,
    pub t_f: f64,
    /// `reached`, `not reached (<mm>)` with what happened in its window (the operator's hold,
    /// or the planner's failure) if anything, `refused: <the planner's reason>`, or
    /// `interrupted: <the operator's hold and the planner's reason>`.
    pub outcome: String,
    /// End-effector distance from the goal at its T_F (mm); none when refused or unseen.
    pub error_mm: Option<f64>,
    /// … and its rotation from the goal's (deg).
    pub error_deg: Option<f64>,
}

/// One process's memory and CPU over the soak, from `resources.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct ResourceSummary {
    pub process: String,
    /// Resident memory of its last incarnation: the first sample after 10 s of it (kB, to
    /// leave start-up out), the last sample, and the largest.
    pub rss_first_kb: u64,
    pub rss_last_kb: u64,
    pub rss_max_kb: u64,
    /// CPU time of its last incarnation (s) and its share of that incarnation's wall time.
    pub cpu_s: f64,
    pub cpu_share: f64,
}

/// Samples of every process, taken by the launcher about once a second.
#[derive(Debug, Default)]
pub struct Sampler {
    start: Option<Instant>,
    last: Option<Instant>,
    /// (wall s, stack s, process, pid, rss kB, cpu s)
    rows: Vec<(f64, f64, String, u32, u64, f64)>,
}

/// Resident memory of `pid` (kB), from `/proc/<pid>/statm`.
fn rss_kb(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/statm")).ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4)
}

impl Sampler {
    /// Takes a sample of `procs` ((name, pid, cpu s) of the running ones) when a second has
    /// passed since the last.
    pub fn maybe_sample(&mut self, stack_s: f64, procs: &[(&str, u32, Option<f64>)]) {
        let now = Instant::now();
        let start = *self.start.get_or_insert(now);
        if self
            .last
            .is_some_and(|l| now - l < std::time::Duration::from_secs(1))
        {
            return;
        }
        self.last = Some(now);
        let wall = (now - start).as_secs_f64();
        for &(name, pid, cpu) in procs {
            if let (Some(rss), Some(cpu)) = (rss_kb(pid), cpu) {
                self.rows
                    .push((wall, stack_s, name.to_string(), pid, rss, cpu));
            }
        }
    }

    /// Writes `resources.csv` (wall_s, stack_s, process, pid, rss_kb, cpu_s).
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut text = String::from("wall_s,stack_s,process,pid,rss_kb,cpu_s\n");
        for (w, s, p, pid, rss, cpu) in &self.rows {
            text.push_str(&format!("{w:.3},{s:.3},{p},{pid},{rss},{cpu:.3}\n"));
        }
        std::fs::write(path, text)?;
        Ok(())
    }

    /// Per process (its last incarnation: the last pid sampled).
    pub fn summary(&self) -> Vec<ResourceSummary> {
        let mut names: Vec<&str> = self.rows.iter().map(|r| r.2.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        names
            .into_iter()
            .filter_map(|name| {
                let last_pid = self.rows.iter().rev().find(|r| r.2 == name)?.3;
                let rows: Vec<_> = self
                    .rows
                    .iter()
                    .filter(|r| r.2 == name && r.3 == last_pid)
                    .collect();
                let (t0, t1) = (rows.first()?.0, rows.last()?.0);
                let settled = rows.iter().find(|r| r.0 >= t0 + 10.0).unwrap_or(&rows[0]);
                let last = rows.last()?;
                Some(ResourceSummary {
                    process: name.to_string(),
                    rss_first_kb: settled.4,
                    rss_last_kb: last.4,
                    rss_max_kb: rows.iter().map(|r| r.4).max().unwrap_or(0),
                    cpu_s: last.5,
                    cpu_share: if t1 > t0 {
                        (last.5 - rows[0].5) / (t1 - t0)
                    } else {
                        0.0
                    },
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soak() -> Soak {
        Soak {
            duration: 120.0,
            goal_time: default_goal_time(),
            pause: default_pause(),
            push_every: 20.0,
            fault_every: 30.0,
        }
    }

    #[test]
    fn the_schedule_fills_the_duration_with_goals_inside_the_limits() {
        let l = Limits::panda();
        let s = schedule(&soak(), 6.0, &l, 1, false);
        assert!(s.goals.len() >= 120 / 8, "{}", s.goals.len());
        let mut prev_tf = 6.0;
        for g in &s.goals {
            assert!((g.send_at - (prev_tf + 0.5)).abs() < 1e-12);
            let d = g.t_f - g.send_at;
            assert!((4.0..=7.0).contains(&d), "{d}");
            assert!(g.t_f <= 120.0);
            for i in 0..NJ {
                assert!(g.q_f[i] > l.q_min[i] && g.q_f[i] < l.q_max[i]);
            }
            prev_tf = g.t_f;
        }
        assert!(!s.pushes.is_empty() && !s.faults.is_empty());
        // Faults and pushes fall inside a motion after the first.
        for f in &s.faults {
            assert!(s.goals.iter().any(|g| f.at > g.send_at && f.at < g.t_f));
        }
        // The same seed, the same schedule.
        assert_eq!(schedule(&soak(), 6.0, &l, 1, false), s);
        assert_ne!(schedule(&soak(), 6.0, &l, 2, false), s);
        // In lockstep, stalls only.
        let ls = schedule(&soak(), 6.0, &l, 1, true);
        assert!(ls
            .faults
            .iter()
            .all(|f| f.kill.is_none() && f.stop.is_some()));
    }

    #[test]
    fn bad_soak_settings_name_the_field() {
        let bad = |f: &dyn Fn(&mut Soak), field: &str| {
            let mut s = soak();
            f(&mut s);
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        };
        bad(&|s| s.duration = 0.0, "soak.duration");
        bad(&|s| s.goal_time = [5.0, 2.0], "soak.goal_time");
        bad(&|s| s.pause = f64::NAN, "soak.pause");
        bad(&|s| s.push_every = 1.0, "soak.push_every");
        bad(&|s| s.fault_every = -1.0, "soak.fault_every");
        assert!(soak().validate().is_ok());
    }
}
