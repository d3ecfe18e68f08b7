//! The `unstuck-planner` process: the iceoryx2 adapter around [`PlannerNode`]. It waits on
//! `state` with a short timeout, and at every wake-up (or timeout) answers goal requests, drains
//! `mode`, then drains `state`, publishing each plan before the status that acknowledges it. In
//! realtime, of several queued states only the newest replans.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use unstuck_msgs::{service as names, ModeEvent, PlanMsg, PlannerStatus, StateMsg, TrajectoryMsg};
use unstuck_runtime::{ClockSetting, Ipc, StackSection};

use crate::node::PlannerNode;
use crate::section::PlannerSection;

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
pub fn run(ipc: &Ipc, stack: &StackSection, cfg: &PlannerSection, stop: &AtomicBool) -> Result<()> {
    let lockstep = stack.clock == ClockSetting::Lockstep;
    let mut node = PlannerNode::new(*cfg, lockstep).context("planner config")?;
    let states = ipc.subscriber::<StateMsg>()?;
    let modes = ipc.subscriber::<ModeEvent>()?;
    // The shaper's reference carries the goal in force: what a restarted planner takes up.
    let references = ipc.subscriber::<TrajectoryMsg>()?;
    let plans = ipc.publisher::<PlanMsg>()?;
    let statuses = ipc.publisher::<PlannerStatus>()?;
    let goals = ipc.goal_server()?;

    tracing::info!(
        namespace = ipc.namespace(),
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

    let mut last_state = Instant::now();
    let mut last_idle = Instant::now();
    let mut last_resend = Instant::now();
    let mut seen_state = false;
    loop {
        if stop.load(Ordering::Relaxed) || ipc.shutdown_requested() {
            tracing::info!(
                dropped = ?node.dropped(),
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
        while let Some(ev) = modes.receive()? {
            let _ = node.on_mode(&ev);
        }
        let mut got = false;
        let mut next = states.receive()?;
        while let Some(s) = next {
            got = true;
            next = states.receive()?;
            if !lockstep && next.is_some() {
                // Realtime and a newer state is queued: this one gets no replan (see
                // `PlannerNode::skip_state`); the newest one does.
                let _ = node.skip_state(&s);
                continue;
            }
            if let Ok(out) = node.on_state(&s) {
                if let Some(p) = &out.plan {
                    plans.send(p)?;
                }
                if let Some(st) = &out.status {
                    statuses.send(st)?;
                }
            }
            // Mode events published while this state was handled, before the next one.
            while let Some(ev) = modes.receive()? {
                let _ = node.on_mode(&ev);
            }
        }
        while let Some(t) = references.receive()? {
            if node.on_reference(&t) {
                statuses.send(&node.status())?;
            }
        }
        if got {
            last_state = Instant::now();
            if !seen_state {
                seen_state = true;
                tracing::info!(tick = node.latest_state().map(|s| s.tick), "state flowing");
            }
        } else if !seen_state {
            // Until states flow, re-announce every poll: a bridge that subscribed after the
            // first announcement receives it (iceoryx2 delivers history on a send), and a
            // lockstep bridge with `wait_for_planner` waits for exactly this.
            statuses.send(&node.status())?;
            if last_idle.elapsed() >= IDLE_PERIOD {
                last_idle = Instant::now();
                tracing::info!(state = ?node.state(), "waiting for state on {}", names::STATE);
            }
        } else if last_state.elapsed() >= RESEND_PERIOD && last_resend.elapsed() >= RESEND_PERIOD {
            // States stopped (the bridge died or stalls): re-announce, so that a bridge started
            // again learns the newest tick this planner saw (the status's `tick`) from the
            // history and continues the stack's clock.
            last_resend = Instant::now();
            statuses.send(&node.status())?;
            if last_idle.elapsed() >= IDLE_PERIOD {
                last_idle = Instant::now();
                tracing::info!(
                    state = ?node.state(),
                    "waiting for state on {}",
                    names::STATE
                );
            }
        }
    }
}
