//! Library-level loop of the real bridge (simulator backend) and the real supervisor, without
//! transport: an operator pushes the end effector with a force source; the supervisor switches
//! to admittance and its gate keeps every joint below the robot's velocity limit, and no command
//! is refused by the robot.

use unstuck_bridge::{Bridge, BridgeConfig, SimBackend};
use unstuck_model::Panda;
use unstuck_msgs::{ClockMode, Mode, RobotModeCode, TrajectoryMsg, NJ};
use unstuck_sim::{Push, Sim, SimConfig};
use unstuck_supervisor::{Supervisor, SupervisorConfig};

fn hold(tick: u64) -> TrajectoryMsg {
    TrajectoryMsg {
        jacobian_rank: 6,
        ..TrajectoryMsg::zeroed(tick)
    }
}

#[test]
fn a_hard_push_in_admittance_stays_within_the_velocity_limits() {
    let panda = Panda::from_embedded().expect("urdf");
    let push = Push {
        start: 0.5,
        duration: 1.5,
        ramp: 0.1,
        force: [0.0, 30.0, 0.0],
        moment: [0.0; 3],
    };
    let sim = Sim::new(
        panda.clone(),
        SimConfig {
            pushes: vec![push],
            ..SimConfig::default()
        },
    )
    .expect("sim");
    let mut bridge = Bridge::new(
        SimBackend::new(sim),
        &BridgeConfig::default(),
        ClockMode::Lockstep,
    );
    let mut sup = Supervisor::new(panda.clone(), SupervisorConfig::default()).expect("supervisor");
    let limits = *panda.limits();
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
