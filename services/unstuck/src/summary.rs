//! The run summary (ARCHITECTURE §11.3), built from the bridge's run report (which sees every
//! tick, so nothing is lost to a slow observer), the planner's status and the mode events; printed
//! for people and written as JSON with the contract's field names.

use serde::Serialize;
use unstuck_model::{ArmModel, JointVec, NJ};
use unstuck_msgs::{Mode, ModeEvent, RunReport, StateMsg, TrajectoryMsg, NO_TICK, TICK};
use unstuck_sim::{Guide, Push};

use crate::launch::{Lost, RunStatus};

/// Velocity below which a joint counts as still for the stiction exposure (rad/s); the bridge
/// counts with the same threshold.
pub const STILL_VELOCITY: f64 = 0.01;

/// What happened to one process during a run.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessReport {
    pub name: String,
    pub pid: u32,
    pub restarts: u32,
    /// Exit status as the launcher saw it ("0", "signal 9", "running" …).
    pub exit: String,
    pub log: String,
    /// CPU time (user + system, s) of its last incarnation, read just before it was stopped;
    /// null when it had already exited.
    pub cpu_s: Option<f64>,
}

/// What the launcher saw of each tick (states, trajectories, mode events): the measures the
/// bridge's run report does not have. The launcher is an observer; a tick it did not see is
/// left out (the counts say how many were used).
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// Measured q by tick.
    q: Vec<Option<[f64; NJ]>>,
    /// Trajectory by tick: q_mpc (the plan at t_{k+1}) and the plan's deploy tick.
    traj: Vec<Option<([f64; NJ], u64)>>,
    /// Mode events (tick, admittance), in tick order.
    modes: Vec<(u64, bool)>,
}

/// The end-effector distance between the measured pose and the plan in force's (FK of the
/// measured q at t_{k+1} against FK of the plan's q at t_{k+1}), over the motion, in trajectory
/// mode on a plan made after the last intervention, pushes left out: the task-space drift that the null-space
/// motion builds up between two replans (the closed loop removes it at each replan; with a
/// replan on every tick at once).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Drift {
    pub max_mm: f64,
    pub rms_mm: f64,
    /// Ticks measured.
    pub ticks: u64,
}

/// How one scenario push ended: the times from its end (s) until the supervisor was back in
/// trajectory mode and until the shaper was back on a plan made from a state at or after both.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PushRecovery {
    /// The push's end (start + duration, s).
    pub end_s: f64,
    /// Whether the push switched the arm to admittance.
    pub admittance: bool,
    /// From the push's end to the switch back to trajectory mode (s); 0 without admittance,
    /// negative when the switch came before the push's end; null if it never came.
    pub back_in_trajectory_s: Option<f64>,
    /// From the push's end to the first tick whose plan in force was planned from a state at
    /// or after the push's end and the switch back (s); null if none came.
    pub back_on_plan_s: Option<f64>,
}

/// How a lead-through ended (scenarios with `[[guides]]`, ARCHITECTURE §6.1): the switches,
/// the time in admittance, and what the supervisor did once the hand let go. The release is
/// the end of the last guide's grip (its start + duration, pauses included); the hand-over is
/// the switch to trajectory mode that ended the admittance in force at the release (or the
/// last one before it, when the arm was handed back while the grip ramped out).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LeadThrough {
    /// Switches to admittance and back to trajectory over the run.
    pub entries: u64,
    pub exits: u64,
    /// Time in admittance over the run (s), and its share of the guides' windows (grip to
    /// release of each guide).
    pub admittance_s: f64,
    pub admittance_share_of_guides: f64,
    /// The release (s).
    pub release_s: f64,
    /// From the release to the hand-over (s): negative when it came before the release; null
    /// if the arm was still in admittance at the end, or never was.
    pub handover_after_release_s: Option<f64>,
    /// Largest end-effector distance (mm) from its position at the release over the ticks
    /// between the release and the hand-over: the released arm's sinking or drifting; null
    /// without a hand-over or states.
    pub drift_after_release_mm: Option<f64>,
}

fn slot<T: Copy>(v: &mut Vec<Option<T>>, tick: u64, x: T) {
    let Ok(i) = usize::try_from(tick) else { return };
    // A tick far beyond the run (a bad message) would cost memory for nothing.
    if i > v.len() + 1_000_000 {
        return;
    }
    if v.len() <= i {
        v.resize(i + 1, None);
    }
    v[i] = Some(x);
}

impl Observed {
    /// Room for `ticks` ticks.
    pub fn with_capacity(ticks: usize) -> Self {
        Observed {
            q: Vec::with_capacity(ticks),
            traj: Vec::with_capacity(ticks),
            modes: Vec::new(),
        }
    }

    /// The first measured q seen at or after `tick`, with its tick.
    pub fn q_at_or_after(&self, tick: u64) -> Option<(u64, [f64; NJ])> {
        let from = usize::try_from(tick).ok()?;
        self.q
            .iter()
            .enumerate()
            .skip(from)
            .find_map(|(k, q)| q.map(|q| (k as u64, q)))
    }

    /// A state (invalid ones are ignored).
    pub fn on_state(&mut self, s: &StateMsg) {
        if s.validate().is_ok() {
            slot(&mut self.q, s.tick, s.q);
        }
    }

    /// A trajectory (invalid ones and those without a plan are ignored).
    pub fn on_trajectory(&mut self, t: &TrajectoryMsg) {
        if t.validate().is_ok() && t.goal_id != 0 && t.plan_deploy_tick != NO_TICK {
            slot(&mut self.traj, t.tick, (t.q_mpc, t.plan_deploy_tick));
        }
    }

    /// A mode event (invalid ones are ignored).
    pub fn on_mode(&mut self, e: &ModeEvent) {
        if let Ok((mode, _, _)) = e.validate() {
            self.modes.push((e.tick, mode == Mode::Admittance));
            self.modes.sort_by_key(|m| m.0);
        }
    }

