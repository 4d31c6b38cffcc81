//! The shipped task files: they load, their numbers are robosuite's (shared/spec/tasks.md),
//! success / reward / observation evaluate to hand-computed values, placement is seeded and
//! respects its ranges, and malformed files are refused with file, field and reason.

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};

use ds4d::spatial::{Se3, Vector3, rotation_about_axis};
use ds4d::tasks::*;

const EPS: f64 = 1e-12;

fn builtin_source(name: &str) -> &'static str {
    builtin_tasks()
        .iter()
        .find(|t| t.name == name)
        .map(|t| t.source)
        .unwrap_or_else(|| panic!("no builtin {name}"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---------------------------------------------------------------- a scene for the tests

/// A scene answering from plain maps: poses, contacts, grasps, joint angles.
struct TestScene {
    poses: HashMap<BodyId, Se3>,
    gripper: Se3,
    contacts: Vec<(BodyId, BodyId)>,
    grasped: Vec<BodyId>,
    joints: HashMap<JointId, f64>,
}

impl TestScene {
    fn new() -> Self {
        Self {
            poses: HashMap::new(),
            gripper: Se3::from_translation(Vector3::new(0.0, 0.0, 1.2)),
            contacts: Vec::new(),
            grasped: Vec::new(),
            joints: HashMap::new(),
        }
    }

    fn at(mut self, spec: &TaskSpec, body: &str, x: f64, y: f64, z: f64) -> Self {
        let id = spec.body_id(body).unwrap();
        self.poses
            .insert(id, Se3::from_translation(Vector3::new(x, y, z)));
        self
    }

    fn gripper_at(mut self, x: f64, y: f64, z: f64) -> Self {
        self.gripper = Se3::from_translation(Vector3::new(x, y, z));
        self
    }

    fn grasping(mut self, spec: &TaskSpec, body: &str) -> Self {
        self.grasped.push(spec.body_id(body).unwrap());
        self
    }

    fn touching(mut self, spec: &TaskSpec, a: &str, b: &str) -> Self {
        self.contacts
            .push((spec.body_id(a).unwrap(), spec.body_id(b).unwrap()));
        self
    }

    fn joint(mut self, spec: &TaskSpec, joint: &str, q: f64) -> Self {
        self.joints.insert(spec.joint_id(joint).unwrap(), q);
        self
    }
}

impl TaskScene for TestScene {
    fn world_from_body(&self, body: BodyId) -> Se3 {
        self.poses.get(&body).copied().unwrap_or_default()
    }
    fn world_from_gripper(&self) -> Se3 {
        self.gripper
    }
    fn in_contact(&self, a: BodyId, b: BodyId) -> bool {
        self.contacts
            .iter()
            .any(|&(p, q)| (p, q) == (a, b) || (q, p) == (a, b))
    }
    fn is_grasped(&self, body: BodyId) -> bool {
        self.grasped.contains(&body)
    }
    fn joint_position_rad(&self, joint: JointId) -> f64 {
        self.joints.get(&joint).copied().unwrap_or(0.0)
    }
}

// ---------------------------------------------------------------- the shipped files

#[test]
fn every_shipped_file_loads_from_the_binary_and_from_disk() {
    let names: Vec<&str> = builtin_tasks().iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        [
            "lift",
            "stack",
            "pick_place_can",
            "nut_assembly_square",
            "nut_assembly_round",
            "door"
        ]
    );
    for t in builtin_tasks() {
        let embedded = load_builtin(t.name).unwrap();
        let path = format!("{}/{}", env!("CARGO_MANIFEST_DIR"), t.path);
        let on_disk = load_task(&path).unwrap();
        assert_eq!(embedded.name, t.name);
        assert_eq!(on_disk.name, t.name);
        assert_eq!(embedded.source, t.path);
        assert_eq!(on_disk.source, path);
        assert_eq!(embedded.horizon_steps, 1000, "{}", t.name);
        assert_eq!(embedded.success_hold_steps, 10, "{}", t.name);
        for camera in ["agentview", "frontview", "birdview", "robot0_eye_in_hand"] {
            let c = embedded.camera(camera).unwrap();
            let norm: f64 = c.quat_wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(close(norm, 1.0, 1e-12), "{} {camera}", t.name);
        }
        let hand = embedded.camera("robot0_eye_in_hand").unwrap();
        assert_eq!(hand.attached_to, "panda_hand");
        assert_eq!(hand.fovy_deg, 75.0);
        assert_eq!(hand.pos_m, Vector3::new(0.05, 0.0, 0.0));
        assert_eq!(embedded.camera("agentview").unwrap().fovy_deg, 45.0);
        // robosuite 1.5.2's compiled cam_pos / cam_quat: robot0_robotview on the robot's base
        // in every task, sideview in the table arenas (the bins arena has none)
        let robotview = embedded.camera("robot0_robotview").unwrap();
        assert_eq!(robotview.attached_to, "panda_link0");
        assert_eq!(robotview.pos_m, Vector3::new(1.0, 0.0, 0.4));
        assert_eq!(robotview.fovy_deg, 45.0);
        match embedded.camera("sideview") {
            Some(side) => {
                assert_eq!(side.attached_to, "world");
                assert_eq!(side.pos_m, Vector3::new(-0.056518, 1.276122, 1.487957));
                assert_eq!(side.fovy_deg, 45.0);
            }
            None => assert_eq!(t.name, "pick_place_can"),
        }
    }
    let err = load_builtin("juggle").unwrap_err();
    assert!(
        err.to_string()
            .contains("no task `juggle`: not a built-in task"),
        "{err}"
    );
}

#[test]
fn lift_numbers_are_robosuites() {
    let spec = load_builtin("lift").unwrap();
    let table = spec.table.as_ref().unwrap();
    assert_eq!(table.top_height_m(), 0.8);
    assert_eq!(table.full_size_m, Vector3::new(0.8, 0.8, 0.05));
    assert_eq!(table.friction, 1.0);
    // robot base: x = -0.16 - table_length / 2
    let base = spec.robot.world_from_base.translation;
    assert!(close(base.x, -0.16 - 0.8 / 2.0, EPS) && base.y == 0.0 && base.z == 0.912);

    let cube = spec.object("cube").unwrap();
    assert_eq!(cube.mass, MassSpec::DensityKgM3(1000.0));
    assert_eq!(
        cube.geoms[0].min,
        Shape::Box {
            half_size_m: Vector3::new(0.020, 0.020, 0.020)
        }
    );
    assert_eq!(
        cube.geoms[0].max,
        Shape::Box {
            half_size_m: Vector3::new(0.022, 0.022, 0.022)
        }
    );
    let p = &cube.placement;
    assert_eq!((p.x_range_m, p.y_range_m), ([-0.03, 0.03], [-0.03, 0.03]));
    assert_eq!(p.z_rotation_rad, [0.0, 2.0 * PI]);
    assert_eq!(p.z_offset_m, 0.01);
    assert_eq!(p.reference_m, Vector3::new(0.0, 0.0, 0.8));

    // success: cube z > table top + 0.04
    let cube_id = spec.body_id("cube").unwrap();
    match &spec.success {
        Predicate::HeightAbove { body, z_m } => {
            assert_eq!(*body, cube_id);
            assert!(close(*z_m, 0.84, EPS));
        }
        other => panic!("lift success is {other:?}"),
    }
    assert_eq!(spec.reward.success_reward, 2.25);
    assert_eq!(spec.reward.normaliser, 2.25);
    assert_eq!(spec.object_observation_size(), 10);
    let agentview = spec.camera("agentview").unwrap();
    assert_eq!(agentview.pos_m, Vector3::new(0.5, 0.0, 1.35));
}

#[test]
fn stack_numbers_are_robosuites() {
    let spec = load_builtin("stack").unwrap();
    assert_eq!(spec.table.as_ref().unwrap().top_height_m(), 0.8);
    let a = spec.object("cubeA").unwrap();
    let b = spec.object("cubeB").unwrap();
    assert_eq!(
        a.geoms[0].max,
        Shape::Box {
            half_size_m: Vector3::new(0.02, 0.02, 0.02)
        }
    );
    assert_eq!(
        b.geoms[0].max,
        Shape::Box {
            half_size_m: Vector3::new(0.025, 0.025, 0.025)
        }
    );
    assert!(a.geoms[0].is_fixed() && b.geoms[0].is_fixed());
    for o in [a, b] {
        assert_eq!(o.placement.x_range_m, [-0.08, 0.08]);
        assert_eq!(o.placement.y_range_m, [-0.08, 0.08]);
        assert_eq!(o.placement.z_offset_m, 0.01);
        assert!(o.placement.avoid_overlap);
    }
    assert_eq!(spec.reward.normaliser, 2.0);
    assert_eq!(spec.reward.combine, Combine::Max);
    assert_eq!(spec.reward.stages.len(), 3);
    assert_eq!(spec.object_observation_size(), 23);
}

#[test]
fn pick_place_can_numbers_are_robosuites() {
    let spec = load_builtin("pick_place_can").unwrap();
    assert!(spec.table.is_none(), "the bins arena has no table");
    let bin1 = spec.fixture("bin1").unwrap();
    let bin2 = spec.fixture("bin2").unwrap();
    assert_eq!(
        bin1.world_from_fixture.translation,
        Vector3::new(0.1, -0.25, 0.8)
    );
    assert_eq!(
        bin2.world_from_fixture.translation,
        Vector3::new(0.1, 0.28, 0.8)
    );
    assert_eq!(
        bin1.geoms[0].shape,
        Shape::Box {
            half_size_m: Vector3::new(0.2, 0.25, 0.02)
        }
    );
    assert_eq!(
        bin1.geoms[1].shape,
        Shape::Box {
            half_size_m: Vector3::new(0.21, 0.01, 0.05)
        }
    );
    assert_eq!(
        bin1.geoms[3].shape,
        Shape::Box {
            half_size_m: Vector3::new(0.01, 0.25, 0.05)
        }
    );
    assert_eq!(bin1.geoms.len(), 5);
    assert_eq!(bin2.geoms.len(), 7, "bin2 is split into four compartments");
    assert_eq!(
        spec.robot.world_from_base.translation,
        Vector3::new(-0.5, -0.1, 0.912)
    );

    let can = spec.object("can").unwrap();
    // robosuite 1.5.2's compiled can: 0.0160 kg, radius 0.0251, z -0.0403 .. +0.0397
    assert_eq!(can.mass, MassSpec::MassKg(0.016));
    assert_eq!(
        can.geoms[0].max,
        Shape::Cylinder {
            radius_m: 0.0251,
            half_height_m: 0.04
        }
    );
    assert_eq!(can.friction, 0.95);
    // robosuite's free-joint damping on the can
    assert_eq!(can.linear_damping_n_s_per_m, 0.0005);
    assert_eq!(can.angular_damping_n_m_s_per_rad, 0.0005);
    assert_eq!(can.horizontal_radius_m, Some(0.025));
    assert!(can.placement.keep_inside);
    assert_eq!(can.placement.x_range_m, [-0.145, 0.145]);
    assert_eq!(can.placement.y_range_m, [-0.195, 0.195]);
    let layout = sample_layout(&spec, 0).unwrap();
    let placed = layout.object("can").unwrap();
    assert!(close(placed.bottom_offset_m, -0.0403, EPS));
    assert!(close(placed.top_offset_m, 0.0397, EPS));
    // at rest on bin1's floor (top 0.82) its origin is at robosuite's 0.860
    assert!(close(placed.world_from_object.translation.z, 0.8603, EPS));
    assert!(close(placed.mass_kg, 0.016, EPS));

    // the target compartment: x in [0.1, 0.295], y in [0.28, 0.525], z in [0.8, 0.9]
    let Predicate::All(parts) = &spec.success else {
        panic!("can success is not all[...]");
    };
    match &parts[0] {
        Predicate::InBox { min_m, max_m, .. } => {
            assert_eq!(*min_m, Vector3::new(0.1, 0.28, 0.8));
            assert_eq!(*max_m, Vector3::new(0.295, 0.525, 0.9));
        }
        other => panic!("{other:?}"),
    }
    match &parts[1] {
        Predicate::GripperFarFrom { distance_m, .. } => {
            // robosuite: 1 - tanh(10 d) < 0.6
            assert!(close(*distance_m, 0.4f64.atanh() / 10.0, 1e-7));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        spec.camera("agentview").unwrap().pos_m,
        Vector3::new(1.0, 0.0, 1.75)
    );
    assert_eq!(spec.object_observation_size(), 14);
}

#[test]
fn nut_assembly_numbers_are_robosuites() {
    for (task, nut, peg, y_range) in [
        (
            "nut_assembly_square",
            "square_nut",
            "peg_square",
            [0.11, 0.225],
        ),
        (
            "nut_assembly_round",
            "round_nut",
            "peg_round",
            [-0.225, -0.11],
        ),
    ] {
        let spec = load_builtin(task).unwrap();
        assert_eq!(spec.table.as_ref().unwrap().top_height_m(), 0.82, "{task}");
        let square = spec.fixture("peg_square").unwrap();
        let round = spec.fixture("peg_round").unwrap();
        assert_eq!(
            square.world_from_fixture.translation,
            Vector3::new(0.23, 0.1, 0.85)
        );
        assert_eq!(
            round.world_from_fixture.translation,
            Vector3::new(0.23, -0.1, 0.85)
        );
        assert_eq!(
            square.geoms[0].shape,
            Shape::Box {
                half_size_m: Vector3::new(0.016, 0.016, 0.1)
            }
        );
        assert_eq!(
            round.geoms[0].shape,
            Shape::Cylinder {
                radius_m: 0.02,
                half_height_m: 0.1
            }
        );
        let n = spec.object(nut).unwrap();
        assert_eq!(n.mass, MassSpec::DensityKgM3(100.0));
        assert_eq!(n.friction, 0.95);
        assert_eq!(n.placement.x_range_m, [-0.115, -0.11]);
        assert_eq!(n.placement.y_range_m, y_range);
        assert_eq!(n.placement.z_offset_m, 0.02);
        // on-peg box: +-0.03 about the peg axis
        let Predicate::All(parts) = &spec.success else {
            panic!("{task}")
        };
        match &parts[0] {
            Predicate::InBox { min_m, max_m, .. } => {
                let axis = spec.fixture(peg).unwrap().world_from_fixture.translation;
                assert!(close(min_m.x, axis.x - 0.03, EPS) && close(max_m.y, axis.y + 0.03, EPS));
            }
            other => panic!("{other:?}"),
        }
        match &parts[1] {
            Predicate::HeightBelow { z_m, .. } => assert!(close(*z_m, 0.87, EPS)),
            other => panic!("{other:?}"),
        }
        assert_eq!(spec.object_observation_size(), 14);
    }
    let spec = load_builtin("nut_assembly_square").unwrap();
    let nut = spec.object("square_nut").unwrap();
    assert_eq!(nut.geoms.len(), 5);
    assert_eq!(
        nut.geoms[0].min,
        Shape::Box {
            half_size_m: Vector3::new(0.0105, 0.04375, 0.01)
        }
    );
    assert_eq!(
        nut.geoms[0].body_from_geom.translation,
        Vector3::new(-0.03325, 0.0, 0.0)
    );
    assert_eq!(
        nut.geoms[4].min,
        Shape::Box {
            half_size_m: Vector3::new(0.02525, 0.015875, 0.01)
        }
    );
    assert_eq!(nut.geoms[4].body_from_geom.translation.x, 0.054);
    let round = load_builtin("nut_assembly_round").unwrap();
    let ring = &round.object("round_nut").unwrap().geoms;
    assert_eq!(ring.len(), 9);
    for g in &ring[..8] {
        let c = g.body_from_geom.translation;
        assert!(close((c.x * c.x + c.y * c.y).sqrt(), 0.04245, 3e-5));
    }
}

#[test]
fn door_numbers_are_robosuites() {
    let spec = load_builtin("door").unwrap();
    let table = spec.table.as_ref().unwrap();
    assert_eq!(table.full_size_m, Vector3::new(0.8, 0.3, 0.05));
    assert_eq!(table.top_center_m, Vector3::new(-0.2, -0.35, 0.8));
    let door = spec.object("door").unwrap();
    assert_eq!(door.base, BaseKind::Fixed);
    assert_eq!(door.placement.x_range_m, [0.07, 0.09]);
    assert_eq!(door.placement.y_range_m, [-0.01, 0.01]);
    assert!(close(
        door.placement.z_rotation_rad[0],
        -FRAC_PI_2 - 0.25,
        EPS
    ));
    assert!(close(door.placement.z_rotation_rad[1], -FRAC_PI_2, EPS));
    let hinge = &door.links[0].hinge;
    assert_eq!(hinge.name, "door_hinge");
    assert_eq!((hinge.lower_rad, hinge.upper_rad), (0.0, 0.4));
    assert_eq!(door.links[0].mass_kg, 2.43455);
    assert_eq!(
        door.links[0].geoms[0].shape,
        Shape::Box {
            half_size_m: Vector3::new(0.22, 0.02, 0.29)
        }
    );
    let latch = &door.links[1].hinge;
    assert_eq!((latch.lower_rad, latch.upper_rad), (-1.57, 1.57));
    assert_eq!(latch.stiffness_n_m_per_rad, 1.0);
    assert_eq!(latch.axis, Vector3::new(0.0, 1.0, 0.0));
    assert_eq!(
        door.links[1].geoms[1].shape,
        Shape::Box {
            half_size_m: Vector3::new(0.075, 0.015, 0.02)
        }
    );
    match &spec.success {
        Predicate::JointAbove { joint, angle_rad } => {
            assert_eq!(*joint, spec.joint_id("door_hinge").unwrap());
            assert_eq!(*angle_rad, 0.3);
        }
        other => panic!("{other:?}"),
    }
    let agentview = spec.camera("agentview").unwrap();
    assert!(close(agentview.pos_m.x, 0.5986, 1e-4) && close(agentview.pos_m.z, 1.5904, 1e-4));
    assert!(
        close(agentview.quat_wxyz[0], 0.638, 1e-3) && close(agentview.quat_wxyz[1], 0.3048, 1e-4)
    );
    assert_eq!(spec.object_observation_size(), 14);
    // the posts stand on the table: origin 0.3 above the top
    let placed = sample_layout(&spec, 5).unwrap();
    assert!(close(
        placed.objects[0].world_from_object.translation.z,
        1.1,
        EPS
    ));
}

// ---------------------------------------------------------------- success and reward

#[test]
fn lift_reward_matches_hand_computation() {
    let spec = load_builtin("lift").unwrap();
    // cube resting, gripper 0.05 m straight above it
    let scene = TestScene::new()
        .at(&spec, "cube", 0.0, 0.0, 0.821)
        .gripper_at(0.0, 0.0, 0.871);
    assert!(!spec.is_success(&scene));
    let shaped = spec.reward(&scene, RewardShaping::Shaped, 1.0);
    assert!(
        close(shaped, (1.0 - 0.5f64.tanh()) / 2.25, 1e-12),
        "{shaped}"
    );
    assert!(close(shaped, 0.239059041217, 1e-11));
    assert_eq!(spec.reward(&scene, RewardShaping::Sparse, 1.0), 0.0);
    let stages = spec.stage_values(&scene);
    assert_eq!(stages.as_slice().len(), 2);
    assert!(close(stages.as_slice()[0], 1.0 - 0.5f64.tanh(), 1e-12));

    // grasped adds 0.25 before the / 2.25
    let scene = scene.grasping(&spec, "cube");
    let shaped = spec.reward(&scene, RewardShaping::Shaped, 1.0);
    assert!(close(shaped, (1.0 - 0.5f64.tanh() + 0.25) / 2.25, 1e-12));

    // lifted: success, reward = reward_scale in both modes
    let lifted = TestScene::new()
        .at(&spec, "cube", 0.0, 0.0, 0.8401)
        .gripper_at(0.0, 0.0, 0.8401);
    assert!(spec.is_success(&lifted));
    assert_eq!(spec.reward(&lifted, RewardShaping::Sparse, 1.0), 1.0);
    assert_eq!(spec.reward(&lifted, RewardShaping::Shaped, 2.0), 2.0);
    let not_yet = TestScene::new().at(&spec, "cube", 0.0, 0.0, 0.8399);
    assert!(!spec.is_success(&not_yet));
}

#[test]
fn stack_reward_is_the_max_of_its_stages() {
    let spec = load_builtin("stack").unwrap();
    // A lifted 0.05 above the table, held, 0.1 m beside B
    let scene = TestScene::new()
        .at(&spec, "cubeA", 0.0, 0.0, 0.85)
        .at(&spec, "cubeB", 0.1, 0.0, 0.825)
        .gripper_at(0.0, 0.0, 0.85)
        .grasping(&spec, "cubeA");
    let stages = spec.stage_values(&scene);
    let [reach, lift, stack] = stages.as_slice() else {
        panic!()
    };
    assert!(close(*reach, 0.25 + 0.25, 1e-12));
    assert!(close(*lift, 1.0 + 0.5 * (1.0 - 0.1f64.tanh()), 1e-12));
    assert_eq!(*stack, 0.0);
    assert!(!spec.is_success(&scene));
    let r = spec.reward(&scene, RewardShaping::Shaped, 1.0);
    assert!(close(r, (1.0 + 0.5 * (1.0 - 0.1f64.tanh())) / 2.0, 1e-12));
    assert!(close(r, 0.725083, 1e-6));

    // released on top of B: success -> 1
    let stacked = TestScene::new()
        .at(&spec, "cubeA", 0.1, 0.0, 0.87)
        .at(&spec, "cubeB", 0.1, 0.0, 0.825)
        .gripper_at(0.1, 0.0, 1.0)
        .touching(&spec, "cubeB", "cubeA");
    assert!(spec.is_success(&stacked));
    assert_eq!(spec.reward(&stacked, RewardShaping::Shaped, 1.0), 1.0);
    assert_eq!(spec.stage_values(&stacked).as_slice()[2], 2.0);
    // still held: not a success
    let held = stacked.grasping(&spec, "cubeA");
    assert!(!spec.is_success(&held));
}

#[test]
fn pick_place_can_reward_and_success_match_hand_computation() {
    let spec = load_builtin("pick_place_can").unwrap();
    // grasped 0.1 above bin1's floor centre
    let scene = TestScene::new()
        .at(&spec, "can", 0.1, -0.25, 0.9)
        .gripper_at(0.1, -0.25, 0.9)
        .grasping(&spec, "can");
    let lift = 0.35 + 0.15 * (1.0 - (15.0f64 * (0.8 + 0.25 - 0.9)).tanh());
    let d_xy = ((0.1975f64 - 0.1).powi(2) + (0.4025f64 + 0.25).powi(2)).sqrt();
    let hover = lift + 0.2 * (1.0 - (10.0 * d_xy).tanh());
    let stages = spec.stage_values(&scene);
    let expected = [0.1, 0.35, lift, hover];
    for (got, want) in stages.as_slice().iter().zip(expected) {
        assert!(
            close(*got, want, 1e-12),
            "{:?} vs {expected:?}",
            stages.as_slice()
        );
    }
    assert!(close(lift, 0.353296, 1e-6));
    assert!(close(
        spec.reward(&scene, RewardShaping::Shaped, 1.0),
        hover,
        1e-12
    ));

    // above the compartment, still held: hover = 0.5 + 0.2 (1 - tanh(10 * 0.01))
    let above = TestScene::new()
        .at(&spec, "can", 0.1975, 0.3925, 1.0)
        .gripper_at(0.1975, 0.3925, 1.0)
        .grasping(&spec, "can");
    let hover = 0.5 + 0.2 * (1.0 - 0.1f64.tanh());
    assert!(close(spec.stage_values(&above).as_slice()[3], hover, 1e-12));
    assert!(close(
        spec.reward(&above, RewardShaping::Shaped, 1.0),
        hover,
        1e-12
    ));

    // dropped in the compartment, gripper 0.1 m away: success
    let placed = TestScene::new()
        .at(&spec, "can", 0.2, 0.4, 0.86)
        .gripper_at(0.2, 0.4, 0.96);
    assert!(spec.is_success(&placed));
    assert_eq!(spec.reward(&placed, RewardShaping::Sparse, 1.0), 1.0);
    // gripper still within 0.0424 m: not released
    let close_by = TestScene::new()
        .at(&spec, "can", 0.2, 0.4, 0.86)
        .gripper_at(0.2, 0.4, 0.90);
    assert!(!spec.is_success(&close_by));
    // the wrong compartment (x < 0.1)
    let wrong = TestScene::new()
        .at(&spec, "can", 0.05, 0.4, 0.86)
        .gripper_at(0.2, 0.4, 1.2);
    assert!(!spec.is_success(&wrong));
}

#[test]
fn nut_assembly_success_and_hover_match_hand_computation() {
    let spec = load_builtin("nut_assembly_square").unwrap();
    let on_peg = TestScene::new()
        .at(&spec, "square_nut", 0.24, 0.08, 0.83)
        .gripper_at(0.0, 0.0, 1.1);
    assert!(spec.is_success(&on_peg));
    let beside = TestScene::new()
        .at(&spec, "square_nut", 0.265, 0.1, 0.83)
        .gripper_at(0.0, 0.0, 1.1);
    assert!(!spec.is_success(&beside), "dx = 0.035 is off the peg");
    let high = TestScene::new()
        .at(&spec, "square_nut", 0.23, 0.1, 0.875)
        .gripper_at(0.0, 0.0, 1.1);
    assert!(!spec.is_success(&high), "z >= table + 0.05");

    // held right above the peg at the lift target (table body centre 0.795 + 0.2)
    let hovering = TestScene::new()
        .at(&spec, "square_nut", 0.23, 0.1, 0.995)
        .gripper_at(0.284, 0.1, 0.995)
        .grasping(&spec, "square_nut");
    let stages = spec.stage_values(&hovering);
    let s = stages.as_slice();
    assert!(close(s[0], 0.1, 1e-12), "gripper on the handle site: {s:?}");
    assert!(close(s[2], 0.5, 1e-12));
    assert!(close(s[3], 0.7, 1e-12));
    assert!(close(
        spec.reward(&hovering, RewardShaping::Shaped, 1.0),
        0.7,
        1e-12
    ));
}

#[test]
fn door_reward_matches_hand_computation() {
    let spec = load_builtin("door").unwrap();
    // latch frame at the origin: the handle site is at (0.125, -0.1, 0)
    let scene = TestScene::new()
        .at(&spec, "door_latch", 0.0, 0.0, 1.0)
        .gripper_at(0.125, -0.1, 1.05)
        .joint(&spec, "door_latch_joint", PI / 4.0);
    let r = spec.reward(&scene, RewardShaping::Shaped, 1.0);
    assert!(close(r, 0.25 * (1.0 - 0.5f64.tanh()) + 0.125, 1e-12), "{r}");
    // turned past pi / 2 the rotate term saturates at 0.25
    let turned = TestScene::new()
        .at(&spec, "door_latch", 0.0, 0.0, 1.0)
        .gripper_at(0.125, -0.1, 1.05)
        .joint(&spec, "door_latch_joint", -2.0);
    let r = spec.reward(&turned, RewardShaping::Shaped, 1.0);
    assert!(close(r, 0.25 * (1.0 - 0.5f64.tanh()) + 0.25, 1e-12));
    assert_eq!(spec.reward(&turned, RewardShaping::Sparse, 1.0), 0.0);
    let open = turned.joint(&spec, "door_hinge", 0.31);
    assert!(spec.is_success(&open));
    assert_eq!(spec.reward(&open, RewardShaping::Shaped, 1.0), 1.0);
}

#[test]
fn success_must_hold_for_ten_consecutive_steps() {
    let spec = load_builtin("lift").unwrap();
    let mut tracker = SuccessTracker::new(&spec);
    for _ in 0..9 {
        assert!(!tracker.update(true));
    }
    assert!(!tracker.update(false), "a miss resets the streak");
    for step in 1..=10 {
        assert_eq!(tracker.update(true), step == 10);
    }
    assert_eq!(tracker.streak(), 10);
}

// ---------------------------------------------------------------- observations

#[test]
fn object_observations_match_robosuites_layout() {
    // Lift: cube_pos, cube_quat (x, y, z, w), eef - cube
    let spec = load_builtin("lift").unwrap();
    let mut scene = TestScene::new().gripper_at(0.01, 0.02, 0.9);
    let theta: f64 = 0.7;
    scene.poses.insert(
        spec.body_id("cube").unwrap(),
        Se3::new(
            rotation_about_axis(&Vector3::z(), theta),
            Vector3::new(0.01, -0.02, 0.821),
        ),
    );
    let mut obs = Vec::new();
    spec.object_observation(&scene, &mut obs);
    let expected = [
        0.01,
        -0.02,
        0.821,
        0.0,
        0.0,
        (theta / 2.0).sin(),
        (theta / 2.0).cos(),
        0.0,
        0.04,
        0.9 - 0.821,
    ];
    assert_eq!(obs.len(), 10);
    for (g, e) in obs.iter().zip(expected) {
        assert!(close(*g, e, 1e-12), "{obs:?}");
    }

    // Can: pose in the gripper frame; gripper turned +90 degrees about z
    let spec = load_builtin("pick_place_can").unwrap();
    let mut scene = TestScene::new().at(&spec, "can", 0.1, 0.1, 0.9);
    scene.gripper = Se3::new(
        rotation_about_axis(&Vector3::z(), FRAC_PI_2),
        Vector3::new(0.1, 0.0, 1.0),
    );
    spec.object_observation(&scene, &mut obs);
    let h = 0.5f64.sqrt();
    let expected = [
        0.1, 0.1, 0.9, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0, -0.1, 0.0, 0.0, -h, h,
    ];
    assert_eq!(obs.len(), 14);
    for (g, e) in obs.iter().zip(expected) {
        assert!(close(*g, e, 1e-12), "{obs:?}");
    }

    // Stack: B - A at the end; Door: joint angles at the end
    let spec = load_builtin("stack").unwrap();
    let scene = TestScene::new()
        .at(&spec, "cubeA", 0.0, 0.0, 0.82)
        .at(&spec, "cubeB", 0.05, 0.0, 0.825)
        .gripper_at(0.0, 0.0, 1.0);
    spec.object_observation(&scene, &mut obs);
    assert_eq!(obs.len(), 23);
    assert!(close(obs[14], 0.0, EPS) && close(obs[16], 0.82 - 1.0, EPS));
    assert!(close(obs[20], 0.05, EPS) && close(obs[22], 0.005, 1e-12));

    let spec = load_builtin("door").unwrap();
    let scene = TestScene::new()
        .at(&spec, "door_latch", 0.0, 0.0, 1.0)
        .at(&spec, "door_panel", -0.1, -0.3, 1.1)
        .gripper_at(0.0, 0.0, 1.0)
        .joint(&spec, "door_hinge", 0.2)
        .joint(&spec, "door_latch_joint", -0.5);
    spec.object_observation(&scene, &mut obs);
    assert_eq!(obs.len(), 14);
    assert_eq!(&obs[0..3], &[-0.1, -0.3, 1.1]);
    assert!(close(obs[3], 0.125, EPS) && close(obs[4], -0.1, EPS));
    assert_eq!(&obs[12..], &[0.2, -0.5]);
}

// ---------------------------------------------------------------- placement

#[test]
fn placement_is_deterministic_per_seed() {
    for t in builtin_tasks() {
        let spec = load_builtin(t.name).unwrap();
        let a = sample_layout(&spec, 42).unwrap();
        let b = sample_layout(&spec, 42).unwrap();
        assert_eq!(a, b, "{}", t.name);
        let c = sample_layout(&spec, 43).unwrap();
        assert_ne!(
            a.objects[0].world_from_object, c.objects[0].world_from_object,
            "{}",
            t.name
        );
    }
    // pinned values: the documented generator must not drift between versions
    let spec = load_builtin("lift").unwrap();
    let first = sample_layout(&spec, 0).unwrap();
    let second = sample_layout(&spec, 0).unwrap();
    assert_eq!(first.objects[0].geoms, second.objects[0].geoms);
    let mut source = UniformSource::new(0);
    let hx = source.uniform(0.020, 0.022);
    let Shape::Box { half_size_m } = first.objects[0].geoms[0].shape else {
        panic!()
    };
    assert_eq!(half_size_m.x, hx, "sizes are the first draws");
}

#[test]
fn placement_respects_ranges_and_non_overlap_over_many_seeds() {
    for t in builtin_tasks() {
        let spec = load_builtin(t.name).unwrap();
        for seed in 0..400 {
            let layout = sample_layout(&spec, seed).unwrap();
            for (object, placed) in spec.objects.iter().zip(&layout.objects) {
                let p = &object.placement;
                let margin = if p.keep_inside {
                    placed.horizontal_radius_m
                } else {
                    0.0
                };
                let at = placed.world_from_object.translation;
                let dx = at.x - p.reference_m.x;
                let dy = at.y - p.reference_m.y;
                assert!(dx >= p.x_range_m[0] + margin - EPS && dx <= p.x_range_m[1] - margin + EPS);
                assert!(dy >= p.y_range_m[0] + margin - EPS && dy <= p.y_range_m[1] - margin + EPS);
                let z = p.reference_m.z + p.z_offset_m - placed.bottom_offset_m;
                assert!(close(at.z, z, EPS), "{} z", t.name);
                let r = placed.z_rotation_rad;
                assert!(r >= p.z_rotation_rad[0] && r <= p.z_rotation_rad[1]);
                // the pose's rotation is the quaternion's
                let q = placed.quat_wxyz();
                let from_q = ds4d::spatial::quaternion_wxyz_to_matrix(q);
                assert!((from_q - placed.world_from_object.rotation).norm() < 1e-12);
                // sampled sizes lie in their ranges
                for (range, geom) in object.geoms.iter().zip(&placed.geoms) {
                    if let (
                        Shape::Box { half_size_m: lo },
                        Shape::Box { half_size_m: hi },
                        Shape::Box { half_size_m: got },
                    ) = (range.min, range.max, geom.shape)
                    {
                        for i in 0..3 {
                            assert!(got[i] >= lo[i] && got[i] <= hi[i]);
                        }
                    }
                }
            }
            // no two horizontal circles meet
            for (i, a) in layout.objects.iter().enumerate() {
                for b in &layout.objects[i + 1..] {
                    let d = (a.world_from_object.translation - b.world_from_object.translation)
                        .xy()
                        .norm();
                    assert!(
                        d > a.horizontal_radius_m + b.horizontal_radius_m,
                        "{} seed {seed}",
                        t.name
                    );
                }
            }
        }
    }
    // the can's range shrinks by its 0.025 m radius: x in 0.1 +- 0.12, y in -0.25 +- 0.17
    let spec = load_builtin("pick_place_can").unwrap();
    let (mut x_min, mut x_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for seed in 0..2000 {
        let x = sample_layout(&spec, seed).unwrap().objects[0]
            .world_from_object
            .translation
            .x;
        x_min = x_min.min(x);
        x_max = x_max.max(x);
    }
    assert!(x_min >= 0.1 - 0.12 && x_max <= 0.1 + 0.12);
    assert!(
        x_min < 0.1 - 0.115 && x_max > 0.1 + 0.115,
        "the whole range is used"
    );
    // Lift's cube mass follows its sampled size at 1000 kg / m^3
    let lift = load_builtin("lift").unwrap();
    let cube = &sample_layout(&lift, 9).unwrap().objects[0];
    let Shape::Box { half_size_m } = cube.geoms[0].shape else {
        panic!()
    };
    assert!(close(
        cube.mass_kg,
        1000.0 * 8.0 * half_size_m.x * half_size_m.y * half_size_m.z,
        1e-15
    ));
}

#[test]
fn crowded_placement_is_an_error_not_a_hang() {
    // two 0.1 m cubes in a 1 cm square cannot avoid each other
    let text = builtin_source("stack")
        .replace(
            "half_size_m = [0.02, 0.02, 0.02]",
            "half_size_m = [0.1, 0.1, 0.1]",
        )
        .replace("x_range_m = [-0.08, 0.08]", "x_range_m = [0.0, 0.01]")
        .replace("y_range_m = [-0.08, 0.08]", "y_range_m = [0.0, 0.01]");
    let spec = parse_task(&text, "crowded.toml").unwrap();
    let err = sample_layout(&spec, 1).unwrap_err();
    assert_eq!(err.object, "cubeB");
    assert_eq!(err.attempts, MAX_PLACEMENT_ATTEMPTS);
}

// ---------------------------------------------------------------- malformed files

/// Applies a replacement to the Lift file (which must occur) and returns the error.
fn lift_with(from: &str, to: &str) -> TaskError {
    mutated("lift", from, to)
}

fn mutated(task: &str, from: &str, to: &str) -> TaskError {
    let source = builtin_source(task);
    assert!(source.contains(from), "`{from}` is not in {task}");
    let text = source.replacen(from, to, 1);
    parse_task(&text, "user/bad_task.toml").expect_err("the mutated file must be refused")
}

fn assert_refused(err: &TaskError, field: &str, problem: &str) {
    let shown = err.to_string();
    assert_eq!(err.file(), "user/bad_task.toml", "{shown}");
    assert_eq!(err.field(), field, "{shown}");
    assert!(shown.contains("user/bad_task.toml"), "{shown}");
    assert!(shown.contains(field), "{shown}");
    assert!(shown.contains(problem), "`{shown}` should say `{problem}`");
}

#[test]
fn malformed_files_name_the_file_the_field_and_the_problem() {
    let cases: Vec<(TaskError, &str, &str)> = vec![
        (
            lift_with(
                "friction = 1.0\nrgba = [1.0, 0.0, 0.0, 1.0]",
                "frictoin = 1.0\nrgba = [1.0, 0.0, 0.0, 1.0]",
            ),
            "objects[0].frictoin",
            "unknown field `frictoin`",
        ),
        (
            lift_with(
                "half_size_m = [0.020, 0.020, 0.020]",
                "half_size_m = [0.020, -0.020, 0.020]",
            ),
            "objects[0].geoms[0].half_size_m[1]",
            "must be positive, got -0.02",
        ),
        (
            lift_with(
                "half_size_max_m = [0.022, 0.022, 0.022]",
                "half_size_max_m = [0.018, 0.022, 0.022]",
            ),
            "objects[0].geoms[0].half_size_max_m[0]",
            "range min 0.02 is greater than max 0.018",
        ),
        (
            lift_with("x_range_m = [-0.03, 0.03]", "x_range_m = [0.03, -0.03]"),
            "objects[0].placement.x_range_m",
            "range min 0.03 is greater than max -0.03",
        ),
        (
            lift_with("x_range_m = [-0.03, 0.03]", "x_range_m = [0.35, 0.45]"),
            "objects[0].placement.x_range_m",
            "cannot fit the object on `table`",
        ),
        (
            mutated(
                "pick_place_can",
                "x_range_m = [-0.145, 0.145]",
                "x_range_m = [-0.02, 0.02]",
            ),
            "objects[0].placement.x_range_m",
            "keep_inside needs at least twice its horizontal radius",
        ),
        (
            lift_with(
                "[success.object_height_above]\nobject = \"cube\"",
                "[success.object_height_above]\nobject = \"ball\"",
            ),
            "success.object_height_above.object",
            "unknown body `ball`",
        ),
        (
            mutated(
                "stack",
                "{ not = { grasped = { object = \"cubeA\" } } },",
                "{ not = { grasped = { object = \"cubeC\" } } },",
            ),
            "success.all[1].not.grasped.object",
            "unknown body `cubeC`",
        ),
        (
            mutated(
                "stack",
                "{ not = { grasped = { object = \"cubeA\" } } },",
                "{ not = { grasped = { objekt = \"cubeA\" } } },",
            ),
            "success.all[1].not.grasped.objekt",
            "unknown field `objekt`",
        ),
        (
            lift_with(
                "quat_wxyz = [0.653, 0.271, 0.271, 0.653]",
                "quat_wxyz = [0.0, 0.0, 0.0, 0.0]",
            ),
            "cameras[0].quat_wxyz",
            "quaternion has zero norm",
        ),
        (
            mutated("stack", "name = \"cubeB\"", "name = \"cubeA\""),
            "objects[1].name",
            "duplicate name `cubeA`",
        ),
        (
            mutated(
                "pick_place_can",
                "{ weight = 1.0, stage = \"lift\"",
                "{ weight = 1.0, stage = \"hover\"",
            ),
            "reward.stages[3].terms[1].stage",
            "`hover` is not an earlier stage",
        ),
        (
            lift_with("object_size = 10", "object_size = 11"),
            "observation.object_size",
            "declared 11, but the components add up to 10",
        ),
        (
            mutated(
                "door",
                "joint = \"door_hinge\"\nangle_rad = 0.3",
                "joint = \"door_hinge_2\"\nangle_rad = 0.3",
            ),
            "success.joint_above.joint",
            "unknown joint `door_hinge_2`",
        ),
        (
            mutated(
                "nut_assembly_square",
                "{ weight = 0.35, when = { grasped = { object = \"square_nut\" } } }]",
                "{ weight = 0.35, when = { grasped = { object = \"peg_square\" } } }]",
            ),
            "reward.stages[1].terms[0].when.grasped.object",
            "is part of the arena",
        ),
        (
            lift_with(
                "density_kg_m3 = 1000.0",
                "density_kg_m3 = 1000.0\nmass_kg = 0.1",
            ),
            "objects[0].mass_kg",
            "not both",
        ),
        (
            lift_with(
                "friction = 1.0\nrgba = [1.0, 0.0, 0.0, 1.0]",
                "friction = nan\nrgba = [1.0, 0.0, 0.0, 1.0]",
            ),
            "objects[0].friction",
            "must be a finite number",
        ),
        (
            lift_with("horizon_steps = 1000", "horizon_steps = \"long\""),
            "task.horizon_steps",
            "invalid type: string \"long\"",
        ),
        (
            lift_with("success_hold_steps = 10", "success_hold_steps = 2000"),
            "task.success_hold_steps",
            "must lie in [1, horizon_steps = 1000]",
        ),
        (
            lift_with("base_pos_m = [-0.56, 0.0, 0.912]", ""),
            "robot",
            "missing field `base_pos_m`",
        ),
        (
            lift_with(
                "[success.object_height_above]",
                "[success.object_hieght_above]",
            ),
            "success",
            "unknown variant `object_hieght_above`",
        ),
        (
            mutated("door", "axis = [0.0, 1.0, 0.0]", "axis = [0.0, 0.0, 0.0]"),
            "objects[0].links[1].hinge.axis",
            "axis has zero length",
        ),
        (
            mutated("door", "range_rad = [0.0, 0.4]", "range_rad = [0.4, 0.0]"),
            "objects[0].links[0].hinge.range_rad",
            "range min 0.4 is greater than max 0",
        ),
        (
            mutated("door", "parent = \"door_panel\"", "parent = \"door_latch\""),
            "objects[0].links[1].parent",
            "must be the object `door` or one of its earlier links",
        ),
        (
            lift_with("fovy_deg = 75.0", "fovy_deg = 180.0"),
            "cameras[5].fovy_deg",
            "must lie in (0, 180) degrees",
        ),
        (
            mutated(
                "pick_place_can",
                "reference = \"bin1\"",
                "reference = \"bin3\"",
            ),
            "objects[0].placement.reference",
            "unknown placement surface `bin3`",
        ),
        (
            lift_with("kind = \"box\"", "kind = \"sphere\""),
            "objects[0].geoms[0].kind",
            "unknown variant `sphere`",
        ),
        (
            lift_with(
                "kind = \"box\"\nhalf_size_m",
                "kind = \"cylinder\"\nhalf_size_m",
            ),
            "objects[0].geoms[0].half_size_m",
            "not a cylinder dimension",
        ),
        (
            lift_with("rgba = [1.0, 0.0, 0.0, 1.0]", "rgba = [1.0, 0.0, 2.0, 1.0]"),
            "objects[0].rgba[2]",
            "colour components must lie in [0, 1]",
        ),
    ];
    assert_eq!(cases.len(), 29);
    for (err, field, problem) in &cases {
        assert_refused(err, field, problem);
    }

    // a syntax error names the file and its line
    let text = builtin_source("lift").replacen("[arena.table]", "[arena.table", 1);
    let err = parse_task(&text, "user/bad_task.toml").unwrap_err();
    let TaskError::Parse { line, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*line, Some(10), "{err}");
    assert!(
        err.to_string().starts_with("user/bad_task.toml:10: "),
        "{err}"
    );
}

#[test]
fn a_users_file_on_disk_is_loaded_and_its_errors_name_its_path() {
    let dir = std::env::temp_dir().join(format!("ds4d-task-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("my_lift.toml");
    std::fs::write(
        &good,
        builtin_source("lift").replace("name = \"lift\"", "name = \"my_lift\""),
    )
    .unwrap();
    assert_eq!(load_task(&good).unwrap().name, "my_lift");

    let bad = dir.join("broken.toml");
    std::fs::write(
        &bad,
        builtin_source("lift").replace("0.8, 0.8, 0.05", "0.8, 0.0, 0.05"),
    )
    .unwrap();
    let err = load_task(&bad).unwrap_err();
    assert_eq!(err.file(), bad.display().to_string());
    assert_eq!(err.field(), "arena.table.full_size_m[1]");

    let missing = dir.join("absent.toml");
    let err = load_task(&missing).unwrap_err();
    assert!(matches!(err, TaskError::Io { .. }));
    assert!(err.to_string().contains("absent.toml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Evaluates everything a simulator would call, to prove no input can make it panic.
fn exercise(spec: &TaskSpec) {
    if let Ok(layout) = sample_layout(spec, 3) {
        let mut scene = TestScene::new();
        for placed in &layout.objects {
            scene.poses.insert(placed.body, placed.world_from_object);
        }
        let _ = spec.is_success(&scene);
        let _ = spec.reward(&scene, RewardShaping::Shaped, 1.0);
        let mut obs = Vec::new();
        spec.object_observation(&scene, &mut obs);
        assert_eq!(obs.len(), spec.object_observation_size());
    }
}

#[test]
fn truncated_and_garbled_files_are_errors_not_panics() {
    let mut source = UniformSource::new(2024);
    let replacements = [
        "",
        "-1",
        "0",
        "nan",
        "inf",
        "1e400",
        "\"x\"",
        "[",
        "]",
        "{",
        "=",
        "\n",
        "[[objects]]",
        "cube",
        "gripper",
    ];
    let mut refused = 0;
    let mut total = 0;
    for t in builtin_tasks() {
        let text = t.source;
        // every truncation on a line boundary, and every 13th byte
        let cuts: Vec<usize> = text
            .char_indices()
            .filter(|(i, c)| *c == '\n' || i % 13 == 0)
            .map(|(i, _)| i)
            .collect();
        for cut in cuts {
            total += 1;
            match parse_task(&text[..cut], "cut.toml") {
                Ok(spec) => exercise(&spec),
                Err(e) => {
                    refused += 1;
                    assert_eq!(e.file(), "cut.toml");
                }
            }
        }
        // random token replacements (the files are ASCII, so any byte index is a boundary)
        assert!(text.is_ascii());
        for _ in 0..400 {
            let mut garbled = text.to_string();
            for _ in 0..3 {
                let at = (source.unit() * garbled.len() as f64) as usize;
                let len = (source.unit() * 6.0) as usize;
                let end = (at + len).min(garbled.len());
                let with = replacements[(source.unit() * replacements.len() as f64) as usize];
                garbled.replace_range(at..end, with);
            }
            total += 1;
            match parse_task(&garbled, "garbled.toml") {
                Ok(spec) => exercise(&spec),
                Err(e) => {
                    refused += 1;
                    assert_eq!(e.file(), "garbled.toml");
                    assert!(!e.to_string().is_empty());
                }
            }
        }
    }
    assert!(
        refused > total / 2,
        "most damaged files are refused ({refused} of {total})"
    );
}

#[test]
fn the_example_in_docs_task_format_loads_and_works() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/task-format.md"))
        .unwrap();
    let start = doc.find("```toml\n").expect("a toml example") + "```toml\n".len();
    let end = start + doc[start..].find("```").unwrap();
    let spec = parse_task(&doc[start..end], "docs/task-format.md").unwrap();
    assert_eq!(spec.name, "place_on_pad");
    assert_eq!(spec.object_observation_size(), 10);

    // on the pad and released: success; still held: the carry stage, 0.5 + 0.25 (1 - tanh(10 d_xy))
    let on_pad = TestScene::new()
        .at(&spec, "block", 0.12, 0.14, 0.822)
        .gripper_at(0.12, 0.14, 1.0);
    assert!(spec.is_success(&on_pad));
    let held = on_pad.grasping(&spec, "block");
    assert!(!spec.is_success(&held));
    let d_xy = (0.02f64 * 0.02 + 0.01 * 0.01).sqrt();
    let expected = 0.5 + 0.25 * (1.0 - (10.0 * d_xy).tanh());
    assert!(close(
        spec.reward(&held, RewardShaping::Shaped, 1.0),
        expected,
        1e-12
    ));

    for seed in 0..50 {
        let layout = sample_layout(&spec, seed).unwrap();
        let block = &layout.objects[0];
        let Shape::Box { half_size_m } = block.geoms[0].shape else {
            panic!()
        };
        assert!(half_size_m.x >= 0.02 && half_size_m.x <= 0.025 && half_size_m.z == 0.02);
        // bottom on the table top + 5 mm
        assert!(close(
            block.world_from_object.translation.z,
            0.8 + 0.005 + 0.02,
            EPS
        ));
    }
}
