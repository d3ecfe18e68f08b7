//! `unstuck run`: its arguments, and the launcher ([`crate::launch`]) run with them. Exit 2
//! unless the status is `completed`.

use std::path::PathBuf;

use anyhow::{bail, Result};
use unstuck_model::Arm;

use crate::launch::{self, Backend, Clock, Realtime, Restart, RunOptions, RunStatus};
use crate::scenario::DEFAULT_SCENARIO;

/// Arguments of `unstuck run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A shipped scenario's name or a scenario TOML file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    scenario: String,
    /// Clock mode (default: the scenario's, else the config's, else lockstep).
    #[arg(long, value_enum)]
    clock: Option<Clock>,
    /// The stack's config file (sections per process); the scenario's values go on top.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Write the JSON summary to this file (default: summary.json in the run directory).
    #[arg(long, value_name = "FILE.json")]
    summary: Option<PathBuf>,
    /// Directory for the run's config, logs and summary (default: runs/<scenario>-<unix time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Namespace of the stack's shared memory (default: the config's, else "unstuck").
    #[arg(long, value_name = "NAME")]
    namespace: Option<String>,
    /// What to do when a process exits on its own.
    #[arg(long, value_enum, default_value = "never")]
    restart: Restart,
    /// Record the run with Rerun to this file (default: recording.rrd in the run directory).
    #[arg(long, value_name = "FILE.rrd", conflicts_with = "no_record")]
    record: Option<PathBuf>,
    /// Do not write a recording (the recorder still runs with --connect).
    #[arg(long)]
    no_record: bool,
    /// Also stream the run to a Rerun viewer on this machine (loopback only), e.g.
    /// rerun+http://127.0.0.1:9876/proxy (start the viewer first: `rerun`).
    #[arg(long, value_name = "URL")]
    connect: Option<String>,
    /// Print the default config of every process (one file, a section each) and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Which robot the bridge drives: the simulator, a Franka robot (a Panda or an FR3, the arm
    /// it reports at connect; realtime only; `panda` is its old name), or unstuck-fci (a robot
    /// on loopback moving the simulator) through the robot backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// The robot's address: required with --backend robot; with --backend emulator the
    /// loopback address unstuck-fci binds (default 127.0.0.1; port 1337).
    #[arg(long, value_name = "IP")]
    robot_ip: Option<String>,
    /// The arm, panda or fr3 (default: the config's [stack] arm, else panda). With --backend
    /// robot the arm the robot reports at connect, and --arm naming another is refused.
    #[arg(long, value_name = "panda|fr3")]
    arm: Option<Arm>,
    /// libfranka's realtime config (default: enforce for robot, ignore for emulator).
    #[arg(long, value_enum)]
    realtime_config: Option<Realtime>,
    /// Realtime runs: do not ask for SCHED_FIFO and locked memory for the bridge, shaper and
    /// supervisor (sets `[runtime] realtime_priority = 0`; on by default where the system
    /// grants it).
    #[arg(long)]
    no_realtime_priority: bool,
    /// Teach: the run's marks (the scenario's `marks`, the simulated person's) and, with
    /// --pause, the arm's rests in admittance become waypoints of a scenario written to FILE
    /// (`[[goals]]`, replayed by `unstuck run --scenario FILE`).
    #[arg(long, value_name = "FILE")]
    teach: Option<PathBuf>,
    /// With --teach: a rest of S s in admittance (every joint below 0.02 rad/s) after the arm
    /// moved also makes a waypoint; S in [0.05, 60].
    #[arg(long, value_name = "S", requires = "teach")]
    pause: Option<f64>,
}

/// Runs `unstuck run`.
pub fn run(args: &RunArgs) -> Result<()> {
    if args.print_default_config {
        return launch::print_default_config();
    }
    let summary = launch::run(&RunOptions {
        scenario: args.scenario.clone(),
        clock: args.clock,
        config: args.config.clone(),
        summary: args.summary.clone(),
        out: args.out.clone(),
        namespace: args.namespace.clone(),
        restart: args.restart,
        record: args.record.clone(),
        no_record: args.no_record,
        connect: args.connect.clone(),
        backend: args.backend,
        robot_ip: args.robot_ip.clone(),
        arm: args.arm,
        realtime_config: args.realtime_config,
        no_realtime_priority: args.no_realtime_priority,
        teach: args.teach.clone(),
        teach_pause: args.pause,
    })?;
    if summary.status != RunStatus::Completed {
        let g = &summary.goal_check;
        bail!(
            "run did not complete: {} (at T_F the end effector was {:.3} mm, {:.3} deg from the \
             goal; tolerance {} mm, {} deg)",
            summary.status,
            g.position_error_mm,
            g.orientation_error_deg,
            g.tolerance_mm,
            g.tolerance_deg
        );
    }
    Ok(())
}
