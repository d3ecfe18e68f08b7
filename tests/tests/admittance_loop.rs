//! Library-level loop of the real bridge (simulator backend) and the real supervisor, without
//! transport: an operator pushes the end effector with a force source; the supervisor switches
//! to admittance and its gate keeps every joint below the robot's velocity limit, and no command
//! is refused by the robot.

use unstuck_bridge::{Bridge, BridgeConfig, SimBackend};
use unstuck_model::{ArmModel, Limits};
use unstuck_msgs::{ClockMode, Mode, RobotModeCode, TrajectoryMsg, NJ};
use unstuck_sim::{Push, Sim, SimConfig};
use unstuck_supervisor::{Supervisor, SupervisorConfig};
use unstuck_testkit::build;
use unstuck_testkit::fuzz::{seeded, Draw, SplitMix64};

fn hold(tick: u64) -> TrajectoryMsg {
    build::trajectory(tick).jacobian_rank(6).build()
}

/// The real bridge on the simulator from `q0`, pushed by `push`, and the real supervisor, in
/// lockstep; and the robot's limits.
fn pushed_stack(q0: [f64; NJ], push: Push) -> (Bridge<SimBackend>, Supervisor, Limits) {
    let panda = ArmModel::panda().expect("urdf");
    let sim = Sim::new(
        panda.clone(),
        SimConfig {
            q0,
            pushes: vec![push],
            ..SimConfig::default()
        },
    )
    .expect("sim");
    let bridge = Bridge::new(
        SimBackend::new(sim),
        &BridgeConfig::default(),
        ClockMode::Lockstep,
    );
    let limits = *panda.limits();
    let sup = Supervisor::new(panda, SupervisorConfig::default()).expect("supervisor");
    (bridge, sup, limits)
}

#[test]
fn a_hard_push_in_admittance_stays_within_the_velocity_limits() {
    let push = Push {
        start: 0.5,
        duration: 1.5,
        ramp: 0.1,
        force: [0.0, 30.0, 0.0],
        moment: [0.0; 3],
    };
    let (mut bridge, mut sup, limits) = pushed_stack(SimConfig::default().q0, push);
    let mut worst = [0.0f64; NJ];
    let mut admittance_ticks = 0;
    for _ in 0..4000 {
        let s = *bridge.state();
        assert_ne!(
            s.mode().expect("mode"),
            RobotModeCode::Reflex,
            "the robot refused a command at tick {}",
            s.tick
        );
        for (w, (v, m)) in worst.iter_mut().zip(s.dq.iter().zip(&limits.dq_max)) {
            *w = w.max(v.abs() / m);
        }
        sup.on_state(&s).expect("state");
        let out = sup.step(&hold(s.tick)).expect("command");
        if sup.mode() == Mode::Admittance {
            admittance_ticks += 1;
        }
        bridge
            .offer_command(&out.command)
            .expect("the bridge takes the gated command");
        bridge.step().expect("step");
    }
    eprintln!("worst |dq|/dq_max per joint: {worst:.3?}; {admittance_ticks} ticks in admittance");
    assert!(admittance_ticks > 1000, "the push switched to admittance");
    assert!(
        worst.iter().all(|&w| w < 1.0),
        "a joint went faster than its limit: {worst:?}"
    );
}

/// Uniform in [lo, hi).
fn range(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.unit()
}

/// What one pushed fast motion did.
#[derive(Debug)]
struct Handover {
    /// Largest measured |q̇|/q̇_max per joint.
    worst: [f64; NJ],
    /// Largest |q̇|/q̇_max over the joints at the tick the supervisor switched to admittance
    /// (`None`: it never did).
    speed_at_switch: Option<f64>,
    /// States with the robot in a reflex.
    reflex_ticks: u64,
    /// Commands the bridge refused.
    refused: u64,
}

