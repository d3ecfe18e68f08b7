//! `unstuck bench loop [--duration S] [--out DIR] [--json]`: the realtime stack's state →
//! command latency and missed commands, on an idle machine and beside two CPU hogs, with and
//! without realtime priority (`[runtime] realtime_priority`), four cases in one invocation
//! (issue 12).
//!
//! Each case is a real `unstuck run` of the whole stack (this executable, as a child process)
//! in realtime: `bench-60s`'s motion with `T_F` = `--duration` (default 60 s; the run lasts
//! 0.5 s longer), `--no-record` (the loop alone: the recorder is an observer), a run directory
//! and a namespace of its own, and `--no-realtime-priority` for the cases without priority.
//! The hogs are two threads of this process that spin on a core each (at normal priority, as
//! a build would), started before the case's stack and stopped after it. The numbers come
//! from the run's `summary.json`: the bridge's histogram of every tick's state → command time
//! (`latency_p50_us`, `latency_p99_us`, `latency_max_us`), the commands that missed their
//! tick (`command_misses`) and the safe stops. Whether the system granted the priority is read
//! from the loop processes' logs (`realtime priority granted`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use unstuck_runtime::realtime::{measure_floor, CpuSetting, Floor, DEFAULT_PRIORITY};

use crate::launch::{priority_in_log, Role};
use crate::scenario::EMBEDDED;

/// The shipped scenario whose motion every case runs.
const SCENARIO: &str = "bench-60s";
/// Accepted `--duration` (s).
const DURATION_RANGE: (f64, f64) = (1.0, 3600.0);
/// CPU hogs beside the stack in the `hogs` cases.
const HOGS: usize = 2;

/// Arguments of `unstuck bench loop`.
#[derive(Debug, clap::Args)]
pub struct LoopBenchArgs {
    /// Length of each case's motion (s of the realtime clock), in [1, 3600]; the four cases
    /// take about 4 × (S + 3) s.
    #[arg(
        long,
        value_name = "S",
        allow_hyphen_values = true,
        default_value_t = 60.0
    )]
    duration: f64,
    /// Directory for the four runs (default: runs/bench-loop-<unix time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print JSON instead of a human-readable table.
    #[arg(long)]
    json: bool,
}

/// What runs beside the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Load {
    /// Nothing.
    Idle,
    /// [`HOGS`] busy loops.
    Hogs,
}

impl Load {
    fn name(self) -> &'static str {
        match self {
            Load::Idle => "idle",
            Load::Hogs => "hogs",
        }
    }
}

/// One case of the JSON report (the contract of issue 12: exactly these fields).
#[derive(Debug, Serialize)]
struct Case {
    load: Load,
    /// Whether the case asked for realtime priority.
    priority: bool,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    /// Commands that missed their tick.
    misses: u64,
    safe_stops: u64,
}

/// The machine's own floor beside one load (`unstuck_runtime::realtime::Floor`).
#[derive(Debug, Serialize)]
struct FloorCase {
    load: Load,
    #[serde(flatten)]
    floor: Floor,
}

/// The JSON report: the contract's `cases`, and the machine's floor measured first.
#[derive(Debug, Serialize)]
struct Report {
    cases: Vec<Case>,
    /// Empty where the system refused the priority.
    floor: Vec<FloorCase>,
}

/// How long the floor is measured per load (s; shorter when `--duration` is).
const FLOOR_SECONDS: f64 = 10.0;

/// What the table shows beside the JSON fields.
#[derive(Debug)]
struct Extra {
    /// Every loop process granted (`Some(true)`), one refused (`Some(false)`), not asked.
    granted: Option<bool>,
    status: String,
    ticks: u64,
    limit_violations: u64,
    reflexes: u64,
    run_dir: PathBuf,
}

