//! The task objects: a nut made of boxes, a can, and a door on a hinge with a latch handle.

mod common;

use common::*;
use ds4d::model::JointKind;
use ds4d::sim::{
    ArticulatedLinkSpec, ArticulatedSpec, BodyId, Mass, Material, ObjectShape, Primitive, ShapePart,
};
use ds4d::spatial::{Inertia, Matrix3, Se3, Vector3, rotation_about_axis};

fn step_for(world: &mut ds4d::sim::World, steps: usize) {
    for _ in 0..steps {
        world.step().unwrap();
    }
}

#[test]
fn square_nut_of_boxes_and_a_can_come_to_rest_on_the_table() {
    let config = lift_config();
    let (_model, mut world, _cube) = lift_world(&config, [-0.3, 0.3]);
    // robosuite's square nut: four bars and a handle, density 100
    let bar = |x: f64, y: f64, half: [f64; 3]| ShapePart {
        object_from_part: Se3::from_translation(Vector3::new(x, y, 0.0)),
        primitive: Primitive::Box {
            half_extents_m: Vector3::new(half[0], half[1], half[2]),
        },
    };
    let nut_shape = ObjectShape {
        parts: vec![
            bar(0.03325, 0.0, [0.0105, 0.04375, 0.01]),
            bar(-0.03325, 0.0, [0.0105, 0.04375, 0.01]),
            bar(0.0, 0.03325, [0.03125, 0.0105, 0.01]),
            bar(0.0, -0.03325, [0.03125, 0.0105, 0.01]),
            bar(0.054, 0.0, [0.02525, 0.015875, 0.01]),
        ],
    };
    let yaw = Se3::from_rotation(rotation_about_axis(&Vector3::z(), 0.7));
    let nut = world
        .add_dynamic(
            "nut",
            &nut_shape,
            &(Se3::from_translation(Vector3::new(0.1, -0.1, TABLE_TOP_Z + 0.03)) * yaw),
            &Mass::DensityKgPerM3(100.0),
            &Material::with_friction(0.95),
        )
        .unwrap();
    let can = world
        .add_dynamic_cylinder(
            "can",
            0.033,
            0.05,
            &Se3::from_translation(Vector3::new(-0.1, 0.15, TABLE_TOP_Z + 0.05 + 0.005)),
            &Mass::DensityKgPerM3(100.0),
            0.95,
        )
        .unwrap();
    step_for(&mut world, 1000);
    let volume: f64 = 2.0 * 8.0 * 0.0105 * 0.04375 * 0.01
        + 2.0 * 8.0 * 0.03125 * 0.0105 * 0.01
        + 8.0 * 0.02525 * 0.015875 * 0.01;
    let nut_pose = world.object_pose(nut).unwrap();
    let can_pose = world.object_pose(can).unwrap();
    println!(
        "nut: {:.4} kg (expected {:.4}), rests at z {:.5}, yaw kept {:.4} rad; can: {:.4} kg, \
         rests at z {:.5}, tilt {:.2e} rad",
        world.object_mass_kg(nut).unwrap(),
        100.0 * volume,
        nut_pose.translation.z,
        nut_pose.rotation[(1, 0)].atan2(nut_pose.rotation[(0, 0)]),
        world.object_mass_kg(can).unwrap(),
        can_pose.translation.z,
        can_pose.rotation[(2, 2)].clamp(-1.0, 1.0).acos()
    );
    assert!((world.object_mass_kg(nut).unwrap() - 100.0 * volume).abs() < 1e-6);
    assert!((nut_pose.translation.z - (TABLE_TOP_Z + 0.01)).abs() < 0.2e-3);
    assert!(nut_pose.rotation[(2, 2)] > 0.9999);
    assert!((can_pose.translation.z - (TABLE_TOP_Z + 0.05)).abs() < 0.2e-3);
    assert!(can_pose.rotation[(2, 2)] > 0.9999);
    for object in [nut, can] {
        let velocity = world.object_velocity(object).unwrap();
        assert!(velocity.linear_world_mps.norm() < 1e-3);
        let table = table_of(&world, object);
        assert!(
            world
                .in_contact(BodyId::Object(object), BodyId::Object(table))
                .unwrap()
        );
    }
}

fn table_of(world: &ds4d::sim::World, object: ds4d::sim::ObjectHandle) -> ds4d::sim::ObjectHandle {
    world
        .touching(BodyId::Object(object))
        .unwrap()
        .into_iter()
        .find_map(|b| match b {
            BodyId::Object(h) if world.object_name(h).unwrap() == "table" => Some(h),
            _ => None,
        })
        .expect("resting on the table")
}

