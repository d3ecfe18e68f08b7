//! Helpers shared by the integration tests.
#![allow(dead_code)]

use unstuck_model::Panda;
use unstuck_sim::{Sim, SimConfig};

pub fn panda() -> Panda {
    Panda::from_embedded().expect("vendored URDF")
}

pub fn sim(config: SimConfig) -> Sim {
    Sim::new(panda(), config).expect("valid config")
}

/// Total energy of the true state, computed with the model (CRBA kinetic energy and forward
/// kinematics potential energy), not with anything the integrator produced.
pub fn energy(p: &Panda, s: &Sim) -> f64 {
    let t = s.truth();
    p.kinetic_energy(&t.q, &t.dq) + p.potential_energy(&t.q)
}
