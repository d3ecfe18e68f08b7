//! The iceoryx2 adapter: woken by `trajectory`, drains `mode_request` and `state`, answers
//! trajectory `k` with `mode` (on a switch) and then `command` `k` (protocol step 3).

use std::time::{Duration, Instant};

use anyhow::Context;
use tracing::{debug, info, warn};
use unstuck_model::Panda;
use unstuck_msgs::{service, CommandMsg, ModeEvent, ModeRequest, StateMsg, TrajectoryMsg};
use unstuck_runtime::{InputWatch, Ipc, Subscriber, Topic, WAIT_SLICE};

use crate::{RateLimited, StepError, Supervisor, SupervisorConfig};

#[derive(Debug, Default)]
struct Counters {
    commands: u64,
    dropped_states: u64,
    dropped_trajectories: u64,
    dropped_requests: u64,
    skipped_trajectories: u64,
    no_state: u64,
    gated: u64,
}

struct Logs {
    bad_state: RateLimited,
    bad_traj: RateLimited,
    bad_request: RateLimited,
    no_state: RateLimited,
}

fn drain_states(
    states: &Subscriber<StateMsg>,
    sup: &mut Supervisor,
    n: &mut Counters,
    logs: &mut Logs,
) -> anyhow::Result<()> {
    while let Some(s) = states.receive()? {
        if let Err(e) = sup.on_state(&s) {
            n.dropped_states += 1;
            if let Some(k) = logs.bad_state.allow() {
                warn!(
                    dropped = n.dropped_states,
                    suppressed = k,
                    "state dropped: {e}"
                );
            }
        }
    }
    Ok(())
}

/// Runs the supervisor until SIGINT/SIGTERM. Errors are failures of the shared-memory layer.
pub fn run(ipc: &Ipc, config: SupervisorConfig) -> anyhow::Result<()> {
    let panda = Panda::from_embedded().context("robot model")?;
    let state_wait = Duration::from_secs_f64(config.state_wait);
    let mut sup = Supervisor::new(panda.clone(), config).map_err(anyhow::Error::msg)?;
    let states = ipc.subscriber::<StateMsg>(Topic::State)?;
    let trajectories = ipc.subscriber::<TrajectoryMsg>(Topic::Trajectory)?;
    let requests = ipc.subscriber::<ModeRequest>(Topic::ModeRequest)?;
    let commands = ipc.publisher::<CommandMsg>(Topic::Command)?;
    let modes = ipc.publisher::<ModeEvent>(Topic::Mode)?;
    let c = sup.config();
    info!(
        namespace = ipc.namespace(),
        enter_threshold = ?c.enter_threshold,
        exit_threshold = ?c.exit_threshold,
        enter_dwell = c.enter_dwell,
        exit_dwell = c.exit_dwell,
        admittance_damping = ?c.admittance_damping,
        gate_margin = c.gate_margin,
        "supervisor ready"
    );

    let mut n = Counters::default();
    let mut logs = Logs {
        bad_state: RateLimited::default(),
        bad_traj: RateLimited::default(),
        bad_request: RateLimited::default(),
        no_state: RateLimited::default(),
    };
    let mut watch = InputWatch::new();

    while !ipc.shutdown_requested() {
        if !trajectories.wait(WAIT_SLICE)? {
            // Keep the state buffer short while nothing else happens.
            drain_states(&states, &mut sup, &mut n, &mut logs)?;
            if watch.idle() {
                info!(
                    topic = service::TRAJECTORY,
                    "waiting for trajectory on {}",
                    service::TRAJECTORY
                );
            }
            continue;
        }
        while let Some(r) = requests.receive()? {
            match sup.request(&r) {
                Ok(m) => info!(id = r.id, mode = m.name(), "operator mode request"),
                Err(e) => {
                    n.dropped_requests += 1;
                    if let Some(k) = logs.bad_request.allow() {
                        warn!(
                            dropped = n.dropped_requests,
                            suppressed = k,
                            "mode request dropped: {e}"
                        );
                    }
                }
            }
        }
        drain_states(&states, &mut sup, &mut n, &mut logs)?;
        // The newest valid trajectory; older ones are for ticks the bridge has left.
        let mut newest: Option<TrajectoryMsg> = None;
        while let Some(t) = trajectories.receive()? {
            match sup.check_trajectory(&t) {
                Ok(()) => {
                    if newest.is_some_and(|x| x.tick < t.tick) {
                        n.skipped_trajectories += 1;
                    }
                    if newest.is_none_or(|x| x.tick < t.tick) {
                        newest = Some(t);
                    }
                }
                Err(e) => {
                    n.dropped_trajectories += 1;
                    if let Some(k) = logs.bad_traj.allow() {
                        warn!(
                            dropped = n.dropped_trajectories,
                            suppressed = k,
                            "trajectory dropped: {e}"
                        );
                    }
                }
            }
        }
        let Some(t) = newest else { continue };
        let first = watch.arrived();
        // State k normally arrived before trajectory k; if not, wait for it briefly.
        let deadline = Instant::now() + state_wait;
        while sup.latest_state_tick().is_none_or(|s| s < t.tick) {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            if ipc.shutdown_requested() {
                break;
            }
            if states.wait(deadline - now)? {
                drain_states(&states, &mut sup, &mut n, &mut logs)?;
            }
        }
        match sup.step(&t) {
            Ok(out) => {
                if let Some(e) = out.event {
                    modes.send(&e)?;
                    info!(
                        tick = e.tick,
                        mode = if e.mode == 1 {
                            "admittance"
                        } else {
                            "trajectory"
                        },
                        reason = if e.reason == 1 {
                            "operator_request"
                        } else {
                            "external_torque"
                        },
                        tau_ext_max = e.tau_ext_max,
                        switches = e.switches,
                        "mode switch"
                    );
                }
                commands.send(&out.command)?;
                n.commands += 1;
                if out.command.gated_joints != 0 {
                    n.gated += 1;
                    debug!(
                        tick = t.tick,
                        gated = out.command.gated_joints,
                        "command gated"
                    );
                }
                if first {
                    info!(
                        tick = t.tick,
                        "trajectory arrived; answering with command on {}",
                        service::COMMAND
                    );
                }
            }
            Err(StepError::NoState { tick, latest }) if latest.is_some_and(|l| l > tick) => {
                n.skipped_trajectories += 1;
                debug!(tick, "trajectory for a tick already passed: skipped");
            }
            Err(e) => {
                n.no_state += 1;
                if let Some(k) = logs.no_state.allow() {
                    warn!(
                        count = n.no_state,
                        suppressed = k,
                        "no command for trajectory: {e}"
                    );
                }
            }
        }
    }
    info!(
        commands = n.commands,
        gated_commands = n.gated,
        mode_switches = sup.switches(),
        dropped_states = n.dropped_states,
        dropped_trajectories = n.dropped_trajectories,
        dropped_requests = n.dropped_requests,
        skipped_trajectories = n.skipped_trajectories,
        unanswered = n.no_state,
        "supervisor stopped"
    );
    Ok(())
}