/// The fields of `summary.json` the bench reads.
#[derive(Debug, Deserialize)]
struct RunSummary {
    status: String,
    latency_p50_us: f64,
    latency_p99_us: f64,
    latency_max_us: f64,
    command_misses: u64,
    safe_stops: u64,
    ticks: u64,
    limit_violations: u64,
    reflexes: u64,
}

fn check(args: &LoopBenchArgs) -> Result<()> {
    let (lo, hi) = DURATION_RANGE;
    if !(args.duration >= lo && args.duration <= hi) {
        bail!("--duration: {} s is outside [{lo}, {hi}] s", args.duration);
    }
    Ok(())
}

/// `bench-60s` with `T_F` = `duration`, as a scenario file's text.
fn scenario_text(duration: f64) -> Result<String> {
    let (_, text) = EMBEDDED
        .iter()
        .find(|(n, _)| *n == SCENARIO)
        .context("the bench-60s scenario is not embedded")?;
    let mut t: toml::Table = toml::from_str(text).context("bench-60s")?;
    t.insert("name".into(), toml::Value::String("bench-loop".into()));
    t.insert("tf".into(), toml::Value::Float(duration));
    Ok(toml::to_string(&t)?)
}

/// Busy loops on [`HOGS`] threads until dropped.
struct Hogs {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Hogs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Hogs({})", self.threads.len())
    }
}

impl Hogs {
    fn start(n: usize) -> Hogs {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..n)
            .map(|_| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(x.wrapping_add(1));
                    }
                })
            })
            .collect();
        Hogs { stop, threads }
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Runs one case: `unstuck run` in realtime with the loop's priority or without, beside the
/// hogs or not.
fn run_case(
    exe: &Path,
    scenario: &Path,
    dir: &Path,
    namespace: &str,
    load: Load,
    priority: bool,
) -> Result<(Case, Extra)> {
    let run_dir = dir.join(format!(
        "{}-{}",
        load.name(),
        if priority { "priority" } else { "no-priority" }
    ));
    let mut cmd = crate::launch::child_run(exe, scenario, "realtime", namespace, &run_dir);
    if !priority {
        cmd.arg("--no-realtime-priority");
    }
    let hogs = (load == Load::Hogs).then(|| Hogs::start(HOGS));
    let out = cmd.output().context("starting unstuck run")?;
    drop(hogs);
    std::fs::create_dir_all(&run_dir)?;
    let _ = std::fs::write(run_dir.join("run.out"), &out.stdout);
    let _ = std::fs::write(run_dir.join("run.err"), &out.stderr);
    let summary = run_dir.join("summary.json");
    let text = std::fs::read_to_string(&summary).with_context(|| {
        format!(
            "case {} {}: the run wrote no {} (exit {}): {}",
            load.name(),
            if priority { "priority" } else { "no priority" },
            summary.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )
    })?;
    let s: RunSummary =
        serde_json::from_str(&text).with_context(|| format!("reading {}", summary.display()))?;
    let mut granted = Some(true);
    for p in Role::LOOP {
        let log = std::fs::read_to_string(run_dir.join(format!("{p}.log"))).unwrap_or_default();
        match priority_in_log(&log) {
            Some(true) => {}
            Some(false) => granted = Some(false),
            None => granted = granted.and(None),
        }
    }
    Ok((
        Case {
            load,
            priority,
            p50_us: s.latency_p50_us,
            p99_us: s.latency_p99_us,
            max_us: s.latency_max_us,
            misses: s.command_misses,
            safe_stops: s.safe_stops,
        },
        Extra {
            granted,
            status: s.status,
            ticks: s.ticks,
            limit_violations: s.limit_violations,
            reflexes: s.reflexes,
            run_dir,
        },
    ))
}

