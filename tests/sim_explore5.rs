mod common;
use common::*;

#[test]
fn explore_timing() {
    let mut config = lift_config();
    if std::env::var("RECYCLE").is_ok() {
        config.contact_recycling = true;
    }
    if let Ok(f) = std::env::var("ITER") {
        config.solver_iterations = f.parse().unwrap();
    }
    let (model, mut world, _cube) = lift_world(&config, [0.0, 0.0]);
    let mut data = ds4d::model::Data::new(&model);
    let mut times = vec![];
    for _ in 0..3000 {
        let g = gravity_torques(&model, &mut data, world.robot_q());
        world.set_joint_efforts(&g).unwrap();
        let t = std::time::Instant::now();
        world.step().unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "step us: median {:.1} p10 {:.1} p90 {:.1}",
        times[1500], times[300], times[2700]
    );
}
