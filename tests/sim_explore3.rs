mod common;
use common::*;
use ds4d::sim::BodyId;

#[test]
fn explore_sink() {
    for hz in [60.0, 100.0, 150.0, 200.0, 300.0] {
        let mut config = lift_config();
        config.contact_natural_frequency_hz = hz;
        let (model, mut world, cube) = lift_world(&config, [0.0, 0.0]);
        let mut data = ds4d::model::Data::new(&model);
        let mut zs = vec![];
        for _ in 0..1000 {
            let g = gravity_torques(&model, &mut data, &world.robot_q().to_vec());
            world.set_joint_efforts(&g).unwrap();
            world.step().unwrap();
            zs.push(world.object_pose(cube).unwrap().translation.z);
        }

        println!(
            "hz {hz}: sink {:.4} mm, min {:.4} max {:.4}",
            (TABLE_TOP_Z + 0.02 - zs[999]) * 1e3,
            (TABLE_TOP_Z + 0.02 - zs.iter().cloned().fold(f64::MAX, f64::min)) * 1e3,
            (TABLE_TOP_Z + 0.02 - zs.iter().cloned().fold(f64::MIN, f64::max)) * 1e3
        );
    }
}
