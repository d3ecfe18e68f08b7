//! `Supervisor::on_state`, `request` and `step` allocate nothing: a counting global allocator
//! watches trajectory ticks, a mode switch to admittance and torque ticks. Separate test binary,
//! so the allocator only affects this test.

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

use unstuck_bench::allocations as allocs;

use unstuck_msgs::{Mode, RobotModeCode, NJ, NO_TICK};
use unstuck_supervisor::{Supervisor, SupervisorConfig};
use unstuck_testkit::build;

#[test]
fn the_tick_path_does_not_allocate() {
    let mut sup = Supervisor::new(
        unstuck_model::ArmModel::panda().expect("urdf"),
        SupervisorConfig::default(),
    )
    .expect("config");
    let q0 = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
    let before = allocs();
    let mut applied = NO_TICK;
    for k in 0..1000u64 {
        let mut s = build::state(k)
            .q(q0)
            .q_d(q0)
            .mode(RobotModeCode::Move)
            .applied_command_tick(applied)
            .build();
        if (100..200).contains(&k) {
            s.tau_ext_hat[1] = 6.0; // a push: admittance after 20 ms
        }
        sup.on_state(&s).expect("valid");
        if k == 950 {
            sup.request(&build::mode_request(Mode::Admittance).build())
                .expect("valid");
        }
        let t = build::trajectory(k)
            .goal_id(1)
            .q_mpc(q0)
            .dq_mpc([0.2; NJ])
            .dq_ref([0.2; NJ])
            .jacobian_rank(6)
            .build();
        let out = sup.step(&t).expect("answered");
        applied = out.command.tick;
    }
    let n = allocs() - before;
    assert_eq!(sup.switches(), 3);
    assert_eq!(n, 0, "{n} allocations in the tick path");
}
