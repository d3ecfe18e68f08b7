//! The arm as a kinematic chain of seven revolute joints, built from the arm's URDF at start.
//!
//! Every link that hangs on a moving link through a fixed joint (the flange `<arm>_link8`, the
//! Panda's hand) or through a joint held still (the Panda's fingers, held at 0) is merged into
//! that moving link as one rigid body, so a mounted hand is part of the arm's dynamics
//! (ARCHITECTURE §8). The vendored FR3 description has no hand.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::{Arm, Jacobian, JointVec, Limits, NJ};

/// The vendored Panda URDF (`robot/panda_description/urdf/panda.urdf`, Apache-2.0), hand and
/// fingers included.
pub const PANDA_URDF: &str = include_str!("../robot/panda_description/urdf/panda.urdf");

/// The vendored FR3 URDF (`robot/fr3_description/urdf/fr3.urdf`, Apache-2.0), without a hand.
pub const FR3_URDF: &str = include_str!("../robot/fr3_description/urdf/fr3.urdf");

impl Arm {
    /// The arm's vendored URDF text.
    pub fn urdf(self) -> &'static str {
        match self {
            Arm::Panda => PANDA_URDF,
            Arm::Fr3 => FR3_URDF,
        }
    }

    /// Name of the root link of the arm's chain (`panda_link0`, `fr3_link0`).
    pub fn base_link(self) -> &'static str {
        match self {
            Arm::Panda => "panda_link0",
            Arm::Fr3 => "fr3_link0",
        }
    }

    /// Name of the flange link, the default end effector (`panda_link8`, `fr3_link8`).
    pub fn flange_link(self) -> &'static str {
        match self {
            Arm::Panda => "panda_link8",
            Arm::Fr3 => "fr3_link8",
        }
    }
}

/// Standard gravity (m/s²).
pub const STANDARD_GRAVITY: f64 = 9.81;

/// Why a robot description could not be turned into a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The URDF did not parse.
    #[error("URDF does not parse: {0}")]
    Urdf(#[from] urdf_rs::UrdfError),
    /// The URDF parsed but is not a 7-joint serial arm with the expected links.
    #[error("URDF is not a 7-DOF serial arm: {0}")]
    Structure(String),
    /// The URDF has neither arm's base link, so which arm it describes is unknown.
    #[error("URDF names no known arm: expected a link panda_link0 (panda) or fr3_link0 (fr3)")]
    UnknownArm,
}

/// One moving body: the joint that carries it and the merged inertia of everything rigidly
/// attached to it, all expressed in the body's own (joint) frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Body {
    /// Rotation of the joint frame at q = 0 relative to the parent body frame.
    pub origin_rot: Matrix3<f64>,
    /// Position of the joint frame origin in the parent body frame (m).
    pub origin_pos: Vector3<f64>,
    /// Unit joint axis in the body frame.
    pub axis: Vector3<f64>,
    /// Mass (kg).
    pub mass: f64,
    /// First mass moment m·c (kg·m), c the centre of mass in the body frame.
    pub mass_moment: Vector3<f64>,
    /// Rotational inertia about the body-frame origin (kg·m²).
    pub inertia_origin: Matrix3<f64>,
}

impl Body {
    /// Rotation of the body frame relative to its parent at joint angle `q`.
    #[inline]
    pub fn rotation(&self, q: f64) -> Matrix3<f64> {
        let axis = nalgebra::Unit::new_unchecked(self.axis);
        self.origin_rot * Rotation3::from_axis_angle(&axis, q).into_inner()
    }

    /// Centre of mass in the body frame (zero for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        if self.mass > 0.0 {
            self.mass_moment / self.mass
        } else {
            Vector3::zeros()
        }
    }
}

/// Mass properties being merged into one body.
#[derive(Debug, Clone, Copy)]
struct MassAccumulator {
    mass: f64,
    mass_moment: Vector3<f64>,
    inertia_origin: Matrix3<f64>,
}

impl MassAccumulator {
    fn zero() -> Self {
        MassAccumulator {
            mass: 0.0,
            mass_moment: Vector3::zeros(),
            inertia_origin: Matrix3::zeros(),
        }
    }

