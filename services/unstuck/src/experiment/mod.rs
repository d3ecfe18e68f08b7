//! `unstuck experiment exp1|exp2|exp3|exp4|all [--out DIR] [--repeats N] [--clock C] [--jobs N]`:
//! the paper's four experiments (Sec. III), each case a real run of the stack, set beside the
//! paper's results (issue 11).
//!
//! Every case is `unstuck run` as a child process ([`crate::cases::run_case`]) on a scenario
//! file of its own, in `DIR/<exp>/runs/<case>/`, with its own iceoryx2 namespace, so `--jobs N`
//! runs N cases at a time (lockstep runs are deterministic: the results do not depend on it).
//! Each experiment writes `DIR/<exp>/table.md`, its figures (PNG) and, last,
//! `DIR/<exp>/results.json`: a directory without `results.json` is not a finished experiment
//! (an older one is removed before the new one starts). `all` writes `DIR/report.md` last, once
//! every experiment finished.
//!
//! Bad input (an unknown experiment, `--repeats 0`, an unknown clock, `--jobs 0`, an `--out`
//! that cannot be written) is refused before anything runs: one line naming the argument and
//! what it accepts, exit 2.

mod exp1;
mod exp2;
mod exp3;
mod exp4;
mod report;

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::Rotation3;
use serde::Serialize;
use serde_json::Value;
use unstuck_dashboards::{Figure, Line, Panel, Source, Style, Table};
use unstuck_model::ArmModel;

use crate::scenario::Scenario;

/// The experiments, in the paper's order.
pub const EXPERIMENTS: [&str; 4] = ["exp1", "exp2", "exp3", "exp4"];
/// `--repeats` by default: the paper ran each trajectory five times (Sec. III-C).
pub const DEFAULT_REPEATS: u32 = 5;

/// Arguments of `unstuck experiment`.
#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// exp1 (null-space sampling, Figs. 3-4), exp2 (Table I), exp3 (joint 3 kept moving,
    /// Figs. 5-7), exp4 (friction dispersion, Fig. 8), or all (the four and DIR/report.md).
    #[arg(value_name = "EXPERIMENT")]
    experiment: Option<String>,
    /// Directory for the results (default: runs/experiment-<unix time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Experiment 2: runs of each trajectory and case, each with its own sensor-noise seed
    /// (default 5, as the paper).
    #[arg(long, value_name = "N")]
    repeats: Option<String>,
    /// Clock of every run: lockstep (default; deterministic) or realtime.
    #[arg(long, value_name = "CLOCK")]
    clock: Option<String>,
    /// Cases run at the same time, each its own stack on its own namespace (default 1).
    #[arg(long, value_name = "N")]
    jobs: Option<String>,
    /// Shortened settings, for the tests: shorter motions, one trajectory in exp2.
    #[arg(long, hide = true)]
    quick: bool,
}

/// What every experiment runs with.
pub struct Ctx {
    /// `"lockstep"` or `"realtime"`.
    pub clock: &'static str,
    pub repeats: u32,
    pub jobs: usize,
    /// Shortened settings (`--quick`).
    pub quick: bool,
    pub panda: ArmModel,
    /// Cases started so far (for unique namespaces).
    seq: AtomicUsize,
}

/// One of the paper's claims, and whether it holds in our runs.
#[derive(Debug, Clone, Serialize)]
pub struct Claim {
    /// What the paper states.
    pub paper: String,
    /// What we measured.
    pub ours: String,
    pub holds: bool,
}

/// What an experiment produced (its files are written by [`run`]).
pub struct Outcome {
    /// `exp1` … `exp4`.
    pub name: &'static str,
    /// Heading in the report.
    pub title: &'static str,
    /// `results.json`.
    pub results: Value,
    /// `table.md`: our results beside the paper's.
    pub table_md: String,
    /// The figures written into the experiment's directory (file names).
    pub figures: Vec<String>,
    pub claims: Vec<Claim>,
    /// What differs from the paper, and why.
    pub notes: Vec<String>,
}

/// One run of the stack to make.
pub struct Case {
    /// Shown in the progress lines and results.
    pub label: String,
    pub scenario: Scenario,
    /// The case's directory (its `scenario.toml` and `run/`).
    pub dir: PathBuf,
    /// The stack's config to start from (TOML), if not the defaults.
    pub config: Option<String>,
}

