//! Teach and replay (ARCHITECTURE §11.2, §12): while a person leads the arm, each mark (`unstuck
//! mark`, a scenario's `marks` for the simulated person) and, with a pause time, each rest of
//! the arm in admittance after it moved records the arm's configuration as a waypoint; the
//! waypoints become a scenario whose `[[goals]]` replay them as fixed-time MPC motions with
//! null-space motion, one after the other.
//!
//! [`Teacher`] is the logic, fed one state, mode event and mark at a time (from `unstuck teach`'s
//! subscribers or the launcher's monitor); it knows no transport. A waypoint keeps the measured q
//! of the state it was taken at, its flange pose (forward kinematics, eq. 1, for the file's
//! comment) and the stack time since the previous waypoint (the first: since teaching started).
//!
//! Each goal's `tf` (its motion's duration, §12) is the taught time, rounded up to 0.1 s, but at
//! least [`feasible_duration`]: the time a minimum-jerk rest-to-rest motion between the two
//! configurations needs to stay within half of every joint's velocity, acceleration and jerk
//! limit (the other half is left for the null-space motion, the FR3's position-dependent
//! velocity bounds and the closed loop's corrections), and at least [`MIN_SEQ_TF`]. The MPC
//! minimises jerk within the full limits, so a motion the minimum-jerk profile makes within half
//! of them is one it can plan (`unstuck plan --q0 … --qf … --tf …` checks one solve).

use anyhow::{bail, Result};
use unstuck_model::{ArmModel, JointVec, Limits, NJ};
use unstuck_msgs::{Mode, TICK};

use crate::scenario::MIN_SEQ_TF;

/// Below this speed (rad/s) on every joint the arm counts as held still (the sensors' noise is
/// about 1e-3 rad/s in the simulator).
pub const STILL_VELOCITY: f64 = 0.02;

/// A pause makes a waypoint only when the arm moved this far (rad, on some joint) from the last
/// waypoint (or where teaching started): a person who holds the arm twice at one place made one
/// waypoint.
pub const MOVED: f64 = 0.05;

/// How a waypoint was taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Taken {
    /// A mark, with its label (may be empty).
    Mark(String),
    /// The arm held still in admittance for the pause time.
    Pause,
}

/// One taught waypoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoint {
    /// Tick of the state it was taken at.
    pub tick: u64,
    /// Measured joint positions (rad).
    pub q: [f64; NJ],
    /// Flange position (m, base frame) and ZYX Euler angles (rad) at `q`.
    pub position: [f64; 3],
    pub euler_zyx: [f64; 3],
    /// Stack time since the previous waypoint, or since teaching started (s).
    pub taught_s: f64,
    pub taken: Taken,
}

/// The teacher: waypoints from states, modes and marks.
#[derive(Debug)]
pub struct Teacher {
    model: ArmModel,
    /// Rest time that makes a waypoint (s); none: marks only.
    pause: Option<f64>,
    /// Stack times of scheduled marks (s, increasing) and the next one due.
    scheduled: Vec<f64>,
    next_scheduled: usize,
    /// Where and when teaching started: the first state.
    start: Option<(u64, [f64; NJ])>,
    /// The latest state: tick, q.
    latest: Option<(u64, [f64; NJ])>,
    admittance: bool,
    /// Tick from which every joint has been still (in admittance).
    still_since: Option<u64>,
    waypoints: Vec<Waypoint>,
}

impl Teacher {
    /// A teacher for `model`'s arm; `pause` (s, > 0) also takes a waypoint when the arm rests
    /// that long in admittance after it moved.
    pub fn new(model: ArmModel, pause: Option<f64>) -> Result<Self> {
        if let Some(p) = pause {
            if !(p.is_finite() && (0.05..=60.0).contains(&p)) {
                bail!("--pause: {p} s is outside [0.05, 60] s");
            }
        }
        Ok(Teacher {
            model,
            pause,
            scheduled: vec![],
            next_scheduled: 0,
            start: None,
            latest: None,
            admittance: false,
            still_since: None,
            waypoints: vec![],
        })
    }

    /// Marks at these stack times (s, increasing): a scenario's `marks`, the simulated
    /// person's. Each is taken at the first state at or after it.
    pub fn with_marks_at(mut self, times: &[f64]) -> Self {
        self.scheduled = times.to_vec();
        self
    }

    /// The waypoints so far.
    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// Where teaching started (the first state's q).
    pub fn start(&self) -> Option<[f64; NJ]> {
        self.start.map(|s| s.1)
    }

    /// A mode switch at `tick` (the supervisor's `ModeEvent`).
    pub fn on_mode(&mut self, _tick: u64, mode: Mode) {
        self.admittance = mode == Mode::Admittance;
        self.still_since = None;
    }

