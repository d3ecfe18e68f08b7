//! `Shaper::on_plan` and `Shaper::step` allocate nothing: a counting global allocator watches a
//! run with plans, plan switches, a deadline miss and null-space sampling. Separate test binary,
//! so the allocator only affects this test.

use unstuck_model::ArmModel;
use unstuck_msgs::{NJ, NO_TICK, TICK};
use unstuck_shaper::{Shaper, ShaperConfig};
use unstuck_testkit::build;

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

use unstuck_bench::allocations as allocs;

#[test]
fn the_tick_path_does_not_allocate() {
    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
    let mut shaper = Box::new(
        Shaper::new(
            ArmModel::panda().expect("model"),
            ShaperConfig {
                nullspace_period: 0.002,
                ..ShaperConfig::default()
            },
        )
        .expect("config"),
    );
    let plan = |deploy: u64, next: u64| {
        build::plan(deploy)
            .hold(Q0)
            .next_deploy_tick(next)
            .solve_time_us(1.0)
            .build()
    };
    let mut q = Q0;
    let before = allocs();
    shaper.on_plan(&plan(0, 100)).expect("valid");
    for k in 0..400u64 {
        // Plan 100 arrives on time; plan 200 is missed and arrives at 250.
        if k == 50 {
            shaper.on_plan(&plan(100, 200)).expect("valid");
        }
        if k == 250 {
            shaper.on_plan(&plan(200, NO_TICK)).expect("valid");
        }
        let t = shaper.step(&build::state(k).q(q).build()).expect("valid");
        for (qi, v) in q.iter_mut().zip(t.dq_ref) {
            *qi += v * TICK;
        }
    }
    let n = allocs() - before;
    assert_eq!(shaper.plan_misses(), 1);
    assert_eq!(n, 0, "{n} allocations in the tick path");
}
