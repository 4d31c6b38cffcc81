//! Bad input and exploded states come back as errors, never as panics.

mod common;

use common::*;
use ds4d::model::Model;
use ds4d::sim::{SimConfig, SimError, World};
use ds4d::spatial::{Se3, Vector3};

#[test]
fn nan_torque_is_refused_and_the_world_keeps_stepping() {
    let config = lift_config();
    let (_model, mut world, _cube) = lift_world(&config, [0.0, 0.0]);
    let good = [1.0; 9];
    world.set_joint_efforts(&good).unwrap();
    let mut bad = good;
    bad[4] = f64::NAN;
    assert!(matches!(
        world.set_joint_efforts(&bad),
        Err(SimError::InvalidInput(_))
    ));
    bad[4] = f64::INFINITY;
    assert!(world.set_joint_efforts(&bad).is_err());
    assert!(matches!(
        world.set_joint_efforts(&good[..7]),
        Err(SimError::WrongLength { .. })
    ));
    // the previous efforts stay in force and stepping goes on
    assert_eq!(world.joint_efforts(), &good);
    world.step().unwrap();
    assert!(world.robot_q().iter().all(|q| q.is_finite()));
    // the other inputs are checked the same way
    assert!(world.set_robot_state(&[f64::NAN; 9], &[0.0; 9]).is_err());
    assert!(
        world
            .cast_ray(&Vector3::new(f64::NAN, 0.0, 0.0), &Vector3::z(), 1.0, true)
            .is_err()
    );
    assert!(
        world
            .add_static_box("bad", Vector3::new(0.1, -0.1, 0.1), &Se3::identity(), 1.0)
            .is_err()
    );
    let bad_config = SimConfig {
        timestep_secs: f64::NAN,
        ..SimConfig::default()
    };
    assert!(World::new(&Model::panda_full9(), &bad_config).is_err());
}

#[test]
fn an_exploding_state_is_reported_and_recoverable() {
    let config = lift_config();
    let (_model, mut world, _cube) = lift_world(&config, [0.0, 0.0]);
    let saved = world.state();
    // a finite but absurd joint velocity
    let mut qd = [0.0; 9];
    qd[5] = 1e4;
    world.set_robot_state(&START_Q, &qd).unwrap();
    let error = world.step().unwrap_err();
    println!("{error}");
    assert!(matches!(error, SimError::Diverged(_)));
    assert!(world.divergence().is_some());
    // stepping stays refused until a state is restored
    assert!(matches!(world.step(), Err(SimError::Diverged(_))));
    world.set_state(&saved).unwrap();
    assert!(world.divergence().is_none());
    world.step().unwrap();
}
