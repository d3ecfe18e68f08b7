//! One case of a bench or an experiment: a scenario run as a real stack (`unstuck run` as a
//! child process, [`crate::launch::child_run`]) in a directory of its own, and what it wrote.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::scenario::Scenario;

/// Runs `s` as a real stack: writes it to `dir/scenario.toml` (the case's file, to run again
/// by hand), runs `unstuck run` on it as a child (no recording, namespace `namespace`, clock
/// `"lockstep"` or `"realtime"`) into `dir/run`, and returns that run directory. An error when
/// the run wrote no `summary.json` (its last stderr line says why); a run that ended with
/// another status than `completed` is not an error: its summary says so.
///
/// `config`, when given, is the stack's config (TOML, sections per process) the run starts
/// from (`unstuck run --config`), written to `dir/config.toml`.
pub fn run_case(
    s: &Scenario,
    dir: &Path,
    clock: &str,
    namespace: &str,
    config: Option<&str>,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let file = dir.join("scenario.toml");
    std::fs::write(&file, toml::to_string(s)?)
        .with_context(|| format!("writing {}", file.display()))?;
    let run_dir = dir.join("run");
    let exe = unstuck_exe()?;
    let mut cmd = crate::launch::child_run(&exe, &file, clock, namespace, &run_dir);
    if let Some(text) = config {
        let path = dir.join("config.toml");
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        cmd.arg("--config").arg(path);
    }
    let out = cmd.output().context("starting unstuck run")?;
    if !run_dir.join("summary.json").exists() {
        bail!(
            "{}: unstuck run wrote no summary ({}): {}",
            s.name,
            out.status,
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    Ok(run_dir)
}

/// This executable, as it was when first asked: a build that replaces the file while a bench or
/// an experiment runs leaves `/proc/self/exe` naming a deleted file, and the later cases still
/// start `unstuck run` from the path (the new build).
pub fn unstuck_exe() -> Result<PathBuf> {
    static EXE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    if let Some(p) = EXE.get() {
        return Ok(p.clone());
    }
    let p = std::env::current_exe().context("the unstuck executable")?;
    Ok(EXE.get_or_init(|| p).clone())
}

/// The `summary.json` of a run directory.
pub fn read_summary(run_dir: &Path) -> Result<serde_json::Value> {
    let path = run_dir.join("summary.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}
