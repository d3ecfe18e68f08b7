//! `unstuck-friction`: parse args, load `[stack]` and `[friction]`, join the stack, run.

use std::process::ExitCode;

use clap::Parser;
use unstuck_friction::{FrictionConfig, PROCESS};
use unstuck_runtime::ProcessArgs;

/// The friction estimator: τ̂_fric per joint every tick (eq. 24) and its dispersion per
/// joint-velocity bin (Fig. 8).
#[derive(Debug, Parser)]
#[command(name = "unstuck-friction", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match unstuck_runtime::start(PROCESS, "friction", &args.process, FrictionConfig::validate) {
        Ok((ipc, stack, config)) => {
            unstuck_runtime::exit_code(unstuck_friction::run(&ipc, stack.arm, config))
        }
        Err(code) => code,
    }
}
