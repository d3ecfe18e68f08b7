//! A real library-level run: the simulator follows a sine velocity reference for 2 s, the
//! friction node estimates friction from its states, a `Series` records both exactly as the
//! launcher feeds it from the topics; then the figures are rendered and checked.

use std::path::{Path, PathBuf};

use unstuck_bridge::{Backend, BackendCommand, BackendMode, SimBackend};
use unstuck_dashboards::{render, FigureSet, RenderError, Series, FRICTION_FILE, SERIES_FILE};
use unstuck_friction::{FrictionConfig, FrictionNode};
use unstuck_model::{ArmModel, JointVec};
use unstuck_msgs::{Mode, TrajectoryMsg, NJ};
use unstuck_sim::{Sim, SimConfig};
use unstuck_testkit::build;

const TICKS: u64 = 2000;

/// A reference like the shaper's: q̇_MPC a slow sine per joint, q̇_NS a faster one along a
/// fixed direction, q̇_ref their sum (eq. 19); all faded in over 0.3 s from rest, as the robot
/// refuses a velocity step.
fn reference(tick: u64) -> TrajectoryMsg {
    let t = tick as f64 * 1e-3;
    let w = std::f64::consts::TAU;
    let fade = if t < 0.3 {
        0.5 * (1.0 - (std::f64::consts::PI * t / 0.3).cos())
    } else {
        1.0
    };
    let dq_mpc: [f64; NJ] = std::array::from_fn(|i| fade * 0.15 * (w * 0.5 * t + i as f64).sin());
    let dq_ns: [f64; NJ] =
        std::array::from_fn(|i| fade * 0.05 * (w * 2.0 * t).sin() * (i as f64 - 3.0) / 3.0);
    build::trajectory(tick)
        .goal_id(1)
        .dq_mpc(dq_mpc)
        .dq_ns(dq_ns)
        .dq_ref(std::array::from_fn(|i| dq_mpc[i] + dq_ns[i]))
        .jacobian_rank(6)
        .nullspace_on(true)
        .build()
}

fn run_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dash-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Drives the simulator for 2 s and saves the series (and friction statistics) into `dir`.
fn record(dir: &Path) -> Series {
    let panda = ArmModel::panda().unwrap();
    let mut robot = SimBackend::new(Sim::new(panda.clone(), SimConfig::default()).unwrap());
    let mut node = FrictionNode::new(panda.clone(), FrictionConfig::default()).unwrap();
    let mut series = Series::with_panda(panda.clone(), TICKS as usize + 1);
    // The bridge's own state message of each simulator state.
    let mut state = robot.state().state_msg(0);
    let mut max_dq3: f64 = 0.0;
    for _ in 0..TICKS {
        series.on_state(&state);
        node.on_state(&state).unwrap();
        if let Some(stats) = node.stats_due() {
            series.on_friction_stats(&stats);
        }
        let traj = reference(state.tick);
        series.on_trajectory(&traj);
        if state.tick == 1200 {
            series.on_mode(&build::mode_event(1200).tau_ext_max(8.0).build());
        }
        if state.tick == 1500 {
            let back = build::mode_event(1500).to(Mode::Trajectory);
            series.on_mode(&back.tau_ext_max(0.5).switches(2).build());
        }
        let s = *robot
            .step(&BackendCommand::Velocity(JointVec::from(traj.dq_ref)))
            .unwrap();
        assert_eq!(s.mode, BackendMode::Move, "tick {}: {:?}", s.tick, s.error);
        state = s.state_msg(s.tick);
        max_dq3 = max_dq3.max(s.dq[2].abs());
    }
    series.on_state(&state);
    let stats = node.stats_msg();
    series.on_friction_stats(&stats);
    series.save(dir).unwrap();
    // The arm really moved, and joint 3's friction estimate filled velocity bins.
    assert!(max_dq3 > 0.1, "max |dq3| = {max_dq3}");
    assert!(
        stats.count[2].iter().sum::<u64>() > 1000,
        "{:?}",
        stats.count[2]
    );
    series
}

/// Pixels that differ from the white background.
fn ink(path: &Path) -> (u32, u32, usize) {
    let img = image::open(path).unwrap().to_rgb8();
    let n = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    (img.width(), img.height(), n)
}

#[test]
fn a_simulated_run_renders_every_shipped_figure() {
    let dir = run_dir("sim");
    let series = record(&dir);
    assert_eq!(series.len(), TICKS as usize + 1);
    assert_eq!(series.counters(), Default::default());
    let text = std::fs::read_to_string(dir.join(SERIES_FILE)).unwrap();
    assert_eq!(text.lines().count(), TICKS as usize + 2);
    assert!(dir.join(FRICTION_FILE).is_file());

    let out = dir.join("figures");
    let rendered = render(&dir, &out).unwrap();
    assert!(rendered.skipped.is_empty(), "{:?}", rendered.skipped);
    let shipped = FigureSet::shipped();
    assert_eq!(rendered.written.len(), shipped.figures.len());
    for (path, fig) in rendered.written.iter().zip(&shipped.figures) {
        let (w, h, n) = ink(path);
        assert_eq!((w, h), (fig.width, fig.height), "{}", path.display());
        // Axes, text and curves: well above a blank page, well below a filled one.
        let total = (w * h) as usize;
        assert!(
            n > total / 50 && n < total * 9 / 10,
            "{}: {n} of {total}",
            path.display()
        );
    }
    // UNSTUCK_KEEP_FIGURES=1 keeps the run directory to look at the figures.
    if std::env::var_os("UNSTUCK_KEEP_FIGURES").is_none() {
        std::fs::remove_dir_all(&dir).ok();
    } else {
        eprintln!("figures kept in {}", out.display());
    }
}

#[test]
fn bad_inputs_name_what_is_missing() {
    let dir = run_dir("missing");
    let e = render(&dir, &dir.join("out")).unwrap_err();
    assert!(matches!(e, RenderError::RunDirMissing(_)), "{e}");
    assert!(e.to_string().contains(&dir.display().to_string()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = render(&dir, &dir.join("out")).unwrap_err();
    assert!(e.to_string().contains(SERIES_FILE), "{e}");
    // A series without friction statistics: the friction figure is skipped, the rest drawn.
    std::fs::write(dir.join(SERIES_FILE), {
        let mut s = unstuck_dashboards::series_header();
        s.push('\n');
        s
    })
    .unwrap();
    let r = render(&dir, &dir.join("out")).unwrap();
    assert_eq!(r.skipped.len(), 1);
    assert!(r.skipped[0].1.contains(FRICTION_FILE));
    // A figure naming a column the series does not have is an error naming it.
    let set = FigureSet::parse(
        r##"
[[figure]]
file = "typo"
title = "T"
source = "series"
[[figure.panel]]
y_label = "y"
[[figure.panel.line]]
column = "ee_w"
label = "w"
color = "#000000"
"##,
    )
    .unwrap();
    let e = unstuck_dashboards::render_with(&set, &dir, &dir.join("out")).unwrap_err();
    assert!(e.to_string().contains("column 'ee_w'"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
