mod common;
use common::*;
use ds4d::model::Data;

#[test]
fn explore_hold() {
    let config = lift_config();
    let (model, mut world, _cube) = lift_world(&config, [0.0, 0.0]);
    let mut data = Data::new(&model);
    let p0 = tcp_position(&model, &world);
    println!("tcp0 {p0:?} q {:?}", world.robot_q());
    for k in 0..1000 {
        let g = gravity_torques(&model, &mut data, &world.robot_q().to_vec());
        world.set_joint_efforts(&g).unwrap();
        world.step().unwrap();
        if k % 100 == 0 {
            let p = tcp_position(&model, &world);
            println!("{k} drift {:.3e} q {:?}", (p - p0).norm(), world.robot_q());
        }
    }
}
