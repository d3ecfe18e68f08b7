//! `unstuck-supervisor`: parse args, load `[stack]` and `[supervisor]`, join the stack, run.

use std::process::ExitCode;

use clap::Parser;
use unstuck_runtime::{LoopStage, ProcessArgs};
use unstuck_supervisor::SupervisorConfig;

/// The supervisor: Algorithm 1 (trajectory vs admittance mode) and the safety gate.
#[derive(Debug, Parser)]
#[command(name = "unstuck-supervisor", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match unstuck_runtime::start_loop(
        LoopStage::Supervisor,
        "supervisor",
        &args.process,
        SupervisorConfig::validate,
    ) {
        Ok((ipc, stack, config)) => {
            unstuck_runtime::exit_code(unstuck_supervisor::run(&ipc, stack.arm, config))
        }
        Err(code) => code,
    }
}
