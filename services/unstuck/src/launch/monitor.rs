//! What the launcher watches while a run goes on (ARCHITECTURE §2.1: it observes `state`,
//! `trajectory`, `mode`, `planner_status`, `bridge_event`, `run_report`, `friction_stats`,
//! polled, so that the loop never waits for it): the [`Monitor`] keeps the tallies the summary
//! is made of, [`Observers`] drains the topics into it.

use anyhow::Result;
use unstuck_dashboards::Series;
use unstuck_model::ArmModel;
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, FrictionStatsMsg, ModeEvent, PlannerStatus, RunReport, StateMsg,
    TrajectoryMsg,
};
use unstuck_runtime::{Ipc, Message, Subscriber};

use crate::summary::Observed;

/// The tallies of a run: the per-tick series (`series.csv`), what the summary's measures are
/// computed from ([`Observed`]), the bridge's newest report, the planner's newest status, the
/// events, counts. Fed one message at a time; knows nothing of transport.
#[derive(Debug)]
pub struct Monitor {
    /// The per-tick series; every message goes in.
    pub series: Series,
    /// Measured states, trajectories and mode events by tick.
    pub observed: Observed,
    /// The newest stack time seen in a state (s).
    pub now: f64,
    /// The bridge's newest run report.
    pub report: Option<RunReport>,
    /// The planner's newest status.
    pub planner: Option<PlannerStatus>,
    /// The planner's first failed replan of each goal: (goal id, its error).
    pub replan_failures: Vec<(u64, String)>,
    /// The shaper's count of plans missing at their deployment tick.
    pub plan_misses: u64,
    /// The supervisor's count of mode switches.
    pub mode_switches: u64,
    /// The run's events, in the order seen (the summary's `events`).
    pub events: Vec<String>,
    /// The friction estimator's newest valid statistics.
    pub friction: Option<FrictionStatsMsg>,
    /// `unstuck run --teach`: the teacher, fed every valid state and mode event.
    pub teacher: Option<crate::teach::Teacher>,
}

impl Monitor {
    /// Room for a run of `ticks` ticks; the series' end-effector pose from `model`, the run's
    /// arm.
    pub fn new(ticks: usize, model: &ArmModel) -> Result<Monitor> {
        Ok(Monitor {
            series: Series::with_panda(model.clone(), ticks),
            observed: Observed::with_capacity(ticks),
            now: 0.0,
            report: None,
            planner: None,
            replan_failures: vec![],
            plan_misses: 0,
            mode_switches: 0,
            events: vec![],
            friction: None,
            teacher: None,
        })
    }

    /// The bridge's run report (every 1000 ticks, on a safe stop, at the end).
    pub fn on_report(&mut self, r: RunReport) {
        self.report = Some(r);
    }

    /// A bridge event: a line in the events, but for the clock's start and end.
    pub fn on_event(&mut self, e: &BridgeEvent) {
        let kind = e.event_kind();
        if matches!(
            kind,
            Ok(BridgeEventKind::Started | BridgeEventKind::Finished)
        ) {
            return;
        }
        let kind = kind
            .map(|k| format!("{k:?}"))
            .unwrap_or_else(|_| "unknown".into());
        self.events.push(format!(
            "t={:.3} s {kind}: {}",
            e.tick as f64 * 1e-3,
            e.detail
        ));
    }

    /// A bridge event read after the bridge ended: only a lockstep timeout or a safe stop is
    /// worth a line then.
    pub fn on_final_event(&mut self, e: &BridgeEvent) {
        if let Ok(BridgeEventKind::LockstepTimeout | BridgeEventKind::SafeStop) = e.event_kind() {
            self.events.push(format!(
                "t={:.3} s {:?}: {}",
                e.tick as f64 * 1e-3,
                e.event_kind(),
                e.detail
            ));
        }
    }

    /// A mode switch: the series, the observed modes, the count and a line.
    pub fn on_mode(&mut self, m: &ModeEvent) {
        self.series.on_mode(m);
        self.observed.on_mode(m);
        self.mode_switches = self.mode_switches.max(m.switches);
        if let (Some(t), Ok((mode, _, _))) = (self.teacher.as_mut(), m.validate()) {
            t.on_mode(m.tick, mode);
        }
        if let Ok((mode, prev, reason)) = m.validate() {
            self.events.push(format!(
                "t={:.3} s mode {} → {} ({reason:?}, max |τ_h| {:.2} Nm)",
                m.tick as f64 * 1e-3,
                prev.name(),
                mode.name(),
                m.tau_ext_max
            ));
        }
    }

