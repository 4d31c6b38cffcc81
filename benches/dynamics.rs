//! Criterion benches of the rigid-body kernels and the full OSC torque computation on the 7-DoF
//! Panda (the same work `ds4d bench dynamics` reports against Pinocchio).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ds4d::control::{OperationalSpaceController, OscConfig, PANDA_REST_POSTURE};
use ds4d::model::algo::{self, ReferenceFrame};
use ds4d::model::{Data, Model};

fn kernels(c: &mut Criterion) {
    let model = Model::panda_arm7();
    let mut data = Data::new(&model);
    let frame = model.frame_index("panda_hand_tcp").unwrap();
    let q = [0.1, 0.3, -0.2, -2.0, 0.4, 2.2, 0.6];
    let v = [0.2, -0.1, 0.3, 0.1, -0.4, 0.2, 0.5];
    let a = [0.5, 0.1, -0.3, 0.2, 0.1, -0.2, 0.3];
    let mut group = c.benchmark_group("panda_arm7");
    group.bench_function("fk", |b| {
        b.iter(|| algo::forward_kinematics(&model, &mut data, black_box(&q)))
    });
    group.bench_function("frame_jacobian", |b| {
        b.iter(|| {
            algo::compute_frame_jacobian(
                &model,
                &mut data,
                black_box(&q),
                frame,
                ReferenceFrame::LocalWorldAligned,
            )[(0, 0)]
        })
    });
    group.bench_function("rnea", |b| {
        b.iter(|| {
            algo::rnea(
                &model,
                &mut data,
                black_box(&q),
                black_box(&v),
                black_box(&a),
            )[0]
        })
    });
    group.bench_function("gravity", |b| {
        b.iter(|| algo::compute_generalized_gravity(&model, &mut data, black_box(&q))[0])
    });
    group.bench_function("nonlinear_effects", |b| {
        b.iter(|| algo::nonlinear_effects(&model, &mut data, black_box(&q), black_box(&v))[0])
    });
    group.bench_function("crba", |b| {
        b.iter(|| algo::crba(&model, &mut data, black_box(&q))[(0, 0)])
    });
    group.bench_function("aba", |b| {
        b.iter(|| {
            algo::aba(
                &model,
                &mut data,
                black_box(&q),
                black_box(&v),
                black_box(&a),
            )[0]
        })
    });
    let mut controller =
        OperationalSpaceController::new(model.clone(), OscConfig::default()).unwrap();
    let goal = controller.ee_pose(&PANDA_REST_POSTURE).unwrap();
    controller.set_goal(goal).unwrap();
    group.bench_function("osc", |b| {
        b.iter(|| {
            controller
                .compute_torques(black_box(&q), black_box(&v))
                .unwrap()[0]
        })
    });
    group.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