    /// A measured state (valid: the caller validated it). A state older than the latest is
    /// ignored. Returns the waypoint it made, if any (a scheduled mark or a pause).
    pub fn on_state(&mut self, tick: u64, q: &[f64; NJ], dq: &[f64; NJ]) -> Option<&Waypoint> {
        if self.latest.is_some_and(|(t, _)| tick <= t) {
            return None;
        }
        self.start.get_or_insert((tick, *q));
        self.latest = Some((tick, *q));
        let t = tick as f64 * TICK;
        if let Some(&due) = self.scheduled.get(self.next_scheduled) {
            if t + 0.5 * TICK >= due {
                let label = format!("marks[{}] at {due} s", self.next_scheduled);
                self.next_scheduled += 1;
                self.still_since = None;
                return self.take(Taken::Mark(label));
            }
        }
        let still = dq.iter().all(|v| v.abs() < STILL_VELOCITY);
        match (self.pause, self.admittance && still) {
            (Some(pause), true) => {
                let since = *self.still_since.get_or_insert(tick);
                let moved = self.moved_since_last(q);
                if moved && (tick - since) as f64 * TICK + 0.5 * TICK >= pause {
                    self.still_since = None;
                    return self.take(Taken::Pause);
                }
                None
            }
            _ => {
                self.still_since = None;
                None
            }
        }
    }

    /// A mark (`unstuck mark`): a waypoint at the latest state. Fails before the first state.
    pub fn on_mark(&mut self, label: &str) -> Result<&Waypoint> {
        if self.latest.is_none() {
            bail!("a mark before the first state: no configuration to keep");
        }
        self.still_since = None;
        Ok(self
            .take(Taken::Mark(label.to_string()))
            .expect("a state is there"))
    }

    fn moved_since_last(&self, q: &[f64; NJ]) -> bool {
        let from = match (self.waypoints.last(), self.start) {
            (Some(w), _) => w.q,
            (None, Some((_, q0))) => q0,
            (None, None) => return false,
        };
        (0..NJ).any(|i| (q[i] - from[i]).abs() >= MOVED)
    }

    fn take(&mut self, taken: Taken) -> Option<&Waypoint> {
        let (tick, q) = self.latest?;
        // A mark where a pause just made a waypoint (the arm not moved since) is the same
        // waypoint, marked: it takes the pause's place.
        let pause_here = self
            .waypoints
            .last()
            .is_some_and(|w| w.taken == Taken::Pause)
            && !self.moved_since_last(&q);
        if matches!(taken, Taken::Mark(_)) && pause_here {
            self.waypoints.pop();
        }
        let since = self
            .waypoints
            .last()
            .map_or(self.start.map_or(tick, |s| s.0), |w| w.tick);
        let ee = self.model.ee_pose(&JointVec::from(q));
        self.waypoints.push(Waypoint {
            tick,
            q,
            position: ee.translation.vector.into(),
            euler_zyx: unstuck_model::euler_zyx(&ee.rotation),
            taught_s: (tick - since) as f64 * TICK,
            taken,
        });
        self.waypoints.last()
    }

    /// The taught scenario: `q0` where teaching started, one `[[goals]]` joint goal per
    /// waypoint (its pose and how it was taken as a comment), each `tf` the taught time made
    /// feasible (the module's doc), null-space motion on. Read back with the run's arm's
    /// scenario reader before it is returned: what is written runs. Fails without a waypoint.
    pub fn scenario_toml(&self, name: &str, taught_by: &str) -> Result<String> {
        let Some((_, q0)) = self.start else {
            bail!("nothing taught: no state was seen");
        };
        if self.waypoints.is_empty() {
            bail!(
                "nothing taught: no mark{}",
                if self.pause.is_some() {
                    " and no pause"
                } else {
                    ""
                }
            );
        }
        let num = |v: &[f64]| {
            // `{:?}`: the shortest text that reads back as the same f64, always with a point.
            let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
            format!("[{}]", items.join(", "))
        };
        let mm = |v: &[f64; 3]| {
            let items: Vec<String> = v.iter().map(|x| format!("{:.4}", x)).collect();
            format!("[{}]", items.join(", "))
        };
        let ee0 = self.model.ee_pose(&JointVec::from(q0));
        let p0: [f64; 3] = ee0.translation.vector.into();
        let mut text = format!(
            "# Taught by {taught_by}: {} waypoints, replayed one after the other as fixed-time MPC\n\
             # motions with null-space motion (`unstuck run --scenario FILE`). Each tf is the\n\
             # motion's duration from the previous goal's T_F: the taught time, at least the\n\
             # minimum-jerk time within half of the arm's limits (ARCHITECTURE §12).\n\
             name = {name:?}\n\
             q0 = {}   # rad, where teaching started; flange at {} m\n\
             nullspace = true\n\
             loop = \"closed\"\n",
            self.waypoints.len(),
            num(&q0),
            mm(&p0),
        );
        let mut previous = q0;
        for (k, w) in self.waypoints.iter().enumerate() {
            let how = match &w.taken {
                Taken::Mark(l) if l.is_empty() => "a mark".to_string(),
                Taken::Mark(l) => format!("mark {l:?}"),
                Taken::Pause => "a pause".to_string(),
            };
            let feasible = feasible_duration(self.model.limits(), &previous, &w.q);
            // Up to the next 0.1 s (a whole-ms taught time is not rounded up by its binary error).
            let tf = (w.taught_s.max(feasible).max(MIN_SEQ_TF) * 10.0 - 1e-9).ceil() / 10.0;
            text.push_str(&format!(
                "\n# waypoint {} ({how}, t = {:.3} s): flange at {} m, ZYX {} rad\n\
                 [[goals]]\n\
                 goal = {}\n\
                 tf = {tf:.1}   # s: taught {:.3} s, feasible from {feasible:.3} s\n",
                k + 1,
                w.tick as f64 * TICK,
                mm(&w.position),
                mm(&w.euler_zyx),
                num(&w.q),
                w.taught_s,
            ));
            previous = w.q;
        }
        crate::scenario::Scenario::parse(&text, &self.model)
            .map_err(|e| anyhow::anyhow!("the taught scenario does not read back: {e:#}"))?;
        Ok(text)
    }
}

