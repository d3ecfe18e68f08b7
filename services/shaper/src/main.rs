//! `unstuck-shaper`: parse args, load `[stack]` and `[shaper]`, join the stack, run.

use std::process::ExitCode;

use clap::Parser;
use unstuck_runtime::{LoopStage, ProcessArgs};
use unstuck_shaper::ShaperConfig;

/// The shaper: the 1 kHz reference q̇_ref = q̇_MPC + q̇_NS (eqs. 16–19).
#[derive(Debug, Parser)]
#[command(name = "unstuck-shaper", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match unstuck_runtime::start_loop(
        LoopStage::Shaper,
        "shaper",
        &args.process,
        ShaperConfig::validate,
    ) {
        Ok((ipc, stack, config)) => {
            unstuck_runtime::exit_code(unstuck_shaper::run(&ipc, stack.arm, config))
        }
        Err(code) => code,
    }
}
