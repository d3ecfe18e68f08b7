//! `unstuck-bridge`: wiring only (ARCHITECTURE §11.1). Exit status: 0 finished or stopped by a
//! signal, 1 runtime error, 2 bad config or arguments, 3 lockstep timeout.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use unstuck_bridge::BridgeConfig;
use unstuck_runtime::{LoopStage, ProcessArgs};

/// The bridge: owns the robot (the simulator, or a Franka arm over the FCI) and the clock;
/// publishes state at 1 kHz and applies commands.
#[derive(Debug, Parser)]
#[command(name = "unstuck-bridge", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Ask the robot at `--robot-ip` which arm it is (one FCI Connect handshake), print
    /// `panda` or `fr3` and exit (1 when it cannot be told).
    #[arg(long, requires = "robot_ip")]
    probe_arm: bool,
    /// The robot's address, for `--probe-arm`.
    #[arg(long, value_name = "IP")]
    robot_ip: Option<String>,
}

/// How long `--probe-arm` waits for the robot.
const PROBE_TIMEOUT: Duration = Duration::from_secs(5);

fn main() -> ExitCode {
    let args = Args::parse();
    if args.probe_arm {
        let ip = args.robot_ip.unwrap_or_default();
        return match unstuck_bridge::probe_arm(&ip, PROBE_TIMEOUT) {
            Ok(arm) => {
                println!("{arm}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(1)
            }
        };
    }
    match unstuck_runtime::start_loop(
        LoopStage::Bridge,
        "bridge",
        &args.process,
        BridgeConfig::validate,
    ) {
        Ok((ipc, stack, config)) => match unstuck_bridge::run(&ipc, &stack, &config) {
            Ok(outcome) => ExitCode::from(outcome.exit_code()),
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        },
        Err(code) => code,
    }
}
