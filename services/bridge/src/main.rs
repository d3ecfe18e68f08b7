//! `unstuck-bridge`: wiring only (ARCHITECTURE §11.1). Exit status: 0 finished or stopped by a
//! signal, 1 runtime error, 2 bad config or arguments, 3 lockstep timeout.

use std::process::ExitCode;

use clap::Parser;
use unstuck_bridge::BridgeConfig;
use unstuck_runtime::{LoopStage, ProcessArgs};

/// The bridge: owns the robot (the simulator) and the clock; publishes state at 1 kHz and
/// applies commands.
#[derive(Debug, Parser)]
#[command(name = "unstuck-bridge", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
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