/// The duration (s) of a minimum-jerk rest-to-rest motion from `a` to `b` (q(t) = a + (b − a)
/// s(t/T), s = 10u³ − 15u⁴ + 6u⁵) that stays within half of every joint's velocity,
/// acceleration and jerk limit: its peaks are 1.875 d/T, 5.7735 d/T² and 60 d/T³ for a joint
/// moving d (the polynomial's closed-form maxima, at u = ½, u = ½ ∓ √3/6 and u = 0).
pub fn feasible_duration(limits: &Limits, a: &[f64; NJ], b: &[f64; NJ]) -> f64 {
    (0..NJ)
        .map(|i| {
            let d = (b[i] - a[i]).abs();
            let v = 1.875 * d / (0.5 * limits.dq_max[i]);
            let acc = (5.773_502_691_896_258 * d / (0.5 * limits.ddq_max[i])).sqrt();
            let jerk = (60.0 * d / (0.5 * limits.jerk_max[i])).cbrt();
            v.max(acc).max(jerk)
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Scenario, EQ22_Q0};

    fn panda() -> ArmModel {
        ArmModel::panda().expect("model")
    }

    /// q moving linearly from `a` to `b` over ticks [t0, t1], at rest outside.
    fn feed(
        t: &mut Teacher,
        from: u64,
        to: u64,
        a: [f64; NJ],
        b: [f64; NJ],
        t0: u64,
        t1: u64,
    ) -> usize {
        let mut made = 0;
        for tick in from..to {
            let u = ((tick.saturating_sub(t0)) as f64 / (t1 - t0) as f64).clamp(0.0, 1.0);
            let moving = tick > t0 && tick < t1;
            let rate = 1.0 / ((t1 - t0) as f64 * TICK);
            let q = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * u);
            let dq = std::array::from_fn(|i| if moving { (b[i] - a[i]) * rate } else { 0.0 });
            if t.on_state(tick, &q, &dq).is_some() {
                made += 1;
            }
        }
        made
    }

    #[test]
    fn the_minimum_jerk_bound_is_the_profiles_peaks_within_half_the_limits() {
        let l = Limits::panda();
        let a = EQ22_Q0;
        let mut b = a;
        b[0] += 0.8;
        let t = feasible_duration(&l, &a, &b);
        // Independently: sample the min-jerk profile at T and check the peaks by finite
        // differences against half the limits; 0.98 T exceeds one of them.
        let peaks = |big_t: f64| {
            let n = 20_000;
            let h = big_t / n as f64;
            let s = |k: i64| {
                let u = (k as f64 * h / big_t).clamp(0.0, 1.0);
                0.8 * u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
            };
            let (mut v, mut acc) = (0.0f64, 0.0f64);
            for k in 1..n as i64 {
                v = v.max(((s(k + 1) - s(k - 1)) / (2.0 * h)).abs());
                acc = acc.max(((s(k + 1) - 2.0 * s(k) + s(k - 1)) / (h * h)).abs());
            }
            (v, acc)
        };
        let (v, acc) = peaks(t);
        assert!(
            v <= 0.5 * l.dq_max[0] * 1.001 && acc <= 0.5 * l.ddq_max[0] * 1.001,
            "{v} {acc}"
        );
        let (v, acc) = peaks(0.98 * t);
        assert!(
            v > 0.5 * l.dq_max[0] || acc > 0.5 * l.ddq_max[0],
            "{v} {acc}"
        );
        assert_eq!(feasible_duration(&l, &a, &a), 0.0);
    }

    #[test]
    fn marks_and_pauses_make_waypoints_and_a_scenario_that_reads_back() {
        let m = panda();
        let mut t = Teacher::new(m.clone(), Some(0.5))
            .expect("pause")
            .with_marks_at(&[2.55]);
        let a = EQ22_Q0;
        let mut b = a;
        b[0] += 0.3;
        b[3] += 0.2;
        let mut c = b;
        c[2] -= 0.25;
        // Trajectory mode: still, but not in admittance, so no pause waypoint.
        assert_eq!(feed(&mut t, 0, 300, a, a, 0, 1), 0);
        t.on_mode(300, Mode::Admittance);
        // Held still at the start: it has not moved, no waypoint.
        assert_eq!(feed(&mut t, 300, 1000, a, a, 0, 1), 0);
        // Led to b (1.0–2.0 s), held: a pause waypoint 0.5 s after it stops (t = 2.5 s) —
        assert_eq!(feed(&mut t, 1000, 2540, a, b, 1000, 2000), 1);
        let w = t.waypoints();
        assert_eq!(w[0].taken, Taken::Pause);
        assert!((w[0].tick as i64 - 2500).abs() <= 1, "{}", w[0].tick);
        assert_eq!(w[0].q, b);
        // — which the scheduled mark at 2.55 s, the arm still there, takes the place of.
        assert_eq!(feed(&mut t, 2540, 2600, b, b, 0, 1), 1);
        let w = t.waypoints();
        assert_eq!((w.len(), w[0].tick), (1, 2550));
        assert!(matches!(&w[0].taken, Taken::Mark(l) if l.starts_with("marks[0]")));
        // Held on at b: not moved since the last waypoint, no more.
        assert_eq!(feed(&mut t, 2600, 3500, b, b, 0, 1), 0);
        // Led on to c and marked by hand.
        feed(&mut t, 3500, 4800, b, c, 3500, 4500);
        let w = t.on_mark("above the bin").expect("a state").clone();
        assert_eq!((w.q, w.tick), (c, 4799));
        assert!((w.taught_s - (4799 - t.waypoints()[0].tick) as f64 * TICK).abs() < 1e-9);
        // FK of the kept q, independently.
        let ee = m.ee_pose(&JointVec::from(c));
        assert_eq!(w.position, <[f64; 3]>::from(ee.translation.vector));

        // Marked again where it is: two marks are two waypoints.
        t.on_mark("again").expect("a state");
        let text = t.scenario_toml("taught", "a test").expect("taught");
        let s = Scenario::parse(&text, &m).expect("reads back");
        assert_eq!(s.q0, Some(a));
        let goals = s.goal_list();
        assert_eq!(goals.len(), 3);
        assert_eq!((goals[0].1, goals[1].1, goals[2].1), (b, c, c));
        // tf: the taught time rounded up (2.55 s from the start, 2.249 s to the hand's mark),
        // then no motion: the shortest tf.
        assert_eq!(s.tf, 2.6);
        assert!((s.goals[0].tf - 2.3).abs() < 1e-9, "{}", s.goals[0].tf);
        assert_eq!(s.goals[1].tf, MIN_SEQ_TF);
        assert!(
            s.nullspace && text.contains("mark \"above the bin\""),
            "{text}"
        );
    }

    #[test]
    fn a_fast_lead_gets_the_feasible_time_and_nothing_taught_is_an_error() {
        let m = panda();
        let mut t = Teacher::new(m.clone(), None).expect("no pause");
        assert!(t.on_mark("early").is_err(), "no state yet");
        let a = EQ22_Q0;
        let mut b = a;
        b[0] += 1.5;
        // 1.5 rad in 0.2 s: far faster than half the limits allow.
        feed(&mut t, 0, 300, a, b, 50, 250);
        let e = t.scenario_toml("x", "a test").unwrap_err().to_string();
        assert_eq!(e, "nothing taught: no mark");
        t.on_mark("").expect("state");
        let text = t.scenario_toml("x", "a test").expect("taught");
        let s = Scenario::parse(&text, &m).expect("reads back");
        let min = feasible_duration(m.limits(), &a, &b);
        assert!(
            min > 1.0 && s.tf >= min && s.tf < min + 0.1,
            "{} {min}",
            s.tf
        );
        assert!(Teacher::new(m, Some(0.0))
            .unwrap_err()
            .to_string()
            .starts_with("--pause"));
    }
}
