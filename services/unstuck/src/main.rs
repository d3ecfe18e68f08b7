//! `unstuck`: the command line of the unstuck control stack (ARCHITECTURE §11.2).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

// `out!`: println that ends quietly on a closed stdout.
#[macro_use]
extern crate unstuck;

// The library's modules, as the commands' own (`crate::scenario`, …).
use unstuck::{args, launch, pose, rng, scenario, summary, teach};

mod bench_cmd;
mod bench_loop;
mod bench_nullspace;
mod cases;
mod experiment;
mod figures_cmd;
mod goal_cmd;
mod model_cmd;
mod plan_cmd;
mod run_cmd;
mod status_cmd;
mod teach_cmd;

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
    /// Send a goal to the running stack's planner (exit 2 when rejected, 1 when no planner).
    Goal(goal_cmd::GoalArgs),
    /// The running stack's latest state, planner status, mode and run report.
    Status(status_cmd::StatusArgs),
    /// Teach: while a person leads the arm, each `unstuck mark` (and with --pause each rest)
    /// keeps a waypoint; at the end (Ctrl-C, --until, the stack's end) a scenario replaying them.
    Teach(teach_cmd::TeachArgs),
    /// Mark a waypoint for the running `unstuck teach` (exit 1 when none listens).
    Mark(teach_cmd::MarkArgs),
    /// The paper-style figures of a run directory as PNG (Figs. 3-8).
    Figures(figures_cmd::FiguresArgs),
    /// The paper's four experiments (Sec. III), each case a real run of the stack, beside the
    /// paper's results: exp1, exp2 (Table I), exp3, exp4, or all (with DIR/report.md).
    Experiment(experiment::ExperimentArgs),
    /// Benchmarks: `bench plan` times both QP solvers on the same shrinking-horizon replans;
    /// `bench loop` the realtime stack's latency, idle and loaded, with and without priority.
    Bench(bench_cmd::BenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Model(a) => model_cmd::run(a),
        Command::Run(a) => run_cmd::run(a),
        Command::Plan(a) => plan_cmd::run(a),
        Command::Bench(a) => bench_cmd::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Goal(a) => return goal_cmd::run(a),
        Command::Status(a) => return status_cmd::run(a),
        Command::Teach(a) => return teach_cmd::run_teach(a),
        Command::Mark(a) => return teach_cmd::run_mark(a),
        Command::Figures(a) => return figures_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
