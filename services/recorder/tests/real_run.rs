//! A real run: `unstuck run` starts the whole stack (simulator bridge, planner, shaper,
//! supervisor, friction estimator and this recorder) in lockstep; its `recording.rrd` decodes
//! again with every entity, one sample per tick where the stack publishes one per tick.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use unstuck_msgs::NJ;

/// `unstuck` from the same build as this test's recorder (`cargo test --workspace` builds every
/// binary of the workspace).
fn unstuck() -> PathBuf {
    let p = Path::new(BIN)
        .parent()
        .expect("bin dir")
        .join(format!("unstuck{}", std::env::consts::EXE_SUFFIX));
    assert!(
        p.exists(),
        "{} is not built: run `cargo test --workspace`",
        p.display()
    );
    p
}

#[test]
fn a_real_run_records_every_entity_at_every_tick() {
    let ns = namespace("real");
    let dir = std::env::temp_dir().join(format!("unstuck-recorder-real-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("run dir");
    // A short motion: 1.2 s to the goal plus the scenario's settle time.
    let scenario = dir.join("short.toml");
    std::fs::write(
        &scenario,
        "name = \"short\"\ngoal = [0.2, -0.6, 0.0, -2.2, 0.1, 1.7, 0.2]\ntf = 1.2\nsettle = 0.3\n",
    )
    .expect("scenario");
    let out = Command::new(unstuck())
        .arg("run")
        .arg("--scenario")
        .arg(&scenario)
        .args(["--clock", "lockstep", "--namespace", &ns, "--out"])
        .arg(&dir)
        .output()
        .expect("unstuck run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}\n--- recorder.log\n{}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(dir.join("recorder.log")).unwrap_or_default()
    );
    let file = dir.join("recording.rrd");
    assert!(
        stdout.contains(&format!("recording       {}", file.display())),
        "the summary names the recording: {stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("JSON");
    assert_eq!(summary["recording"], file.display().to_string());
    let recorder = summary["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .find(|p| p["name"] == "recorder")
        .expect("the recorder ran");
    assert_eq!(recorder["exit"], "0", "it ends by itself: {recorder}");
    let log = std::fs::read_to_string(dir.join("recorder.log")).expect("recorder log");
    assert!(log.contains("; dropped 0 ("), "{log}");

    // States 0..=1500: the bridge publishes one per tick, tick 0 included; every other per-tick
    // topic answers each state but the last (the run ends with it).
    let states = 1501;
    let d = decode(&file);
    assert!(d.error.is_none(), "decode error {:?}", d.error);
    assert!(d.timelines.contains("sim_time"), "{:?}", d.timelines);
    for j in 1..=NJ {
        for e in ["q/measured", "dq/measured", "tau_ext"] {
            assert_eq!(d.rows(&format!("joints/j{j}/{e}")), states, "j{j} {e}");
        }
        for e in ["q/plan", "dq/mpc", "dq/ns", "dq/ref", "command"] {
            let n = d.rows(&format!("joints/j{j}/{e}"));
            assert!(n == states || n == states - 1, "j{j} {e}: {n} rows");
        }
        // The estimate lags by the filter's half window and needs a full window first.
        let f = d.rows(&format!("friction/estimate/j{j}"));
        assert!(f > states - 100 && f < states, "friction j{j}: {f}");
        assert!(d.rows(&format!("friction/j{j}/std")) >= 1);
        assert!(d.rows(&format!("friction/dispersion/j{j}/near_zero")) >= 1);
        // The arm every 20 ms, its mesh once.
        assert_eq!(d.rows(&format!("arm/link{j}")), 76, "{:?}", d.rows);
        assert_eq!(d.static_rows.get(&format!("arm/link{j}")), Some(&1), "mesh");
        assert!(d.rows(&format!("plans/j{j}")) >= 10, "plans as they arrive");
    }
    for e in ["x", "y", "z"] {
        assert_eq!(d.rows(&format!("ee/position/{e}")), states);
    }
    for e in ["yaw_z", "pitch_y", "roll_x"] {
        assert_eq!(d.rows(&format!("ee/orientation/{e}")), states);
    }
    assert!(d.rows("arm/ee_path") >= 15);
    assert_eq!(d.rows("robot/mode"), states);
    assert!(d.rows("mode/commanded") >= states - 1);
    assert_eq!(d.rows("deadlines/missed_commands"), states);
    assert!(d.rows("planner/solve_time_ms") >= 10);
    // Started and Finished.
    assert_eq!(d.rows("events/bridge"), 2, "{:?}", d.rows);
    assert!(d.rows("run/safe_stops") >= 1, "run reports");
    assert!(d.blueprint_msgs > 0, "blueprint sent with the recording");
    let _ = std::fs::remove_dir_all(&dir);
}
