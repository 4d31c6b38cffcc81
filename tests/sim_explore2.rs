mod common;
use common::*;
use ds4d::model::Data;
use ds4d::sim::{BodyId, Mass};
use ds4d::spatial::{Se3, Vector3};

/// Descend from 3 cm above onto a cube with open fingers, then close at 20 N.
#[test]
fn explore_descend_pinch() {
    let mut config = lift_config();
    if let Ok(f) = std::env::var("HZ") {
        config.contact_natural_frequency_hz = f.parse().unwrap();
    }
    if let Ok(f) = std::env::var("FARM") {
        let a: f64 = f.parse().unwrap();
        config.joint_armature = vec![0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, a, a];
    }
    let (model, mut world) = robot_world(&config);
    let hand = world_from_hand(&model, &world);
    let tcp = tcp_position(&model, &world);
    let cube_c = tcp - Vector3::new(0.0, 0.0, 0.03);
    world
        .add_static_box(
            "support",
            Vector3::new(0.03, 0.03, 0.01),
            &Se3::from_translation(cube_c - Vector3::new(0.0, 0.0, 0.03)),
            1.0,
        )
        .unwrap();
    let cube = world
        .add_dynamic_box(
            "cube",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::new(hand.rotation, cube_c),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    let q_down = ik_tcp(&model, &config.world_from_robot_base, &START_Q, &cube_c);
    let mut data = Data::new(&model);
    for k in 0..1500 {
        let s = ((k as f64) / 500.0).min(1.0);
        let target: Vec<f64> = (0..9)
            .map(|j| START_Q[j] + s * (q_down[j] - START_Q[j]))
            .collect();
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let force = if k < 700 { 0.0 } else { -20.0 };
        let tau = hold_efforts(&model, &mut data, &q, &qd, &target, force);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
        if k % 100 == 0 || k == 1499 {
            let hand = world_from_hand(&model, &world);
            let y = hand.rotation.column(1).into_owned();
            let c = world.object_pose(cube).unwrap().translation;
            let left = (pad_face_world(&world, 8) - c).dot(&y);
            let right = (pad_face_world(&world, 9) - c).dot(&y);
            let fl = world
                .contact_force(BodyId::Robot(8), BodyId::Object(cube))
                .unwrap();
            let fr = world
                .contact_force(BodyId::Robot(9), BodyId::Object(cube))
                .unwrap();
            let tcp = tcp_position(&model, &world);
            println!(
                "{k} q78 {:.5} {:.5} pen L {:.3} R {:.3} mm F {:.2} {:.2} tcp-cube z {:.2} mm",
                world.robot_q()[7],
                world.robot_q()[8],
                (0.02 - left) * 1e3,
                (0.02 + right) * 1e3,
                fl.norm(),
                fr.norm(),
                (tcp.z - c.z) * 1e3
            );
            if std::env::var("PTS").is_ok() && k == 1499 {
                for f in [8, 9] {
                    for p in world
                        .contact_points(BodyId::Robot(f), BodyId::Object(cube))
                        .unwrap()
                    {
                        if p.normal_force_n > 0.01 {
                            println!(
                                "   finger {f}: d {:.3} mm F {:.2} n.y {:.2} at y {:.3} z {:.3} mm",
                                p.distance_m * 1e3,
                                p.normal_force_n,
                                p.normal_world.dot(&y),
                                (p.point_world - c).dot(&y) * 1e3,
                                (p.point_world - c).z * 1e3
                            );
                        }
                    }
                }
            }
        }
    }
}