/// A case that ran.
pub struct Ran {
    pub label: String,
    pub run_dir: PathBuf,
    pub summary: Value,
}

fn parse_args(args: &ExperimentArgs) -> Result<(Vec<&'static str>, Ctx)> {
    let Some(name) = args.experiment.as_deref() else {
        bail!("experiment: none given; accepted: exp1, exp2, exp3, exp4, all");
    };
    let which: Vec<&'static str> = match name {
        "all" => EXPERIMENTS.to_vec(),
        e => match EXPERIMENTS.iter().find(|&&n| n == e) {
            Some(&n) => vec![n],
            None => bail!(
                "experiment: '{e}' is not an experiment; accepted: exp1, exp2, exp3, exp4, all"
            ),
        },
    };
    let whole = |flag: &str, v: &Option<String>, default: u32, max: u32| -> Result<u32> {
        let Some(text) = v else { return Ok(default) };
        match text.trim().parse::<u32>() {
            Ok(n) if (1..=max).contains(&n) => Ok(n),
            _ => bail!("{flag}: '{text}' is not accepted; a whole number in [1, {max}] (default {default})"),
        }
    };
    let repeats = whole("--repeats", &args.repeats, DEFAULT_REPEATS, 1000)?;
    let jobs = whole("--jobs", &args.jobs, 1, 64)? as usize;
    let clock = match args.clock.as_deref().map(str::trim) {
        None | Some("lockstep") => "lockstep",
        Some("realtime") => "realtime",
        Some(c) => {
            bail!("--clock: '{c}' is not a clock; accepted: lockstep (default), realtime")
        }
    };
    Ok((
        which,
        Ctx {
            clock,
            repeats,
            jobs,
            quick: args.quick,
            panda: ArmModel::panda()?,
            seq: AtomicUsize::new(0),
        },
    ))
}

/// Creates `dir` and checks that a file can be written in it.
fn check_writable(dir: &Path) -> Result<()> {
    let probe = dir.join(format!(".unstuck-write-test-{}", std::process::id()));
    let r = std::fs::create_dir_all(dir).and_then(|_| std::fs::write(&probe, b""));
    let _ = std::fs::remove_file(&probe);
    r.map_err(|e| {
        anyhow::anyhow!(
            "--out: {} cannot be written ({e}); give a directory that can be created and \
             written",
            dir.display()
        )
    })
}

/// Runs `unstuck experiment`.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    let (which, ctx) = parse_args(args)?;
    crate::cases::unstuck_exe()?;
    if ctx.clock == "realtime" && ctx.jobs > 1 {
        eprintln!(
            "warning: --clock realtime with --jobs {}: stacks at the same time share the CPUs,              and realtime results depend on the load (lockstep ones do not)",
            ctx.jobs
        );
    }
    let out = crate::launch::out_dir(args.out.as_deref(), "experiment");
    check_writable(&out)?;
    let all = which.len() > 1;
    let report_file = out.join("report.md");
    if all && report_file.exists() {
        std::fs::remove_file(&report_file)
            .with_context(|| format!("removing the old {}", report_file.display()))?;
    }
    let started = Instant::now();
    let mut outcomes = vec![];
    for name in which {
        let dir = out.join(name);
        if dir.exists() {
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("removing the old {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let t0 = Instant::now();
        let mut o = match name {
            "exp1" => exp1::run(&ctx, &dir),
            "exp2" => exp2::run(&ctx, &dir),
            "exp3" => exp3::run(&ctx, &dir),
            _ => exp4::run(&ctx, &dir),
        }
        .with_context(|| format!("{name} (its runs so far are in {})", dir.display()))?;
        let wall = t0.elapsed().as_secs_f64();
        if let Value::Object(m) = &mut o.results {
            m.insert("experiment".into(), Value::from(name));
            m.insert("clock".into(), Value::from(ctx.clock));
            m.insert("jobs".into(), Value::from(ctx.jobs));
            m.insert("quick".into(), Value::from(ctx.quick));
            m.insert("wall_s".into(), Value::from(wall));
            m.insert("claims".into(), serde_json::to_value(&o.claims)?);
        }
        std::fs::write(dir.join("table.md"), &o.table_md)?;
        // Last: its presence says the experiment finished.
        std::fs::write(
            dir.join("results.json"),
            serde_json::to_string_pretty(&o.results)? + "\n",
        )?;
        out!("\n{}  ({wall:.1} s)\n\n{}", o.title, o.table_md.trim_end());
        for c in &o.claims {
            out!(
                "- {} {}: {}",
                if c.holds { "holds:" } else { "does not hold:" },
                c.paper,
                c.ours
            );
        }
        out!("files in {}", dir.display());
        outcomes.push((o, wall));
    }
    if all {
        let total = started.elapsed().as_secs_f64();
        let text = report::report(&outcomes, &ctx, total);
        let tmp = out.join(".report.md.partial");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, &report_file)?;
        out!(
            "\nall four experiments in {total:.0} s; report: {}",
            report_file.display()
        );
    }
    Ok(())
}