    /// The last time the operator held the arm (admittance, from the switch to it to the switch
    /// back: ticks) that ended in `(from, to]`; one still going at `to` ends there.
    fn last_hold_in(&self, from: u64, to: u64) -> Option<(u64, u64)> {
        let mut found = None;
        let mut entered = None;
        for &(t, a) in &self.modes {
            match (a, entered) {
                (true, None) => entered = Some(t),
                (false, Some(e)) => {
                    if t > from && t <= to {
                        found = Some((e, t));
                    }
                    entered = None;
                }
                _ => {}
            }
        }
        match entered {
            Some(e) if e <= to => Some((e, to)),
            _ => found,
        }
    }

    /// Whether command `k` was in admittance, and the tick of the last switch to trajectory at
    /// or before `k` (0 if none).
    fn mode_at(&self, k: u64) -> (bool, u64) {
        let mut admittance = false;
        let mut back = 0;
        for &(t, a) in self.modes.iter().take_while(|m| m.0 <= k) {
            admittance = a;
            if !a {
                back = t;
            }
        }
        (admittance, back)
    }

    /// [`Drift`] over the ticks `k < t_f/1 ms`, leaving out each push from its start until the
    /// arm is back on a plan ([`Observed::push_recoveries`]: the push moves the arm, not the
    /// null-space motion). Null when no tick could be measured.
    pub fn drift(
        &self,
        panda: &ArmModel,
        t_f: f64,
        pushes: &[Push],
        delay_ticks: u64,
    ) -> Option<Drift> {
        let end = (t_f / TICK).round().max(0.0) as usize;
        let pushed: Vec<(u64, u64)> = pushes
            .iter()
            .zip(self.push_recoveries(pushes, delay_ticks))
            .map(|(p, r)| {
                let back = r.end_s + r.back_on_plan_s.unwrap_or(f64::INFINITY);
                let tick = |t: f64| (t / TICK).round().clamp(0.0, u64::MAX as f64) as u64;
                (tick(p.start), tick(back))
            })
            .collect();
        let (mut max, mut sum, mut n) = (0.0f64, 0.0, 0u64);
        for k in 0..end.min(self.traj.len()) {
            let (Some((q_mpc, deploy)), Some(Some(q))) = (self.traj[k], self.q.get(k + 1)) else {
                continue;
            };
            let (admittance, back) = self.mode_at(k as u64);
            let k_pushed = pushed.iter().any(|&(a, b)| (a..b).contains(&(k as u64)));
            if admittance || deploy < back || k_pushed {
                continue;
            }
            let a = panda.ee_pose(&JointVec::from(*q)).translation.vector;
            let b = panda.ee_pose(&JointVec::from(q_mpc)).translation.vector;
            let d = (a - b).norm() * 1e3;
            max = max.max(d);
            sum += d * d;
            n += 1;
        }
        (n > 0).then(|| Drift {
            max_mm: max,
            rms_mm: (sum / n as f64).sqrt(),
            ticks: n,
        })
    }

    /// [`LeadThrough`] of a run with `guides` (null without guides); the end effector from
    /// `panda`'s forward kinematics of the measured q.
    pub fn leadthrough(&self, panda: &ArmModel, guides: &[Guide]) -> Option<LeadThrough> {
        let tick = |t: f64| (t / TICK).round().max(0.0) as u64;
        let release_s = guides
            .iter()
            .map(|g| g.start + g.duration())
            .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))))?;
        let release = tick(release_s);
        let end = self.q.len() as u64;
        // Holds (entered, left), the last one open at the end of the run.
        let mut holds: Vec<(u64, Option<u64>)> = Vec::new();
        let (mut entries, mut exits) = (0, 0);
        for &(t, a) in &self.modes {
            match (a, holds.last_mut()) {
                (true, last) if last.as_ref().is_none_or(|h| h.1.is_some()) => {
                    entries += 1;
                    holds.push((t, None));
                }
                (false, Some(h)) if h.1.is_none() => {
                    exits += 1;
                    h.1 = Some(t);
                }
                _ => {}
            }
        }
        let overlap = |(a, b): (u64, u64), (c, d): (u64, u64)| b.min(d).saturating_sub(a.max(c));
        let closed = |h: &(u64, Option<u64>)| (h.0, h.1.unwrap_or(end.max(h.0)));
        let admittance: u64 = holds.iter().map(|h| closed(h).1 - h.0).sum();
        let windows: Vec<(u64, u64)> = guides
            .iter()
            .map(|g| (tick(g.start), tick(g.start + g.duration())))
            .collect();
        let window_ticks: u64 = windows.iter().map(|w| w.1 - w.0).sum();
        let in_windows: u64 = holds
            .iter()
            .map(|h| windows.iter().map(|w| overlap(closed(h), *w)).sum::<u64>())
            .sum();
        // The hold in force at the release, else the last one that ended before it.
        let hold = holds
            .iter()
            .rev()
            .find(|h| h.0 <= release && h.1.is_none_or(|l| l > release))
            .or_else(|| {
                holds
                    .iter()
                    .rev()
                    .find(|h| h.1.is_some_and(|l| l <= release))
            });
        let handover = hold.and_then(|h| h.1);
        let drift = handover.and_then(|h| {
            let (a, b) = (release.min(h), release.max(h));
            let (_, q0) = self.q_at_or_after(a)?;
            let p0 = panda.ee_pose(&JointVec::from(q0)).translation.vector;
            let far = (a..=b)
                .filter_map(|k| self.q.get(k as usize).copied().flatten())
                .map(|q| (panda.ee_pose(&JointVec::from(q)).translation.vector - p0).norm())
                .fold(0.0f64, f64::max);
            Some(far * 1e3)
        });
        Some(LeadThrough {
            entries,
            exits,
            admittance_s: admittance as f64 * TICK,
            admittance_share_of_guides: if window_ticks == 0 {
                0.0
            } else {
                in_windows as f64 / window_ticks as f64
            },
            release_s,
            handover_after_release_s: handover.map(|h| (h as f64 - release as f64) * TICK),
            drift_after_release_mm: drift,
        })
    }

    /// [`PushRecovery`] of each push; `delay_ticks`: the planner's δ (a plan deployed at `d`
    /// was planned from state `d − δ`).
    pub fn push_recoveries(&self, pushes: &[Push], delay_ticks: u64) -> Vec<PushRecovery> {
        pushes
            .iter()
            .map(|p| {
                let end_s = p.start + p.duration;
                let start = (p.start / TICK).round().max(0.0) as u64;
                let end = (end_s / TICK).round().max(0.0) as u64;
                let entered = self
                    .modes
                    .iter()
                    .find(|m| m.1 && m.0 >= start && m.0 <= end);
                let back = entered.and_then(|e| self.modes.iter().find(|m| !m.1 && m.0 > e.0));
                let back_in = match (entered, back) {
                    (None, _) => Some(0.0),
                    (Some(_), Some(b)) => Some((b.0 as f64 - end as f64) * TICK),
                    (Some(_), None) => None,
                };
                let from = end.max(back.map_or(0, |b| b.0));
                let on_plan = (from as usize..self.traj.len()).find_map(|k| {
                    let (_, deploy) = self.traj[k]?;
                    let (admittance, _) = self.mode_at(k as u64);
                    (!admittance && deploy >= from + delay_ticks)
                        .then_some((k as f64 - end as f64) * TICK)
                });
                PushRecovery {
                    end_s,
                    admittance: entered.is_some(),
                    back_in_trajectory_s: back_in,
                    back_on_plan_s: on_plan,
                }
            })
            .collect()
    }
}

