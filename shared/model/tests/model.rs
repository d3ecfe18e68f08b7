//! The model of each arm against independent computations: finite differences of FK and of the
//! energies, the Lagrangian structure of the dynamics, closed-form values of the zero
//! configuration, the masses and limits of the FR3's published parameter files.

use nalgebra::{Isometry3, Matrix3, Vector3};
use unstuck_model::{Arm, ArmModel, IkError, IkOptions, JointVec, LimitKind, NullSpace, NJ};

/// Small deterministic generator for test configurations (splitmix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn q(&mut self, p: &ArmModel) -> JointVec {
        let l = p.limits();
        JointVec::from_fn(|i, _| {
            let m = 0.05 * (l.q_max[i] - l.q_min[i]);
            l.q_min[i] + m + (l.q_max[i] - l.q_min[i] - 2.0 * m) * self.next()
        })
    }
    fn v(&mut self, scale: f64) -> JointVec {
        JointVec::from_fn(|_, _| scale * (2.0 * self.next() - 1.0))
    }
}

fn panda() -> ArmModel {
    ArmModel::panda().expect("vendored URDF loads")
}

fn fr3() -> ArmModel {
    ArmModel::fr3().expect("vendored URDF loads")
}

/// The model of every arm: the tests that hold for any arm run for each.
fn arms() -> Vec<ArmModel> {
    Arm::ALL
        .into_iter()
        .map(|a| {
            let m = ArmModel::new(a).expect("vendored URDF loads");
            assert_eq!(m.arm(), a);
            m
        })
        .collect()
}

#[test]
fn zero_configuration_closed_form() {
    // At q = 0 the arm points straight up: flange at x = a4 − a5 + a7 = 0.088,
    // z = d1 + d3 + d5 − d_flange = 0.333 + 0.316 + 0.384 − 0.107, pointing down.
    let p = panda();
    let t = p.ee_pose(&JointVec::zeros());
    let x = t.translation.vector;
    assert!((x - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12, "{x}");
    let r = t.rotation.to_rotation_matrix().into_inner();
    assert!(
        (r - Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))).norm() < 1e-12,
        "{r}"
    );
}

#[test]
fn total_mass_includes_hand_and_fingers() {
    let arm = 4.970684 + 0.646926 + 3.228604 + 3.587895 + 1.225946 + 1.666555 + 0.735522;
    let hand = 0.73 + 2.0 * 0.015;
    assert!((panda().total_mass() - arm - hand).abs() < 1e-12);
}

#[test]
fn jacobian_matches_finite_differences_of_fk() {
    for p in arms() {
        let mut rng = Rng(1);
        let eps = 1e-6;
        for _ in 0..20 {
            let q = rng.q(&p);
            let j = p.jacobian(&q);
            let t0 = p.ee_pose(&q);
            for k in 0..NJ {
                let mut qp = q;
                let mut qm = q;
                qp[k] += eps;
                qm[k] -= eps;
                let (tp, tm) = (p.ee_pose(&qp), p.ee_pose(&qm));
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * eps);
                // ω from the rotation increment: R(q+ε) R(q−ε)ᵀ ≈ exp([ω]× 2ε).
                let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * eps);
                let col = j.column(k);
                assert!((col.fixed_rows::<3>(0) - w).norm() < 1e-7, "ω column {k}");
                assert!((col.fixed_rows::<3>(3) - v).norm() < 1e-7, "v column {k}");
            }
            let _ = t0;
        }
    }
}

#[test]
fn tool_frame_moves_the_end_effector() {
    for mut p in arms() {
        let q = JointVec::from_column_slice(&[0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.4]);
        let flange = p.ee_pose(&q);
        let tool = Isometry3::translation(0.0, 0.0, 0.1034);
        p.set_tool(Some(tool));
        let tcp = p.ee_pose(&q);
        assert!((tcp.translation.vector - (flange * tool).translation.vector).norm() < 1e-12);
        // The Jacobian follows the tool point: v_tool = v_flange + ω × r.
        let j = p.jacobian(&q);
        let dq = JointVec::from_column_slice(&[0.1, -0.2, 0.3, 0.1, -0.4, 0.2, 0.5]);
        p.set_tool(None);
        let jf = p.jacobian(&q);
        let tw = jf * dq;
        let r = tcp.translation.vector - flange.translation.vector;
        let v_expected = tw.fixed_rows::<3>(3) + tw.fixed_rows::<3>(0).cross(&r);
        assert!(((j * dq).fixed_rows::<3>(3) - v_expected).norm() < 1e-12);
    }
}

