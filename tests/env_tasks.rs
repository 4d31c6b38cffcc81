//! The environment in closed loop: scripted experts solve the tasks through delta actions,
//! observations have robomimic's keys and sizes, the same seed and actions give bit-identical
//! states, states round-trip exactly, and bad actions are refused without a panic.

use ds4d::env::{Action, CONTROL_RATE_HZ, Env, EnvConfig, GripperAction, LOW_DIM_KEYS};
use ds4d::policy::episodes::run_batch;
use ds4d::policy::{Plan, ScriptedExpert};
use ds4d::record::ObsValue;
use ds4d::tasks::{TaskScene, load_builtin};

fn env(task: &str) -> Env {
    Env::new(load_builtin(task).unwrap(), EnvConfig::default(), 0).unwrap()
}

/// `task` with robosuite's gripper rule (the finger command integrates the sign of the last
/// action component), as the Table 2 datasets are recorded and evaluated.
fn env_with_robosuites_gripper(task: &str) -> Env {
    let config = EnvConfig {
        gripper_action: GripperAction::Robosuite,
        ..EnvConfig::default()
    };
    Env::new(load_builtin(task).unwrap(), config, 0).unwrap()
}

/// At least `min_successes` of `episodes` consecutive seeds succeed (success held 10 steps),
/// each success within `max_steps` control steps: a demonstration must end well inside
/// robomimic's 400-step evaluation horizon for a policy imitating it to have time to succeed.
fn expert_solves(task: &str, episodes: usize, min_successes: usize, max_steps: usize) {
    let mut env = env(task);
    let mut expert = ScriptedExpert::new(Plan::for_task(task).unwrap());
    let (results, wall_secs) = run_batch(&mut env, &mut expert, 100, episodes).unwrap();
    let successes = results.iter().filter(|r| r.success).count();
    let mean_steps = results.iter().map(|r| r.steps).sum::<usize>() as f64 / episodes as f64;
    eprintln!(
        "{task}: {successes}/{episodes} successes, mean {mean_steps:.0} steps, {wall_secs:.1} s"
    );
    assert!(
        successes >= min_successes,
        "{task}: {successes}/{episodes} successes: {results:?}"
    );
    for r in results.iter().filter(|r| r.success) {
        assert!(
            r.steps <= max_steps,
            "{task}: a success after {} steps (at most {max_steps}): {results:?}",
            r.steps
        );
    }
}

#[test]
fn scripted_expert_lifts_the_cube() {
    expert_solves("lift", 5, 5, 150);
}

#[test]
fn scripted_expert_stacks_the_cubes() {
    expert_solves("stack", 4, 4, 250);
}

/// Within 300 steps: aiming at the compartment's centre (out of reach with the gripper straight
/// down) the expert waited out two phase limits and took ~410 steps (about 190 now).
#[test]
fn scripted_expert_places_the_can_in_its_bin() {
    expert_solves("pick_place_can", 3, 3, 300);
}

#[test]
fn scripted_expert_fits_the_nuts_on_their_pegs() {
    expert_solves("nut_assembly_round", 4, 3, 400);
    expert_solves("nut_assembly_square", 4, 3, 400);
}

/// The square nut's handle sticks out of the ring by 3.55 cm and a fingertip is ~2 cm wide: the
/// expert grips the middle of that part. Gripping the handle box's centre (robosuite's handle
/// site, 0.054 m from the nut's centre), a few millimetres of tracking error toward the ring put
/// the fingers on the ring's bar and the hand stalled 2 cm above the handle, at every regrasp:
/// these seeds (robomimic's gripper rule, as the Table 2 datasets are recorded) failed so in the
/// scripted Square dataset. Now the first grasp holds the handle in both fingers and the nut goes
/// onto its peg well inside the 400-step evaluation horizon.
#[test]
fn square_nut_expert_grips_the_handle_clear_of_the_ring() {
    let mut env = env_with_robosuites_gripper("nut_assembly_square");
    let nut = env.spec().body_id("square_nut").unwrap();
    let mut expert = ScriptedExpert::new(Plan::for_task("nut_assembly_square").unwrap());
    for seed in [300_013, 300_029, 300_040, 300_059, 300_067, 300_134] {
        env.reset(seed).unwrap();
        expert.reset();
        let mut grasped_at = None;
        let mut succeeded_at = None;
        for step in 1..=400 {
            let action = expert.act(&env);
            let info = env.step(&action).unwrap();
            if grasped_at.is_none() && expert.phase() == 3 {
                assert!(
                    env.scene().is_grasped(nut),
                    "seed {seed}: the expert rises at step {step} without the nut in both fingers"
                );
                grasped_at = Some(step);
            }
            if info.success_held {
                succeeded_at = Some(step);
                break;
            }
        }
        let grasped_at = grasped_at.unwrap_or_else(|| panic!("seed {seed}: no grasp"));
        assert!(
            grasped_at < 100,
            "seed {seed}: grasped at step {grasped_at}"
        );
        assert!(
            succeeded_at.is_some(),
            "seed {seed}: not on the peg in 400 steps"
        );
    }
}