/// The JSON summary of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    /// Which robot ran it: `sim`, `robot` or `emulator` (the same fields mean the same).
    pub backend: String,
    /// Which arm: `panda` or `fr3` (on a robot, the one it reported at connect).
    pub arm: String,
    /// The robot's (or the emulator's) address; null for the simulator.
    pub robot_ip: Option<String>,
    pub clock: String,
    pub namespace: String,
    /// `completed` (the goal was reached at T_F, see [`GoalCheck`]), or what happened instead:
    /// `goal not reached`, `safe stopped`, `aborted: <process>`, or how the bridge ended
    /// ([`RunStatus`], written as its text).
    pub status: RunStatus,
    /// The end effector against the goal at T_F, and the scenario's tolerance.
    pub goal_check: GoalCheck,
    pub final_q: [f64; NJ],
    pub goal_q: [f64; NJ],
    /// Eq. (23): distance of the final end-effector position from the goal's (mm).
    pub final_position_error_mm: f64,
    pub final_orientation_error_deg: f64,
    pub max_abs_dq: [f64; NJ],
    pub limit_violations: u64,
    /// Per joint: the fraction of ticks in [0.1 T_F, 0.9 T_F] with |q̇ᵢ| < 0.01 rad/s.
    pub stiction_exposure: [f64; NJ],
    /// Commands missing at the bridge's deadline plus plans missing at their deployment tick.
    pub deadline_misses: u64,
    pub command_misses: u64,
    pub plan_misses: u64,
    pub ticks: u64,
    pub mode_switches: u64,
    pub safe_stops: u64,
    pub reflexes: u64,
    pub bad_commands: u64,
    /// Velocity commands the bridge had to rate-limit (0 when the gate's view was current).
    pub rate_limited_commands: u64,
    pub replans: u64,
    pub replan_failures: u64,
    /// The planner's replanning period and planning delay δ, in 1 ms ticks (its status);
    /// null if it never reported.
    pub metaperiod_ticks: Option<u32>,
    pub delay_ticks: Option<u32>,
    /// The planner process's CPU time (s), its share of one core over the run (bridge start to
    /// end) and per replan (µs); null when it could not be read.
    pub planner_cpu_s: Option<f64>,
    pub planner_cpu_share: Option<f64>,
    pub planner_cpu_per_replan_us: Option<f64>,
    /// Closed-loop null-space drift ([`Drift`]): end-effector distance between the measured
    /// pose and the plan in force's, over [0, T_F] in trajectory mode (mm); null without data.
    pub nullspace_drift: Option<Drift>,
    /// One entry per scenario push ([`PushRecovery`]).
    pub pushes: Vec<PushRecovery>,
    /// A lead-through's switches, admittance time, hand-over and drift after the release
    /// ([`LeadThrough`]; scenarios with `[[guides]]` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub leadthrough: Option<LeadThrough>,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
    pub simulated_s: f64,
    pub wall_s: f64,
    pub events: Vec<String>,
    pub processes: Vec<ProcessReport>,
    pub run_dir: String,
    /// The Rerun recording of the run (`rerun FILE` opens it); null with `--no-record`.
    pub recording: Option<String>,
    /// The viewer the run was streamed to (`--connect`).
    pub viewer: Option<String>,
    /// σ of the friction estimate (eq. 24) per joint near zero velocity (the bins within the
    /// run's `[friction] near_zero`, 0.02 rad/s by default) and elsewhere (Nm; the paper's
    /// Fig. 8); null where a joint had too few samples.
    pub friction_sigma_near_zero_nm: Option<[Option<f64>; NJ]>,
    pub friction_sigma_elsewhere_nm: Option<[Option<f64>; NJ]>,
    /// A soak's goals and resources (`[soak]` scenarios only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub soak: Option<SoakReport>,
    /// A sequence of goals (`[[goals]]` scenarios only, ARCHITECTURE §12): every goal judged
    /// at its own T_F as a soak's are (no resources).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sequence: Option<SoakReport>,
}

/// What a soak did: every goal's outcome, and every process's memory and CPU.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub goals: Vec<crate::soak::GoalOutcome>,
    pub reached: usize,
    pub refused: usize,
    /// Not reached because the operator held the arm until the planner could no longer make
    /// T_F (the outcome names the hold and the planner's reason).
    pub interrupted: usize,
    pub not_reached: usize,
    pub resources: Vec<crate::soak::ResourceSummary>,
}