/// A fast motion (every joint at up to `peak` of q̇_max in direction `dir`, ramped in with a
/// quintic over 0.4 s, for 3 s, braked by the gate near the position limits) pushed by `push`.
fn pushed_fast_motion(q0: [f64; NJ], dir: [f64; NJ], peak: f64, push: Push) -> Handover {
    let (mut bridge, mut sup, limits) = pushed_stack(q0, push);
    let mut out = Handover {
        worst: [0.0; NJ],
        speed_at_switch: None,
        reflex_ticks: 0,
        refused: 0,
    };
    let ramp = 0.4;
    for _ in 0..3000 {
        let s = *bridge.state();
        if s.mode().expect("mode") == RobotModeCode::Reflex {
            out.reflex_ticks += 1;
        }
        let speed: [f64; NJ] = std::array::from_fn(|i| s.dq[i].abs() / limits.dq_max[i]);
        for (w, v) in out.worst.iter_mut().zip(speed) {
            *w = w.max(v);
        }
        sup.on_state(&s).expect("state");
        let x = (s.tick as f64 * 1e-3 / ramp).min(1.0);
        let shape = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        let dq_ref: [f64; NJ] = std::array::from_fn(|i| dir[i] * peak * limits.dq_max[i] * shape);
        let reference = build::from(hold(s.tick))
            .dq_ref(dq_ref)
            .dq_mpc(dq_ref)
            .build();
        let cmd = sup.step(&reference).expect("command");
        if sup.mode() == Mode::Admittance && out.speed_at_switch.is_none() {
            out.speed_at_switch = Some(speed.iter().fold(0.0f64, |m, v| m.max(*v)));
        }
        if bridge.offer_command(&cmd.command).is_err() {
            out.refused += 1;
        }
        bridge.step().expect("step");
    }
    out
}

/// The hand-over the hour-long soak found broken: a person pushes an arm that moves at up to
/// 85 % of q̇_max. The supervisor brakes in the velocity interface before torque commands take
/// over, shapes the admittance torque within an acceleration envelope, and moves the torque on
/// one straight line at the rate limit; the bridge's guard sees the sensed external torque.
/// Before that, 34 of these 400 random cases (the first 48 here included) drove joints past
/// q̇_max, up to 10.6 times it, behind torque commands the bridge refused.
#[test]
fn pushes_during_fast_motions_hand_over_to_admittance_within_the_velocity_limits() {
    let mut rng = seeded(7);
    let (mut switched, mut fast_switches) = (0, 0);
    // HANDOVER_CASES=400 for a deeper search.
    let cases = std::env::var("HANDOVER_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(48);
    for case in 0..cases {
        let q0: [f64; NJ] = [
            range(&mut rng, -1.0, 1.0),
            range(&mut rng, -0.6, 0.4),
            range(&mut rng, -1.0, 1.0),
            range(&mut rng, -2.4, -1.2),
            range(&mut rng, -1.0, 1.0),
            range(&mut rng, 1.0, 2.5),
            range(&mut rng, -1.0, 1.0),
        ];
        let dir: [f64; NJ] = std::array::from_fn(|_| range(&mut rng, -1.0, 1.0));
        let peak = range(&mut rng, 0.5, 0.85);
        let f = range(&mut rng, 10.0, 35.0);
        let th = range(&mut rng, 0.0, std::f64::consts::TAU);
        let fz = range(&mut rng, -0.5, 0.5);
        let push = Push {
            start: range(&mut rng, 0.3, 1.2),
            duration: 0.6,
            ramp: range(&mut rng, 0.02, 0.15),
            force: [f * th.cos(), f * th.sin(), f * fz],
            moment: [0.0; 3],
        };
        let h = pushed_fast_motion(q0, dir, peak, push.clone());
        let what = format!("case {case}: {h:?}, q0 {q0:?}, dir {dir:?}, peak {peak}, {push:?}");
        assert_eq!(h.reflex_ticks, 0, "a reflex: {what}");
        assert_eq!(h.refused, 0, "the bridge refused commands: {what}");
        assert!(h.worst.iter().all(|&w| w < 1.0), "over q̇_max: {what}");
        if let Some(v) = h.speed_at_switch {
            switched += 1;
            if v >= 0.6 {
                fast_switches += 1;
            }
        }
    }
    assert!(
        switched >= cases * 3 / 4,
        "only {switched} of {cases} pushes switched"
    );
    assert!(
        fast_switches >= 10,
        "only {fast_switches} switches with a joint at 60 % of q̇_max or more"
    );
}