    /// The planner's newest status, and the reason of a goal's first failed replan.
    pub fn on_planner_status(&mut self, s: PlannerStatus) {
        if s.failures > 0
            && s.goal_id != 0
            && !s.last_error.as_str().is_empty()
            && !self.replan_failures.iter().any(|(id, _)| *id == s.goal_id)
        {
            let why = s.last_error.as_str().to_string();
            self.replan_failures.push((s.goal_id, why));
        }
        self.planner = Some(s);
    }

    /// A state: the stack's time, the series, the observed states.
    pub fn on_state(&mut self, s: &StateMsg) {
        self.now = self.now.max(s.time);
        self.series.on_state(s);
        self.observed.on_state(s);
        if let (Some(t), true) = (self.teacher.as_mut(), s.validate().is_ok()) {
            t.on_state(s.tick, &s.q, &s.dq);
        }
    }

    /// A trajectory: the series, the observed plan, the plan misses.
    pub fn on_trajectory(&mut self, t: &TrajectoryMsg) {
        self.series.on_trajectory(t);
        self.observed.on_trajectory(t);
        self.on_plan_misses(t);
    }

    /// The plan misses a trajectory counts (all that a trajectory read after the end gives).
    pub fn on_plan_misses(&mut self, t: &TrajectoryMsg) {
        self.plan_misses = self.plan_misses.max(t.plan_misses);
    }

    /// Friction statistics: the series, and the newest valid ones for the summary.
    pub fn on_friction_stats(&mut self, f: &FrictionStatsMsg) {
        self.series.on_friction_stats(f);
        self.on_final_friction_stats(f);
    }

    /// The friction estimator's final statistics (on the bridge's `Finished`, on SIGTERM),
    /// kept when valid; they go into the series once, before it is saved.
    pub fn on_final_friction_stats(&mut self, f: &FrictionStatsMsg) {
        if unstuck_friction::validate_stats(f).is_ok() {
            self.friction = Some(*f);
        }
    }
}

/// The launcher's subscribers: polled (no listeners), so that the launcher watches without
/// costing the control loop a notification per message.
#[derive(Debug)]
pub struct Observers {
    pub reports: Subscriber<RunReport>,
    events: Subscriber<BridgeEvent>,
    modes: Subscriber<ModeEvent>,
    statuses: Subscriber<PlannerStatus>,
    states: Subscriber<StateMsg>,
    trajectories: Subscriber<TrajectoryMsg>,
    friction: Subscriber<FrictionStatsMsg>,
}

fn drain<T: Message>(sub: &Subscriber<T>, mut f: impl FnMut(T)) -> Result<()> {
    while let Some(m) = sub.receive()? {
        f(m);
    }
    Ok(())
}

impl Observers {
    /// Subscribes to every topic the launcher watches.
    pub fn new(ipc: &Ipc) -> Result<Observers> {
        Ok(Observers {
            reports: ipc.subscriber_polled::<RunReport>()?,
            events: ipc.subscriber_polled::<BridgeEvent>()?,
            modes: ipc.subscriber_polled::<ModeEvent>()?,
            statuses: ipc.subscriber_polled::<PlannerStatus>()?,
            states: ipc.subscriber_polled::<StateMsg>()?,
            trajectories: ipc.subscriber_polled::<TrajectoryMsg>()?,
            friction: ipc.subscriber_polled::<FrictionStatsMsg>()?,
        })
    }

    /// Everything that came in, into `m`. Every topic is read all along: an iceoryx2
    /// subscriber that never reads has no open connection, and what is sent to it meanwhile is
    /// lost.
    pub fn drain(&self, m: &mut Monitor) -> Result<()> {
        drain(&self.reports, |r| m.on_report(r))?;
        drain(&self.events, |e| m.on_event(&e))?;
        drain(&self.modes, |e| m.on_mode(&e))?;
        drain(&self.statuses, |s| m.on_planner_status(s))?;
        drain(&self.states, |s| m.on_state(&s))?;
        drain(&self.trajectories, |t| m.on_trajectory(&t))?;
        drain(&self.friction, |f| m.on_friction_stats(&f))
    }

    /// The last reports, events, statuses and plan misses once the bridge has ended.
    pub fn drain_end(&self, m: &mut Monitor) -> Result<()> {
        drain(&self.reports, |r| m.on_report(r))?;
        drain(&self.events, |e| m.on_final_event(&e))?;
        drain(&self.statuses, |s| m.on_planner_status(s))?;
        drain(&self.trajectories, |t| m.on_plan_misses(&t))
    }

