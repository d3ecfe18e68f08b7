//! The CLI's top level: help lists the subcommands, unknown ones are refused.

use std::process::Command;

#[test]
fn help_lists_subcommands() {
    let out = Command::new(env!("CARGO_BIN_EXE_unstuck"))
        .arg("--help")
        .output()
        .expect("runs");
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("model"), "{s}");
}

#[test]
fn unknown_subcommand_fails() {
    let out = Command::new(env!("CARGO_BIN_EXE_unstuck"))
        .arg("frobnicate")
        .output()
        .expect("runs");
    assert!(!out.status.success());
}
