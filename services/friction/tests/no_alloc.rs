//! `FrictionNode::on_state` (validation, estimate, statistics) and `stats_due` allocate
//! nothing: a counting global allocator watches 2 s of simulated states, a gap and bad states.
//! Separate test binary, so the allocator only affects this test.

use unstuck_bridge::{Backend, BackendCommand, SimBackend};
use unstuck_friction::{FrictionConfig, FrictionNode};
use unstuck_model::{ArmModel, JointVec};
use unstuck_sim::{Sim, SimConfig};

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

use unstuck_bench::allocations as allocs;

#[test]
fn the_tick_path_does_not_allocate() {
    let panda = ArmModel::panda().expect("model");
    let mut robot = SimBackend::new(Sim::new(panda.clone(), SimConfig::default()).expect("sim"));
    let mut node = Box::new(FrictionNode::new(panda, FrictionConfig::default()).expect("n"));
    // Precompute the states (the simulator and the message mapping are not under test).
    let mut states = Vec::with_capacity(2000);
    for k in 0..2000u64 {
        let mut v = JointVec::zeros();
        v[0] = 0.2 * (k as f64 * 1e-3 * 3.0).sin();
        let s = robot.step(&BackendCommand::Velocity(v)).expect("step");
        if k == 1000 {
            continue; // a lost state: a gap
        }
        states.push(s.state_msg(s.tick));
    }
    let mut bad = states[10];
    bad.tau_d[0] = f64::NAN;
    // Valid-state path only: a rejected state formats its error (allocation is fine there, it
    // is not the per-tick path).
    let before = allocs();
    let mut estimates = 0;
    let mut stats = 0;
    for s in &states {
        if let Ok(Some(_)) = node.on_state(s) {
            estimates += 1;
        }
        if node.stats_due().is_some() {
            stats += 1;
        }
    }
    let after = allocs();
    assert_eq!(after - before, 0, "allocations in the tick path");
    assert_eq!(node.gaps(), 1);
    assert!(estimates > 1900 && stats >= 3, "{estimates} {stats}");
    assert!(node.on_state(&bad).is_err());
}
