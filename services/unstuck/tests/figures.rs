//! `unstuck figures`: PNGs from a run directory's series, one-line errors with exit 2.

use std::path::PathBuf;
use std::process::Command;

use unstuck_dashboards::{Series, SERIES_FILE};
use unstuck_testkit::build;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("unstuck-fig-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn figures(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_unstuck"))
        .arg("figures")
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_run_dir_or_series_is_one_line_and_exit_2() {
    let d = dir("missing");
    let run = d.display().to_string();
    let (code, _, err) = figures(&["--run", &run]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(&run), "{err}");
    std::fs::create_dir_all(&d).unwrap();
    let (code, _, err) = figures(&["--run", &run]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(SERIES_FILE), "{err}");
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "[[figure]]\nfile = 3\n").unwrap();
    let (code, _, err) = figures(&["--run", &run, "--figures", &bad.display().to_string()]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--figures"), "{err}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_series_renders_to_pngs_and_the_friction_figure_is_skipped_without_stats() {
    let d = dir("ok");
    let mut series = Series::new(200).unwrap();
    for k in 0..200 {
        let s = build::state(k)
            .q([0.001 * k as f64, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
            .dq([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .build();
        series.on_state(&s);
    }
    series.save(&d).unwrap();
    let out = d.join("png");
    let (code, stdout, err) = figures(&[
        "--run",
        &d.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("fig3_ee_position.png"), "{stdout}");
    assert!(out.join("fig5_joint_velocities.png").is_file());
    assert!(err.contains("skipped fig8_friction_dispersion"), "{err}");
    std::fs::remove_dir_all(&d).ok();
}
