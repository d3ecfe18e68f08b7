//! `unstuck-planner`: the MPC planner process (see the crate README, "The service").

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use unstuck_planner::{service, PlannerSection};
use unstuck_runtime::config::default_section_toml;
use unstuck_runtime::{load_config, logging, Ipc, ProcessArgs, StackSection};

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
    if args.process.print_default_config {
        print!(
            "{}\n{}",
            default_section_toml::<StackSection>("stack"),
            default_section_toml::<PlannerSection>("planner")
        );
        return ExitCode::SUCCESS;
    }
    let (mut stack, cfg) = match load_config(
        args.process.config.as_deref(),
        "planner",
        PlannerSection::validate,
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
    logging::init("planner");
    let ipc = match Ipc::new("planner", &stack.namespace) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    static STOP: AtomicBool = AtomicBool::new(false);
    match service::run(&ipc, &stack, &cfg, &STOP) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
