//! `unstuck-recorder`: parse args, load `[stack]` and `[recorder]`, join the stack, record.

use std::process::ExitCode;

use clap::Parser;
use unstuck_recorder::{RecorderConfig, PROCESS};
use unstuck_runtime::ProcessArgs;

/// The recorder: every topic of the stack to a Rerun recording (an `.rrd` file, a viewer on
/// this machine, or both), on the stack-time timeline `sim_time`.
#[derive(Debug, Parser)]
#[command(name = "unstuck-recorder", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Write the recording to FILE (overrides `[recorder] file`; "" writes no file).
    #[arg(long, value_name = "FILE")]
    record: Option<String>,
    /// Stream to the Rerun viewer at URL, loopback only, e.g.
    /// rerun+http://127.0.0.1:9876/proxy (overrides `[recorder] connect`; "" streams nowhere).
    #[arg(long, value_name = "URL")]
    connect: Option<String>,
}

fn with_flags(config: &RecorderConfig, args: &Args) -> RecorderConfig {
    let mut c = config.clone();
    if let Some(f) = &args.record {
        c.file = f.clone();
    }
    if let Some(u) = &args.connect {
        c.connect = u.clone();
    }
    c
}

fn main() -> ExitCode {
    let args = Args::parse();
    let validate = |c: &RecorderConfig| with_flags(c, &args).validate();
    match unstuck_runtime::start(PROCESS, "recorder", &args.process, validate) {
        Ok((ipc, stack, config)) => unstuck_runtime::exit_code(
            with_flags(&config, &args)
                .with_friction(args.process.config.as_deref())
                .map_err(anyhow::Error::from)
                .and_then(|c| unstuck_recorder::run(&ipc, stack.arm, c)),
        ),
        Err(code) => code,
    }
}
