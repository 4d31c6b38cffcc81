//! Criterion bench of one 2 ms physics step of robosuite's Lift scene (the Panda, the table and
//! a 4 cm cube on it), the arm held by gravity compensation from ds4d's own model. Only
//! `World::step` is timed; MuJoCo takes about 36 us per step for this scene.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use ds4d::model::{Data, Model, algo};
use ds4d::sim::{Mass, SimConfig, World};
use ds4d::spatial::{Se3, Vector3};

fn lift_scene() -> (Model, World) {
    let model = Model::panda_full9();
    let config = SimConfig {
        world_from_robot_base: Se3::from_translation(Vector3::new(-0.56, 0.0, 0.912)),
        ..SimConfig::default()
    };
    let mut world = World::new(&model, &config).unwrap();
    let q = [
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
    world.set_robot_state(&q, &[0.0; 9]).unwrap();
    world
        .add_static_box(
            "table",
            Vector3::new(0.4, 0.4, 0.025),
            &Se3::from_translation(Vector3::new(0.0, 0.0, 0.775)),
            1.0,
        )
        .unwrap();
    world
        .add_dynamic_box(
            "cube",
            Vector3::new(0.02, 0.02, 0.02),
            &Se3::from_translation(Vector3::new(0.0, 0.0, 0.82)),
            &Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    (model, world)
}

fn step(c: &mut Criterion) {
    let (model, mut world) = lift_scene();
    let mut data = Data::new(&model);
    let mut q = [0.0; 9];
    c.bench_function("sim/lift_scene_step", |b| {
        b.iter_custom(|iterations| {
            let mut timed = Duration::ZERO;
            for _ in 0..iterations {
                q.copy_from_slice(world.robot_q());
                let tau = algo::compute_generalized_gravity(&model, &mut data, &q);
                world.set_joint_efforts(tau.as_slice()).unwrap();
                let start = Instant::now();
                world.step().unwrap();
                timed += start.elapsed();
            }
            black_box(world.robot_q()[0]);
            timed
        })
    });
}

criterion_group!(benches, step);
criterion_main!(benches);
