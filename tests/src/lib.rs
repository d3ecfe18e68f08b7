//! Helpers for the end-to-end tests in `tests/tests/`: finding the workspace's real binaries.
//!
//! `cargo test --workspace` builds every binary of the workspace before it runs any test (each
//! binary crate has an integration test of its own, which makes cargo build the binary), and puts
//! them beside the test executables' `deps/` folder.

use std::path::PathBuf;
use std::process::Command;

/// Path of a workspace binary built in the same profile as this test.
pub fn bin_path(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is not built: run `cargo test --workspace` (or `cargo build --workspace` first)",
        path.display()
    );
    path
}

/// A command for a workspace binary.
pub fn bin(name: &str) -> Command {
    Command::new(bin_path(name))
}