/// A grasp that holds: the scripted expert grips the can and lifts it, then the arm is shaken
/// at full delta speed (every axis, both ways, reversing every 4 control steps) with the
/// fingers closed. The can must stay where it is in the fingers (a policy's grasp that slips
/// when the arm moves fast would make Pick-and-Place fail for the simulator's sake, not the
/// policy's).
#[test]
fn a_held_can_stays_in_the_fingers_while_the_arm_is_shaken_at_full_speed() {
    let mut env = env_with_robosuites_gripper("pick_place_can");
    let can = env.spec().body_id("can").unwrap();
    let mut expert = ScriptedExpert::new(Plan::for_task("pick_place_can").unwrap());
    let gripper_from_can = |env: &Env| {
        env.scene()
            .world_from_gripper()
            .inverse_transform_point(&env.scene().world_from_body(can).translation)
    };
    for seed in [0, 1, 2] {
        env.reset(seed).unwrap();
        expert.reset();
        // the expert's grasp and lift (phase 4 begins 2 cm below its carry height)
        let mut steps = 0;
        while expert.phase() < 4 {
            let action = expert.act(&env);
            env.step(&action).unwrap();
            steps += 1;
            assert!(steps < 200, "seed {seed}: no lift in 200 steps");
        }
        assert!(env.scene().is_grasped(can), "seed {seed}: lifted, not held");
        let held_at = gripper_from_can(&env);
        let (mut max_slip_m, mut max_speed_mps) = (0.0_f64, 0.0_f64);
        let mut last_m = env.scene().world_from_gripper().translation;
        for step in 0..48 {
            let mut delta = [0.0; 7];
            let axis = (step / 16) % 3;
            delta[axis] = if (step / 4) % 2 == 0 { 1.0 } else { -1.0 };
            delta[6] = 1.0;
            env.step(&Action::Delta(delta)).unwrap();
            let hand_m = env.scene().world_from_gripper().translation;
            max_speed_mps = max_speed_mps.max((hand_m - last_m).norm() * CONTROL_RATE_HZ);
            last_m = hand_m;
            max_slip_m = max_slip_m.max((gripper_from_can(&env) - held_at).norm());
        }
        println!(
            "seed {seed}: hand up to {max_speed_mps:.2} m/s, the can moved {:.1} mm in the fingers",
            max_slip_m * 1e3
        );
        assert!(max_speed_mps > 0.15, "seed {seed}: the shake was slow");
        assert!(
            max_slip_m < 0.004,
            "seed {seed}: the can moved {max_slip_m} m in the fingers"
        );
        assert!(env.scene().is_grasped(can), "seed {seed}: dropped");
    }
}

