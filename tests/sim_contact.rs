//! Contacts: a cube resting on the table, a 20 N pinch after a real approach (the regression test
//! for pitfall 5, wrong finger-cube contact geometry), contact forces and ray casts.

mod common;

use common::*;
use ds4d::model::{Data, Model};
use ds4d::sim::{BodyId, Mass, ObjectHandle, SimConfig, World};
use ds4d::spatial::{Se3, Vector3};

#[test]
fn cube_resting_on_the_table_sinks_less_than_0_2_mm() {
    let config = lift_config();
    let (model, mut world, cube) = lift_world(&config, [0.0, 0.0]);
    let BodyId::Object(table) = world.touching(BodyId::Object(cube)).unwrap()[0] else {
        panic!("the cube should rest on the table");
    };
    let mut data = Data::new(&model);
    let mut deepest_m: f64 = 0.0;
    for _ in 0..1000 {
        let q = world.robot_q().to_vec();
        world
            .set_joint_efforts(&gravity_torques(&model, &mut data, &q))
            .unwrap();
        world.step().unwrap();
        let bottom_z = world.object_pose(cube).unwrap().translation.z - 0.02;
        deepest_m = deepest_m.max(TABLE_TOP_Z - bottom_z);
    }
    let force = world
        .contact_force(BodyId::Object(cube), BodyId::Object(table))
        .unwrap();
    println!(
        "cube on table: deepest sink {:.4} mm over 2 s; table force on cube {force:.4?} N",
        deepest_m * 1e3
    );
    assert!(deepest_m < 0.2e-3, "{deepest_m}");
    // the table carries the cube's weight, upwards
    assert!((force.z - 0.074 * 9.81).abs() < 0.01 && force.xy().norm() < 1e-3);
    assert!(
        world
            .in_contact(BodyId::Object(cube), BodyId::Object(table))
            .unwrap()
    );
}

struct Pinch {
    left_penetration_m: f64,
    right_penetration_m: f64,
    width_m: f64,
    forces_n: [f64; 2],
    /// Largest |reported contact distance - measured face overlap| of load-carrying points.
    worst_reported_distance_error_m: f64,
}