/// robosuite's Door: a frame of two posts, a 2.435 kg panel on a vertical hinge (range [0, 0.4],
/// damping 1, friction loss 1) and a handle on a sprung latch joint (range +-1.57, stiffness 1).
fn door() -> ArticulatedSpec {
    let post = |x: f64| ShapePart {
        object_from_part: Se3::from_translation(Vector3::new(x, 0.0, 0.0)),
        primitive: Primitive::Cylinder {
            radius_m: 0.03,
            half_height_m: 0.3,
        },
    };
    ArticulatedSpec {
        name: "door".into(),
        world_from_base: Se3::from_translation(Vector3::new(0.3, 0.0, TABLE_TOP_Z + 0.3)),
        base_shape: Some(ObjectShape {
            parts: vec![post(-0.26), post(0.26)],
        }),
        base_material: Material::default(),
        links: vec![
            ArticulatedLinkSpec {
                name: "panel".into(),
                parent: None,
                // the hinge runs up the left post; the panel spans +x from it
                parent_from_joint: Se3::from_translation(Vector3::new(-0.23, 0.0, 0.0)),
                kind: JointKind::Revolute,
                axis: Vector3::z(),
                lower: 0.0,
                upper: 0.4,
                damping: 1.0,
                friction_loss: 1.0,
                armature: 0.0,
                spring_stiffness: 0.0,
                spring_rest: 0.0,
                shape: ObjectShape {
                    parts: vec![ShapePart {
                        object_from_part: Se3::from_translation(Vector3::new(0.225, 0.0, 0.0)),
                        primitive: Primitive::Box {
                            half_extents_m: Vector3::new(0.22, 0.02, 0.29),
                        },
                    }],
                },
                mass: Mass::TotalKg(2.435),
                inertia: None,
                material: Material::default(),
            },
            ArticulatedLinkSpec {
                name: "handle".into(),
                parent: Some(0),
                parent_from_joint: Se3::from_translation(Vector3::new(0.36, -0.05, 0.0)),
                kind: JointKind::Revolute,
                axis: Vector3::y(),
                lower: -1.57,
                upper: 1.57,
                damping: 0.01,
                friction_loss: 0.0,
                armature: 0.0,
                spring_stiffness: 1.0,
                spring_rest: 0.0,
                shape: ObjectShape::cuboid(Vector3::new(0.075, 0.015, 0.02)),
                mass: Mass::DensityKgPerM3(1000.0),
                inertia: None,
                material: Material::default(),
            },
        ],
    }
}

#[test]
fn hinged_door_respects_limits_friction_spring_and_latch() {
    let config = lift_config();
    let (_model, mut world) = robot_world(&config);
    let door = world.add_articulated(&door()).unwrap();
    let panel = world.articulated_object(door, 1).unwrap();
    assert_eq!(world.object_name(panel).unwrap(), "door/panel");
    assert!((world.object_mass_kg(panel).unwrap() - 2.435).abs() < 1e-5);
    step_for(&mut world, 100);
    // gravity moves neither joint: the hinge is vertical, the handle sits on its spring's rest
    let q = world.articulated_q(door).unwrap();
    assert!(q[0].abs() < 1e-6 && q[1].abs() < 1e-3, "{q:?}");

    // flung open at 6 rad/s: stops at the 0.4 rad limit, and friction holds it there
    world
        .set_articulated_state(door, &[0.0, 0.0], &[6.0, 0.0])
        .unwrap();
    let mut widest: f64 = 0.0;
    for _ in 0..500 {
        world.step().unwrap();
        widest = widest.max(world.articulated_q(door).unwrap()[0]);
    }
    let q = world.articulated_q(door).unwrap();
    let qd = world.articulated_qd(door).unwrap();
    println!(
        "door flung open: widest {widest:.4} rad, then at {:.4} rad, {:.2e} rad/s",
        q[0], qd[0]
    );
    assert!(widest < 0.41 && q[0] > 0.35 && qd[0].abs() < 1e-3);

    // a slow push (0.3 rad/s) dies out under 1 N m of dry friction and damping 1
    world
        .set_articulated_state(door, &[0.1, 0.0], &[0.3, 0.0])
        .unwrap();
    step_for(&mut world, 500);
    let q = world.articulated_q(door).unwrap();
    println!(
        "slow push from 0.1 rad at 0.3 rad/s: stopped at {:.4} rad",
        q[0]
    );
    assert!(q[0] > 0.1 && q[0] < 0.2 && world.articulated_qd(door).unwrap()[0].abs() < 1e-3);

    // the handle's spring turns it back toward rest
    world
        .set_articulated_state(door, &[0.0, 1.0], &[0.0, 0.0])
        .unwrap();
    step_for(&mut world, 1500);
    let q = world.articulated_q(door).unwrap();
    println!("handle released at 1 rad: {:.4} rad after 3 s", q[1]);
    assert!(q[1].abs() < 0.2, "{q:?}");

    // a latch: while the hinge is limited to [0, 0], a push does not open the door
    world.set_articulated_limits(door, 0, 0.0, 0.0).unwrap();
    world
        .set_articulated_state(door, &[0.0, 0.0], &[2.0, 0.0])
        .unwrap();
    step_for(&mut world, 200);
    let latched = world.articulated_q(door).unwrap()[0];
    world.set_articulated_limits(door, 0, 0.0, 0.4).unwrap();
    world
        .set_articulated_state(door, &[0.0, 0.0], &[2.0, 0.0])
        .unwrap();
    step_for(&mut world, 200);
    let unlatched = world.articulated_q(door).unwrap()[0];
    println!("push at 2 rad/s: latched {latched:.4} rad, unlatched {unlatched:.4} rad");
    assert!(latched.abs() < 0.01 && unlatched > 0.1);
    // the limits survive a state restore (the world is rebuilt from its recipe)
    world.set_articulated_limits(door, 0, 0.0, 0.0).unwrap();
    let state = world.state();
    world.set_state(&state).unwrap();
    world
        .set_articulated_state(door, &[0.0, 0.0], &[2.0, 0.0])
        .unwrap();
    step_for(&mut world, 200);
    assert!(world.articulated_q(door).unwrap()[0].abs() < 0.01);
}

