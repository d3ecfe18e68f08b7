//! The `unstuck-planner` process: the iceoryx2 adapter around [`PlannerNode`]. It waits on
//! `state` with a short timeout, and at every wake-up (or timeout) answers goal requests, then
//! drains `state`, draining `mode` before each state it takes, publishing each plan before the
//! status that acknowledges it. Its intakes count and log what the node refuses; the node
//! decides which state to answer ([`PlannerNode::answer`]) and [`Announce`] when to announce the
//! status while no state flows.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use unstuck_msgs::{ModeEvent, PlanMsg, PlannerStatus, StateMsg, TrajectoryMsg};
use unstuck_runtime::{ClockSetting, Ipc, Message, StackSection};

use crate::config::PlannerConfig;
use crate::node::{Announce, Dropped, PlannerNode};

/// Longest wait on `state` before goal requests are checked again.
pub const POLL: Duration = Duration::from_millis(20);
/// How often "waiting for state" is logged, and how often the status is re-sent while no state
/// flows (so that a subscriber that joined late gets the history sample: iceoryx2 delivers
/// history when the publisher next updates its connections, i.e. on a send).
pub const IDLE_PERIOD: Duration = Duration::from_secs(2);
/// Without states for this long, the status is re-announced this often.
pub const RESEND_PERIOD: Duration = Duration::from_millis(50);

/// Runs the planner until SIGINT/SIGTERM or until `stop` is set. Errors are the shared-memory
/// layer's (a port that cannot be created or a send that fails).
pub fn run(ipc: &Ipc, stack: &StackSection, cfg: &PlannerConfig, stop: &AtomicBool) -> Result<()> {
    let lockstep = stack.clock == ClockSetting::Lockstep;
    let mut node = PlannerNode::for_arm(stack.arm, *cfg, lockstep).context("planner config")?;
    let mut states = ipc.intake::<StateMsg>()?;
    let mut modes = ipc.intake::<ModeEvent>()?;
    // The shaper's reference carries the goal in force: what a restarted planner takes up.
    let mut references = ipc.intake::<TrajectoryMsg>()?;
    let plans = ipc.publisher::<PlanMsg>()?;
    let statuses = ipc.publisher::<PlannerStatus>()?;
    let goals = ipc.goal_server()?;

    tracing::info!(
        namespace = ipc.namespace(),
        arm = %stack.arm,
        clock = ?stack.clock,
        metaperiod = cfg.metaperiod,
        delay = cfg.delay,
        min_remaining = cfg.min_remaining,
        dq_margin = ?cfg.dq_margin,
        initial_state = ?cfg.initial_state,
        goal_update = cfg.goal_update.as_str(),
        "planner ready"
    );
    // Announce: a bridge started later gets it from the history.
    statuses.send(&node.status())?;

    let mut announce = Announce::new(Instant::now());
    loop {
        if stop.load(Ordering::Relaxed) || ipc.shutdown_requested() {
            let dropped = Dropped {
                states: states.refused(),
                modes: modes.refused(),
                goals: node.rejected_goals(),
                references: references.refused(),
            };
            tracing::info!(
                ?dropped,
                skipped = node.skipped(),
                goal_moves = ?node.goal_moves(),
                "planner stopping"
            );
            return Ok(());
        }
        // A signal ends the wait early; the check above sees SIGINT/SIGTERM next pass.
        states.wait(POLL)?;

        goals.serve(|req| node.on_goal(req))?;
        if let Some(s) = node.take_status_change() {
            statuses.send(&s)?;
        }
        let mut got = false;
        loop {
            // Mode events after a state is seen waiting, before it is taken: the supervisor
            // publishes the event of tick k before the command that lets state k + 1 exist, so
            // every event of an earlier tick is in by then (one drained before looking could
            // miss an event published in between, and state k + 1 be answered without it).
            let waiting = states.subscriber().has_samples();
            modes.drain(|ev| node.on_mode(ev))?;
            if !waiting {
                break;
            }
            let Some(s) = states.next(|s| node.take_state(s).map(|()| *s))? else {
                break;
            };
            got = true;
            let newer_waiting = states.subscriber().has_samples();
            let out = node.answer(&s, newer_waiting);
            if let Some(p) = &out.plan {
                plans.send(p)?;
            }
            if let Some(st) = &out.status {
                statuses.send(st)?;
            }
        }
        let mut took_goal = false;
        references.drain(|t| {
            took_goal |= node.on_reference(t)?;
            Ok::<(), unstuck_msgs::MsgError>(())
        })?;
        if took_goal {
            statuses.send(&node.status())?;
        }
        let pass = announce.after_pass(got, Instant::now());
        if pass.first_state {
            tracing::info!(tick = node.latest_state().map(|s| s.tick), "state flowing");
        }
        if pass.resend {
            statuses.send(&node.status())?;
        }
        if pass.log_waiting {
            let topic = StateMsg::TOPIC.name();
            tracing::info!(state = ?node.state(), "waiting for state on {topic}");
        }
    }
}
