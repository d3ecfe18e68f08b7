//! The iceoryx2 adapter: woken by `state`, processes every state in order, publishes `friction`
//! for each estimate and `friction_stats` every `stats_period` of state time, when the bridge
//! reports the end of the run, and before exiting. An observer: nobody waits for it. What a
//! message means is [`FrictionNode`]'s; its intakes count and log what it refuses.

use anyhow::Context;
use tracing::{debug, info, warn};
use unstuck_model::{Arm, ArmModel};
use unstuck_msgs::{service, BridgeEvent, FrictionMsg, FrictionStatsMsg, StateMsg};
use unstuck_runtime::{Ipc, Publisher, WAIT_SLICE};

use crate::stats::dispersion;
use crate::{FrictionConfig, FrictionNode, RateLimited};

/// Runs the estimator for `arm` (`[stack] arm`) until SIGINT/SIGTERM. Errors are failures of
/// the shared-memory layer.
pub fn run(ipc: &Ipc, arm: Arm, config: FrictionConfig) -> anyhow::Result<()> {
    let panda = ArmModel::new(arm).context("robot model")?;
    let mut node = Box::new(FrictionNode::new(panda, config).map_err(anyhow::Error::msg)?);
    let mut events = ipc.intake::<BridgeEvent>()?;
    let estimates = ipc.publisher::<FrictionMsg>()?;
    let stats = ipc.publisher::<FrictionStatsMsg>()?;
    // Last: a launcher counts `state` subscribers to see that the observers are connected.
    let mut states = ipc.intake_polled::<StateMsg>()?;
    let c = node.config();
    info!(
        namespace = ipc.namespace(),
        %arm,
        window = c.window,
        torque_filter = ?c.torque_filter,
        bins = c.bin_edges.len() - 1,
        stats_period = c.stats_period,
        near_zero = c.near_zero,
        include_idle = c.include_idle,
        "friction ready"
    );

    let mut gap_log = RateLimited::default();

    loop {
        if !ipc.shutdown_requested() {
            states.wait_logged(WAIT_SLICE)?;
        }
        // A signal may have ended the wait: this pass drains what is in, then stops.
        let stopping = ipc.shutdown_requested();
        // Every state, in order: the filter needs consecutive ticks.
        while let Some((tick, est)) = states.next(|s| node.on_state(s).map(|e| (s.tick, e)))? {
            if states.arrived() {
                info!(
                    tick,
                    "state arrived; publishing estimates on {} once the filter window is full",
                    service::FRICTION
                );
            }
            match est {
                Some(est) => {
                    estimates.send(&est)?;
                    debug!(tick = est.tick, tau_fric = ?est.tau_fric, "friction");
                }
                None => debug!(tick, "filling the filter window"),
            }
            if let Some(m) = node.stats_due() {
                publish_stats(&stats, &m, node.config().near_zero, false)?;
            }
        }
        let restarts = node.take_restarts();
        if restarts.gaps {
            if let Some(n) = gap_log.allow() {
                warn!(
                    gaps = node.gaps(),
                    suppressed = n,
                    "states lost (fell behind or the bridge skipped ticks): filter restarted"
                );
            }
        }
        if restarts.clock {
            info!(
                tick = node.last_tick(),
                restarts = node.counters().restarts,
                "the bridge restarted its clock: filter restarted"
            );
        }
        // End of the run: every state is in (`FrictionNode::on_bridge_event`).
        while let Some((tick, finished)) =
            events.next(|ev| node.on_bridge_event(ev).map(|f| (ev.tick, f)))?
        {
            if finished {
                info!(tick, "bridge finished the run");
                publish_stats(&stats, &node.stats_msg(), node.config().near_zero, true)?;
            }
        }
        if stopping {
            break;
        }
    }
    publish_stats(&stats, &node.stats_msg(), node.config().near_zero, true)?;
    let k = node.counters();
    info!(
        states = k.states,
        estimates = k.estimates,
        in_stats = k.in_stats,
        dropped_states = k.dropped,
        gaps = node.gaps(),
        restarts = k.restarts,
        outside_bins = ?node.stats().outside(),
        "friction stopped"
    );
    Ok(())
}

/// Publishes statistics; `summary` also logs the dispersion per joint at info.
fn publish_stats(
    publisher: &Publisher<FrictionStatsMsg>,
    m: &FrictionStatsMsg,
    near_zero: f64,
    summary: bool,
) -> anyhow::Result<()> {
    publisher.send(m)?;
    if summary {
        let d = dispersion(m, near_zero);
        let fmt = |x: Option<f64>| x.map_or_else(|| "-".to_string(), |v| format!("{v:.4}"));
        let near: Vec<String> = d.iter().map(|j| fmt(j.near_zero)).collect();
        let far: Vec<String> = d.iter().map(|j| fmt(j.elsewhere)).collect();
        info!(
            tick = m.tick,
            near_zero = near_zero,
            sigma_near_zero = %near.join(","),
            sigma_elsewhere = %far.join(","),
            "friction statistics published (final)"
        );
    } else {
        debug!(tick = m.tick, "friction statistics published");
    }
    Ok(())
}
