//! `unstuck model --q Q [--dq Q] [--arm panda|fr3] [--json]`: the robot model at one
//! configuration (ARCHITECTURE §11.2).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::Serialize;
use unstuck_model::{euler_zyx, Arm, ArmModel, JointVec, LimitKind, NullSpace, NJ};

use crate::args::{parse_joints, parse_vec};

/// Arguments of `unstuck model`.
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Joint positions: 7 comma-separated numbers (rad), inside the URDF limits.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    q: String,
    /// Joint velocities for C(q, q̇)q̇: 7 comma-separated numbers (rad/s), default zero.
    #[arg(long, allow_hyphen_values = true, value_name = "Q")]
    dq: Option<String>,
    /// Tool frame relative to the flange: x,y,z (m) and optionally roll,pitch,yaw (rad).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,Z[,R,P,Y]")]
    tool: Option<String>,
    /// The arm: "panda" (the default) or "fr3", its vendored description and limits.
    #[arg(long, value_name = "ARM")]
    arm: Option<Arm>,
    /// Load this URDF instead of the arm's vendored description (the arm is recognised from
    /// its base link, panda_link0 or fr3_link0; a given --arm must agree).
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// Print JSON instead of a human-readable report.
    #[arg(long)]
    json: bool,
}

/// The JSON report; field names are part of the CLI contract (ARCHITECTURE §11.3).
#[derive(Debug, Serialize)]
struct ModelReport {
    /// "panda" or "fr3".
    arm: Arm,
    q: [f64; NJ],
    dq: [f64; NJ],
    /// End-effector position in the base frame (m).
    position: [f64; 3],
    /// End-effector rotation matrix, row-major.
    rotation: [[f64; 3]; 3],
    /// ZYX Euler angles [z, y, x] (rad).
    euler_zyx: [f64; 3],
    /// Geometric Jacobian, 6 rows (ω then v) × 7.
    jacobian: Vec<[f64; NJ]>,
    /// Unit null-space vector (largest-magnitude component positive).
    nullspace: [f64; NJ],
    /// Rank of the Jacobian and its smallest singular value.
    jacobian_rank: usize,
    sigma_min: f64,
    manipulability: f64,
    mass_matrix: Vec<[f64; NJ]>,
    gravity: [f64; NJ],
    coriolis: [f64; NJ],
    kinetic_energy: f64,
    potential_energy: f64,
}

fn parse_tool(text: &str) -> Result<Isometry3<f64>> {
    let n = text.split(',').count();
    let v: Vec<f64> = match n {
        3 => parse_vec::<3>("--tool", text, "m")?.to_vec(),
        _ => parse_vec::<6>("--tool", text, "m and rad: x,y,z or x,y,z,roll,pitch,yaw")?.to_vec(),
    };
    let (r, p, y) = if v.len() == 6 {
        (v[3], v[4], v[5])
    } else {
        (0.0, 0.0, 0.0)
    };
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_euler_angles(r, p, y),
    ))
}

fn rows<const R: usize>(m: &nalgebra::SMatrix<f64, R, NJ>) -> Vec<[f64; NJ]> {
    (0..R).map(|r| std::array::from_fn(|c| m[(r, c)])).collect()
}

/// Runs `unstuck model`.
pub fn run(args: &ModelArgs) -> Result<()> {
    let mut model = match &args.urdf {
        Some(p) => {
            let m =
                ArmModel::from_urdf_file(p).with_context(|| format!("--urdf {}", p.display()))?;
            if let Some(a) = args.arm.filter(|a| *a != m.arm()) {
                bail!(
                    "--arm {a}: --urdf {} describes a {} (its base link is {})",
                    p.display(),
                    m.arm(),
                    m.arm().base_link()
                );
            }
            m
        }
        None => ArmModel::new(args.arm.unwrap_or_default())?,
    };
    let limits = *model.limits();
    let q = parse_joints("--q", &args.q, &limits, LimitKind::Position)?;
    let dq = match &args.dq {
        Some(t) => parse_joints("--dq", t, &limits, LimitKind::Velocity)?,
        None => JointVec::zeros(),
    };
    if let Some(t) = &args.tool {
        model.set_tool(Some(parse_tool(t)?));
    }
    let pose = model.ee_pose(&q);
    let j = model.jacobian(&q);
    let ns = NullSpace::of(&j);
    let r = pose.rotation.to_rotation_matrix().into_inner();
    let report = ModelReport {
        arm: model.arm(),
        q: q.into(),
        dq: dq.into(),
        position: pose.translation.vector.into(),
        rotation: std::array::from_fn(|i| std::array::from_fn(|k| r[(i, k)])),
        euler_zyx: euler_zyx(&pose.rotation),
        jacobian: rows(&j),
        nullspace: ns.basis_vector.into(),
        jacobian_rank: ns.rank,
        sigma_min: ns.sigma_min,
        manipulability: ns.manipulability,
        mass_matrix: rows(&model.mass_matrix(&q)),
        gravity: model.gravity(&q).into(),
        coriolis: model.coriolis(&q, &dq).into(),
        kinetic_energy: model.kinetic_energy(&q, &dq),
        potential_energy: model.potential_energy(&q),
    };
    if args.json {
        out!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_human(&report);
    }
    Ok(())
}

fn fmt_row(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:>9.4}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_human(r: &ModelReport) {
    out!("arm                  {}", r.arm);
    out!("q            [rad]   {}", fmt_row(&r.q));
    out!("dq           [rad/s] {}", fmt_row(&r.dq));
    out!(
        "end effector [m]     x {:.4}  y {:.4}  z {:.4}",
        r.position[0],
        r.position[1],
        r.position[2]
    );
    let e = r.euler_zyx.map(f64::to_degrees);
    out!(
        "orientation  [deg]   ZYX  z {:.2}  y {:.2}  x {:.2}",
        e[0],
        e[1],
        e[2]
    );
    out!("rotation");
    for row in &r.rotation {
        out!("    {}", fmt_row(row));
    }
    out!(
        "jacobian (rows wx wy wz vx vy vz)   rank {}  sigma_min {:.3e}  manipulability {:.4e}{}",
        r.jacobian_rank,
        r.sigma_min,
        r.manipulability,
        if r.jacobian_rank < 6 {
            "  SINGULAR"
        } else {
            ""
        }
    );
    for row in &r.jacobian {
        out!("    {}", fmt_row(row));
    }
    out!("null space (unit)    {}", fmt_row(&r.nullspace));
    out!("mass matrix [kg m^2]");
    for row in &r.mass_matrix {
        out!("    {}", fmt_row(row));
    }
    out!("gravity g(q)  [Nm]   {}", fmt_row(&r.gravity));
    out!("coriolis C q̇ [Nm]   {}", fmt_row(&r.coriolis));
    out!(
        "energy [J]           kinetic {:.4}  potential {:.4}",
        r.kinetic_energy,
        r.potential_energy
    );
}
