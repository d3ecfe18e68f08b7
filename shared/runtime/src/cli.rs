//! The arguments every process binary takes (ARCHITECTURE §11.1).

use std::path::PathBuf;
use std::process::ExitCode;

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::config::{
    default_section_toml, load_config, ClockSetting, ConfigError, ConfigFile, StackSection,
};
use crate::realtime::{LoopStage, RuntimeSection};
use crate::Ipc;

/// Reads and checks `[runtime]` (absent: the defaults).
pub fn load_runtime(path: Option<&std::path::Path>) -> Result<RuntimeSection, ConfigError> {
    let file = ConfigFile::read(path)?;
    let r: RuntimeSection = file.section("runtime")?;
    r.validate().map_err(|d| file.invalid("runtime", d))?;
    Ok(r)
}

/// `--config FILE`, `--print-default-config`, `--check-config`, `--namespace NAME`.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The stack's TOML config file (a section per process; every field has a default).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print this process's default config sections and exit.
    #[arg(long)]
    pub print_default_config: bool,
    /// Load and check the config (and the other flags) as a start would, print `config ok`
    /// and exit 0 (2 with the error), without joining the stack.
    #[arg(long)]
    pub check_config: bool,
    /// Override `[stack] namespace` (which stack's shared memory to join).
    #[arg(long, value_name = "NAME")]
    pub namespace: Option<String>,
}

/// What every process's `main` does before its own loop (ARCHITECTURE §11.1): with
/// `--print-default-config` print `[stack]` and `section`'s defaults and stop (exit 0);
/// otherwise load `[stack]` and `section` from `--config` (bad config: one line, exit 2), apply
/// `--namespace`, stop there with `--check-config` (exit 0), else set up logging and join the
/// stack as `process` (failure: exit 1). `Err` holds the exit code `main` returns.
pub fn start<T: Serialize + DeserializeOwned + Default>(
    process: &'static str,
    section: &'static str,
    args: &ProcessArgs,
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(Ipc, StackSection, T), ExitCode> {
    start_with(process, section, args, validate, None)
}

/// [`start`] for a process of the 1 kHz loop (the bridge, the shaper, the supervisor; the
/// process is named after its stage): it also reads `[runtime]` (printed with the defaults,
/// checked by `--check-config`) and, in a realtime run with `realtime_priority` not 0, asks
/// for `SCHED_FIFO` at the stage's priority on `realtime_cpu`, with its memory locked
/// ([`crate::realtime::request`]), before it joins the stack. One log line says whether the
/// system granted it; a refusal is a warning, not an error: the process runs on.
pub fn start_loop<T: Serialize + DeserializeOwned + Default>(
    stage: LoopStage,
    section: &'static str,
    args: &ProcessArgs,
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(Ipc, StackSection, T), ExitCode> {
    start_with(stage.name(), section, args, validate, Some(stage))
}

fn start_with<T: Serialize + DeserializeOwned + Default>(
    process: &'static str,
    section: &'static str,
    args: &ProcessArgs,
    validate: impl FnOnce(&T) -> Result<(), String>,
    stage: Option<LoopStage>,
) -> Result<(Ipc, StackSection, T), ExitCode> {
    if args.print_default_config {
        print!(
            "{}\n{}",
            default_section_toml::<StackSection>("stack"),
            default_section_toml::<T>(section)
        );
        if stage.is_some() {
            print!("\n{}", default_section_toml::<RuntimeSection>("runtime"));
        }
        return Err(ExitCode::SUCCESS);
    }
    let bad = |e: ConfigError| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    };
    let (mut stack, config) =
        load_config::<T>(args.config.as_deref(), section, validate).map_err(bad)?;
    let runtime = match stage {
        Some(s) => Some((s, load_runtime(args.config.as_deref()).map_err(bad)?)),
        None => None,
    };
    if let Some(ns) = &args.namespace {
        stack.namespace = ns.clone();
        stack.validate().map_err(|e| {
            eprintln!("error: --namespace: {e}");
            ExitCode::from(2)
        })?;
    }
    if args.check_config {
        println!("config ok");
        return Err(ExitCode::SUCCESS);
    }
    crate::logging::init(process);
    match (&runtime, stack.clock) {
        (Some((stage, r)), ClockSetting::Realtime) => match r.priority(*stage) {
            Some(p) => crate::realtime::request(p, r.realtime_cpu).log(),
            None => tracing::info!("realtime priority off ([runtime] realtime_priority = 0)"),
        },
        (Some(_), ClockSetting::Lockstep) => {
            tracing::debug!("realtime priority not asked for: lockstep clock")
        }
        (None, _) => {}
    }
    let ipc = Ipc::new(process, &stack.namespace).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(1)
    })?;
    Ok((ipc, stack, config))
}

/// Exit status of a process's run: 0, or the error on one line and 1.
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