/// A link's inertia given outright replaces its geoms' uniform density: the sprung handle
/// swings with the period 2 pi sqrt(I / k) of the given I (robosuite's latch: 0.0176 kg m^2,
/// 66 times its box's), not of its box.
#[test]
fn a_given_link_inertia_sets_the_dynamics() {
    let quarter_period = |inertia: Option<Inertia>| {
        let mut config = lift_config();
        config.gravity_world_mps2 = Vector3::zeros();
        let (_model, mut world) = robot_world(&config);
        let mut spec = door();
        spec.links[1].damping = 0.0;
        spec.links[1].inertia = inertia;
        let door = world.add_articulated(&spec).unwrap();
        world
            .set_articulated_state(door, &[0.0, 0.5], &[0.0, 0.0])
            .unwrap();
        let dt = config.timestep_secs;
        for step in 1..2000 {
            world.step().unwrap();
            if world.articulated_q(door).unwrap()[1] <= 0.0 {
                return step as f64 * dt;
            }
        }
        f64::INFINITY
    };
    let i_axis = 0.017621;
    let given = Inertia::new(
        0.1,
        Vector3::zeros(),
        Matrix3::from_diagonal(&Vector3::new(0.01, i_axis, 0.01)),
    );
    let with_given = quarter_period(Some(given));
    let expected = 0.5 * std::f64::consts::PI * (i_axis / 1.0_f64).sqrt();
    println!("latch quarter period: given inertia {with_given:.4} s (expected {expected:.4} s)");
    assert!(
        (with_given - expected).abs() < 0.05 * expected,
        "{with_given} s against {expected} s"
    );
    let from_box = quarter_period(None);
    println!("from the box's density: {from_box:.4} s");
    assert!(from_box < 0.5 * with_given, "{from_box} s");
}

#[test]
fn a_held_joint_effort_turns_a_sprung_handle_to_effort_over_stiffness_and_survives_set_state() {
    let config = lift_config();
    let (_model, mut world) = robot_world(&config);
    let door = world.add_articulated(&door()).unwrap();
    // the handle's spring is 1 N m/rad: 0.5 N m holds it at 0.5 rad
    world.set_articulated_effort(door, 1, 0.5).unwrap();
    step_for(&mut world, 1000);
    let (held, _) = world.articulated_joint(door, 1).unwrap();
    assert!((held - 0.5).abs() < 0.01, "handle at {held} rad");
    // the panel's joint got nothing
    assert!(world.articulated_joint(door, 0).unwrap().0.abs() < 1e-3);
    // a setting, not state: set_state keeps it
    let state = world.state();
    world.set_state(&state).unwrap();
    step_for(&mut world, 500);
    let (still, _) = world.articulated_joint(door, 1).unwrap();
    assert!((still - 0.5).abs() < 0.01, "after set_state: {still} rad");
    // 0 removes it: the spring takes the handle back
    world.set_articulated_effort(door, 1, 0.0).unwrap();
    step_for(&mut world, 1000);
    let (back, _) = world.articulated_joint(door, 1).unwrap();
    assert!(back.abs() < 0.01, "released: {back} rad");
    // bad input is refused and changes nothing
    assert!(world.set_articulated_effort(door, 1, f64::NAN).is_err());
    assert!(world.set_articulated_effort(door, 2, 1.0).is_err());
    step_for(&mut world, 100);
    assert!(world.articulated_joint(door, 1).unwrap().0.abs() < 0.01);
}