/// The can expert lets go while its gripper is still moving down (expert revision 3): the
/// state at its first "open" action is well apart from the state at its last "close", so a
/// policy imitating it can learn where to let go from the observations. Before, the expert
/// stopped at its release height and opened there: those two states were the same to within a
/// millimetre, and policies held the can over its compartment to the end of the episode.
#[test]
fn the_can_expert_lets_go_on_its_way_down_into_the_compartment() {
    let mut env = env_with_robosuites_gripper("pick_place_can");
    let mut expert = ScriptedExpert::new(Plan::for_task("pick_place_can").unwrap());
    for seed in [0, 1, 2] {
        env.reset(seed).unwrap();
        expert.reset();
        let mut last_close_m = None;
        let mut release = None;
        let mut succeeded = false;
        for step in 0..300 {
            let hand_m = env.scene().world_from_gripper().translation;
            let action = expert.act(&env);
            let Action::Delta(a) = action else {
                panic!("the experts act through delta actions")
            };
            if expert.phase() >= 3 && release.is_none() {
                if a[6] > 0.0 {
                    last_close_m = Some(hand_m);
                } else {
                    release = Some((step, hand_m));
                }
            }
            if env.step(&action).unwrap().success_held {
                succeeded = true;
                break;
            }
        }
        let (step, open_m) = release.expect("the expert never let go");
        let close_m = last_close_m.unwrap();
        println!(
            "seed {seed}: open at step {step}, hand z {:.3} m (last close step at {:.3} m)",
            open_m.z, close_m.z
        );
        assert!(succeeded, "seed {seed}: no success in 300 steps");
        assert!(
            close_m.z - open_m.z > 0.005,
            "seed {seed}: the last close step at {:.4} m, the first open at {:.4} m",
            close_m.z,
            open_m.z
        );
        // over its compartment (x 0.1..0.295, y 0.28..0.525), 2 cm or more from its walls
        assert!(
            (0.145..0.25).contains(&open_m.x) && (0.325..0.48).contains(&open_m.y),
            "seed {seed}: let go at {open_m:?}"
        );
        assert!(
            (0.93..0.96).contains(&open_m.z),
            "seed {seed}: let go at {:.3} m",
            open_m.z
        );
    }
}

#[test]
fn scripted_expert_turns_the_handle_and_opens_the_door() {
    expert_solves("door", 3, 3, 250);
}

/// The latch holds the door: with the lever grasped but not turned, pulling moves the door by
/// less than the latch tip's 7.5 mm play at the post (0.017 rad); the expert then turns the
/// lever and the same pull opens it past robosuite's 0.3 rad.
#[test]
fn the_latch_holds_the_door_until_the_handle_turns() {
    let mut env = env("door");
    let mut expert = ScriptedExpert::new(Plan::Door);
    let hinge = env.spec().joint_id("door_hinge").unwrap();
    let latch = env.spec().joint_id("door_latch_joint").unwrap();
    let angle = |env: &Env, joint| env.scene().joint_position_rad(joint);
    // up to the grasp of the lever (phase 3 turns it)
    for _ in 0..200 {
        if expert.phase() >= 3 {
            break;
        }
        let action = expert.act(&env);
        env.step(&action).unwrap();
    }
    assert_eq!(expert.phase(), 3, "the expert grasps the lever");
    let lever = env.spec().body_id("door_latch").unwrap();
    assert!(env.scene().is_grasped(lever), "both fingers on the lever");
    // pull toward the robot (the door swings toward +y) without turning the lever
    let mut max_hinge: f64 = 0.0;
    for _ in 0..20 {
        env.step(&Action::Delta([0.0, 0.6, 0.0, 0.0, 0.0, 0.0, 1.0]))
            .unwrap();
        max_hinge = max_hinge.max(angle(&env, hinge));
    }
    assert!(
        max_hinge < 0.03,
        "the latched door opened to {max_hinge} rad (latch {})",
        angle(&env, latch)
    );
    let mut opened = false;
    let mut max_turn: f64 = 0.0;
    for _ in 0..300 {
        let action = expert.act(&env);
        let info = env.step(&action).unwrap();
        max_turn = max_turn.max(angle(&env, latch).abs());
        if info.success_held {
            opened = true;
            break;
        }
    }
    assert!(opened, "hinge {} rad", angle(&env, hinge));
    assert!(angle(&env, hinge) > 0.3);
    // the latch tip clears the post only beyond about 1.3 rad
    assert!(max_turn > 1.3, "the handle was turned to {max_turn} rad");
}

