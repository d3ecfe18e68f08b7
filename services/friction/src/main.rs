//! `unstuck-friction`: parse args, load `[stack]` and `[friction]`, join the stack, run.

use std::process::ExitCode;

use clap::Parser;
use unstuck_friction::{FrictionConfig, PROCESS};
use unstuck_runtime::config::default_section_toml;
use unstuck_runtime::{load_config, logging, Ipc, ProcessArgs, StackSection};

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
    if args.process.print_default_config {
        print!(
            "{}\n{}",
            default_section_toml::<StackSection>("stack"),
            default_section_toml::<FrictionConfig>("friction")
        );
        return ExitCode::SUCCESS;
    }
    let (mut stack, config) = match load_config::<FrictionConfig>(
        args.process.config.as_deref(),
        "friction",
        FrictionConfig::validate,
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(ns) = args.process.namespace {
        stack.namespace = ns;
        if let Err(e) = stack.validate() {
            eprintln!("error: --namespace: {e}");
            return ExitCode::from(2);
        }
    }
    logging::init(PROCESS);
    let result = Ipc::new(PROCESS, &stack.namespace)
        .map_err(anyhow::Error::from)
        .and_then(|ipc| unstuck_friction::run(&ipc, config));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
