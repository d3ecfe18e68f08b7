//! The estimator and the statistics behind the checks every message from shared memory gets:
//! what the service does per state, without the transport (unit-testable).

use unstuck_model::ArmModel;
use unstuck_msgs::{
    BridgeEvent, BridgeEventKind, FrictionMsg, FrictionStatsMsg, MsgError, RobotModeCode,
    SessionChange, SessionWatch, StateMsg, TickOrder,
};

use crate::config::FrictionConfig;
use crate::estimator::FrictionEstimator;
use crate::stats::VelocityStats;

/// This many consecutive, in-order states all older than the last accepted tick mean that the
/// bridge restarted its clock: the tick order and the filter start again.
pub const RESTART_TICKS: u32 = 50;

/// What happened so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    /// States accepted.
    pub states: u64,
    /// Estimates produced.
    pub estimates: u64,
    /// Estimates that went into the statistics.
    pub in_stats: u64,
    /// States dropped (invalid, stale or out of order).
    pub dropped: u64,
    /// Bridge clock restarts recognised.
    pub restarts: u64,
}

/// Filter restarts not yet reported ([`FrictionNode::take_restarts`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Restarts {
    /// States were lost (the service fell behind, or the bridge skipped ticks).
    pub gaps: bool,
    /// The bridge restarted its clock (or another bridge's session began).
    pub clock: bool,
}

/// Validation, tick order, the estimator and the statistics.
#[derive(Debug, Clone)]
pub struct FrictionNode {
    config: FrictionConfig,
    estimator: FrictionEstimator,
    stats: VelocityStats,
    order: TickOrder,
    /// Last stale tick and how many stale ticks in a row followed each other.
    stale: Option<(u64, u32)>,
    next_stats: Option<u64>,
    counters: NodeCounters,
    /// The session of the states taken.
    session: SessionWatch,
    /// Gaps and clock restarts already reported by [`FrictionNode::take_restarts`].
    reported: (u64, u64),
}

impl FrictionNode {
    /// A node with a validated config.
    pub fn new(panda: ArmModel, config: FrictionConfig) -> Result<Self, String> {
        config.validate()?;
        let estimator = FrictionEstimator::new(panda, config.window, config.torque_filter)?;
        let stats = VelocityStats::new(&config.bin_edges)?;
        Ok(FrictionNode {
            config,
            estimator,
            stats,
            order: TickOrder::new(),
            stale: None,
            next_stats: None,
            counters: NodeCounters::default(),
            session: SessionWatch::new(),
            reported: (0, 0),
        })
    }

    /// The config.
    pub fn config(&self) -> &FrictionConfig {
        &self.config
    }

    /// The counters.
    pub fn counters(&self) -> NodeCounters {
        self.counters
    }

    /// Tick discontinuities (lost states) that restarted the filter.
    pub fn gaps(&self) -> u64 {
        self.estimator.gaps()
    }

    /// The statistics so far.
    pub fn stats(&self) -> &VelocityStats {
        &self.stats
    }

    /// The newest accepted state tick.
    pub fn last_tick(&self) -> Option<u64> {
        self.order.last()
    }

    /// Starts the tick order, the filter window and the statistics period over (a bridge
    /// started again), counted.
    fn restart(&mut self) {
        self.counters.restarts += 1;
        self.order.reset();
        self.estimator.reset();
        self.next_stats = None;
    }

