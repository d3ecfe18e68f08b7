//! `unstuck`: the command line of the unstuck control stack (DESIGN §4).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod model_cmd;
mod plan_cmd;
mod run_cmd;
mod scenario;
mod summary;

/// unstuck: fixed-time MPC with null-space motion for the Franka Emika Panda.
#[derive(Debug, Parser)]
#[command(name = "unstuck", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The robot model at one configuration: pose, Jacobian, null space, dynamics.
    Model(model_cmd::ModelArgs),
    /// One MPC solve (eqs. 5–14) from an initial state to a goal at T_F; no processes.
    Plan(plan_cmd::PlanArgs),
    /// Run a scenario (default: the paper's Experiment 3) and print its summary.
    Run(run_cmd::RunArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Model(a) => model_cmd::run(a),
        Command::Run(a) => run_cmd::run(a),
        Command::Plan(a) => plan_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
