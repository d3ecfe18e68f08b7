//! Config files: TOML in and out, unknown fields rejected, bad values named.

mod common;

use unstuck_model::ArmModel;
use unstuck_sim::{Sim, SimConfig, SimError};

#[test]
fn toml_round_trip_and_partial_files() {
    let c = SimConfig::default();
    let text = toml::to_string(&c).expect("serialise");
    let back: SimConfig = toml::from_str(&text).expect("parse");
    assert_eq!(back, c);

    let partial = r#"
        seed = 9
        [friction]
        stiction_variation = false
        [[pushes]]
        start = 0.5
        duration = 1.0
        force = [0.0, 10.0, 0.0]
    "#;
    let c: SimConfig = toml::from_str(partial).expect("parse");
    assert_eq!(c.seed, 9);
    assert!(!c.friction.stiction_variation);
    assert!(c.friction.stiction);
    assert_eq!(c.pushes.len(), 1);
    assert_eq!(c.pushes[0].ramp, 0.2);
    c.validate().expect("valid");
}

#[test]
fn unknown_fields_are_errors() {
    let e = toml::from_str::<SimConfig>("[friction]\nstiktion = true\n").unwrap_err();
    assert!(e.to_string().contains("stiktion"), "{e}");
}

#[test]
fn bad_values_are_named() {
    let c: SimConfig = toml::from_str("[[pushes]]\nduration = 1.0\nramp = 0.7\n").expect("parse");
    let e = Sim::new(common::panda(), c).unwrap_err();
    assert!(e.to_string().contains("pushes[0].ramp"), "{e}");

    let c = SimConfig {
        q0: [0.0, -0.79, 0.0, 0.5, 0.0, 1.57, 0.0],
        ..SimConfig::default()
    };
    match Sim::new(ArmModel::panda().expect("urdf"), c) {
        Err(SimError::InitialPosition(v)) => assert_eq!(v.joint, 4),
        other => panic!("got {other:?}"),
    }
}
