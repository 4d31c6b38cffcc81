//! Closed-loop demo: joint-space PD with gravity compensation from ds4d's own model picks the
//! Lift cube off the table (robosuite's success: cube centre 4 cm above the table top).

mod common;

use common::*;
use ds4d::model::Data;
use ds4d::sim::BodyId;
use ds4d::spatial::Vector3;

#[test]
fn joint_pd_with_gravity_compensation_lifts_the_cube() {
    let config = lift_config();
    let cube_xy = [0.02, -0.01];
    let (model, mut world, cube) = lift_world(&config, cube_xy);
    let base = config.world_from_robot_base;
    let cube_start = world.object_pose(cube).unwrap().translation;
    // waypoints for the TCP: above the cube, around it, lifted 10 cm
    let above = cube_start + Vector3::new(0.0, 0.0, 0.08);
    let q_above = ik_tcp(&model, &base, &START_Q, &above);
    let q_grasp = ik_tcp(&model, &base, &q_above, &cube_start);
    let q_lifted = ik_tcp(
        &model,
        &base,
        &q_grasp,
        &(cube_start + Vector3::new(0.0, 0.0, 0.1)),
    );
    // (from step, to waypoint, over steps, finger force)
    let plan = [
        (0, &q_above, 600, 0.0),
        (700, &q_grasp, 400, 0.0),
        (1200, &q_grasp, 1, -20.0),
        (1450, &q_lifted, 600, -20.0),
    ];
    let mut data = Data::new(&model);
    let mut q_from = START_Q.to_vec();
    let mut segment = 0;
    let mut min_force_n = f64::INFINITY;
    for k in 0..2500 {
        if segment + 1 < plan.len() && k >= plan[segment + 1].0 {
            // start the next segment from where the previous one aimed
            q_from = plan[segment].1.clone();
            segment += 1;
        }
        let (from_step, to, duration, grip) = plan[segment];
        let s = ((k - from_step) as f64 / duration as f64).min(1.0);
        let s = s * s * (3.0 - 2.0 * s);
        let target: Vec<f64> = (0..9)
            .map(|j| q_from[j] + s * (to[j] - q_from[j]))
            .collect();
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let tau = hold_efforts(&model, &mut data, &q, &qd, &target, grip);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
        if k > 1600 {
            let force = world
                .contact_force(BodyId::Robot(8), BodyId::Object(cube))
                .unwrap()
                .norm();
            min_force_n = min_force_n.min(force);
        }
    }
    let cube_end = world.object_pose(cube).unwrap().translation;
    let tcp = tcp_position(&model, &world);
    println!(
        "cube lifted to z = {:.4} m ({:.1} mm above its start); TCP-cube offset {:.2?} mm; \
         finger width {:.2} mm; weakest finger force while lifted {min_force_n:.1} N",
        cube_end.z,
        (cube_end.z - cube_start.z) * 1e3,
        (tcp - cube_end) * 1e3,
        (world.robot_q()[7] + world.robot_q()[8]) * 1e3
    );
    assert!(
        cube_end.z > TABLE_TOP_Z + 0.04 + 0.02,
        "cube at {}",
        cube_end.z
    );
    assert!((tcp - cube_end).norm() < 0.01);
    assert!(
        world
            .in_contact(BodyId::Robot(8), BodyId::Object(cube))
            .unwrap()
    );
    assert!(
        world
            .in_contact(BodyId::Robot(9), BodyId::Object(cube))
            .unwrap()
    );
    assert!(min_force_n > 15.0);
}