impl Ctx {
    /// Runs every case (up to `jobs` at a time), in order of the list; progress on stderr (a
    /// progress line on a terminal, plain lines otherwise). The first case that fails stops
    /// the others from starting and is the error.
    pub fn run_cases(&self, exp: &str, cases: Vec<Case>) -> Result<Vec<Ran>> {
        let total = cases.len();
        let next = AtomicUsize::new(0);
        let stop = AtomicBool::new(false);
        let results: Mutex<Vec<Option<Result<Ran>>>> =
            Mutex::new((0..total).map(|_| None).collect());
        let progress = Mutex::new(Progress::new(exp, total));
        let pid = std::process::id();
        std::thread::scope(|scope| {
            for _ in 0..self.jobs.min(total).max(1) {
                scope.spawn(|| loop {
                    if stop.load(Ordering::SeqCst) {
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(case) = cases.get(i) else { return };
                    let seq = self.seq.fetch_add(1, Ordering::SeqCst);
                    let namespace = format!("exp{pid}x{seq}");
                    let t0 = Instant::now();
                    let r = crate::cases::run_case(
                        &case.scenario,
                        &case.dir,
                        self.clock,
                        &namespace,
                        case.config.as_deref(),
                    )
                    .and_then(|run_dir| {
                        let summary = crate::cases::read_summary(&run_dir)?;
                        Ok(Ran {
                            label: case.label.clone(),
                            run_dir,
                            summary,
                        })
                    })
                    .with_context(|| format!("case {}", case.label));
                    let what = match &r {
                        Ok(ran) => format!(
                            "{}, {:.3} mm at the end",
                            ran.summary["status"].as_str().unwrap_or("?"),
                            num(&ran.summary, "final_position_error_mm")
                        ),
                        Err(e) => {
                            stop.store(true, Ordering::SeqCst);
                            format!("failed: {e:#}")
                        }
                    };
                    if let Ok(mut p) = progress.lock() {
                        p.done(&case.label, &what, t0.elapsed().as_secs_f64());
                    }
                    if let Ok(mut res) = results.lock() {
                        res[i] = Some(r);
                    }
                });
            }
        });
        if let Ok(mut p) = progress.lock() {
            p.finish();
        }
        let results = results.into_inner().unwrap_or_default();
        let mut out = Vec::with_capacity(total);
        for r in results {
            match r {
                Some(r) => out.push(r?),
                None => bail!("{exp}: stopped after a failed case"),
            }
        }
        Ok(out)
    }
}

/// Progress of one experiment's cases on stderr.
struct Progress {
    exp: String,
    total: usize,
    done: usize,
    tty: bool,
}

impl Progress {
    fn new(exp: &str, total: usize) -> Self {
        let p = Progress {
            exp: exp.to_string(),
            total,
            done: 0,
            tty: std::io::stderr().is_terminal(),
        };
        if !p.tty {
            eprintln!("{exp}: {total} runs of the stack");
        }
        p
    }