    /// Adds a link with mass `m`, centre of mass `c` and inertia `i_c` about `c`, both in the
    /// body frame (parallel-axis theorem to the body origin).
    fn add(&mut self, m: f64, c: Vector3<f64>, i_c: Matrix3<f64>) {
        let cx = c.cross_matrix();
        self.mass += m;
        self.mass_moment += m * c;
        self.inertia_origin += i_c + m * cx * cx.transpose();
    }
}

/// The model of one Franka arm: a 7-joint serial chain with merged rigid bodies, the flange
/// frame, an optional tool frame, the gravity vector and the arm's limits.
#[derive(Debug, Clone)]
pub struct ArmModel {
    pub(crate) bodies: [Body; NJ],
    /// Flange frame (`<arm>_link8`) in the frame of body 7.
    flange: Isometry3<f64>,
    /// Optional tool frame relative to the flange.
    tool: Option<Isometry3<f64>>,
    /// Gravity in the base frame (m/s²).
    pub(crate) gravity: Vector3<f64>,
    limits: Limits,
    joint_names: [String; NJ],
    /// Reflected rotor inertia of each joint's motor (kg·m²), added to the mass matrix diagonal.
    pub(crate) armature: [f64; NJ],
}

/// Default reflected rotor (armature) inertia per joint (kg·m²). Neither URDF has one; the
/// Panda's motors behind ~100:1 gears reflect an inertia of this order, and it is what keeps a
/// 1 kHz joint impedance loop stable where the links alone are nearly weightless (joint 7, or
/// joints 1 and 3 turning against each other when joint 2 is near 0). 0.1 kg·m² as in MuJoCo
/// Menagerie's Panda model, used for the FR3 too (Franka publishes no rotor inertia for either);
/// `set_armature` changes it.
pub const DEFAULT_ARMATURE: [f64; NJ] = [0.1; NJ];

/// The arm a parsed description is of, from its base link.
fn detect_arm(robot: &urdf_rs::Robot) -> Result<Arm, ModelError> {
    Arm::ALL
        .into_iter()
        .find(|a| robot.links.iter().any(|l| l.name == a.base_link()))
        .ok_or(ModelError::UnknownArm)
}

fn pose_to_isometry(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]);
    Isometry3::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), rot)
}

impl ArmModel {
    /// The model of `arm` from its vendored URDF.
    pub fn new(arm: Arm) -> Result<Self, ModelError> {
        Self::from_robot(&urdf_rs::read_from_string(arm.urdf())?, arm)
    }

    /// The Panda from its vendored URDF (hand and fingers merged into link 7).
    pub fn panda() -> Result<Self, ModelError> {
        Self::new(Arm::Panda)
    }

    /// The FR3 from its vendored URDF (no hand).
    pub fn fr3() -> Result<Self, ModelError> {
        Self::new(Arm::Fr3)
    }

