//! `unstuck-bridge`: wiring only (DESIGN §4). Exit status: 0 finished or stopped by a signal,
//! 1 runtime error, 2 bad config or arguments, 3 lockstep timeout.

use std::process::ExitCode;

use clap::Parser;
use unstuck_bridge::BridgeConfig;
use unstuck_runtime::config::default_section_toml;
use unstuck_runtime::{load_config, Ipc, ProcessArgs, StackSection};

/// The bridge: owns the robot (the simulator) and the clock; publishes state at 1 kHz and
/// applies commands.
#[derive(Debug, Parser)]
#[command(name = "unstuck-bridge", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.process.print_default_config {
        print!(
            "{}\n{}",
            default_section_toml::<StackSection>("stack"),
            default_section_toml::<BridgeConfig>("bridge")
        );
        return ExitCode::SUCCESS;
    }
    let (mut stack, config) = match load_config(
        args.process.config.as_deref(),
        "bridge",
        BridgeConfig::validate,
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(ns) = &args.process.namespace {
        stack.namespace = ns.clone();
        if let Err(e) = stack.validate() {
            eprintln!("error: --namespace: {e}");
            return ExitCode::from(2);
        }
    }
    unstuck_runtime::logging::init("bridge");
    let ipc = match Ipc::new("bridge", &stack.namespace) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    match unstuck_bridge::run(&ipc, &stack, &config) {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
