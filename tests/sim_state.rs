//! Determinism and exact state restore: the same inputs give bit-identical states; a `Snapshot`
//! continues bit for bit; the flat `state()` vector round-trips bit for bit and restoring it
//! always continues the same way.

mod common;

use common::*;
use ds4d::model::{Data, Model};
use ds4d::sim::World;

/// The Lift scene mid-grasp: the arm descends onto the cube and closes at 20 N (contacts on the
/// table and both fingers, so contact caches matter).
fn scene() -> (Model, World) {
    let config = lift_config();
    let (model, world, _cube) = lift_world(&config, [-0.1019, 0.0]);
    (model, world)
}

/// Closed-loop inputs: joint PD toward a descent, then the grip; recomputed from the state.
fn advance(
    model: &Model,
    data: &mut Data,
    world: &mut World,
    from_step: usize,
    steps: usize,
) -> Vec<Vec<f64>> {
    let q_down = ik_tcp(
        model,
        &lift_config().world_from_robot_base,
        &START_Q,
        &ds4d::spatial::Vector3::new(-0.1019, 0.0, TABLE_TOP_Z + 0.02),
    );
    let mut states = Vec::with_capacity(steps);
    for k in from_step..from_step + steps {
        let s = (k as f64 / 400.0).min(1.0);
        let target: Vec<f64> = (0..9)
            .map(|j| START_Q[j] + s * (q_down[j] - START_Q[j]))
            .collect();
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let grip = if k < 450 { 0.0 } else { -20.0 };
        let tau = hold_efforts(model, data, &q, &qd, &target, grip);
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
        states.push(world.state());
    }
    states
}

fn bits(states: &[Vec<f64>]) -> Vec<Vec<u64>> {
    states
        .iter()
        .map(|s| s.iter().map(|x| x.to_bits()).collect())
        .collect()
}

/// Where the flat-state test saves: 150 steps into the 20 N grip.
const AT: usize = 600;

#[test]
fn identical_worlds_given_identical_inputs_stay_bit_identical() {
    let (model, mut a) = scene();
    let (_, mut b) = scene();
    let mut data = Data::new(&model);
    let run_a = advance(&model, &mut data, &mut a, 0, 700);
    let run_b = advance(&model, &mut data, &mut b, 0, 700);
    assert_eq!(bits(&run_a), bits(&run_b));
}

#[test]
fn snapshot_round_trips_bit_for_bit_and_continues_identically() {
    let (model, mut world) = scene();
    let mut data = Data::new(&model);
    advance(&model, &mut data, &mut world, 0, 500);
    let snapshot = world.snapshot();
    let at_snapshot = world.state();
    let original = advance(&model, &mut data, &mut world, 500, 300);
    world.restore(&snapshot).unwrap();
    assert_eq!(bits(&[world.state()]), bits(&[at_snapshot]));
    let resumed = advance(&model, &mut data, &mut world, 500, 300);
    assert_eq!(bits(&original), bits(&resumed));
    // a snapshot only fits a world with the same objects
    let (_, mut robot_only) = robot_world(&lift_config());
    assert!(matches!(
        robot_only.restore(&snapshot),
        Err(ds4d::sim::SimError::SnapshotMismatch)
    ));
}

#[test]
fn flat_state_round_trips_bit_for_bit_and_restores_deterministically() {
    let (model, mut world) = scene();
    let mut data = Data::new(&model);
    advance(&model, &mut data, &mut world, 0, AT);
    let state = world.state();
    assert_eq!(state.len(), world.state_len());
    let original = advance(&model, &mut data, &mut world, AT, 300);

    world.set_state(&state).unwrap();
    assert_eq!(bits(&[world.state()]), bits(std::slice::from_ref(&state)));
    let restored = advance(&model, &mut data, &mut world, AT, 300);
    // restoring the same state again, here or in a fresh world with the same objects,
    // continues bit for bit the same way
    world.set_state(&state).unwrap();
    let again = advance(&model, &mut data, &mut world, AT, 300);
    let (_, mut fresh) = scene();
    fresh.set_state(&state).unwrap();
    let in_fresh = advance(&model, &mut data, &mut fresh, AT, 300);
    assert_eq!(bits(&restored), bits(&again));
    assert_eq!(bits(&restored), bits(&in_fresh));
    // the flat state carries no contact caches: the restored run departs from the
    // uninterrupted one a little (the solver's warm start is rebuilt from the state)
    let departure = |range: std::ops::Range<usize>| {
        original
            .iter()
            .zip(&restored)
            .flat_map(|(x, y)| range.clone().map(move |i| (x[i] - y[i]).abs()))
            .fold(0.0, f64::max)
    };
    // layout: time, efforts (9), q (9), qd (9), link velocities (54), cube (13)
    let (q, qd, cube_position, cube_angular) = (
        departure(10..19),
        departure(19..28),
        departure(82..85),
        departure(92..95),
    );
    println!(
        "flat-state restore vs uninterrupted run over 0.6 s, max |difference|: q {q:.2e} rad, \
         qd {qd:.2e} rad/s, cube position {cube_position:.2e} m, cube angular velocity \
         {cube_angular:.2e} rad/s"
    );
    assert!(q < 1e-4 && cube_position < 1e-4 && qd < 0.05 && cube_angular < 0.1);
    // wrong input is refused and leaves the world as it was
    let before = world.state();
    assert!(world.set_state(&state[1..]).is_err());
    let mut bad = state.clone();
    bad[3] = f64::NAN;
    assert!(world.set_state(&bad).is_err());
    assert_eq!(bits(&[world.state()]), bits(&[before]));
}
