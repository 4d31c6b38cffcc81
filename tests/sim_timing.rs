//! Step timing of the Lift scene (arm + table + cube), ignored by default: run with
//! `cargo test --release --test sim_timing -- --ignored --nocapture`.

mod common;

use common::*;
use ds4d::model::Data;

#[test]
#[ignore = "timing: run explicitly, on a quiet machine"]
fn lift_scene_step_time() {
    let config = lift_config();
    let (model, mut world, _cube) = lift_world(&config, [0.0, 0.0]);
    let mut data = Data::new(&model);
    let steps = 5000;
    let mut step_us = Vec::with_capacity(steps);
    for _ in 0..steps {
        let q = world.robot_q().to_vec();
        world
            .set_joint_efforts(&gravity_torques(&model, &mut data, &q))
            .unwrap();
        let start = std::time::Instant::now();
        world.step().unwrap();
        step_us.push(start.elapsed().as_secs_f64() * 1e6);
    }
    step_us.sort_by(f64::total_cmp);
    let at = |p: f64| step_us[((steps - 1) as f64 * p) as usize];
    println!(
        "Lift step over {steps} steps: median {:.1} us, p10 {:.1} us, p90 {:.1} us",
        at(0.5),
        at(0.1),
        at(0.9)
    );
}