    /// Takes one state from shared memory: validates it (a bad or stale one is an error and
    /// changes nothing), feeds the estimator and, for samples in Move (or any mode with
    /// `include_idle`), the statistics. Returns the estimate to publish, if the window is full.
    pub fn on_state(&mut self, s: &StateMsg) -> Result<Option<FrictionMsg>, MsgError> {
        if let Err(e) = s.validate() {
            self.counters.dropped += 1;
            return Err(e);
        }
        match self.session.check("state", s.session) {
            // A bridge started again (another session): the filter window and the tick order
            // belong to the one before.
            Ok(SessionChange::New) => self.restart(),
            Ok(_) => {}
            Err(e) => {
                self.counters.dropped += 1;
                return Err(e);
            }
        }
        if let Err(e) = self.order.accept("state", s.tick) {
            self.counters.dropped += 1;
            // Only a run of older ticks is a clock restart: a run of ticks too far ahead (or
            // beyond `MAX_TICK`) is garbage, and taking it would overflow the tick arithmetic.
            let older = self.order.last().is_some_and(|l| s.tick <= l);
            let run = match self.stale {
                Some((t, n)) if older && s.tick == t.wrapping_add(1) => n + 1,
                _ => 1,
            };
            self.stale = Some((s.tick, run));
            if run < RESTART_TICKS {
                return Err(e);
            }
            // The bridge restarted its clock: start again from this state.
            self.restart();
            // A reset tick order accepts any tick.
            let _ = self.order.accept("state", s.tick);
        }
        // Taken: only a state taken keeps its session alive.
        self.session.heard(s.session);
        self.stale = None;
        self.counters.states += 1;
        if self.next_stats.is_none() {
            self.next_stats = Some(s.tick + self.config.stats_period_ticks());
        }
        let Some(e) = self.estimator.push(s) else {
            return Ok(None);
        };
        self.counters.estimates += 1;
        if self.config.include_idle || e.robot_mode == RobotModeCode::Move as u32 {
            self.stats.add(&e.msg.dq, &e.msg.tau_fric);
            self.counters.in_stats += 1;
        }
        Ok(Some(e.msg))
    }

    /// The statistics message when a period of state time has passed since the last one.
    pub fn stats_due(&mut self) -> Option<FrictionStatsMsg> {
        let tick = self.order.last()?;
        let next = self.next_stats?;
        if tick < next {
            return None;
        }
        self.next_stats = Some(tick + self.config.stats_period_ticks());
        Some(self.stats_msg())
    }

    /// A bridge event: whether it ends the run (`Finished`, which follows the run's last state:
    /// every state is in, and the final statistics are due). A bad one is refused.
    pub fn on_bridge_event(&mut self, ev: &BridgeEvent) -> Result<bool, MsgError> {
        Ok(ev.event_kind()? == BridgeEventKind::Finished)
    }

    /// The filter restarts since the last call, for the log.
    pub fn take_restarts(&mut self) -> Restarts {
        let now = (self.gaps(), self.counters.restarts);
        let r = Restarts {
            gaps: now.0 > self.reported.0,
            clock: now.1 > self.reported.1,
        };
        self.reported = now;
        r
    }

