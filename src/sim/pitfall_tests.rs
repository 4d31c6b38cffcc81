//! Minimal Rapier-level reproductions of the two mechanisms behind pitfall 5 (wrong finger-cube
//! contact geometry in the full arm), and checks of the other Rapier defaults `World` overrides.
//! They pin Rapier's behaviour as measured on 0.36.1; `World` avoids both mechanisms.

use rapier3d::math::{Pose, Vector};
use rapier3d::prelude::*;

fn world_without_gravity(recycling: bool, contact_hz: f32) -> PhysicsWorld {
    let mut world = PhysicsWorld {
        gravity: Vector::ZERO,
        ..PhysicsWorld::default()
    };
    let parameters = &mut world.integration_parameters;
    parameters.dt = 0.002;
    parameters.contact_recycling = recycling;
    parameters.contact_softness = SpringCoefficients::new(contact_hz, 10.0);
    parameters.static_contact_softness = SpringCoefficients::new(contact_hz, 10.0);
    world
}

fn zero_length_step(world: &mut PhysicsWorld) {
    let dt = world.integration_parameters.dt;
    world.integration_parameters.dt = 0.0;
    world.step();
    world.integration_parameters.dt = dt;
}

/// A fixed base and one prismatic link along x carrying a small box.
fn slider(world: &mut PhysicsWorld) -> (RigidBodyHandle, ColliderHandle, MultibodyIndex) {
    let base = world.insert_body(RigidBodyBuilder::fixed());
    let link = world.insert_body(RigidBodyBuilder::dynamic().additional_mass(0.1));
    let collider = world.insert_collider(ColliderBuilder::cuboid(0.01, 0.01, 0.01), Some(link));
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES).build();
    world
        .multibody_joints
        .insert(base, link, joint, true)
        .unwrap();
    let index = world
        .multibody_joints
        .rigid_body_link(link)
        .unwrap()
        .multibody;
    world
        .multibody_joints
        .get_multibody_mut(index)
        .unwrap()
        .forward_kinematics(&world.bodies, true);
    zero_length_step(world);
    (link, collider, index)
}

/// Mechanism 1: the start-pose recipe (`apply_displacements`, `forward_kinematics`,
/// `update_rigid_bodies`) moves the link's rigid body but not its colliders, so contacts and
/// queries stay at the old pose until a real step has run.
#[test]
fn pitfall_5_multibody_update_rigid_bodies_leaves_the_colliders_behind() {
    let mut world = world_without_gravity(false, 240.0);
    let (link, collider, index) = slider(&mut world);
    let multibody = world.multibody_joints.get_multibody_mut(index).unwrap();
    multibody.apply_displacements(&[0.3]);
    multibody.forward_kinematics(&world.bodies, true);
    multibody.update_rigid_bodies(&mut world.bodies, true);
    zero_length_step(&mut world);
    assert!((world.bodies[link].translation().x - 0.3).abs() < 1e-6);
    // the collider did not follow
    assert!(world.colliders[collider].position().translation.x.abs() < 1e-6);

    // flagging the move with `set_position` (what `World::set_robot_state` does) fixes it
    let pose = *world.bodies[link].position();
    world.bodies[link].set_position(Pose::IDENTITY, false);
    world.bodies[link].set_position(pose, true);
    zero_length_step(&mut world);
    assert!((world.colliders[collider].position().translation.x - 0.3).abs() < 1e-6);
}

