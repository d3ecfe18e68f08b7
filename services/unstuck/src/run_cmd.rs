//! `unstuck run`: runs a scenario and prints its summary (DESIGN §4).
//!
//! Until the process stack (bridge, planner, shaper, supervisor over iceoryx2) is built, this runs
//! the simulator alone: it holds the scenario's start configuration through the joint-velocity
//! interface (zero velocity command) for the scenario's duration and reports what the arm did.
//! Every joint stands still, so the stiction exposure is 100 % — the problem unstuck exists to
//! solve.

use std::path::PathBuf;

use anyhow::{Context, Result};
use unstuck_model::{JointVec, Panda};
use unstuck_sim::{Command, Sim, SimConfig, DT};

use crate::scenario::{Scenario, DEFAULT_SCENARIO};
use crate::summary::SummaryBuilder;

/// Arguments of `unstuck run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A shipped scenario's name or a scenario TOML file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    scenario: String,
    /// Write the JSON summary to this file.
    #[arg(long, value_name = "FILE.json")]
    summary: Option<PathBuf>,
}

/// Runs `unstuck run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let panda = Panda::from_embedded()?;
    let scenario = Scenario::load(&args.scenario, panda.limits())?;
    let config = SimConfig {
        seed: scenario.seed,
        q0: scenario.q0,
        pushes: scenario.pushes.clone(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(panda.clone(), config)?;
    let q0 = JointVec::from(scenario.q0);
    let mut summary = SummaryBuilder::new(*panda.limits(), scenario.tf, q0);
    let ticks = (scenario.duration() / DT).round() as u64;
    let hold = Command::Velocity(JointVec::zeros());
    for _ in 0..ticks {
        let s = sim.step(&hold);
        summary.tick(s.time, &s.q, &s.dq);
    }
    let status = match sim.state().error {
        Some(e) => format!("reflex: {e}"),
        None => {
            "held start configuration (simulator only; the process stack is not built yet)".into()
        }
    };
    let out = summary.finish(&panda, &scenario.name, &status, &q0);
    out.print_human();
    if let Some(path) = &args.summary {
        std::fs::write(path, serde_json::to_string_pretty(&out)? + "\n")
            .with_context(|| format!("--summary {}", path.display()))?;
        println!("summary       {}", path.display());
    }
    Ok(())
}