    /// The statistics now, stamped with the newest state tick (they cover the estimates up to
    /// that tick − window).
    pub fn stats_msg(&self) -> FrictionStatsMsg {
        self.stats.to_msg(self.order.last().unwrap_or(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_testkit::build;

    fn node() -> FrictionNode {
        let config = FrictionConfig {
            window: 2,
            stats_period: 0.01,
            include_idle: true,
            ..FrictionConfig::default()
        };
        FrictionNode::new(ArmModel::panda().expect("model"), config).expect("node")
    }

    fn state(tick: u64) -> StateMsg {
        build::state(tick)
            .q(build::HOME)
            .mode(RobotModeCode::Move)
            .build()
    }

    #[test]
    fn bad_and_stale_states_change_nothing() {
        let mut n = node();
        for k in 0..5 {
            n.on_state(&state(k)).expect("valid");
        }
        let before = (n.stats_msg(), n.counters().estimates, n.gaps());
        let mut bad = state(5);
        bad.tau_ext_hat[2] = f64::NAN;
        let e = n.on_state(&bad).unwrap_err().to_string();
        assert!(e.contains("tau_ext_hat[3]"), "{e}");
        let e = n.on_state(&state(3)).unwrap_err().to_string();
        assert!(e.contains("not newer"), "{e}");
        let mut t = state(5);
        t.time = 1.0;
        assert!(n.on_state(&t).is_err());
        assert_eq!((n.stats_msg(), n.counters().estimates, n.gaps()), before);
        assert_eq!(n.counters().dropped, 3);
        // The next good state continues the window without a gap.
        assert!(n.on_state(&state(5)).expect("valid").is_some());
        assert_eq!(n.gaps(), 0);
    }

    #[test]
    fn finished_ends_the_run_and_restarts_are_reported_once() {
        let mut n = node();
        let ev = |kind: BridgeEventKind| BridgeEvent {
            tick: 7,
            kind: kind as u32,
            reserved: 0,
            count: 1,
            detail: unstuck_msgs::Text::empty(),
        };
        assert!(n
            .on_bridge_event(&ev(BridgeEventKind::Finished))
            .expect("valid"));
        assert!(!n
            .on_bridge_event(&ev(BridgeEventKind::SafeStop))
            .expect("valid"));
        let mut bad = ev(BridgeEventKind::Finished);
        bad.kind = 99;
        let e = n.on_bridge_event(&bad).unwrap_err().to_string();
        assert!(e.starts_with("bridge_event.kind"), "{e}");

        for k in 1000..1005 {
            n.on_state(&state(k)).expect("valid");
        }
        assert_eq!(n.take_restarts(), Restarts::default());
        // A lost state restarts the filter: reported once.
        n.on_state(&state(1007)).expect("valid");
        let r = n.take_restarts();
        assert!(r.gaps && !r.clock, "{r:?}");
        assert_eq!(n.take_restarts(), Restarts::default());
        // The bridge restarted its clock: reported once, when it is recognised.
        for k in 0..RESTART_TICKS as u64 {
            let _ = n.on_state(&state(k));
        }
        let r = n.take_restarts();
        assert!(r.clock && !r.gaps, "{r:?}");
        assert_eq!(n.take_restarts(), Restarts::default());
    }

    #[test]
    fn stats_come_every_period_of_state_time() {
        let mut n = node();
        let mut due = Vec::new();
        for k in 100..135 {
            n.on_state(&state(k)).expect("valid");
            if let Some(m) = n.stats_due() {
                due.push(m.tick);
            }
        }
        assert_eq!(due, vec![110, 120, 130]);
    }

    #[test]
    fn a_restarted_bridge_clock_is_followed() {
        let mut n = node();
        for k in 1000..1010 {
            n.on_state(&state(k)).expect("valid");
        }
        for k in 0..RESTART_TICKS as u64 - 1 {
            assert!(n.on_state(&state(k)).is_err(), "tick {k}");
        }
        assert_eq!(n.counters().restarts, 0);
        n.on_state(&state(RESTART_TICKS as u64 - 1))
            .expect("restart recognised");
        assert_eq!(n.counters().restarts, 1);
        assert_eq!(n.last_tick(), Some(RESTART_TICKS as u64 - 1));
        // A single stale state after the restart is still refused.
        assert!(n.on_state(&state(3)).is_err());
    }

    #[test]
    fn a_run_of_ticks_from_the_far_future_is_no_restart() {
        let mut n = node();
        for k in 1000..1010 {
            n.on_state(&state(k)).expect("valid");
        }
        // Consecutive ticks near the end of the tick range (they used to restart the filter
        // and then overflow `tick + stats period`), and far ahead of the stream.
        for start in [u64::MAX - 2 * RESTART_TICKS as u64, 1 << 39] {
            for k in start..start + 2 * RESTART_TICKS as u64 {
                assert!(n.on_state(&state(k)).is_err(), "tick {k}");
                assert!(n.stats_due().is_none());
            }
        }
        assert_eq!(n.counters().restarts, 0);
        assert_eq!(n.counters().dropped, 4 * RESTART_TICKS as u64);
        n.on_state(&state(1010)).expect("the real stream goes on");
    }

    #[test]
    fn idle_samples_stay_out_of_the_statistics_by_default() {
        let config = FrictionConfig {
            window: 2,
            ..FrictionConfig::default()
        };
        let mut n = FrictionNode::new(ArmModel::panda().expect("model"), config).expect("n");
        for k in 0..20 {
            let mut s = state(k);
            if k < 10 {
                s.robot_mode = RobotModeCode::Idle as u32;
            }
            n.on_state(&s).expect("valid");
        }
        // Estimates for ticks 2..=17; those for ticks 10..=17 are in Move.
        assert_eq!(n.counters().estimates, 16);
        assert_eq!(n.counters().in_stats, 8);
    }
}
