//! The iceoryx2 adapter: woken by `trajectory`, drains `mode_request` and `state`, answers
//! trajectory `k` with `mode` (on a switch) and then `command` `k` (protocol step 3).

use std::time::{Duration, Instant};

use anyhow::Context;
use tracing::{debug, info, warn};
use unstuck_model::{Arm, ArmModel};
use unstuck_msgs::{
    service, CommandMsg, ModeEvent, ModeRequest, MsgError, StateMsg, TrajectoryMsg,
};
use unstuck_runtime::{Ipc, WAIT_SLICE};

use crate::{RateLimited, Supervisor, SupervisorConfig};

/// Runs the supervisor for `arm` (`[stack] arm`) until SIGINT/SIGTERM. Errors are failures of
/// the shared-memory layer.
pub fn run(ipc: &Ipc, arm: Arm, config: SupervisorConfig) -> anyhow::Result<()> {
    let panda = ArmModel::new(arm).context("robot model")?;
    let state_wait = Duration::from_secs_f64(config.state_wait);
    let mut sup = Supervisor::new(panda.clone(), config).map_err(anyhow::Error::msg)?;
    let mut states = ipc.intake::<StateMsg>()?;
    let mut trajectories = ipc.intake::<TrajectoryMsg>()?;
    let mut requests = ipc.intake::<ModeRequest>()?;
    let commands = ipc.publisher::<CommandMsg>()?;
    let modes = ipc.publisher::<ModeEvent>()?;
    let c = sup.config();
    info!(
        namespace = ipc.namespace(),
        %arm,
        enter_threshold = ?c.enter_threshold,
        exit_threshold = ?c.exit_threshold,
        enter_dwell = c.enter_dwell,
        exit_dwell = c.exit_dwell,
        admittance_damping = ?c.admittance_damping,
        gate_margin = c.gate_margin,
        "supervisor ready"
    );

    let (mut commands_sent, mut gated, mut unanswered) = (0u64, 0u64, 0u64);
    let mut unanswered_log = RateLimited::default();

    while !ipc.shutdown_requested() {
        if !trajectories.wait_logged(WAIT_SLICE)? {
            // Keep the state buffer short while nothing else happens.
            states.drain(|s| sup.on_state(s))?;
            continue;
        }
        requests.drain(|r| {
            let m = sup.request(r)?;
            info!(id = r.id, mode = m.name(), "operator mode request");
            Ok::<(), MsgError>(())
        })?;
        states.drain(|s| sup.on_state(s))?;
        // The newest valid trajectory; older ones are for ticks the bridge has left.
        let Some(t) = trajectories.newest(|t| sup.check_trajectory(t))? else {
            continue;
        };
        let first = trajectories.arrived();
        let deadline = Instant::now() + state_wait;
        while sup.awaits_state(&t) && !ipc.shutdown_requested() {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            if states.wait(deadline - now)? {
                states.drain(|s| sup.on_state(s))?;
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
                        offset = ?sup.offset().parameters(),
                        offset_samples = sup.offset().updates(),
                        "mode switch"
                    );
                }
                commands.send(&out.command)?;
                commands_sent += 1;
                if out.command.gated_joints != 0 {
                    gated += 1;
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
            Err(e) if e.is_passed() => {
                trajectories.tally().skip();
                debug!(
                    tick = t.tick,
                    "trajectory for a tick already passed: skipped"
                );
            }
            Err(e) => {
                unanswered += 1;
                if let Some(k) = unanswered_log.allow() {
                    warn!(
                        count = unanswered,
                        suppressed = k,
                        "no command for trajectory: {e}"
                    );
                }
            }
        }
    }
    info!(
        commands = commands_sent,
        gated_commands = gated,
        mode_switches = sup.switches(),
        dropped_states = states.refused(),
        dropped_trajectories = trajectories.refused(),
        dropped_requests = requests.refused(),
        skipped_trajectories = trajectories.skipped(),
        unanswered,
        "supervisor stopped"
    );
    Ok(())
}
