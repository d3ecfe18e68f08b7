//! `unstuck-planner`: the MPC planner process (see the crate README, "The service").

use std::process::ExitCode;

use clap::Parser;
use std::sync::atomic::AtomicBool;

use unstuck_planner::{service, PlannerConfig};
use unstuck_runtime::ProcessArgs;

/// The unstuck planner: shrinking-horizon fixed-time MPC (eqs. 5–14), replanning every
/// metaperiod from the bridge's state, serving goals.
#[derive(Debug, Parser)]
#[command(name = "unstuck-planner", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    static STOP: AtomicBool = AtomicBool::new(false);
    match unstuck_runtime::start("planner", "planner", &args.process, PlannerConfig::validate) {
        Ok((ipc, stack, cfg)) => {
            unstuck_runtime::exit_code(service::run(&ipc, &stack, &cfg, &STOP))
        }
        Err(code) => code,
    }
}
