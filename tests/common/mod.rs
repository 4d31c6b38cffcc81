//! Shared scene set-up for the `sim_*` integration tests: robosuite's Lift layout.

#![allow(dead_code)]

use std::f64::consts::PI;

use ds4d::model::{Data, Model, algo};
use ds4d::sim::{Mass, ObjectHandle, SimConfig, World};
use ds4d::spatial::{Se3, Vector3};

/// robosuite's Panda start posture, fingers open (0.04 m each).
pub const START_Q: [f64; 9] = [
    0.0,
    PI / 16.0,
    0.0,
    -PI / 2.0 - PI / 3.0,
    0.0,
    PI - 0.2,
    PI / 4.0,
    0.04,
    0.04,
];

/// Lift: table top at z = 0.8, robot base at x = -0.16 - 0.8 / 2, on its mount 0.912 high.
pub const TABLE_TOP_Z: f64 = 0.8;

pub fn lift_config() -> SimConfig {
    SimConfig {
        world_from_robot_base: Se3::from_translation(Vector3::new(-0.56, 0.0, 0.912)),
        ..SimConfig::default()
    }
}

/// The robot alone, at the start posture.
pub fn robot_world(config: &SimConfig) -> (Model, World) {
    let model = Model::panda_full9();
    let mut world = World::new(&model, config).expect("world builds");
    world
        .set_robot_state(&START_Q, &[0.0; 9])
        .expect("start posture");
    (model, world)
}

/// Robot, 0.8 x 0.8 x 0.05 table (friction 1) and a 4 cm cube (74 g, friction 1) at `cube_xy`.
pub fn lift_world(config: &SimConfig, cube_xy: [f64; 2]) -> (Model, World, ObjectHandle) {
    let (model, mut world) = robot_world(config);
    world
        .add_static_box(
            "table",
            Vector3::new(0.4, 0.4, 0.025),
            &Se3::from_translation(Vector3::new(0.0, 0.0, TABLE_TOP_Z - 0.025)),
            1.0,
        )
        .expect("table");
    let cube = world
        .add_dynamic_box(
            "cube",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::from_translation(Vector3::new(cube_xy[0], cube_xy[1], TABLE_TOP_Z + 0.02)),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .expect("cube");
    (model, world, cube)
}

/// Generalized gravity g(q) from ds4d's own RNEA, for the world's current q.
pub fn gravity_torques(model: &Model, data: &mut Data, q: &[f64]) -> Vec<f64> {
    algo::compute_generalized_gravity(model, data, q)
        .as_slice()
        .to_vec()
}

/// World position of the TCP (`panda_hand_tcp`) from the simulator's hand body.
pub fn tcp_position(model: &Model, world: &World) -> Vector3<f64> {
    let frame = &model.frames[model.frame_index("panda_hand_tcp").unwrap()];
    let world_from_body = world.robot_body_pose(frame.body).unwrap();
    (world_from_body * frame.body_from_frame).translation
}
