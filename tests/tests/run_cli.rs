//! `unstuck run`'s own arguments: the default config it prints, unknown scenarios.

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
    for section in ["stack", "bridge", "planner", "shaper", "supervisor"] {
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
