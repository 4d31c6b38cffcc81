mod common;
use common::*;
use ds4d::model::Data;
use ds4d::sim::{BodyId, Mass, World};
use ds4d::spatial::{Se3, Vector3};

#[test]
fn explore_pinch() {
    let mut config = lift_config();
    if let Ok(f) = std::env::var("HZ") {
        config.contact_natural_frequency_hz = f.parse().unwrap();
    }
    if let Ok(f) = std::env::var("FARM") {
        let a: f64 = f.parse().unwrap();
        config.joint_armature = vec![0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, a, a];
    }
    if let Ok(f) = std::env::var("FDAMP") {
        let d: f64 = f.parse().unwrap();
        config.joint_damping = vec![0.003, 0.003, 0.003, 0.003, 0.003, 0.003, 0.003, d, d];
    }
    if let Ok(f) = std::env::var("ITER") {
        config.solver_iterations = f.parse().unwrap();
    }
    if let Ok(f) = std::env::var("ZETA") {
        config.contact_damping_ratio = f.parse().unwrap();
    }
    let (model, mut world) = robot_world(&config);
    let hand = world_from_hand(&model, &world);
    let tcp = tcp_position(&model, &world);
    println!("hand {:?} tcp {tcp:?}", hand.translation);
    world
        .add_static_box(
            "support",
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
    let mut data = Data::new(&model);
    let q0 = START_Q;
    for k in 0..1000 {
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let force = if k < 100 { 0.0 } else { -20.0 };
        let tau = hold_efforts(&model, &mut data, &q, &qd, &q0, force);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
        if k % 50 == 0 || k == 999 || (std::env::var("DENSE").is_ok() && (300..330).contains(&k)) {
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
            println!(
                "{k} q78 {:.5} {:.5} left face {:.3} mm right face {:.3} mm (cube faces at +-20) pen L {:.3} R {:.3} F {:.2} {:.2} cube z {:.4}",
                world.robot_q()[7],
                world.robot_q()[8],
                left * 1e3,
                right * 1e3,
                (0.02 - left) * 1e3,
                (0.02 + right) * 1e3,
                fl.norm(),
                fr.norm(),
                c.z
            );
            if std::env::var("PTS").is_ok() {
                for f in [8, 9] {
                    for p in world
                        .contact_points(BodyId::Robot(f), BodyId::Object(cube))
                        .unwrap()
                    {
                        println!(
                            "   finger {f}: d {:.3} mm F {:.2} n {:.2?} at y {:.3} mm",
                            p.distance_m * 1e3,
                            p.normal_force_n,
                            p.normal_world.dot(&y),
                            (p.point_world - c).dot(&y) * 1e3
                        );
                    }
                }
                println!("   cube y {:.4} mm", c.dot(&y) * 1e3);
            }
        }
    }
    let _ = World::state_len;
}
