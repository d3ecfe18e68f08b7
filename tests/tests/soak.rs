//! A short soak as a user runs one (`[soak]` in a scenario): random goals one after the other,
//! operator pushes and faults, in lockstep. Every goal is reached at its T_F, refused with a
//! reason or interrupted by the operator (with the planner's reason), nothing is violated, and every process's memory and CPU are sampled into
//! `resources.csv`.

use unstuck_e2e::explain;

#[test]
fn a_short_soak_reaches_or_refuses_every_goal_and_samples_every_process() {
    let (dir, _) = unstuck_e2e::place("s", "soak-scenario");
    let scenario = dir.join("soak.toml");
    std::fs::write(
        &scenario,
        "name = \"soak-short\"\ngoal = [0.5, -0.4, 0.0, -2.0, 0.3, 1.9, 0.6]\ntf = 5.0\n\
         seed = 3\n[soak]\nduration = 40.0\npush_every = 10.0\nfault_every = 15.0\n",
    )
    .expect("scenario");
    let (out, json, dir) = unstuck_e2e::run_unstuck(
        "s",
        "soak",
        &[
            "--scenario",
            scenario.to_str().expect("utf-8"),
            "--no-record",
        ],
    );
    let s = json.unwrap_or_else(|| panic!("no summary: {}", explain(&out, &dir)));
    assert_eq!(s["status"], "completed", "{}", explain(&out, &dir));
    assert!(out.status.success());
    assert_eq!(s["limit_violations"], 0, "{s}");
    assert_eq!(s["reflexes"], 0, "{s}");
    let soak = &s["soak"];
    let goals = soak["goals"].as_array().expect("goals");
    assert!(goals.len() >= 5, "{soak}");
    for g in goals {
        let o = g["outcome"].as_str().expect("outcome");
        assert!(
            o == "reached" || o.starts_with("refused: ") || o.starts_with("interrupted: "),
            "{g}"
        );
    }
    assert_eq!(soak["not_reached"], 0, "{soak}");
    // The schedule pushed the arm and hit processes.
    let events = s["events"].to_string();
    assert!(events.contains("admittance"), "{events}");
    assert!(events.contains("fault:"), "{events}");
    // Every process sampled, with a plausible resident size.
    let resources = soak["resources"].as_array().expect("resources");
    for p in ["bridge", "planner", "shaper", "supervisor", "friction"] {
        let r = resources
            .iter()
            .find(|r| r["process"] == p)
            .unwrap_or_else(|| panic!("{p} not sampled: {soak}"));
        let rss = r["rss_last_kb"].as_u64().expect("rss");
        assert!(rss > 1000 && rss < 2_000_000, "{r}");
    }
    let csv = std::fs::read_to_string(dir.join("resources.csv")).expect("resources.csv");
    assert!(csv.starts_with("wall_s,stack_s,process,pid,rss_kb,cpu_s\n"));
    assert!(csv.lines().count() > 5, "{csv}");
}