/// Load average over the last minute, from `/proc/loadavg`.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Runs `unstuck bench loop`.
pub fn run(args: &LoopBenchArgs) -> Result<()> {
    check(args)?;
    let exe = std::env::current_exe().context("locating the unstuck executable")?;
    let dir = crate::launch::out_dir(args.out.as_deref(), "bench-loop");
    std::fs::create_dir_all(&dir).with_context(|| format!("--out {}", dir.display()))?;
    let scenario = dir.join("bench-loop.toml");
    std::fs::write(&scenario, scenario_text(args.duration)?)
        .with_context(|| format!("writing {}", scenario.display()))?;
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load_before = load_average();
    let cases = [
        (Load::Idle, true),
        (Load::Idle, false),
        (Load::Hogs, true),
        (Load::Hogs, false),
    ];
    let mut report = Report {
        cases: vec![],
        floor: vec![],
    };
    let floor_time = std::time::Duration::from_secs_f64(FLOOR_SECONDS.min(args.duration));
    'floor: for load in [Load::Idle, Load::Hogs] {
        // CPU idle states held off as a loop process with its priority holds them, and not,
        // as without it.
        for hold_idle in [true, false] {
            eprintln!(
                "bench loop: the machine's floor, {}, CPU idle states {}: a timer wake and a hop at SCHED_FIFO {DEFAULT_PRIORITY} ({} s)",
                load.name(),
                if hold_idle { "held off" } else { "allowed" },
                floor_time.as_secs_f64()
            );
            let hogs = (load == Load::Hogs).then(|| Hogs::start(HOGS));
            let floor = measure_floor(
                floor_time,
                DEFAULT_PRIORITY as u8,
                CpuSetting::Last,
                hold_idle,
            );
            drop(hogs);
            match floor {
                Ok(floor) => report.floor.push(FloorCase { load, floor }),
                Err(e) => {
                    eprintln!("warning: the machine's floor is not measured: {e}");
                    break 'floor;
                }
            }
        }
    }
    let mut extras = vec![];
    for (i, (load, priority)) in cases.into_iter().enumerate() {
        eprintln!(
            "bench loop: case {}/{}: {}, priority {} ({} s realtime)",
            i + 1,
            cases.len(),
            load.name(),
            if priority { "on" } else { "off" },
            args.duration
        );
        let namespace = format!("bench-loop-{}-{i}", std::process::id());
        let (case, extra) = run_case(&exe, &scenario, &dir, &namespace, load, priority)?;
        if priority && extra.granted == Some(false) {
            eprintln!(
                "warning: case {}: the system refused the realtime priority (see the logs in {})",
                load.name(),
                extra.run_dir.display()
            );
        }
        report.cases.push(case);
        extras.push(extra);
    }
    if args.json {
        out!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_human(args, &dir, cpus, load_before, &report, &extras);
    }
    Ok(())
}

