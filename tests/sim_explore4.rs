mod common;
use common::*;
use ds4d::sim::{BodyId, Mass};
use ds4d::spatial::{Se3, Vector3};

#[test]
fn explore_drop() {
    let config = lift_config();
    let (_model, mut world, cube) = lift_world(&config, [0.0, 0.0]);
    let table = world.touching(BodyId::Object(cube)).unwrap()[0];
    let BodyId::Object(table) = table else {
        panic!()
    };
    let cube2 = world
        .add_dynamic_box(
            "cube2",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::from_translation(Vector3::new(0.1, 0.1, 0.83)),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    for k in 0..60 {
        world.step().unwrap();
        let z = world.object_pose(cube).unwrap().translation.z;
        let z2 = world.object_pose(cube2).unwrap().translation.z;
        let f = world
            .contact_force(BodyId::Object(cube), BodyId::Object(table))
            .ok();
        if k % 5 == 0 {
            println!(
                "{k} z {:.7} v {:?} z2 {:.7} v2 {:.5} f {:?}",
                z,
                world.object_velocity(cube).unwrap().linear_world_mps.z,
                z2,
                world.object_velocity(cube2).unwrap().linear_world_mps.z,
                f
            );
        }
    }
}
