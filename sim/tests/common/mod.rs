//! Helpers shared by the integration tests.
#![allow(dead_code)]

use unstuck_model::ArmModel;
use unstuck_sim::{Sim, SimConfig};

pub fn panda() -> ArmModel {
    ArmModel::panda().expect("vendored URDF")
}

pub fn sim(config: SimConfig) -> Sim {
    Sim::new(panda(), config).expect("valid config")
}

/// Total energy of the true state, computed with the model (CRBA kinetic energy and forward
/// kinematics potential energy), not with anything the integrator produced.
pub fn energy(p: &ArmModel, s: &Sim) -> f64 {
    let t = s.truth();
    p.kinetic_energy(&t.q, &t.dq) + p.potential_energy(&t.q)
}
