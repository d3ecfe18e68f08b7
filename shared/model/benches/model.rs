//! Timing of the model's per-tick functions: `cargo bench -p unstuck-model`.

use std::hint::black_box;

use unstuck_bench::measure;
use unstuck_model::{ArmModel, JointVec, NullSpace};

fn main() {
    let p = ArmModel::panda().expect("vendored URDF");
    let q = JointVec::from_column_slice(&[0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.3]);
    let dq = JointVec::from_column_slice(&[0.3, -0.2, 0.1, 0.4, -0.5, 0.2, 0.6]);
    let ddq = JointVec::from_column_slice(&[1.0, -2.0, 0.5, 1.5, -1.0, 2.0, 3.0]);
    let n = 100_000;
    measure("fk (8 link poses)", n, || p.link_poses(black_box(&q)));
    measure("fk + jacobian", n, || {
        (p.ee_pose(black_box(&q)), p.jacobian(black_box(&q)))
    });
    measure("null space (SVD, projector)", n, || {
        NullSpace::of(&p.jacobian(black_box(&q)))
    });
    measure("rnea inverse dynamics", n, || {
        p.inverse_dynamics(black_box(&q), &dq, &ddq)
    });
    measure("crba mass matrix", n, || p.mass_matrix(black_box(&q)));
    measure("forward dynamics (rnea+crba+chol)", n, || {
        p.forward_dynamics(black_box(&q), &dq, &ddq)
    });
}
