//! Where a robot's arm is before a run starts: the configuration the run plans from.
//!
//! The launcher runs the bridge once on its own before the stack (`bridge-start.toml`, the
//! run's config for one tick, logged to `bridge-start.log`): it connects to the robot, publishes
//! the state it reads there as state 0, holds the arm for its one tick (a zero velocity command
//! while the rest of the stack is not there) and ends. The launcher reads that state over
//! iceoryx2 as its monitor reads the run's, checks the scenario's `q0` against it
//! ([`crate::scenario::Scenario::start_from`]) and only then starts the planner and the others.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use unstuck_model::NJ;
use unstuck_msgs::StateMsg;
use unstuck_runtime::Ipc;

use super::config::RunConfig;
use super::proc::{Proc, Role};

/// How long the bridge may take to publish the robot's state: its connect timeout, the
/// moment it listens for a running stack's clock, and room for a loaded machine.
const STATE_TIMEOUT_ROOM: Duration = Duration::from_secs(10);
/// How long it may take to end after its one tick before it is stopped.
const END_TIMEOUT: Duration = Duration::from_secs(5);

/// The files of the bridge's start-up run in the run directory.
fn files(run_dir: &Path) -> (PathBuf, PathBuf) {
    (
        run_dir.join("bridge-start.toml"),
        run_dir.join("bridge-start.log"),
    )
}

/// The run's config for the start-up run: one tick, no planner to wait for.
pub fn start_config(config: &RunConfig) -> RunConfig {
    let mut c = config.clone();
    c.bridge.max_ticks = 1;
    c.bridge.wait_for_planner = false;
    c
}

/// Runs the bridge's start-up run (the module's doc) and returns the joint positions of its
/// state 0, the robot's measured configuration. `bridge` is the bridge's binary, `config` the
/// run's config; the namespace is the run's (checked to be free before).
pub fn measured_configuration(
    ipc: &Ipc,
    bridge: &Path,
    config: &RunConfig,
    run_dir: &Path,
) -> Result<[f64; NJ]> {
    let (config_path, log) = files(run_dir);
    start_config(config).write(&config_path)?;
    let states = ipc.subscriber_polled::<StateMsg>()?;
    let mut proc =
        Proc::new(Role::Bridge, bridge.to_path_buf(), &config_path, run_dir).logging_to(&log);
    proc.start()?;
    let timeout = Duration::from_secs_f64(config.bridge.robot.connect_timeout) + STATE_TIMEOUT_ROOM;
    let deadline = Instant::now() + timeout;
    let mut first = None;
    let take = |first: &mut Option<[f64; NJ]>| -> Result<()> {
        while let Some(s) = states.receive()? {
            if first.is_none() && s.validate().is_ok() {
                *first = Some(s.q);
            }
        }
        Ok(())
    };
    while first.is_none() && proc.running() {
        take(&mut first)?;
        if first.is_none() && proc.poll().is_none() {
            if Instant::now() >= deadline {
                proc.stop();
                bail!(
                    "the bridge published no state of the robot within {} s (log: {})",
                    timeout.as_secs(),
                    log.display()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    proc.wait_exit(END_TIMEOUT);
    let ended = !proc.running();
    if !ended {
        proc.stop();
    }
    // A state read while the process ended is still the robot's.
    take(&mut first)?;
    match first {
        Some(q) if ended && proc.exit() == Some("0") => Ok(q),
        _ => {
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            let why = text
                .lines()
                .rev()
                .find_map(|l| l.strip_prefix("error: "))
                .map(str::to_string)
                .unwrap_or_else(|| match (ended, proc.exit()) {
                    (true, Some(status)) => format!("it exited with status {status}"),
                    _ => "it did not end after its one tick".into(),
                });
            bail!(
                "the bridge could not read the robot's state before the run: {why} (log: {})",
                log.display()
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_up_run_is_the_runs_config_for_one_tick_without_a_planner() {
        let mut c = RunConfig {
            stack: Default::default(),
            runtime: Default::default(),
            bridge: Default::default(),
            planner: Default::default(),
            shaper: Default::default(),
            supervisor: Default::default(),
            friction: Default::default(),
            recorder: None,
            fci: None,
        };
        c.bridge.max_ticks = 5500;
        c.bridge.wait_for_planner = true;
        c.bridge.robot.robot_ip = "172.16.0.2".into();
        let s = start_config(&c);
        assert_eq!((s.bridge.max_ticks, s.bridge.wait_for_planner), (1, false));
        assert_eq!(
            s.bridge.robot, c.bridge.robot,
            "the same robot, the same way"
        );
        assert_eq!(
            (s.stack.clone(), s.runtime.clone()),
            (c.stack.clone(), c.runtime.clone())
        );
    }
}
