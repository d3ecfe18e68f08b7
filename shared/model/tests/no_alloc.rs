//! The per-tick model functions allocate nothing: a counting global allocator watches them.

use unstuck_model::{align_sign, Arm, ArmModel, JointVec, NullSpace};

#[global_allocator]
static GLOBAL: unstuck_bench::CountingAllocator = unstuck_bench::CountingAllocator;

#[test]
fn per_tick_functions_do_not_allocate() {
    for arm in Arm::ALL {
        per_tick_functions_of(&ArmModel::new(arm).expect("vendored URDF"));
    }
}

fn per_tick_functions_of(p: &ArmModel) {
    let q = JointVec::from_column_slice(&[0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.3]);
    let dq = JointVec::from_element(0.2);
    let qa = JointVec::from_element(1.0);
    let mut prev = JointVec::from_element(1.0);
    let before = unstuck_bench::allocations();
    let mut acc = 0.0;
    for _ in 0..100 {
        acc += p.link_poses(&q)[7].translation.x;
        acc += p.ee_pose(&q).translation.z;
        let j = p.jacobian(&q);
        let ns = NullSpace::of(&j);
        let mut n = ns.unit_vector(&qa);
        align_sign(&mut n, &prev);
        prev = n;
        acc += p.inverse_dynamics(&q, &dq, &dq).sum();
        acc += p.mass_matrix(&q).sum();
        acc += p.gravity(&q).sum() + p.coriolis(&q, &dq).sum();
        acc += p.forward_dynamics(&q, &dq, &dq).sum();
        acc += p.kinetic_energy(&q, &dq) + p.potential_energy(&q);
        let (lo, hi) = p.limits().dq_bounds(&q);
        acc += lo.sum() + hi.sum();
        acc += p.limits().check_dq_at(&q, &dq, 0.0).map_or(1.0, |_| 0.0);
    }
    let after = unstuck_bench::allocations();
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "{}: per-tick model functions allocated",
        p.arm()
    );
}
