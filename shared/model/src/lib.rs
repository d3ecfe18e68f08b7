#![doc = include_str!("../README.md")]

mod arm;
mod arm_model;
mod dynamics;
mod ik;
pub mod limits;
mod nullspace;

pub use arm::{Arm, UnknownArm};
pub use arm_model::{
    euler_zyx, ArmModel, ModelError, DEFAULT_ARMATURE, FR3_URDF, PANDA_URDF, STANDARD_GRAVITY,
};
pub use ik::{pose_error, IkError, IkOptions, IkSolution};
pub use nullspace::{align_sign, NullSpace, DEFAULT_RANK_TOLERANCE};

pub use limits::{LimitKind, LimitViolation, Limits, TORQUE_STOP_ROOM};

/// Number of arm joints.
pub const NJ: usize = 7;

/// A vector with one entry per joint (rad, rad/s, Nm, …).
pub type JointVec = nalgebra::SVector<f64, NJ>;
/// A 6×7 geometric Jacobian, rows ordered [ω; v] (eq. 15).
pub type Jacobian = nalgebra::SMatrix<f64, 6, NJ>;
/// A 7×7 joint-space matrix (mass matrix, null-space projector).
pub type JointMatrix = nalgebra::SMatrix<f64, NJ, NJ>;