/// Mechanism 2: with contact recycling, a pair first seen while one body slides past the other
/// keeps the contact points of that moment as long as the relative motion stays under the 5 cm
/// recycle window: the points then carry load at distances that are no longer true.
#[test]
fn pitfall_5_recycled_contacts_keep_the_geometry_of_the_approach() {
    let loaded_distances_m = |recycling: bool| {
        let mut world = world_without_gravity(recycling, 100.0);
        // a wall, a 4 cm cube against it, and a pad 15 mm from the cube and 3 cm higher
        world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.05, 0.0, 0.0)),
            ColliderBuilder::cuboid(0.01, 0.1, 0.1),
        );
        world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.02, 0.0, 0.0))
                .can_sleep(false),
            ColliderBuilder::cuboid(0.02, 0.02, 0.02).density(1000.0),
        );
        let (pad, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(-0.0226, 0.0, 0.03))
                .lock_rotations()
                .can_sleep(false),
            ColliderBuilder::cuboid(0.0076, 0.00875, 0.00925).density(3000.0),
        );
        for k in 0..1000 {
            world.bodies[pad].reset_forces(false);
            match k {
                // slide down beside the cube (inside the 2 cm prediction distance), stop,
                // then press it against the wall with 20 N
                0..250 => world.bodies[pad].set_linvel(Vector::new(0.0, 0.0, -0.06), true),
                250 => world.bodies[pad].set_linvel(Vector::ZERO, true),
                _ => world.bodies[pad].add_force(Vector::new(20.0, 0.0, 0.0), true),
            }
            world.step();
        }
        let mut distances = Vec::new();
        for pair in world.narrow_phase.contact_pairs() {
            for manifold in pair.manifolds() {
                for point in manifold.points.iter().filter(|p| p.data.impulse > 0.0) {
                    distances.push(point.dist);
                }
            }
        }
        distances
    };
    let fresh = loaded_distances_m(false);
    let recycled = loaded_distances_m(true);
    // fresh: every load-carrying point touches (penetrating ~1 mm: 100 Hz contacts are soft)
    assert!(
        !fresh.is_empty() && fresh.iter().all(|d| *d < 0.1e-3 && *d > -2e-3),
        "{fresh:?}"
    );
    // recycled: some carry load while reported millimetres apart (measured +7.4 mm at 100 Hz)
    assert!(recycled.iter().any(|d| *d > 3e-3), "{recycled:?}");
}

/// Pitfalls 1 and 2: Rapier enables self-contacts on every multibody and gives each angular
/// DoF a damping of 0.1; `World` disables the first and writes the damping it means.
#[test]
fn world_overrides_self_contacts_and_default_damping() {
    let model = crate::model::Model::panda_full9();
    let config = super::SimConfig {
        joint_damping: vec![0.0; 9],
        ..super::SimConfig::default()
    };
    let world = super::World::new(&model, &config).unwrap();
    let index = world.robot.multibody.unwrap();
    let multibody = world.physics.multibody_joints.get_multibody(index).unwrap();
    assert!(!multibody.self_contacts_enabled());
    assert!(multibody.damping().iter().all(|d| *d == 0.0));
    assert_eq!(multibody.ndofs(), 9);
    let armature: Vec<f32> = multibody.armature().iter().copied().collect();
    assert_eq!(armature, [0.1f32, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]);
    // a bare Rapier multibody gets 0.1 on its angular DoF
    let mut bare = world_without_gravity(false, 240.0);
    let base = bare.insert_body(RigidBodyBuilder::fixed());
    let link = bare.insert_body(RigidBodyBuilder::dynamic().additional_mass(1.0));
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES).build();
    bare.multibody_joints
        .insert(base, link, joint, true)
        .unwrap();
    let index = bare
        .multibody_joints
        .rigid_body_link(link)
        .unwrap()
        .multibody;
    let multibody = bare.multibody_joints.get_multibody_mut(index).unwrap();
    multibody.forward_kinematics(&bare.bodies, true);
    assert!(multibody.self_contacts_enabled());
    assert_eq!(multibody.damping().as_slice(), &[0.1]);
    // and its masses read zero until a step has run (pitfall 7)
    assert_eq!(bare.bodies[link].mass(), 0.0);
    zero_length_step(&mut bare);
    assert_eq!(bare.bodies[link].mass(), 1.0);
}

/// Pitfall 7: a fresh world is ready: link and object masses are the URDF's / the requested ones
/// before any step (Rapier applies mass properties only during a step; `World::new` runs a
/// zero-length one).
#[test]
fn masses_are_ready_before_the_first_step() {
    let model = crate::model::Model::panda_full9();
    let mut world = super::World::new(&model, &super::SimConfig::default()).unwrap();
    for i in 1..=model.nv {
        let rb = &world.physics.bodies[world.robot.bodies[i]];
        assert!(
            (f64::from(rb.mass()) - model.inertias[i].mass).abs() < 1e-6,
            "body {i}"
        );
    }
    let cube = world
        .add_dynamic_box(
            "cube",
            nalgebra::Vector3::new(0.02, 0.02, 0.02),
            &crate::spatial::Se3::identity(),
            &super::Mass::TotalKg(0.074),
            1.0,
        )
        .unwrap();
    assert!((world.object_mass_kg(cube).unwrap() - 0.074).abs() < 1e-6);
}