    fn done(&mut self, label: &str, what: &str, wall: f64) {
        self.done += 1;
        let mut err = std::io::stderr();
        if self.tty {
            const WIDTH: usize = 24;
            let filled = WIDTH * self.done / self.total.max(1);
            let line = format!(
                "{} [{}{}] {}/{}  {label}: {what} ({wall:.1} s)",
                self.exp,
                "#".repeat(filled),
                ".".repeat(WIDTH - filled),
                self.done,
                self.total
            );
            let _ = write!(err, "\r\x1b[2K{line}");
            let _ = err.flush();
        } else {
            let _ = writeln!(
                err,
                "{} {}/{} {label}: {what} ({wall:.1} s)",
                self.exp, self.done, self.total
            );
        }
    }

    fn finish(&mut self) {
        if self.tty {
            eprintln!();
        }
    }
}

/// A number of a summary, NaN when absent.
pub fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

/// Per-joint numbers of a summary (`null` entries NaN).
pub fn per_joint(v: &Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

/// Mean and sample standard deviation (0 for a single value).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// A run's `series.csv`.
pub fn series(run_dir: &Path) -> Result<Table> {
    Ok(Table::read(&run_dir.join(unstuck_dashboards::SERIES_FILE))?)
}

/// The end-effector pose of a series row: position (m) and rotation (from the ZYX angles,
/// R = Rz(rz)·Ry(ry)·Rx(rx)). `None` past the end or for a missing column.
pub fn ee_pose(t: &Table, row: usize) -> Option<([f64; 3], Rotation3<f64>)> {
    let c = |n: &str| t.column(n).and_then(|c| c.get(row)).copied();
    let p = [c("ee_x")?, c("ee_y")?, c("ee_z")?];
    let r = Rotation3::from_euler_angles(c("ee_rx")?, c("ee_ry")?, c("ee_rz")?);
    Some((p, r))
}

/// Distance (mm) and rotation angle (deg) between two poses.
pub fn pose_distance(a: &([f64; 3], Rotation3<f64>), b: &([f64; 3], Rotation3<f64>)) -> (f64, f64) {
    let d =
        ((a.0[0] - b.0[0]).powi(2) + (a.0[1] - b.0[1]).powi(2) + (a.0[2] - b.0[2]).powi(2)).sqrt();
    (d * 1e3, (a.1 * b.1.inverse()).angle().to_degrees())
}

/// Curve colours, one per run.
pub const COLORS: [&str; 5] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd"];

/// Several runs' columns side by side in one table: `time` (the longest run's) and
/// `<column>@<k>` for run k, so one figure draws a curve per run.
pub fn overlay(runs: &[&Table], columns: &[&str]) -> Table {
    let longest = runs.iter().max_by_key(|t| t.len());
    let mut cols = vec![(
        "time".to_string(),
        longest
            .and_then(|t| t.column("time"))
            .map(<[f64]>::to_vec)
            .unwrap_or_default(),
    )];
    for (k, t) in runs.iter().enumerate() {
        for c in columns {
            cols.push((
                format!("{c}@{k}"),
                t.column(c).map(<[f64]>::to_vec).unwrap_or_default(),
            ));
        }
    }
    Table::from_columns(Path::new("(runs side by side)"), cols)
}

/// A line of an overlay figure: column `column` of run `k`.
pub fn line(column: &str, k: usize, label: &str, scale: f64, style: Style) -> Line {
    Line {
        column: format!("{column}@{k}"),
        label: label.to_string(),
        scale,
        color: COLORS[k % COLORS.len()].to_string(),
        style,
        stroke: 2,
        unwrap: column.starts_with("ee_r"),
    }
}

/// A figure with the given panels and defaults for the rest.
pub fn figure(file: &str, title: &str, source: Source, panels: Vec<Panel>) -> Figure {
    Figure {
        file: file.to_string(),
        title: title.to_string(),
        source,
        width: 1400,
        height: if panels.len() >= 3 { 1200 } else { 900 },
        columns: 1,
        x_label: None,
        joint: 3,
        shade_admittance: true,
        panels,
    }
}

/// The paper's Figs. 3/4 (and 6/7) for several runs: the end-effector position (x, y, z) and
/// its ZYX angles over time, one curve per run. Returns the two file names written.
pub fn ee_figures(
    dir: &Path,
    files: [&str; 2],
    titles: [&str; 2],
    runs: &[(&str, &Table)],
) -> Result<Vec<String>> {
    let tables: Vec<&Table> = runs.iter().map(|r| r.1).collect();
    let table = overlay(
        &tables,
        &["ee_x", "ee_y", "ee_z", "ee_rz", "ee_ry", "ee_rx", "mode"],
    );
    let deg = 180.0 / std::f64::consts::PI;
    let panel = |title: &str, col: &str, y_label: &str, scale: f64| Panel {
        title: title.to_string(),
        y_label: y_label.to_string(),
        for_each_joint: false,
        lines: runs
            .iter()
            .enumerate()
            .map(|(k, (label, _))| line(col, k, label, scale, Style::Line))
            .collect(),
    };
    let position = figure(
        files[0],
        titles[0],
        Source::Series,
        vec![
            panel("x", "ee_x", "x [m]", 1.0),
            panel("y", "ee_y", "y [m]", 1.0),
            panel("z", "ee_z", "z [m]", 1.0),
        ],
    );
    let orientation = figure(
        files[1],
        titles[1],
        Source::Series,
        vec![
            panel("rotation about z", "ee_rz", "angle z [deg]", deg),
            panel("rotation about y", "ee_ry", "angle y [deg]", deg),
            panel("rotation about x", "ee_rx", "angle x [deg]", deg),
        ],
    );
    let mut out = vec![];
    for mut f in [position, orientation] {
        f.shade_admittance = false;
        unstuck_dashboards::render_figure(&f, &table, dir)?;
        out.push(format!("{}.png", f.file));
    }
    Ok(out)
}

/// `x` with `digits` decimals, or `-` for NaN.
pub fn fmt(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "-".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(
        e: &str,
        repeats: Option<&str>,
        clock: Option<&str>,
        jobs: Option<&str>,
    ) -> ExperimentArgs {
        ExperimentArgs {
            experiment: Some(e.into()),
            out: None,
            repeats: repeats.map(Into::into),
            clock: clock.map(Into::into),
            jobs: jobs.map(Into::into),
            quick: false,
        }
    }

    #[test]
    fn bad_arguments_name_the_field_and_what_is_accepted() {
        let e = |a: ExperimentArgs| parse_args(&a).err().expect("refused").to_string();
        assert_eq!(
            e(args("exp5", None, None, None)),
            "experiment: 'exp5' is not an experiment; accepted: exp1, exp2, exp3, exp4, all"
        );
        assert_eq!(
            e(args("exp2", Some("0"), None, None)),
            "--repeats: '0' is not accepted; a whole number in [1, 1000] (default 5)"
        );
        assert!(e(args("exp2", Some("x"), None, None)).starts_with("--repeats: 'x'"));
        assert!(e(args("all", None, None, Some("0"))).starts_with("--jobs: '0'"));
        let mut none = args("all", None, None, None);
        none.experiment = None;
        assert_eq!(
            e(none),
            "experiment: none given; accepted: exp1, exp2, exp3, exp4, all"
        );
        assert_eq!(
            e(args("exp1", None, Some("fast"), None)),
            "--clock: 'fast' is not a clock; accepted: lockstep (default), realtime"
        );
        let (w, c) = parse_args(&args("all", Some("3"), Some("realtime"), Some("2"))).expect("ok");
        assert_eq!(w, EXPERIMENTS);
        assert_eq!((c.repeats, c.clock, c.jobs), (3, "realtime", 2));
        let (w, c) = parse_args(&args("exp4", None, None, None)).expect("ok");
        assert_eq!(w, ["exp4"]);
        assert_eq!(
            (c.repeats, c.clock, c.jobs),
            (DEFAULT_REPEATS, "lockstep", 1)
        );
    }

    #[test]
    fn statistics_and_poses() {
        assert_eq!(mean_std(&[2.0]), (2.0, 0.0));
        let (m, s) = mean_std(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
        assert!(mean_std(&[]).0.is_nan());
        let a = ([0.0, 0.0, 0.0], Rotation3::identity());
        let b = (
            [0.003, 0.004, 0.0],
            Rotation3::from_euler_angles(0.0, 0.0, 0.1),
        );
        let (mm, deg) = pose_distance(&a, &b);
        assert!((mm - 5.0).abs() < 1e-9);
        assert!((deg - 0.1f64.to_degrees()).abs() < 1e-9);
    }
}