    /// Parses a URDF file (e.g. an arm with another tool mounted). The arm is recognised by its
    /// base link, as in [`ArmModel::from_urdf_str`].
    pub fn from_urdf_file(path: &Path) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_file(path)?;
        let arm = detect_arm(&robot)?;
        Self::from_robot(&robot, arm)
    }

    /// Parses URDF text. Which arm it describes (and so its link names and the limits other than
    /// the positions) is recognised from the base link: `panda_link0` is a Panda, `fr3_link0` an
    /// FR3; a description with neither is [`ModelError::UnknownArm`].
    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text)?;
        let arm = detect_arm(&robot)?;
        Self::from_robot(&robot, arm)
    }

    fn from_robot(robot: &urdf_rs::Robot, arm: Arm) -> Result<Self, ModelError> {
        let base_link = arm.base_link();
        let flange_link = arm.flange_link();
        let links: HashMap<&str, &urdf_rs::Link> =
            robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        for j in &robot.joints {
            children.entry(j.parent.link.as_str()).or_default().push(j);
        }
        if !links.contains_key(base_link) {
            return Err(ModelError::Structure(format!("no link named {base_link}")));
        }

        // Depth-first walk from the base: a revolute joint starts a new body, anything else is
        // rigidly merged (prismatic finger joints are held at 0).
        struct Walk<'a> {
            bodies: Vec<(
                Isometry3<f64>,
                Vector3<f64>,
                MassAccumulator,
                &'a urdf_rs::Joint,
            )>,
            frames: HashMap<String, (usize, Isometry3<f64>)>,
        }
        fn visit<'a>(
            link: &str,
            body: usize,
            t_body_link: Isometry3<f64>,
            links: &HashMap<&str, &'a urdf_rs::Link>,
            children: &HashMap<&str, Vec<&'a urdf_rs::Joint>>,
            walk: &mut Walk<'a>,
        ) -> Result<(), ModelError> {
            let l = links.get(link).ok_or_else(|| {
                ModelError::Structure(format!("joint points at missing link {link}"))
            })?;
            walk.frames.insert(link.to_string(), (body, t_body_link));
            if body > 0 {
                let inertial = &l.inertial;
                let t = t_body_link * pose_to_isometry(&inertial.origin);
                let r = t.rotation.to_rotation_matrix().into_inner();
                let i = &inertial.inertia;
                let i_local = Matrix3::new(
                    i.ixx, i.ixy, i.ixz, //
                    i.ixy, i.iyy, i.iyz, //
                    i.ixz, i.iyz, i.izz,
                );
                walk.bodies[body - 1].2.add(
                    inertial.mass.value,
                    t.translation.vector,
                    r * i_local * r.transpose(),
                );
            }
            for j in children.get(link).map(Vec::as_slice).unwrap_or(&[]) {
                let t_joint = t_body_link * pose_to_isometry(&j.origin);
                match j.joint_type {
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                        let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                        let n = axis.norm();
                        if !(n > 0.0) {
                            return Err(ModelError::Structure(format!(
                                "joint {} has a zero axis",
                                j.name
                            )));
                        }
                        walk.bodies
                            .push((t_joint, axis / n, MassAccumulator::zero(), j));
                        let idx = walk.bodies.len();
                        visit(
                            &j.child.link,
                            idx,
                            Isometry3::identity(),
                            links,
                            children,
                            walk,
                        )?;
                    }
                    _ => visit(&j.child.link, body, t_joint, links, children, walk)?,
                }
            }
            Ok(())
        }
        let mut walk = Walk {
            bodies: Vec::new(),
            frames: HashMap::new(),
        };
        visit(
            base_link,
            0,
            Isometry3::identity(),
            &links,
            &children,
            &mut walk,
        )?;
        if walk.bodies.len() != NJ {
            return Err(ModelError::Structure(format!(
                "found {} revolute joints, expected {NJ}",
                walk.bodies.len()
            )));
        }
        // A serial chain: body k's joint must hang on body k-1.
        for (k, (_, _, _, j)) in walk.bodies.iter().enumerate() {
            let parent_body = walk.frames.get(j.parent.link.as_str()).map(|f| f.0);
            if parent_body != Some(k) {
                return Err(ModelError::Structure(format!(
                    "joint {} is not in a serial chain after joint {k}",
                    j.name
                )));
            }
        }
        let (flange_body, flange) = *walk
            .frames
            .get(flange_link)
            .ok_or_else(|| ModelError::Structure(format!("no link named {flange_link}")))?;
        if flange_body != NJ {
            return Err(ModelError::Structure(format!(
                "{flange_link} is not fixed to the last joint"
            )));
        }

        let mut q_min = [0.0; NJ];
        let mut q_max = [0.0; NJ];
        let bodies: [Body; NJ] = std::array::from_fn(|k| {
            let (t, axis, acc, j) = &walk.bodies[k];
            q_min[k] = j.limit.lower;
            q_max[k] = j.limit.upper;
            Body {
                origin_rot: t.rotation.to_rotation_matrix().into_inner(),
                origin_pos: t.translation.vector,
                axis: *axis,
                mass: acc.mass,
                mass_moment: acc.mass_moment,
                inertia_origin: acc.inertia_origin,
            }
        });
        for k in 0..NJ {
            if !(q_min[k] < q_max[k]) {
                return Err(ModelError::Structure(format!(
                    "joint {} has limits [{}, {}]",
                    k + 1,
                    q_min[k],
                    q_max[k]
                )));
            }
        }
        let joint_names = std::array::from_fn(|k| walk.bodies[k].3.name.clone());
        Ok(ArmModel {
            bodies,
            flange,
            tool: None,
            gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
            limits: Limits::for_arm_with_positions(arm, q_min, q_max),
            joint_names,
            armature: DEFAULT_ARMATURE,
        })
    }

    /// Which arm this is.
    pub fn arm(&self) -> Arm {
        self.limits.arm
    }

    /// The arm's joint limits: positions from the URDF, the rest as Franka publishes them for
    /// the arm (ARCHITECTURE §8, [`Limits::for_arm`]).
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// URDF names of the seven joints.
    pub fn joint_names(&self) -> &[String; NJ] {
        &self.joint_names
    }

    /// Sets (or clears) a tool frame relative to the flange; the end effector becomes the tool.
    pub fn set_tool(&mut self, tool: Option<Isometry3<f64>>) {
        self.tool = tool;
    }

    /// The tool frame relative to the flange, if one is set.
    pub fn tool(&self) -> Option<&Isometry3<f64>> {
        self.tool.as_ref()
    }

    /// Sets the gravity vector in the base frame (default `[0, 0, -9.81]` m/s²).
    pub fn set_gravity(&mut self, gravity: Vector3<f64>) {
        self.gravity = gravity;
    }

    /// The gravity vector in the base frame (m/s²).
    pub fn gravity_vector(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets the reflected rotor inertia per joint (kg·m², ≥ 0); see [`DEFAULT_ARMATURE`].
    pub fn set_armature(&mut self, armature: [f64; NJ]) {
        self.armature = armature.map(|a| if a.is_finite() { a.max(0.0) } else { 0.0 });
    }

    /// The reflected rotor inertia per joint (kg·m²).
    pub fn armature(&self) -> &[f64; NJ] {
        &self.armature
    }

    /// Total mass of the moving bodies (kg), the Panda's hand and fingers included.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// Forward kinematics of every moving body: the poses of `<arm>_link1` … `<arm>_link7` and
    /// of the flange `<arm>_link8`, in the base frame.
    pub fn link_poses(&self, q: &JointVec) -> [Isometry3<f64>; NJ + 1] {
        let mut out = [Isometry3::identity(); NJ + 1];
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (k, b) in self.bodies.iter().enumerate() {
            p += r * b.origin_pos;
            r *= b.rotation(q[k]);
            out[k] = isometry(&r, &p);
        }
        out[NJ] = out[NJ - 1] * self.flange;
        out
    }

    /// Pose of the end effector (tool frame if set, else the flange) in the base frame.
    pub fn ee_pose(&self, q: &JointVec) -> Isometry3<f64> {
        let flange = self.link_poses(q)[NJ];
        match &self.tool {
            Some(t) => flange * t,
            None => flange,
        }
    }

    /// Geometric Jacobian of the end effector in the base frame, twist ordered [ω; v] (eq. 15):
    /// column i is [zᵢ; zᵢ × (p_ee − oᵢ)] with zᵢ the joint axis and oᵢ a point on it.
    pub fn jacobian(&self, q: &JointVec) -> Jacobian {
        let mut axes = [Vector3::zeros(); NJ];
        let mut origins = [Vector3::zeros(); NJ];
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (k, b) in self.bodies.iter().enumerate() {
            p += r * b.origin_pos;
            r *= b.rotation(q[k]);
            axes[k] = r * b.axis;
            origins[k] = p;
        }
        let last = isometry(&r, &p);
        let ee = match &self.tool {
            Some(t) => last * self.flange * t,
            None => last * self.flange,
        };
        let p_ee = ee.translation.vector;
        let mut j = Jacobian::zeros();
        for k in 0..NJ {
            let z = axes[k];
            let v = z.cross(&(p_ee - origins[k]));
            j.fixed_view_mut::<3, 1>(0, k).copy_from(&z);
            j.fixed_view_mut::<3, 1>(3, k).copy_from(&v);
        }
        j
    }
}

/// An isometry from a rotation matrix and a translation (the matrix is orthonormal by
/// construction: products of URDF rotations).
pub(crate) fn isometry(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Isometry3::from_parts(Translation3::from(*p), rot)
}

/// ZYX Euler angles `[yaw (z), pitch (y), roll (x)]` (rad) of a rotation, as in the paper's Figs.
/// 4 and 7: R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn euler_zyx(rot: &UnitQuaternion<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = rot.euler_angles();
    [yaw, pitch, roll]
}