#[test]
fn nullspace_vector_is_in_the_null_space() {
    for p in arms() {
        let mut rng = Rng(2);
        for _ in 0..50 {
            let q = rng.q(&p);
            let j = p.jacobian(&q);
            let ns = NullSpace::of(&j);
            assert_eq!(ns.rank, 6);
            let qa = rng.v(1.0);
            let n = ns.unit_vector(&qa);
            assert!((n.norm() - 1.0).abs() < 1e-12);
            assert!((j * n).norm() < 1e-12, "J n = {}", (j * n).norm());
            // N is a symmetric idempotent projector of rank 1.
            let nn = ns.projector;
            assert!((nn * nn - nn).norm() < 1e-12);
            assert!((nn - nn.transpose()).norm() < 1e-12);
            assert!((nn.trace() - 1.0).abs() < 1e-10);
            // Against the closed form N = I − Jᵀ(JJᵀ)⁻¹J for full rank.
            let pinv = j.transpose() * (j * j.transpose()).try_inverse().expect("full rank");
            let dense = unstuck_model::JointMatrix::identity() - pinv * j;
            assert!((dense - nn).norm() < 1e-8);
            // Manipulability is √det(JJᵀ).
            assert!((ns.manipulability - (j * j.transpose()).determinant().sqrt()).abs() < 1e-10);
        }
    }
}

