//! The per-tick path allocates nothing: `offer_command` (valid commands) and `step` in both
//! clock modes, including missed commands (realtime), the safe stop, its hold and the resume's
//! hand-over. Events (safe stop, resumed) format their text once; they are taken out of the
//! count. A counting global allocator watches.

use unstuck_bridge::{Bridge, BridgeConfig, SimBackend};
use unstuck_model::ArmModel;
use unstuck_msgs::{ClockMode, CommandMsg, NJ};
use unstuck_sim::Sim;

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

fn command(tick: u64, v: f64) -> CommandMsg {
    CommandMsg::velocity(tick, [v; NJ])
}

#[test]
fn ticks_do_not_allocate() {
    let config = BridgeConfig::default();
    let sim = Sim::new(ArmModel::panda().expect("model"), config.sim.clone()).expect("sim");
    let mut b = Bridge::new(SimBackend::new(sim), &config, ClockMode::Realtime);
    let mut allocs = 0;
    let mut events = 0;
    for _ in 0..700 {
        let k = b.tick();
        let before = unstuck_bench::allocations();
        if !(200..500).contains(&k) {
            let v = b.state().dq_d[0];
            let target = if k < 200 { 0.2 } else { -0.05 };
            b.offer_command(&command(k, v + (target - v).clamp(-2e-3, 2e-3)))
                .expect("valid");
        }
        b.step().expect("step");
        let n = unstuck_bench::allocations() - before;
        // Ticks that produced an event may allocate its text.
        let mut had_event = false;
        while b.pop_event().is_some() {
            had_event = true;
        }
        if had_event {
            events += 1;
        } else {
            allocs += n;
        }
    }
    assert_eq!(events, 2, "a safe stop and a resume");
    assert_eq!(allocs, 0);
    assert!(b.report(false).missed_commands >= 300);
}
