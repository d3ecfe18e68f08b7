//! `unstuck figures --run DIR [--out DIR] [--figures FILE]`: the paper-style figures of a run as
//! PNG, from the run directory's `series.csv` and `friction_stats.csv` (unstuck-dashboards).

use std::path::PathBuf;
use std::process::ExitCode;

use unstuck_dashboards::{render_with, FigureSet, RenderError};

/// Arguments of `unstuck figures`.
#[derive(Debug, clap::Args)]
pub struct FiguresArgs {
    /// Run directory written by `unstuck run` (holds series.csv).
    #[arg(long, value_name = "DIR")]
    run: PathBuf,
    /// Where to write the PNGs (default: DIR/figures).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Figure definitions to use instead of the shipped dashboards/figures.toml.
    #[arg(long, value_name = "FILE")]
    figures: Option<PathBuf>,
}

/// Runs `unstuck figures`: exit 0 drawn, 2 bad input (one line naming it), 1 drawing failed.
pub fn run(args: &FiguresArgs) -> ExitCode {
    let set = match &args.figures {
        None => FigureSet::shipped(),
        Some(path) => match std::fs::read_to_string(path) {
            Ok(text) => match FigureSet::parse(&text) {
                Ok(set) => set,
                Err(e) => {
                    let e = e.lines().collect::<Vec<_>>().join(" ");
                    eprintln!("error: --figures {}: {e}", path.display());
                    return ExitCode::from(2);
                }
            },
            Err(e) => {
                eprintln!("error: --figures {}: {e}", path.display());
                return ExitCode::from(2);
            }
        },
    };
    let out = args.out.clone().unwrap_or_else(|| args.run.join("figures"));
    match render_with(&set, &args.run, &out) {
        Ok(r) => {
            for p in &r.written {
                out!("{}", p.display());
            }
            for (file, why) in &r.skipped {
                eprintln!("skipped {file}: {why}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            match e {
                RenderError::Draw { .. } | RenderError::OutDir { .. } => ExitCode::from(1),
                _ => ExitCode::from(2),
            }
        }
    }
}
