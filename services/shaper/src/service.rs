//! The iceoryx2 adapter: woken by `state`, drains `mode` and `plan`, answers the newest state
//! with `trajectory` (protocol step 2).

use anyhow::Context;
use tracing::{debug, info, warn};
use unstuck_model::{Arm, ArmModel};
use unstuck_msgs::{service, ModeEvent, MsgError, PlanMsg, StateMsg, TrajectoryMsg};
use unstuck_runtime::{Ipc, WAIT_SLICE};

use crate::{RateLimited, Shaper, ShaperConfig};

/// Runs the shaper for `arm` (`[stack] arm`) until SIGINT/SIGTERM. Errors are failures of the
/// shared-memory layer.
pub fn run(ipc: &Ipc, arm: Arm, config: ShaperConfig) -> anyhow::Result<()> {
    let panda = ArmModel::new(arm).context("robot model")?;
    let mut shaper = Box::new(Shaper::new(panda, config).map_err(anyhow::Error::msg)?);
    let mut states = ipc.intake::<StateMsg>()?;
    let mut plans = ipc.intake::<PlanMsg>()?;
    let mut modes = ipc.intake::<ModeEvent>()?;
    let trajectory = ipc.publisher::<TrajectoryMsg>()?;
    let c = shaper.config();
    info!(
        namespace = ipc.namespace(),
        %arm,
        nullspace = c.nullspace,
        alpha = c.alpha,
        nullspace_period = c.nullspace_period,
        sine_period = ?c.sine_period,
        qa = ?c.qa,
        "shaper ready"
    );

    let mut miss_log = RateLimited::default();
    let mut misses_logged = 0;

    while !ipc.shutdown_requested() {
        if !states.wait_logged(WAIT_SLICE)? {
            continue;
        }
        // Mode events and plans first: both are published before the state that needs them.
        modes.drain(|m| shaper.on_mode_event(m))?;
        plans.drain(|p| {
            shaper.on_plan(p)?;
            debug!(goal = p.goal_id, deploy_tick = p.deploy_tick, "plan queued");
            Ok::<(), MsgError>(())
        })?;
        let Some(s) = states.newest(|s| shaper.check_state(s))? else {
            continue;
        };
        let first = states.arrived();
        match shaper.step(&s) {
            Ok(t) => {
                trajectory.send(&t)?;
                if first {
                    info!(
                        tick = s.tick,
                        "state arrived; answering with trajectory on {}",
                        service::TRAJECTORY
                    );
                }
                if let Some(g) = shaper.take_goal_start() {
                    info!(
                        goal = g.goal_id,
                        t_start = g.t_start,
                        sine_period = g.period,
                        window = g.window,
                        qa = ?g.qa,
                        "goal motion started"
                    );
                }
                if t.plan_misses > misses_logged {
                    misses_logged = t.plan_misses;
                    if let Some(n) = miss_log.allow() {
                        warn!(
                            tick = s.tick,
                            plan_misses = t.plan_misses,
                            suppressed = n,
                            "plan deadline missed: keeping the previous plan"
                        );
                    }
                }
                debug!(
                    tick = s.tick,
                    goal = t.goal_id,
                    ns_scale = t.ns_scale,
                    "trajectory"
                );
            }
            Err(e) => states.tally().refuse(e),
        }
    }
    let st = shaper.stats();
    info!(
        ticks = st.ticks,
        plans = st.plans_received,
        adopted = st.plans_adopted,
        plan_misses = shaper.plan_misses(),
        dropped_states = states.refused(),
        dropped_plans = plans.refused(),
        dropped_modes = modes.refused(),
        skipped_states = states.skipped(),
        "shaper stopped"
    );
    Ok(())
}
