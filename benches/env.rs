//! Criterion bench of environment steps (one 20 Hz control step: 25 physics substeps of 2 ms
//! with the OSC and finger controllers, no rendering) per task, the scripted expert acting.
//! `ds4d bench env --task T` prints the same measurement with ratios against robosuite.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use ds4d::env::{Env, EnvConfig};
use ds4d::policy::{Plan, ScriptedExpert};
use ds4d::tasks::load_builtin;

fn env_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for task in [
        "lift",
        "pick_place_can",
        "stack",
        "nut_assembly_round",
        "nut_assembly_square",
        "door",
    ] {
        let spec = load_builtin(task).unwrap();
        let plan = Plan::for_task(task).unwrap();
        let mut env = Env::new(spec, EnvConfig::default(), 0).unwrap();
        let mut expert = ScriptedExpert::new(plan);
        let mut seed = 0;
        group.bench_function(task, |b| {
            b.iter(|| {
                let action = expert.act(&env);
                let info = env.step(black_box(&action)).unwrap();
                if info.success_held || info.horizon_reached || info.diverged {
                    seed += 1;
                    env.reset(seed).unwrap();
                    expert.reset();
                }
                info.reward
            })
        });
    }
    group.finish();
}

criterion_group!(benches, env_steps);
criterion_main!(benches);