#[test]
fn nullspace_at_a_singularity() {
    // Arm stretched with joint 2, 4 and 6 at zero: joints 1, 3, 5 and 7 are coaxial, J loses rank.
    for p in arms() {
        let q = JointVec::from_column_slice(&[0.0, 0.0, 0.3, 0.0, -0.2, 0.0, 0.1]);
        let j = p.jacobian(&q);
        let ns = NullSpace::of(&j);
        assert!(ns.is_singular(), "rank {}", ns.rank);
        assert!(ns.sigma_min < 1e-9);
        let nn = ns.projector;
        assert!((nn.trace() - (NJ - ns.rank) as f64).abs() < 1e-9);
        let mut rng = Rng(3);
        for _ in 0..10 {
            let n = ns.unit_vector(&rng.v(1.0));
            assert!((n.norm() - 1.0).abs() < 1e-12);
            assert!((j * n).norm() < 1e-9);
        }
        // q̇_a entirely in J's row space: the basis vector is used, still unit and in the null space.
        let row = j.row(3).transpose();
        let n = NullSpace::of(&p.jacobian(&JointVec::from_column_slice(&[
            0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.4,
        ])))
        .unit_vector(&(row * 0.0));
        assert!((n.norm() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn sign_alignment_keeps_direction_continuous() {
    let mut v = JointVec::from_element(1.0);
    let prev = -JointVec::from_element(0.5);
    assert!(unstuck_model::align_sign(&mut v, &prev));
    assert!(v.dot(&prev) > 0.0);
    assert!(!unstuck_model::align_sign(&mut v, &prev));
}

#[test]
fn rnea_equals_mass_matrix_plus_bias() {
    for p in arms() {
        let mut rng = Rng(4);
        for _ in 0..30 {
            let (q, dq, ddq) = (rng.q(&p), rng.v(2.0), rng.v(10.0));
            let tau = p.inverse_dynamics(&q, &dq, &ddq);
            let m = p.mass_matrix(&q);
            let rhs = m * ddq + p.coriolis(&q, &dq) + p.gravity(&q);
            assert!(
                (tau - rhs).norm() < 1e-10 * (1.0 + tau.norm()),
                "{}",
                (tau - rhs).norm()
            );
            let back = p.forward_dynamics(&q, &dq, &tau);
            assert!((back - ddq).norm() < 1e-8, "{}", (back - ddq).norm());
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    for p in arms() {
        let mut rng = Rng(5);
        for _ in 0..30 {
            let m = p.mass_matrix(&rng.q(&p));
            assert!((m - m.transpose()).norm() < 1e-14);
            let eig = m.symmetric_eigenvalues();
            assert!(eig.min() > 1e-4, "{eig}");
        }
    }
}

#[test]
fn gravity_is_the_gradient_of_potential_energy() {
    for p in arms() {
        let mut rng = Rng(6);
        let eps = 1e-6;
        for _ in 0..20 {
            let q = rng.q(&p);
            let g = p.gravity(&q);
            for k in 0..NJ {
                let (mut qp, mut qm) = (q, q);
                qp[k] += eps;
                qm[k] -= eps;
                let d = (p.potential_energy(&qp) - p.potential_energy(&qm)) / (2.0 * eps);
                assert!(
                    (g[k] - d).abs() < 1e-6,
                    "joint {k}: g {} vs dV/dq {d}",
                    g[k]
                );
            }
        }
    }
}

#[test]
fn coriolis_matches_lagrangian_finite_differences() {
    // C(q, q̇) q̇ = Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q, with Ṁ = dM/dt along q̇.
    for p in arms() {
        let mut rng = Rng(7);
        let eps = 1e-6;
        for _ in 0..20 {
            let (q, dq) = (rng.q(&p), rng.v(2.0));
            let mdot =
                (p.mass_matrix(&(q + dq * eps)) - p.mass_matrix(&(q - dq * eps))) / (2.0 * eps);
            let grad = JointVec::from_fn(|k, _| {
                let (mut qp, mut qm) = (q, q);
                qp[k] += eps;
                qm[k] -= eps;
                (dq.dot(&(p.mass_matrix(&qp) * dq)) - dq.dot(&(p.mass_matrix(&qm) * dq)))
                    / (2.0 * eps)
            });
            let expected = mdot * dq - 0.5 * grad;
            let c = p.coriolis(&q, &dq);
            assert!((c - expected).norm() < 1e-6, "{} vs {}", c, expected);
        }
    }
}

#[test]
fn ik_round_trips_random_reachable_poses() {
    for p in arms() {
        let mut rng = Rng(8);
        let opts = IkOptions::default();
        for _ in 0..25 {
            let q_true = rng.q(&p);
            let goal = p.ee_pose(&q_true);
            // Start away from the answer.
            let seed = p.limits().clamp_q(&(q_true + rng.v(0.4)));
            let sol = p
                .inverse_kinematics(&goal, &seed, &opts)
                .expect("reachable");
            let reached = p.ee_pose(&sol.q);
            assert!((reached.translation.vector - goal.translation.vector).norm() < 1e-6);
            assert!((reached.rotation * goal.rotation.inverse()).angle() < 1e-6);
            assert!(p.limits().check_q(&sol.q).is_ok());
        }
    }
}

#[test]
fn ik_reports_unreachable_poses() {
    for p in arms() {
        let goal = Isometry3::translation(1.5, 0.0, 0.5);
        let err = p
            .inverse_kinematics(&goal, &JointVec::zeros(), &IkOptions::default())
            .expect_err("1.5 m is out of reach");
        match err {
            IkError::Unreachable {
                position_error_mm, ..
            } => assert!(position_error_mm > 300.0),
            e => panic!("{e}"),
        }
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.5);
        assert!(matches!(
            p.inverse_kinematics(&nan, &JointVec::zeros(), &IkOptions::default()),
            Err(IkError::NotFinite(_))
        ));
    }
}

#[test]
fn malformed_urdf_is_an_error() {
    assert!(ArmModel::from_urdf_str("<robot name='x'>").is_err());
    let no_arm = "<robot name='x'><link name='panda_link0'/></robot>";
    let e = ArmModel::from_urdf_str(no_arm).unwrap_err().to_string();
    assert!(e.contains("found 0 revolute joints"), "{e}");
}

#[test]
fn limits_come_from_the_urdf() {
    let p = panda();
    assert_eq!(p.limits().q_min[3], -3.0718);
    assert_eq!(p.limits().q_max[5], 3.7525);
    assert_eq!(p.joint_names()[0], "panda_joint1");
}

/// `project_to_pose` against the nearest point of the self-motion manifold found independently:
/// the manifold through `q_goal` traced by integrating its null-space vector (RK4, sign kept
/// continuous), every sample compared with the start.
#[test]
fn projection_to_a_pose_is_the_nearest_configuration_on_its_self_motion_manifold() {
    for p in arms() {
        let mut rng = Rng(21);
        let tangent = |q: &JointVec, prev: &JointVec| {
            let mut n = NullSpace::of(&p.jacobian(q)).basis_vector;
            if n.dot(prev) < 0.0 {
                n = -n;
            }
            n
        };
        for _ in 0..6 {
            let q_goal = rng.q(&p);
            let goal = p.ee_pose(&q_goal);
            let n0 = NullSpace::of(&p.jacobian(&q_goal)).basis_vector;
            // A null-space displacement and a small range-space error, as the closed loop sees.
            let start = q_goal + n0 * (0.4 * rng.next() - 0.2) + rng.v(0.01);
            let Some(q) = p.project_to_pose(&goal, &start, 10, 0.0) else {
                panic!("no projection from {start:?}");
            };
            let reached = p.ee_pose(&q);
            assert!((reached.translation.vector - goal.translation.vector).norm() < 1e-9);
            assert!((reached.rotation * goal.rotation.inverse()).angle() < 1e-9);
            // Trace the manifold both ways from q_goal, 1e-4 rad steps, 0.4 rad each way.
            let h = 1e-4;
            let mut best = ((q_goal - start).norm(), q_goal);
            for dir in [1.0, -1.0] {
                let (mut x, mut prev) = (q_goal, n0 * dir);
                for _ in 0..4000 {
                    let k1 = tangent(&x, &prev);
                    let k2 = tangent(&(x + k1 * (h / 2.0)), &k1);
                    let k3 = tangent(&(x + k2 * (h / 2.0)), &k2);
                    let k4 = tangent(&(x + k3 * h), &k3);
                    x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
                    prev = k4;
                    let d = (x - start).norm();
                    if d < best.0 {
                        best = (d, x);
                    }
                }
            }
            let d_proj = (q - start).norm();
            assert!(
                d_proj <= best.0 + 1e-6,
                "projection {d_proj} farther than the traced nearest {}",
                best.0
            );
            assert!((q - best.1).norm() < 2e-3, "{:?} vs {:?}", q, best.1);
        }
        // Out of the margin: none.
        let q_goal = JointVec::from([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]);
        assert!(p
            .project_to_pose(&p.ee_pose(&q_goal), &q_goal, 10, 1.0)
            .is_none());
    }
}

/// The FR3's flange at q = 0 in closed form from its joint origins (`config/kinematics.yaml`,
/// the URDF's `<origin>`s): the frames alternate ±90° about x, so the arm points straight up,
/// x = 0.0825 − 0.0825 + 0.088 (joints 4, 5, 7), z = 0.333 + 0.316 + 0.384 − 0.107 (joints 1,
/// 3, 5 and the flange offset, which points down), the flange's z axis pointing down.
#[test]
fn fr3_zero_configuration_closed_form() {
    let p = fr3();
    let t = p.ee_pose(&JointVec::zeros());
    let x = t.translation.vector;
    let expected = Vector3::new(0.0825 - 0.0825 + 0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107);
    assert!((x - expected).norm() < 1e-12, "{x}");
    let r = t.rotation.to_rotation_matrix().into_inner();
    assert!(
        (r - Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))).norm() < 1e-12,
        "{r}"
    );
    // Joint 4 bent by −π/2 from there swings the forearm (0.384 m above joint 4, offset
    // −0.0825 m) and the 0.088 m / 0.107 m flange about joint 4's axis. The frames of joints 2,
    // 3 and 4 turn by −π/2, +π/2, +π/2 about x, so joint 4's z axis is −y in the base frame and
    // −π/2 about it is +π/2 about +y: (dx, dz) from joint 4 becomes (dz, −dx).
    let mut q = JointVec::zeros();
    q[3] = -std::f64::consts::FRAC_PI_2;
    let x = p.ee_pose(&q).translation.vector;
    // Joint 4 sits at (0.0825, 0, 0.333 + 0.316); the flange is (0.088 − 0.0825, 0.384 − 0.107)
    // from it in (x, z) before the bend.
    let (dx, dz) = (0.088 - 0.0825, 0.384 - 0.107);
    let bent = Vector3::new(0.0825 + dz, 0.0, 0.333 + 0.316 - dx);
    assert!((x - bent).norm() < 1e-12, "{x} vs {bent}");
}

/// The FR3's moving mass is the sum of links 1–7 of `config/inertials.yaml` (link 0 is the base;
/// the description has no hand).
#[test]
fn fr3_total_mass_is_the_published_links() {
    let links = 2.9274653454
        + 2.9355370338
        + 2.2449013699
        + 2.6155955791
        + 2.3271207594
        + 1.8170376524
        + 0.6271432862;
    assert!(
        (fr3().total_mass() - links).abs() < 1e-12,
        "{}",
        fr3().total_mass()
    );
}

/// The values of one key in each `jointN:` block of Franka's `joint_limits.yaml`, in joint order.
fn yaml_joint_values(text: &str, key: &str) -> [f64; NJ] {
    let mut out = [f64::NAN; NJ];
    let mut joint = None;
    for line in text.lines() {
        let t = line.trim();
        if let Some(n) = t.strip_prefix("joint").and_then(|r| r.strip_suffix(':')) {
            joint = n.parse::<usize>().ok();
        } else if let (Some(j), Some(v)) = (joint, t.strip_prefix(&format!("{key}:"))) {
            out[j - 1] = v.trim().parse().expect("a number");
        }
    }
    assert!(out.iter().all(|v| v.is_finite()), "{key}: {out:?}");
    out
}

#[test]
fn fr3_limits_are_franka_joint_limits_yaml() {
    let yaml = include_str!("../robot/fr3_description/config/joint_limits.yaml");
    let l = *fr3().limits();
    assert_eq!(l.arm, Arm::Fr3);
    assert_eq!(l.q_min, yaml_joint_values(yaml, "lower"));
    assert_eq!(l.q_max, yaml_joint_values(yaml, "upper"));
    assert_eq!(l.dq_max, yaml_joint_values(yaml, "velocity"));
    assert_eq!(l.tau_max, yaml_joint_values(yaml, "effort"));
    // The model reads the positions from the URDF; they agree with the arm's table.
    assert_eq!(l, unstuck_model::Limits::for_arm(Arm::Fr3));
    assert_eq!(*panda().limits(), unstuck_model::Limits::panda());
    // The range a check reports is the arm's.
    let mut q = JointVec::from_column_slice(&[0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]);
    q[5] = 0.3;
    assert!(panda().limits().check_q(&q).is_ok());
    let e = l.check_q(&q).unwrap_err();
    assert_eq!((e.joint, e.kind, e.lower), (6, LimitKind::Position, 0.5445));
    assert_eq!(fr3().joint_names()[6], "fr3_joint7");
}

#[test]
fn the_arm_is_recognised_from_its_urdf() {
    for arm in Arm::ALL {
        let m = ArmModel::from_urdf_str(arm.urdf()).expect("loads");
        assert_eq!(m.arm(), arm);
        assert_eq!(m.limits().arm, arm);
    }
    let e = ArmModel::from_urdf_str("<robot name='x'><link name='ur5_link0'/></robot>")
        .unwrap_err()
        .to_string();
    assert!(e.contains("panda_link0") && e.contains("fr3_link0"), "{e}");
}