/// A cube on a small stand below the TCP; the arm descends 3 cm onto it with open fingers
/// (the finger-cube pairs are first detected during this approach), then closes at 20 N.
fn descend_and_pinch(config: &SimConfig) -> Pinch {
    let (model, mut world) = robot_world(config);
    let hand = world_from_hand(&model, &world);
    let cube_centre = tcp_position(&model, &world) - Vector3::new(0.0, 0.0, 0.03);
    world
        .add_static_box(
            "stand",
            Vector3::new(0.03, 0.03, 0.01),
            &Se3::from_translation(cube_centre - Vector3::new(0.0, 0.0, 0.03)),
            1.0,
        )
        .unwrap();
    let cube = world
        .add_dynamic_box(
            "cube",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::new(hand.rotation, cube_centre),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    let q_down = ik_tcp(
        &model,
        &config.world_from_robot_base,
        &START_Q,
        &cube_centre,
    );
    let mut data = Data::new(&model);
    for k in 0..1500 {
        let s = (k as f64 / 500.0).min(1.0);
        let target: Vec<f64> = (0..9)
            .map(|j| START_Q[j] + s * (q_down[j] - START_Q[j]))
            .collect();
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let force = if k < 700 { 0.0 } else { -20.0 };
        let tau = hold_efforts(&model, &mut data, &q, &qd, &target, force);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
    }
    measure_pinch(&model, &world, cube)
}

fn measure_pinch(model: &Model, world: &World, cube: ObjectHandle) -> Pinch {
    let hand_y = world_from_hand(model, world)
        .rotation
        .column(1)
        .into_owned();
    let centre = world.object_pose(cube).unwrap().translation;
    // faces along the hand's y axis: left finger at +y, right at -y
    let left_face = (pad_face_world(world, 8) - centre).dot(&hand_y);
    let right_face = (pad_face_world(world, 9) - centre).dot(&hand_y);
    let left_penetration_m = 0.02 - left_face;
    let right_penetration_m = 0.02 + right_face;
    let mut worst_reported_distance_error_m: f64 = 0.0;
    let mut forces_n = [0.0; 2];
    for (side, (finger, penetration)) in [(8, left_penetration_m), (9, right_penetration_m)]
        .into_iter()
        .enumerate()
    {
        forces_n[side] = world
            .contact_force(BodyId::Robot(finger), BodyId::Object(cube))
            .unwrap()
            .norm();
        for point in world
            .contact_points(BodyId::Robot(finger), BodyId::Object(cube))
            .unwrap()
        {
            if point.normal_force_n > 0.1 {
                worst_reported_distance_error_m =
                    worst_reported_distance_error_m.max((point.distance_m + penetration).abs());
            }
        }
    }
    Pinch {
        left_penetration_m,
        right_penetration_m,
        width_m: left_face - right_face,
        forces_n,
        worst_reported_distance_error_m,
    }
}

#[test]
fn pitfall_5_finger_cube_contact_geometry_after_an_approach() {
    let pinch = descend_and_pinch(&lift_config());
    println!(
        "20 N pinch: penetration left {:.3} mm, right {:.3} mm; finger width {:.3} mm for a \
         40 mm cube; forces {:.2?} N; reported contact distances within {:.3} mm",
        pinch.left_penetration_m * 1e3,
        pinch.right_penetration_m * 1e3,
        pinch.width_m * 1e3,
        pinch.forces_n,
        pinch.worst_reported_distance_error_m * 1e3
    );
    for penetration in [pinch.left_penetration_m, pinch.right_penetration_m] {
        assert!((0.0..0.5e-3).contains(&penetration), "{penetration}");
    }
    assert!((pinch.width_m - 0.04).abs() < 1e-3);
    for force in pinch.forces_n {
        assert!((force - 20.0).abs() < 1.0, "{:?}", pinch.forces_n);
    }
    assert!(pinch.worst_reported_distance_error_m < 0.3e-3);
}

/// The other half of pitfall 5: teleporting the arm must move its collision shapes at once
/// (Rapier's `Multibody::update_rigid_bodies` leaves them behind until a step has run, and with
/// contact recycling the stale manifolds could then survive the grasp). Here the open fingers
/// are teleported around a cube, 0.5 mm from its faces, and queried before any step.
#[test]
fn pitfall_5_teleported_fingers_collide_where_they_now_are() {
    let config = lift_config();
    let model = Model::panda_full9();
    let mut world = World::new(&model, &config).unwrap();
    // where the TCP and hand will be at the start posture
    let mut probe = World::new(&model, &config).unwrap();
    probe.set_robot_state(&START_Q, &[0.0; 9]).unwrap();
    let hand = world_from_hand(&model, &probe);
    let tcp = tcp_position(&model, &probe);
    world
        .add_static_box(
            "stand",
            Vector3::new(0.03, 0.03, 0.01),
            &Se3::from_translation(tcp - Vector3::new(0.0, 0.0, 0.03)),
            1.0,
        )
        .unwrap();
    let cube = world
        .add_dynamic_box(
            "cube",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::new(hand.rotation, tcp),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    // pads 0.5 mm from the faces: finger q = 20 mm + 0.5 mm + the 0.02 mm pad offset
    let mut q = START_Q;
    q[7] = 0.02052;
    q[8] = 0.02052;
    world.set_robot_state(&q, &[0.0; 9]).unwrap();
    for finger in [8, 9] {
        let nearest = world
            .contact_points(BodyId::Robot(finger), BodyId::Object(cube))
            .unwrap()
            .iter()
            .map(|p| p.distance_m)
            .fold(f64::INFINITY, f64::min);
        println!(
            "finger {finger} right after the teleport: nearest contact {:.3} mm",
            nearest * 1e3
        );
        assert!((nearest - 0.5e-3).abs() < 0.05e-3, "{nearest}");
    }
    // close at 20 N from the very first step
    let mut data = Data::new(&model);
    for _ in 0..500 {
        let qm = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let tau = hold_efforts(&model, &mut data, &qm, &qd, &q, -20.0);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
    }
    let pinch = measure_pinch(&model, &world, cube);
    println!(
        "pinch after the teleport: penetration {:.3} / {:.3} mm, width {:.3} mm, forces {:.2?} N",
        pinch.left_penetration_m * 1e3,
        pinch.right_penetration_m * 1e3,
        pinch.width_m * 1e3,
        pinch.forces_n
    );
    for penetration in [pinch.left_penetration_m, pinch.right_penetration_m] {
        assert!((0.0..0.5e-3).contains(&penetration), "{penetration}");
    }
    assert!((pinch.width_m - 0.04).abs() < 1e-3);
    assert!(pinch.worst_reported_distance_error_m < 0.3e-3);
}

#[test]
fn ray_cast_finds_the_cube_top_and_skips_the_robot_on_request() {
    let config = lift_config();
    let (_model, world, cube) = lift_world(&config, [0.1, -0.05]);
    let down = Vector3::new(0.0, 0.0, -1.0);
    let hit = world
        .cast_ray(&Vector3::new(0.1, -0.05, 1.5), &down, 10.0, true)
        .unwrap()
        .unwrap();
    println!("ray onto the cube: {hit:?}");
    assert_eq!(hit.body, BodyId::Object(cube));
    assert!((hit.distance_m - (1.5 - TABLE_TOP_Z - 0.04)).abs() < 1e-5);
    // straight down through the hand: the robot is hit first unless excluded
    let tcp = tcp_position(&Model::panda_full9(), &world);
    let above_hand = tcp + Vector3::new(0.0, 0.0, 0.5);
    let with_robot = world
        .cast_ray(&above_hand, &down, 10.0, true)
        .unwrap()
        .unwrap();
    assert!(matches!(with_robot.body, BodyId::Robot(_)));
    let without = world
        .cast_ray(&above_hand, &down, 10.0, false)
        .unwrap()
        .unwrap();
    assert!(matches!(without.body, BodyId::Object(_)));
    assert!((without.distance_m - (above_hand.z - TABLE_TOP_Z)).abs() < 1e-4);
    // misses and bad input
    assert!(
        world
            .cast_ray(&Vector3::new(5.0, 5.0, 1.5), &down, 10.0, true)
            .unwrap()
            .is_none()
    );
    assert!(
        world
            .cast_ray(&above_hand, &Vector3::zeros(), 1.0, true)
            .is_err()
    );
}