#[test]
fn observations_have_robomimics_keys_and_sizes() {
    for (task, object_size) in [
        ("lift", 10),
        ("pick_place_can", 14),
        ("nut_assembly_square", 14),
        ("stack", 23),
        ("door", 14),
    ] {
        let env = env(task);
        let obs = env.observations().to_map();
        let keys: Vec<&str> = obs.keys().map(String::as_str).collect();
        for key in LOW_DIM_KEYS {
            assert!(keys.contains(&key), "{task}: {key} missing");
        }
        let size = |key: &str| match &obs[key] {
            ObsValue::LowDim(v) => v.len(),
            ObsValue::Image { .. } => 0,
        };
        assert_eq!(size("object"), object_size, "{task}");
        assert_eq!(size("robot0_eef_pos"), 3);
        assert_eq!(size("robot0_eef_quat"), 4);
        assert_eq!(size("robot0_joint_pos"), 7);
        assert_eq!(size("robot0_gripper_qpos"), 2);
        // robosuite's finger convention ([left, -right]) and its start opening (init_qpos)
        let ObsValue::LowDim(fingers) = &obs["robot0_gripper_qpos"] else {
            unreachable!()
        };
        assert!(
            (fingers[0] - 0.020833).abs() < 1e-6 && (fingers[1] + 0.020833).abs() < 1e-6,
            "{fingers:?}"
        );
        // the gripper starts above the table, pointing down
        let ObsValue::LowDim(eef) = &obs["robot0_eef_pos"] else {
            unreachable!()
        };
        assert!(eef[2] > 0.9 && eef[2] < 1.1, "{task}: eef z {}", eef[2]);
        let down = env.world_from_gripper().rotation.column(2).into_owned();
        assert!(
            down.z < -0.95,
            "{task}: the gripper z axis points down: {down:?}"
        );
    }
}

/// `robot0_eef_quat` is continuous through a whole grasp, as robosuite's (MuJoCo's `xquat`):
/// the gripper points down (a half turn about a horizontal axis, w near 0), where a quaternion
/// canonicalised to w >= 0 flips to its negative from one step to the next. It is still the
/// gripper's rotation.
#[test]
fn the_eef_quaternion_never_flips_sign_through_a_grasp() {
    let mut env = env("lift");
    let mut steps = 0;
    let mut near_w_zero = 0;
    for seed in 0..4 {
        env.reset(seed).unwrap();
        let mut expert = ScriptedExpert::new(Plan::Lift);
        let mut previous: Option<[f64; 4]> = None;
        for _ in 0..150 {
            let action = expert.act(&env);
            env.step(&action).unwrap();
            let [x, y, z, w] = env.observations().eef_quat_xyzw();
            let q = [w, x, y, z];
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9);
            // the same rotation as the gripper's frame
            let r = ds4d::spatial::quaternion_wxyz_to_matrix(q);
            let gripper = env.world_from_gripper().rotation;
            assert!((r - gripper).abs().max() < 1e-9, "{r} vs {gripper}");
            if let Some(p) = previous {
                let jump = p
                    .iter()
                    .zip(&q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(jump < 0.1, "seed {seed}: {p:?} -> {q:?}");
            }
            if w.abs() < 0.05 {
                near_w_zero += 1;
            }
            previous = Some(q);
            steps += 1;
        }
    }
    // the grasp pose is where the w >= 0 rule would flip
    assert!(near_w_zero > steps / 2, "{near_w_zero} of {steps}");
}

#[test]
fn the_fingers_settle_on_their_target_and_close_as_fast_as_robosuites() {
    // robosuite's finger joints are damped (100 N s/m): a gripper command moves the fingers to
    // its width and they stay there (with the URDF's 0.3 N s/m they swung over the whole
    // 0-40 mm range at 21 Hz, and robot0_gripper_qpos with them)
    let mut env = env("lift");
    env.reset(3).unwrap();
    let finger = |env: &Env| env.observations().gripper_qpos[0];
    let hold = |env: &mut Env, gripper: f64, steps: usize| -> Vec<f64> {
        (0..steps)
            .map(|_| {
                env.step(&Action::Delta([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, gripper]))
                    .unwrap();
                finger(env)
            })
            .collect()
    };
    for (command, target_m) in [(-0.75, 0.035), (0.0, 0.02), (-1.0, 0.04)] {
        let path = hold(&mut env, command, 30);
        // settled within 0.5 s (10 control steps), then still: no swing, no offset
        let (min, max) = path[10..]
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), &q| (lo.min(q), hi.max(q)));
        println!(
            "command {command}: finger {:.4?} .. settled {min:.5}-{max:.5} m",
            &path[..6]
        );
        assert!(max - min < 2e-4, "command {command}: swings {min}..{max}");
        assert!(
            (0.5 * (min + max) - target_m).abs() < 1e-3,
            "{command}: {min}..{max}"
        );
        // no overshoot past the target on the way
        let overshoot = path
            .iter()
            .map(|q| (q - target_m).abs())
            .skip(3)
            .fold(0.0, f64::max);
        assert!(overshoot < 3e-3, "command {command}: overshoot {overshoot}");
    }
    // closing from fully open: robosuite's fingers close at up to 0.2 m/s (20 N / 100 N s/m),
    // so 4 cm per finger takes a few control steps, not one
    let path = hold(&mut env, 1.0, 10);
    println!("closing: finger {path:.4?} m");
    assert!(path[0] > 0.005, "closed within one 50 ms step: {path:?}");
    assert!(path[9] < 0.001, "not closed after 0.5 s: {path:?}");
}