    /// The friction estimator's final statistics, once every process is stopped.
    pub fn drain_friction_end(&self, m: &mut Monitor) -> Result<()> {
        drain(&self.friction, |f| m.on_final_friction_stats(&f))
    }
}

#[cfg(test)]
mod tests {
    use unstuck_msgs::Mode;
    use unstuck_testkit::build;

    use super::*;

    fn event(tick: u64, kind: BridgeEventKind, detail: &str) -> BridgeEvent {
        build::bridge_event(tick, kind).detail(detail).build()
    }

    fn status(goal_id: u64, failures: u64, error: &str) -> PlannerStatus {
        build::planner_status(0)
            .goal_id(goal_id)
            .failures(failures)
            .last_error(error)
            .build()
    }

    #[test]
    fn events_modes_and_counts() {
        let mut m = Monitor::new(100, &ArmModel::panda().unwrap()).unwrap();
        m.on_event(&event(0, BridgeEventKind::Started, "clock"));
        m.on_event(&event(
            1500,
            BridgeEventKind::SafeStop,
            "20 commands missed",
        ));
        let unknown = build::from(event(1600, BridgeEventKind::Resumed, "?")).with(|e| e.kind = 99);
        m.on_event(&unknown.build());
        m.on_event(&event(5500, BridgeEventKind::Finished, "done"));
        let to = |tick, mode, switches| {
            build::mode_event(tick)
                .to(mode)
                .tau_ext_max(7.5)
                .switches(switches)
                .build()
        };
        m.on_mode(&to(2000, Mode::Admittance, 1));
        m.on_mode(&to(2400, Mode::Trajectory, 2));
        assert_eq!(
            m.events,
            [
                "t=1.500 s SafeStop: 20 commands missed",
                "t=1.600 s unknown: ?",
                "t=2.000 s mode trajectory → admittance (ExternalTorque, max |τ_h| 7.50 Nm)",
                "t=2.400 s mode admittance → trajectory (ExternalTorque, max |τ_h| 7.50 Nm)",
            ]
        );
        assert_eq!(m.mode_switches, 2);
        // After the end only a lockstep timeout or a safe stop is worth a line.
        m.on_final_event(&event(5500, BridgeEventKind::Finished, "done"));
        m.on_final_event(&event(5500, BridgeEventKind::LockstepTimeout, "shaper"));
        assert_eq!(
            m.events.last().map(String::as_str),
            Some("t=5.500 s Ok(LockstepTimeout): shaper")
        );
        assert_eq!(m.events.len(), 5);
        m.on_report(build::run_report(5500).finished(true).build());
        assert_eq!(m.report.map(|r| r.finished), Some(1));
    }

    #[test]
    fn states_trajectories_and_the_planner() {
        let mut m = Monitor::new(100, &ArmModel::panda().unwrap()).unwrap();
        for k in [3, 1, 2] {
            m.on_state(&build::state(k).build());
        }
        assert_eq!(m.now, 0.003, "the newest time, whatever the order");
        assert_eq!(m.observed.q_at_or_after(2).map(|(k, _)| k), Some(2));
        let t = build::trajectory(3).plan_misses(4).build();
        m.on_trajectory(&t);
        m.on_plan_misses(&build::from(t).plan_misses(2).build());
        assert_eq!(m.plan_misses, 4, "a count: the largest seen");
        m.on_planner_status(status(1, 0, ""));
        m.on_planner_status(status(1, 1, "infeasible: joint 2"));
        m.on_planner_status(status(1, 2, "infeasible: joint 3"));
        m.on_planner_status(status(2, 3, ""));
        m.on_planner_status(status(3, 4, "solver failed"));
        assert_eq!(
            m.replan_failures,
            [
                (1, "infeasible: joint 2".to_string()),
                (3, "solver failed".to_string())
            ],
            "each goal's first failure with a reason"
        );
        assert_eq!(m.planner.map(|s| s.failures), Some(4));
    }

    #[test]
    fn only_valid_friction_statistics_are_kept() {
        let mut m = Monitor::new(10, &ArmModel::panda().unwrap()).unwrap();
        let f = build::friction_stats(500).edges(&[-0.1, 0.0, 0.1]).build();
        m.on_friction_stats(&f);
        assert_eq!(m.friction.map(|s| s.tick), Some(500));
        let bad = build::from(f)
            .with(|f| {
                f.bins = 0;
                f.tick = 900;
            })
            .build();
        m.on_final_friction_stats(&bad);
        assert_eq!(m.friction.map(|s| s.tick), Some(500));
    }
}
