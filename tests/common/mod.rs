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

/// Joint-space PD toward `q_target` plus gravity compensation, for the 7 arm joints; the fingers
/// get gravity compensation plus `finger_force_n` each (negative closes).
pub fn hold_efforts(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    q_target: &[f64],
    finger_force_n: f64,
) -> Vec<f64> {
    const KP: [f64; 7] = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0];
    const KD: [f64; 7] = [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0];
    let mut tau = gravity_torques(model, data, q);
    for j in 0..7 {
        tau[j] += KP[j] * (q_target[j] - q[j]) - KD[j] * qd[j];
    }
    tau[7] += finger_force_n;
    tau[8] += finger_force_n;
    tau
}

/// World placement of the `panda_hand` frame.
pub fn world_from_hand(model: &Model, world: &World) -> Se3 {
    let frame = &model.frames[model.frame_index("panda_hand").unwrap()];
    world.robot_body_pose(frame.body).unwrap() * frame.body_from_frame
}

/// Centre of the inner (grasping) face of a finger's rubber tip, world frame. The tip box sits at
/// y = +-7.58 mm with half-width 7.6 mm, so the face is 0.02 mm past the finger frame's origin.
pub fn pad_face_world(world: &World, finger_body: usize) -> Vector3<f64> {
    let sign = if finger_body == 8 { 1.0 } else { -1.0 };
    let face_in_finger = Vector3::new(0.0, sign * (7.58e-3 - 7.6e-3), 45.25e-3);
    world
        .robot_body_pose(finger_body)
        .unwrap()
        .transform_point(&face_in_finger)
}

/// Joint positions that put the TCP at `tcp_world` with the orientation it has at `q_start`
/// (damped least squares on ds4d's own kinematics; fingers kept). `world_from_base` places the
/// model in the world.
pub fn ik_tcp(
    model: &Model,
    world_from_base: &Se3,
    q_start: &[f64],
    tcp_world: &Vector3<f64>,
) -> Vec<f64> {
    use ds4d::model::algo::{ReferenceFrame, compute_frame_jacobian};
    use ds4d::spatial::orientation_error;
    let frame = model.frame_index("panda_hand_tcp").unwrap();
    let mut data = Data::new(model);
    let mut q = q_start.to_vec();
    compute_frame_jacobian(
        model,
        &mut data,
        &q,
        frame,
        ReferenceFrame::LocalWorldAligned,
    );
    let rotation_goal = data.world_from_frame[frame].rotation;
    let target = world_from_base.inverse().transform_point(tcp_world);
    for _ in 0..100 {
        let jacobian = compute_frame_jacobian(
            model,
            &mut data,
            &q,
            frame,
            ReferenceFrame::LocalWorldAligned,
        )
        .columns(0, 7)
        .into_owned();
        let current = data.world_from_frame[frame];
        let mut error = nalgebra::Vector6::zeros();
        error
            .fixed_rows_mut::<3>(0)
            .copy_from(&(target - current.translation));
        error
            .fixed_rows_mut::<3>(3)
            .copy_from(&orientation_error(&rotation_goal, &current.rotation));
        if error.norm() < 1e-10 {
            break;
        }
        let jjt = &jacobian * jacobian.transpose() + nalgebra::Matrix6::identity() * 1e-6;
        let step = jacobian.transpose() * jjt.try_inverse().unwrap() * error;
        for j in 0..7 {
            q[j] += step[j];
        }
    }
    q
}