#[test]
fn same_seed_and_actions_give_bit_identical_states() {
    let actions: Vec<Action> = (0..30)
        .map(|k| {
            let t = k as f64 * 0.2;
            Action::Delta([
                0.3 * t.sin(),
                0.3 * t.cos(),
                -0.2,
                0.05,
                0.0,
                0.1,
                if k > 15 { 1.0 } else { -1.0 },
            ])
        })
        .collect();
    let run = || {
        let mut env = env("lift");
        env.reset(7).unwrap();
        let mut states = vec![env.state()];
        for a in &actions {
            env.step(a).unwrap();
            states.push(env.state());
        }
        states
    };
    let (first, second) = (run(), run());
    assert_eq!(first.len(), second.len());
    for (k, (a, b)) in first.iter().zip(&second).enumerate() {
        assert!(
            a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "step {k} differs"
        );
    }
    // different seeds place the cube differently
    let mut other = env("lift");
    other.reset(8).unwrap();
    assert_ne!(other.state(), first[0]);
}

#[test]
fn the_state_round_trips_exactly_and_restores_the_observation() {
    let mut env = env("pick_place_can");
    env.reset(3).unwrap();
    for _ in 0..10 {
        env.step(&Action::Delta([0.2, -0.1, -0.3, 0.0, 0.0, 0.0, -1.0]))
            .unwrap();
    }
    let state = env.state();
    let eef = env.observations().world_from_gripper.translation;
    let object = env.observations().object.clone();
    for _ in 0..10 {
        env.step(&Action::Delta([-0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 1.0]))
            .unwrap();
    }
    assert!((env.observations().world_from_gripper.translation - eef).norm() > 0.01);
    env.set_state(&state).unwrap();
    let restored = env.state();
    assert!(
        state
            .iter()
            .zip(&restored)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert!((env.observations().world_from_gripper.translation - eef).norm() < 1e-12);
    assert_eq!(env.observations().object, object);
    assert!(env.set_state(&state[..state.len() - 1]).is_err());
}

#[test]
fn bad_actions_are_refused_and_the_episode_goes_on() {
    let mut env = env("lift");
    let before = env.state();
    assert!(
        env.step(&Action::Delta([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
            .is_err()
    );
    assert!(
        env.step(&Action::Delta([
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            f64::INFINITY
        ]))
        .is_err()
    );
    let mut goal = env.world_from_gripper();
    goal.translation.x = f64::NAN;
    assert!(
        env.step(&Action::Absolute {
            world_from_gripper_goal: goal,
            gripper: 0.0
        })
        .is_err()
    );
    assert_eq!(env.state(), before, "a refused action changes nothing");
    // out-of-range delta actions are clipped like robosuite's, not refused
    let info = env
        .step(&Action::Delta([5.0, 0.0, 0.0, 0.0, 0.0, 0.0, -3.0]))
        .unwrap();
    assert!(!info.diverged);
    let moved = env.world_from_gripper().translation.x - before[0];
    assert!(moved.is_finite());
}

#[test]
fn absolute_actions_track_a_world_goal() {
    let mut env = env("lift");
    let start = env.world_from_gripper();
    let mut goal = start;
    goal.translation += ds4d::spatial::Vector3::new(0.05, -0.04, -0.06);
    for _ in 0..40 {
        env.step(&Action::Absolute {
            world_from_gripper_goal: goal,
            gripper: -1.0,
        })
        .unwrap();
    }
    let error = (env.world_from_gripper().translation - goal.translation).norm();
    assert!(error < 0.003, "absolute goal tracked to {error} m");
    assert!(
        env.last_action_abs()[..3]
            .iter()
            .zip(goal.translation.iter())
            .all(|(a, b)| (a - b).abs() < 1e-12)
    );
}