fn print_human(
    args: &LoopBenchArgs,
    dir: &Path,
    cpus: usize,
    load_before: Option<f64>,
    r: &Report,
    extras: &[Extra],
) {
    out!(
        "bench loop: {} realtime runs of {}'s motion over {} s (--no-record), {cpus} CPUs, \
         load average {} before; files in {}",
        r.cases.len(),
        SCENARIO,
        args.duration,
        load_before.map_or("?".into(), |l| format!("{l:.2}")),
        dir.display()
    );
    out!(
        "{:<5} {:<9} {:<8} {:>8} {:>8} {:>9} {:>14} {:>10} {:>10} {:>8}  status",
        "load",
        "priority",
        "granted",
        "p50 µs",
        "p99 µs",
        "max µs",
        "misses",
        "safe stops",
        "violations",
        "reflexes"
    );
    for (c, e) in r.cases.iter().zip(extras) {
        let granted = match e.granted {
            Some(true) => "yes",
            Some(false) => "REFUSED",
            None => "-",
        };
        out!(
            "{:<5} {:<9} {:<8} {:>8.0} {:>8.0} {:>9.0} {:>14} {:>10} {:>10} {:>8}  {}",
            c.load.name(),
            if c.priority { "on" } else { "off" },
            granted,
            c.p50_us,
            c.p99_us,
            c.max_us,
            format!("{} of {}", c.misses, e.ticks),
            c.safe_stops,
            e.limit_violations,
            e.reflexes,
            e.status
        );
    }
    if r.floor.is_empty() {
        return;
    }
    out!(
        "the machine's floor (no stack; a SCHED_FIFO {DEFAULT_PRIORITY} thread on the loop's CPU): \
         its 1 ms timer wake-up, and one hop (a datagram to the thread one priority above)"
    );
    out!(
        "{:<5} {:<10} {:>11} {:>11} {:>11} {:>9} {:>9} {:>9}",
        "load",
        "idle CPU",
        "wake p50 µs",
        "wake p99 µs",
        "wake max µs",
        "hop p50",
        "hop p99",
        "hop max"
    );
    for f in &r.floor {
        let x = &f.floor;
        out!(
            "{:<5} {:<10} {:>11.1} {:>11.1} {:>11.0} {:>9.1} {:>9.1} {:>9.0}",
            f.load.name(),
            if x.idle_states_held { "polls" } else { "halts" },
            x.timer_p50_us,
            x.timer_p99_us,
            x.timer_max_us,
            x.hop_p50_us,
            x.hop_p99_us,
            x.hop_max_us
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_durations_name_the_flag() {
        let args = |duration| LoopBenchArgs {
            duration,
            out: None,
            json: false,
        };
        for d in [0.0, 0.5, -1.0, 3601.0, f64::NAN, f64::INFINITY] {
            let e = check(&args(d)).unwrap_err().to_string();
            assert_eq!(e, format!("--duration: {d} s is outside [1, 3600] s"));
        }
        assert!(check(&args(1.0)).is_ok());
        assert!(check(&args(60.0)).is_ok());
    }

    #[test]
    fn the_scenario_is_bench_60s_with_the_duration() {
        let panda = unstuck_model::ArmModel::panda().expect("model");
        let dir = std::env::temp_dir().join(format!("bench-loop-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let f = dir.join("s.toml");
        std::fs::write(&f, scenario_text(7.5).expect("text")).expect("write");
        let s = crate::scenario::Scenario::load(f.to_str().expect("utf-8"), &panda)
            .expect("a valid scenario");
        let b = crate::scenario::Scenario::load(SCENARIO, &panda).expect("bench-60s");
        assert_eq!(s.tf, 7.5);
        assert_eq!(s.name, "bench-loop");
        assert_eq!((s.q0, s.goal, s.seed), (b.q0, b.goal, b.seed));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_json_has_exactly_the_contract_fields() {
        let r = Report {
            cases: vec![Case {
                load: Load::Hogs,
                priority: true,
                p50_us: 1.0,
                p99_us: 2.0,
                max_us: 3.0,
                misses: 4,
                safe_stops: 0,
            }],
            floor: vec![FloorCase {
                load: Load::Idle,
                floor: Floor {
                    timer_p50_us: 5.0,
                    timer_p99_us: 6.0,
                    timer_max_us: 7.0,
                    hop_p50_us: 8.0,
                    hop_p99_us: 9.0,
                    hop_max_us: 10.0,
                    ticks: 11,
                    idle_states_held: true,
                },
            }],
        };
        let v: serde_json::Value = serde_json::to_value(&r).expect("json");
        assert_eq!(
            v,
            serde_json::json!({"cases": [{"load": "hogs", "priority": true, "p50_us": 1.0,
                "p99_us": 2.0, "max_us": 3.0, "misses": 4, "safe_stops": 0}],
                "floor": [{"load": "idle", "timer_p50_us": 5.0, "timer_p99_us": 6.0,
                "timer_max_us": 7.0, "hop_p50_us": 8.0, "hop_p99_us": 9.0, "hop_max_us": 10.0,
                "ticks": 11, "idle_states_held": true}]})
        );
    }
}
