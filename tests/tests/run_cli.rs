//! `unstuck run`'s own arguments: the default config it prints, unknown scenarios, the
//! recording flags.

use std::process::Command;

fn unstuck() -> Command {
    unstuck_e2e::bin("unstuck")
}

#[test]
fn print_default_config_has_every_section() {
    let out = unstuck()
        .args(["run", "--print-default-config"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let t: toml::Table = toml::from_str(&text).expect("TOML");
    // Every section a config file may have.
    for &section in unstuck_runtime::config::SECTIONS {
        assert!(t.contains_key(section), "no [{section}] in\n{text}");
    }
}

#[test]
fn unknown_scenario_is_one_clear_line() {
    let out = unstuck()
        .args(["run", "--scenario", "no-such-scenario"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--scenario: 'no-such-scenario' is neither a shipped scenario"),
        "{err}"
    );
}

/// A fresh run directory (not created) and namespace.
fn place(tag: &str) -> (std::path::PathBuf, String) {
    let ns = format!("c{}{tag}", std::process::id());
    let dir = std::env::temp_dir().join(format!("unstuck-cli-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    (dir, ns)
}

#[test]
fn a_viewer_that_is_not_loopback_is_refused_before_anything_starts() {
    let (dir, ns) = place("nl");
    let out = unstuck()
        .args(["run", "--namespace", &ns, "--out"])
        .arg(&dir)
        .args(["--connect", "rerun+http://192.168.1.7:9876/proxy"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("unstuck-recorder refuses the run's config")
            && err.contains("connect = \"rerun+http://192.168.1.7:9876/proxy\"")
            && err.contains("is not loopback"),
        "{err}"
    );
    assert!(!dir.exists(), "nothing is left behind");
}

#[test]
fn no_record_with_a_viewer_nobody_runs_still_completes() {
    // --no-record and --connect: the recorder streams only (to a port nobody listens on: it
    // drops and counts, the run goes on); no file is written.
    let (dir, ns) = place("nr");
    let scenario = std::env::temp_dir().join(format!("unstuck-cli-{ns}.toml"));
    std::fs::write(
        &scenario,
        "name = \"tiny\"\ngoal = [0.1, -0.7, 0.0, -2.3, 0.0, 1.6, 0.1]\ntf = 0.5\nsettle = 0.1\n",
    )
    .expect("scenario");
    let out = unstuck()
        .args(["run", "--no-record", "--namespace", &ns, "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&dir)
        .args(["--connect", "rerun+http://127.0.0.1:9/proxy"])
        .output()
        .expect("runs");
    let _ = std::fs::remove_file(&scenario);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("JSON");
    assert_eq!(s["status"], "completed");
    assert!(s["recording"].is_null(), "{}", s["recording"]);
    assert_eq!(s["viewer"], "rerun+http://127.0.0.1:9/proxy");
    assert!(!dir.join("recording.rrd").exists());
    let names: Vec<&str> = s["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .map(|p| p["name"].as_str().expect("name"))
        .collect();
    assert!(names.contains(&"recorder"), "{names:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