impl SoakReport {
    /// Judges every goal (the scenario's first, then the soak's: `(id, q_f, t_f)`) at its T_F
    /// from the observed states, or by the planner's refusal.
    pub fn new(
        panda: &ArmModel,
        observed: &Observed,
        goals: &[(u64, [f64; NJ], f64)],
        refused: &[(u64, String)],
        replan_failures: &[(u64, String)],
        tolerance: (f64, f64),
        resources: Vec<crate::soak::ResourceSummary>,
    ) -> Self {
        let tick_of = |t: f64| (t / TICK).round() as u64;
        let goals: Vec<crate::soak::GoalOutcome> = goals
            .iter()
            .enumerate()
            .map(|(i, &(id, q_f, t_f))| {
                if let Some((_, why)) = refused.iter().find(|(r, _)| *r == id) {
                    return crate::soak::GoalOutcome {
                        id,
                        t_f,
                        outcome: format!("refused: {why}"),
                        error_mm: None,
                        error_deg: None,
                    };
                }
                match observed.q_at_or_after(tick_of(t_f)) {
                    Some((_, q)) => {
                        let (mm, deg) = pose_error(panda, &q, &q_f);
                        let ok = mm <= tolerance.0 && deg <= tolerance.1;
                        // Not reached because the operator held the arm until too little time
                        // was left: the planner said so (its replans after the hold failed).
                        let from = if i == 0 { 0 } else { tick_of(goals[i - 1].2) };
                        let why = replan_failures.iter().find(|(g, _)| *g == id);
                        let outcome = match (ok, observed.last_hold_in(from, tick_of(t_f)), why) {
                            (true, _, _) => "reached".to_string(),
                            (false, Some((a, b)), Some((_, why))) => format!(
                                "interrupted: the operator held the arm {:.3}–{:.3} s, {:.2} s \
                                 before T_F; the planner: {why}",
                                a as f64 * TICK,
                                b as f64 * TICK,
                                t_f - b as f64 * TICK
                            ),
                            // Missed all the same: said with what happened in its window, so
                            // that no goal is missed without a word (still "not reached").
                            (false, Some((a, b)), None) => format!(
                                "not reached ({mm:.2} mm) after the operator held the arm \
                                 {:.3}–{:.3} s, {:.2} s before T_F",
                                a as f64 * TICK,
                                b as f64 * TICK,
                                t_f - b as f64 * TICK
                            ),
                            (false, None, Some((_, why))) => {
                                format!("not reached ({mm:.2} mm); the planner: {why}")
                            }
                            (false, None, None) => format!("not reached ({mm:.2} mm)"),
                        };
                        crate::soak::GoalOutcome {
                            id,
                            t_f,
                            outcome,
                            error_mm: Some(mm),
                            error_deg: Some(deg),
                        }
                    }
                    None => crate::soak::GoalOutcome {
                        id,
                        t_f,
                        outcome: "not reached (no state seen at its T_F)".into(),
                        error_mm: None,
                        error_deg: None,
                    },
                }
            })
            .collect();
        let count = |p: &dyn Fn(&str) -> bool| goals.iter().filter(|g| p(&g.outcome)).count();
        SoakReport {
            reached: count(&|o| o == "reached"),
            refused: count(&|o| o.starts_with("refused")),
            interrupted: count(&|o| o.starts_with("interrupted")),
            not_reached: count(&|o| o.starts_with("not reached")),
            goals,
            resources,
        }
    }

    /// The soak's status: `completed` when every goal was reached, refused with a reason or
    /// interrupted by the operator.
    pub fn status(&self) -> RunStatus {
        if self.not_reached == 0 {
            RunStatus::Completed
        } else {
            RunStatus::GoalsNotReached {
                ids: self
                    .goals
                    .iter()
                    .filter(|g| g.outcome.starts_with("not reached"))
                    .map(|g| g.id)
                    .collect(),
                of: self.goals.len(),
            }
        }
    }

    /// A sequence's status: `completed` only when every goal was reached (a refused or
    /// interrupted one is a goal of the scenario not reached).
    pub fn sequence_status(&self) -> RunStatus {
        if self.reached == self.goals.len() {
            RunStatus::Completed
        } else {
            RunStatus::GoalsNotReached {
                ids: self
                    .goals
                    .iter()
                    .filter(|g| g.outcome != "reached")
                    .map(|g| g.id)
                    .collect(),
                of: self.goals.len(),
            }
        }
    }

    /// The sequence's lines: one per goal.
    pub fn print_sequence(&self) {
        out!(
            "goals           {} of {} reached",
            self.reached,
            self.goals.len()
        );
        for g in &self.goals {
            let err = match (g.error_mm, g.error_deg) {
                (Some(mm), Some(deg)) => format!(" ({mm:.3} mm, {deg:.3} deg)"),
                _ => String::new(),
            };
            out!(
                "goal            {} (T_F {:.3} s): {}{err}",
                g.id,
                g.t_f,
                g.outcome
            );
        }
    }

    fn print_human(&self) {
        out!(
            "soak goals      {} reached, {} refused, {} interrupted, {} not reached (of {})",
            self.reached,
            self.refused,
            self.interrupted,
            self.not_reached,
            self.goals.len()
        );
        for g in self
            .goals
            .iter()
            .filter(|g| g.outcome != "reached")
            .take(10)
        {
            out!(
                "soak goal       {} (T_F {:.3} s): {}",
                g.id,
                g.t_f,
                g.outcome
            );
        }
        for r in &self.resources {
            out!(
                "resources       {:<10} RSS {:>7} kB after 10 s, {:>7} kB at the end (max {:>7})   CPU {:.1} s ({:.0} % of a core)",
                r.process,
                r.rss_first_kb,
                r.rss_last_kb,
                r.rss_max_kb,
                r.cpu_s,
                100.0 * r.cpu_share
            );
        }
    }
}

/// Whether a run reached its goal: the end-effector pose of the measured state at T_F (the
/// first the launcher saw at or after it; the bridge's final state if it saw none) against the
/// goal's, within the scenario's `goal_tolerance_mm` and `goal_tolerance_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GoalCheck {
    pub reached: bool,
    pub position_error_mm: f64,
    pub orientation_error_deg: f64,
    pub tolerance_mm: f64,
    pub tolerance_deg: f64,
    /// Tick of the state it was judged at.
    pub tick: u64,
}

/// Distance (mm) and rotation (deg) of the end effector at `q` from its pose at `goal`.
fn pose_error(panda: &ArmModel, q: &[f64; NJ], goal: &[f64; NJ]) -> (f64, f64) {
    let reached = panda.ee_pose(&JointVec::from(*q));
    let target = panda.ee_pose(&JointVec::from(*goal));
    (
        (reached.translation.vector - target.translation.vector).norm() * 1e3,
        (target.rotation * reached.rotation.inverse())
            .angle()
            .to_degrees(),
    )
}

/// The parts of a summary that are not in the run report.
#[derive(Debug, Clone, Default)]
pub struct RunContext {
    pub scenario: String,
    /// `sim`, `robot` or `emulator`.
    pub backend: String,
    /// `panda` or `fr3`.
    pub arm: String,
    /// The robot's (or the emulator's) address; none for the simulator.
    pub robot_ip: Option<String>,
    pub clock: String,
    pub namespace: String,
    /// How the run ended as the launcher saw it ([`RunStatus::Completed`]: the bridge finished
    /// normally; [`Summary::new`] then judges the goal).
    pub status: RunStatus,
    pub goal: [f64; NJ],
    /// The measured state the goal is judged at (tick, q), see [`GoalCheck`].
    pub state_at_tf: Option<(u64, [f64; NJ])>,
    /// The scenario's `goal_tolerance_mm`, `goal_tolerance_deg`.
    pub tolerance: (f64, f64),
    /// The stack's processes (the bridge aside) that were not running when the run ended.
    pub lost: Vec<Lost>,
    pub plan_misses: u64,
    pub mode_switches: u64,
    pub replans: u64,
    pub replan_failures: u64,
    pub metaperiod_ticks: Option<u32>,
    pub delay_ticks: Option<u32>,
    /// Wall time from the bridge's start to its end (s).
    pub run_wall_s: f64,
    pub nullspace_drift: Option<Drift>,
    pub pushes: Vec<PushRecovery>,
    pub leadthrough: Option<LeadThrough>,
    pub wall_s: f64,
    pub events: Vec<String>,
    pub processes: Vec<ProcessReport>,
    pub run_dir: String,
    pub recording: Option<String>,
    pub viewer: Option<String>,
    pub friction_near_zero: Option<[Option<f64>; NJ]>,
    pub friction_elsewhere: Option<[Option<f64>; NJ]>,
}

impl Summary {
    /// Combines the bridge's last run report with the run's context.
    pub fn new(panda: &ArmModel, report: &RunReport, ctx: RunContext) -> Self {
        let (final_mm, final_deg) = pose_error(panda, &report.final_q, &ctx.goal);
        let (tick, q) = ctx.state_at_tf.unwrap_or((report.tick, report.final_q));
        let (mm, deg) = pose_error(panda, &q, &ctx.goal);
        let goal_check = GoalCheck {
            reached: mm <= ctx.tolerance.0 && deg <= ctx.tolerance.1,
            position_error_mm: mm,
            orientation_error_deg: deg,
            tolerance_mm: ctx.tolerance.0,
            tolerance_deg: ctx.tolerance.1,
            tick,
        };
        let status = ctx
            .status
            .judge(goal_check.reached, &ctx.lost, report.safe_stops);
        let exposure = std::array::from_fn(|i| {
            if report.window_ticks == 0 {
                0.0
            } else {
                report.still_ticks[i] as f64 / report.window_ticks as f64
            }
        });
        let planner_cpu_s = ctx
            .processes
            .iter()
            .find(|p| p.name == "planner")
            .and_then(|p| p.cpu_s);
        let planner_cpu_share = planner_cpu_s
            .filter(|_| ctx.run_wall_s > 0.0)
            .map(|c| c / ctx.run_wall_s);
        let planner_cpu_per_replan_us = planner_cpu_s
            .filter(|_| ctx.replans > 0)
            .map(|c| c * 1e6 / ctx.replans as f64);
        Summary {
            scenario: ctx.scenario,
            backend: ctx.backend,
            arm: ctx.arm,
            robot_ip: ctx.robot_ip,
            clock: ctx.clock,
            namespace: ctx.namespace,
            status,
            goal_check,
            final_q: report.final_q,
            goal_q: ctx.goal,
            final_position_error_mm: final_mm,
            final_orientation_error_deg: final_deg,
            max_abs_dq: report.max_abs_dq,
            limit_violations: report.limit_violations,
            stiction_exposure: exposure,
            deadline_misses: report.missed_commands + ctx.plan_misses,
            command_misses: report.missed_commands,
            plan_misses: ctx.plan_misses,
            ticks: report.ticks,
            mode_switches: ctx.mode_switches,
            safe_stops: report.safe_stops,
            reflexes: report.reflexes,
            bad_commands: report.bad_commands,
            rate_limited_commands: report.rate_limited_commands,
            replans: ctx.replans,
            replan_failures: ctx.replan_failures,
            metaperiod_ticks: ctx.metaperiod_ticks,
            delay_ticks: ctx.delay_ticks,
            planner_cpu_s,
            planner_cpu_share,
            planner_cpu_per_replan_us,
            nullspace_drift: ctx.nullspace_drift,
            pushes: ctx.pushes,
            leadthrough: ctx.leadthrough,
            latency_p50_us: report.latency_p50_us,
            latency_p99_us: report.latency_p99_us,
            latency_max_us: report.latency_max_us,
            simulated_s: report.tick as f64 * 1e-3,
            wall_s: ctx.wall_s,
            events: ctx.events,
            processes: ctx.processes,
            run_dir: ctx.run_dir,
            recording: ctx.recording,
            viewer: ctx.viewer,
            friction_sigma_near_zero_nm: ctx.friction_near_zero,
            friction_sigma_elsewhere_nm: ctx.friction_elsewhere,
            soak: None,
            sequence: None,
        }
    }

    /// Prints the summary for people.
    pub fn print_human(&self) {
        let row = |v: &[f64; NJ], scale: f64| {
            v.iter()
                .map(|x| format!("{:>8.3}", x * scale))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let robot = match &self.robot_ip {
            Some(ip) => format!("{} backend at {ip}, {}", self.backend, self.arm),
            None => format!("{} backend, {}", self.backend, self.arm),
        };
        out!(
            "scenario        {}  ({} clock, namespace {}, {robot})",
            self.scenario,
            self.clock,
            self.namespace
        );
        let g = &self.goal_check;
        out!(
            "status          {}   (at T_F {:.3} mm, {:.3} deg from the goal; tolerance {} mm, {} deg)",
            self.status,
            g.position_error_mm,
            g.orientation_error_deg,
            g.tolerance_mm,
            g.tolerance_deg
        );
        out!(
            "time            {:.3} s simulated in {:.2} s wall ({} ticks)",
            self.simulated_s,
            self.wall_s,
            self.ticks
        );
        out!("final q         {} rad", row(&self.final_q, 1.0));
        out!("goal q          {} rad", row(&self.goal_q, 1.0));
        out!(
            "final error     {:.3} mm, {:.3} deg (end effector, eq. 23)",
            self.final_position_error_mm,
            self.final_orientation_error_deg
        );
        out!("max |dq|        {} rad/s", row(&self.max_abs_dq, 1.0));
        out!(
            "still (%)       {}   (|dq| < {STILL_VELOCITY} rad/s in [0.1, 0.9] T_F)",
            row(&self.stiction_exposure, 100.0)
        );
        out!(
            "replans         {} ({} failed)   mode switches {}   safe stops {}   reflexes {}",
            self.replans,
            self.replan_failures,
            self.mode_switches,
            self.safe_stops,
            self.reflexes
        );
        if let (Some(m), Some(d)) = (self.metaperiod_ticks, self.delay_ticks) {
            let cpu = match (self.planner_cpu_s, self.planner_cpu_share) {
                (Some(c), Some(f)) => format!(
                    "   CPU {c:.2} s ({:.0} % of a core, {:.0} µs per replan)",
                    f * 100.0,
                    self.planner_cpu_per_replan_us.unwrap_or(0.0)
                ),
                _ => String::new(),
            };
            out!("planner         metaperiod {m} ms, delay {d} ms{cpu}");
        }
        if let Some(d) = &self.nullspace_drift {
            out!(
                "drift           {:.3} mm max, {:.3} mm rms (end effector vs plan in force, {} ticks)",
                d.max_mm,
                d.rms_mm,
                d.ticks
            );
        }
        for p in &self.pushes {
            let s = |x: Option<f64>| x.map_or("never".to_string(), |v| format!("{v:+.3} s"));
            out!(
                "push            ends {:.3} s{}: back on a plan {}",
                p.end_s,
                if p.admittance {
                    format!(", back in trajectory {}", s(p.back_in_trajectory_s))
                } else {
                    " (no admittance)".to_string()
                },
                s(p.back_on_plan_s)
            );
        }
        if let Some(l) = &self.leadthrough {
            let s = |x: Option<f64>, f: &dyn Fn(f64) -> String| x.map_or("-".to_string(), f);
            out!(
                "lead-through    {} entries, {} exits, {:.2} s in admittance ({:.1} % of the guide); released {:.3} s, handed over {}, drift {}",
                l.entries,
                l.exits,
                l.admittance_s,
                100.0 * l.admittance_share_of_guides,
                l.release_s,
                s(l.handover_after_release_s, &|v| format!("{v:+.3} s")),
                s(l.drift_after_release_mm, &|v| format!("{v:.3} mm"))
            );
        }
        out!(
            "limits          {} violations   deadline misses {} (commands {}, plans {})   rate-limited {}",
            self.limit_violations,
            self.deadline_misses,
            self.command_misses,
            self.plan_misses,
            self.rate_limited_commands
        );
        if self.latency_max_us > 0.0 {
            out!(
                "latency         state → command p50 {:.0} µs  p99 {:.0} µs  max {:.0} µs",
                self.latency_p50_us,
                self.latency_p99_us,
                self.latency_max_us
            );
        }
        if let (Some(a), Some(b)) = (
            &self.friction_sigma_near_zero_nm,
            &self.friction_sigma_elsewhere_nm,
        ) {
            let cell = |x: &Option<f64>| x.map_or("       -".to_string(), |v| format!("{v:>8.3}"));
            let row = |v: &[Option<f64>; NJ]| v.iter().map(cell).collect::<Vec<_>>().join(" ");
            out!(
                "σ friction     {} Nm  near zero velocity (eq. 24, Fig. 8)",
                row(a)
            );
            out!("               {} Nm  elsewhere", row(b));
        }
        for e in &self.events {
            out!("event           {e}");
        }
        for p in &self.processes {
            if p.restarts > 0 || !(p.exit == "0" || p.exit == "terminated") {
                out!(
                    "process         {} (pid {}): exit {}, {} restarts, log {}",
                    p.name,
                    p.pid,
                    p.exit,
                    p.restarts,
                    p.log
                );
            }
        }
        if let Some(soak) = &self.soak {
            soak.print_human();
        }
        out!("run files       {}", self.run_dir);
        if let Some(r) = &self.recording {
            out!("recording       {r}   (open it: rerun {r})");
        }
        if let Some(v) = &self.viewer {
            out!("viewer          streamed to {v}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::Role;

    fn report() -> RunReport {
        RunReport {
            tick: 1000,
            ticks: 1000,
            final_q: [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0],
            max_abs_dq: [0.1; NJ],
            limit_violations: 0,
            window_ticks: 800,
            still_ticks: [400, 0, 800, 0, 0, 0, 0],
            missed_commands: 2,
            safe_stops: 0,
            reflexes: 0,
            bad_commands: 0,
            rate_limited_commands: 0,
            velocity_ticks: 1000,
            torque_ticks: 0,
            latency_p50_us: 0.0,
            latency_p99_us: 0.0,
            latency_max_us: 0.0,
            finished: 1,
            reserved: 0,
        }
    }

    fn traj(k: u64, q_mpc: [f64; NJ], deploy: u64) -> TrajectoryMsg {
        TrajectoryMsg {
            goal_id: 1,
            plan_deploy_tick: deploy,
            q_mpc,
            jacobian_rank: 6,
            ..TrajectoryMsg::zeroed(k)
        }
    }

    fn mode(tick: u64, m: Mode) -> ModeEvent {
        ModeEvent {
            tick,
            mode: m as u32,
            previous: 1 - m as u32,
            reason: 0,
            reserved: 0,
            tau_ext_max: 5.0,
            switches: 1,
        }
    }

    #[test]
    fn leadthrough_switches_admittance_time_handover_and_drift() {
        let p = ArmModel::panda().expect("urdf");
        let q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
        let guide = Guide {
            start: 0.5,
            waypoints: vec![[0.0, 0.1, 0.0]],
            durations: vec![1.0],
            pauses: vec![0.5],
            ..Guide::default()
        };
        assert!(Observed::with_capacity(0).leadthrough(&p, &[]).is_none());
        let mut o = Observed::with_capacity(0);
        // The release at 2.0 s (0.5 + 1.0 + 0.5); joint 1 turns 1 mrad per tick from 2.0 s
        // to 2.1 s, then the arm rests.
        for k in 0..3000u64 {
            let mut s = StateMsg::zeroed(k);
            s.q = q0;
            s.q[0] = 1e-3 * (k.clamp(2000, 2100) - 2000) as f64;
            o.on_state(&s);
        }
        o.on_mode(&mode(600, Mode::Admittance));
        o.on_mode(&mode(1200, Mode::Trajectory));
        o.on_mode(&mode(1300, Mode::Admittance));
        o.on_mode(&mode(2300, Mode::Trajectory));
        let l = o
            .leadthrough(&p, std::slice::from_ref(&guide))
            .expect("guides");
        assert_eq!((l.entries, l.exits), (2, 2));
        assert!((l.admittance_s - 1.6).abs() < 1e-9, "{l:?}");
        // The guide's window is 0.5..2.0 s: 0.6 + 0.7 s of it in admittance.
        assert!((l.admittance_share_of_guides - 1.3 / 1.5).abs() < 1e-9);
        assert!((l.release_s - 2.0).abs() < 1e-12);
        assert!((l.handover_after_release_s.expect("handed over") - 0.3).abs() < 1e-9);
        // 0.1 rad on joint 1 at the flange's distance from the axis (FK, independently).
        let a = p.ee_pose(&JointVec::from(q0)).translation.vector;
        let mut q1 = q0;
        q1[0] = 0.1;
        let b = p.ee_pose(&JointVec::from(q1)).translation.vector;
        let want = (a - b).norm() * 1e3;
        let got = l.drift_after_release_mm.expect("drift");
        assert!((got - want).abs() < 1e-9 && want > 10.0, "{got} vs {want}");
        // Still in admittance at the end: no hand-over, the hold counted to the last state.
        let mut o2 = o.clone();
        o2.modes.truncate(3);
        let l = o2.leadthrough(&p, &[guide]).expect("guides");
        assert_eq!(
            (l.entries, l.exits, l.handover_after_release_s),
            (2, 1, None)
        );
        assert!((l.admittance_s - (0.6 + 1.7)).abs() < 1e-9, "{l:?}");
    }

    #[test]
    fn drift_is_the_ee_distance_from_the_plan_and_pushes_are_timed_from_their_end() {
        let p = ArmModel::panda().expect("urdf");
        let q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
        let mut moved = q0;
        moved[1] += 0.001; // about 0.5 mm at the flange
        let d_moved = (p.ee_pose(&JointVec::from(moved)).translation.vector
            - p.ee_pose(&JointVec::from(q0)).translation.vector)
            .norm()
            * 1e3;
        let mut o = Observed::with_capacity(0);
        // A plan every 100 ticks, deployed at its slot; δ = 20 ticks.
        let deploy = |k: u64| k / 100 * 100;
        // Ticks 0..1000 on the plan, except ticks 300..310 off it by `moved`; a push from
        // 0.5 s to 0.6 s, admittance from tick 520 to 650, the next plan at 700 (state 680).
        for k in 0..1000u64 {
            let mut s = StateMsg::zeroed(k);
            s.q = if (301..=310).contains(&k) { moved } else { q0 };
            o.on_state(&s);
            o.on_trajectory(&traj(k, q0, deploy(k)));
        }
        o.on_mode(&mode(520, Mode::Admittance));
        o.on_mode(&mode(650, Mode::Trajectory));
        let push = Push {
            start: 0.5,
            duration: 0.1,
            ..Push::default()
        };
        let r = o.push_recoveries(std::slice::from_ref(&push), 20);
        assert_eq!(r.len(), 1);
        assert!(r[0].admittance);
        assert!((r[0].back_in_trajectory_s.unwrap() - 0.05).abs() < 1e-9);
        // The first tick whose plan was planned from state ≥ 650: the plan deployed at 700.
        assert!((r[0].back_on_plan_s.unwrap() - 0.1).abs() < 1e-9);
        // Off the plan at 10 ticks; the push (ticks 500..700) is left out even off the plan.
        let mut pushed = o.clone();
        for k in 500..700u64 {
            let mut s = StateMsg::zeroed(k + 1);
            s.q = moved;
            pushed.on_state(&s);
        }
        let d = pushed.drift(&p, 1.0, &[push], 20).expect("drift");
        assert!(
            (d.max_mm - d_moved).abs() < 1e-9,
            "{} vs {d_moved}",
            d.max_mm
        );
        assert!((d.rms_mm - d_moved * (10.0 / d.ticks as f64).sqrt()).abs() < 1e-9);
        assert_eq!(d.ticks, 1000 - 200 - 1, "tick 999 has no state 1000");
        // A push without admittance: back on the first plan planned from a state after it.
        let r = o.push_recoveries(
            &[Push {
                start: 0.8,
                duration: 0.05,
                ..Push::default()
            }],
            20,
        );
        assert!(!r[0].admittance);
        assert_eq!(r[0].back_in_trajectory_s, Some(0.0));
        // Ends at tick 850; the plan deployed at 900 was planned from state 880 ≥ 850.
        assert!((r[0].back_on_plan_s.unwrap() - 0.05).abs() < 1e-9);
    }

    #[test]
    fn a_soak_goal_held_by_the_operator_until_the_planner_gave_up_is_interrupted() {
        let p = ArmModel::panda().expect("urdf");
        let q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
        let mut away = q0;
        away[0] += 0.3;
        let mut o = Observed::with_capacity(0);
        for k in 0..3000u64 {
            let mut s = StateMsg::zeroed(k);
            // At goal 1's T_F (tick 1000) on it; at goals 2's and 3's (2000, 2999) away.
            s.q = if k < 1500 { q0 } else { away };
            o.on_state(&s);
        }
        // The operator held the arm during goal 2 (ticks 1600..1900), not during goal 3.
        o.on_mode(&mode(1600, Mode::Admittance));
        o.on_mode(&mode(1900, Mode::Trajectory));
        let goals = [(1, q0, 1.0), (2, q0, 2.0), (3, q0, 2.999), (4, q0, 2.9995)];
        let failures = [
            (2, "infeasible: joint 1 …".to_string()),
            (3, "infeasible: joint 2 …".to_string()),
        ];
        let refused = [(4, "T_F is in the past".to_string())];
        let r = SoakReport::new(&p, &o, &goals, &refused, &failures, (1.0, 0.5), vec![]);
        let outcomes: Vec<&str> = r.goals.iter().map(|g| g.outcome.as_str()).collect();
        assert_eq!(outcomes[0], "reached");
        assert_eq!(
            outcomes[1],
            "interrupted: the operator held the arm 1.600–1.900 s, 0.10 s before T_F; the \
             planner: infeasible: joint 1 …"
        );
        // Goal 3 failed its replans without a hold: a failure of the stack, not the operator's.
        assert!(
            outcomes[2].starts_with("not reached (")
                && outcomes[2].ends_with(" mm); the planner: infeasible: joint 2 …"),
            "{}",
            outcomes[2]
        );
        assert_eq!(outcomes[3], "refused: T_F is in the past");
        assert_eq!(
            (r.reached, r.interrupted, r.not_reached, r.refused),
            (1, 1, 1, 1)
        );
        assert_eq!(r.status().to_string(), "goals not reached: 1 of 4 (ids 3)");
        // Held, but the planner never gave up: missed all the same, and said with the hold.
        let r = SoakReport::new(&p, &o, &goals, &refused, &failures[1..], (1.0, 0.5), vec![]);
        let g2 = &r.goals[1].outcome;
        assert!(
            g2.starts_with("not reached (")
                && g2.ends_with(
                    " mm) after the operator held the arm 1.600–1.900 s, 0.10 s before T_F"
                ),
            "{g2}"
        );
        assert_eq!((r.interrupted, r.not_reached), (0, 2));
    }

    #[test]
    fn exposure_and_errors_from_the_report() {
        let p = ArmModel::panda().expect("urdf");
        let r = report();
        let ctx = RunContext {
            goal: r.final_q,
            plan_misses: 3,
            ..RunContext::default()
        };
        let s = Summary::new(&p, &r, ctx);
        assert_eq!(s.stiction_exposure[0], 0.5);
        assert_eq!(s.stiction_exposure[2], 1.0);
        assert_eq!(s.deadline_misses, 5);
        assert!(s.final_position_error_mm < 1e-9);
        // 1 cm along z moves the flange by about 1 cm.
        let mut g = r.final_q;
        g[1] += 0.01;
        let s = Summary::new(
            &p,
            &r,
            RunContext {
                goal: g,
                ..RunContext::default()
            },
        );
        assert!(s.final_position_error_mm > 1.0 && s.final_position_error_mm < 20.0);
    }

    #[test]
    fn completed_only_when_the_goal_is_reached_at_tf_else_what_happened() {
        let p = ArmModel::panda().expect("urdf");
        let r = report();
        let mut off = r.final_q;
        off[1] += 0.01; // ~1 cm from the goal
        let ctx = |status: RunStatus, state: [f64; NJ], lost: &[Role]| RunContext {
            status,
            goal: r.final_q,
            state_at_tf: Some((5000, state)),
            tolerance: (1.0, 0.5),
            lost: lost
                .iter()
                .map(|&role| Lost {
                    role,
                    exit: "signal 9".into(),
                })
                .collect(),
            ..RunContext::default()
        };
        let completed = RunStatus::Completed;
        let s = Summary::new(&p, &r, ctx(completed.clone(), r.final_q, &[]));
        assert_eq!(s.status.to_string(), "completed");
        assert!(s.goal_check.reached && s.goal_check.tick == 5000);
        // Judged at T_F, not at the run's end: the final state is on the goal, T_F's is not.
        let s = Summary::new(&p, &r, ctx(completed.clone(), off, &[]));
        assert_eq!(s.status.to_string(), "goal not reached");
        assert!(s.goal_check.position_error_mm > 1.0 && s.final_position_error_mm < 1e-9);
        let s = Summary::new(&p, &r, ctx(completed.clone(), off, &[Role::Planner]));
        assert_eq!(s.status.to_string(), "aborted: planner (signal 9)");
        let mut stopped = r;
        stopped.safe_stops = 1;
        let s = Summary::new(&p, &stopped, ctx(completed.clone(), off, &[]));
        assert_eq!(s.status.to_string(), "safe stopped");
        // A reached goal after a safe stop and a restart is still a completed run.
        let s = Summary::new(&p, &stopped, ctx(completed.clone(), r.final_q, &[]));
        assert_eq!(s.status, RunStatus::Completed);
        // How the bridge ended wins over the goal.
        let s = Summary::new(&p, &r, ctx(RunStatus::Interrupted, r.final_q, &[]));
        assert_eq!(s.status.to_string(), "interrupted");
        // No state seen at T_F: the bridge's final state is judged.
        let s = Summary::new(
            &p,
            &r,
            RunContext {
                state_at_tf: None,
                ..ctx(completed, off, &[])
            },
        );
        assert_eq!(
            (s.status.to_string().as_str(), s.goal_check.tick),
            ("completed", r.tick)
        );
    }
}
