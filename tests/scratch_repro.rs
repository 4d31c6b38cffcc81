use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

/// A fixed base, [optional welded intermediate link], a prismatic "finger" link along +X with a
/// box pad offset from its frame, pushing a 4 cm cube against a static wall with 20 N.
fn run(weld: bool, weld_mass: f32, pad_offset: Vector, com_offset: Vector, armature: f32, hz: f32) {
    let mut w = PhysicsWorld::default();
    w.gravity = Vector::ZERO;
    w.integration_parameters.dt = 0.002;
    w.integration_parameters.contact_recycling = false;
    w.integration_parameters.contact_softness = SpringCoefficients::new(hz, 10.0);
    w.integration_parameters.static_contact_softness = SpringCoefficients::new(hz, 10.0);
    // wall face at x = 0.1
    w.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.11, 0.0, pad_offset.z)),
        ColliderBuilder::cuboid(0.01, 0.1, 0.1),
    );
    let (cube, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.08, 0.0, pad_offset.z))
            .can_sleep(false),
        ColliderBuilder::cuboid(0.02, 0.02, 0.02).density(0.074 / 6.4e-5),
    );
    let base = w.insert_body(RigidBodyBuilder::fixed());
    let mut parent = base;
    if weld {
        let mid = w.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(
            MassProperties::new(
                Vector::new(0.0, 0.0, 0.01),
                weld_mass,
                Vector::splat(weld_mass * 1e-3),
            ),
        ));
        w.multibody_joints
            .insert(
                base,
                mid,
                FixedJointBuilder::new()
                    .local_frame1(Pose::from_translation(Vector::new(0.0, 0.0, 0.05)))
                    .build(),
                true,
            )
            .unwrap();
        parent = mid;
    }
    // finger link frame starts at x = 0 (pad face at x = pad_offset.x + 0.005)
    let finger = w.insert_body(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                com_offset,
                0.015,
                Vector::splat(2.4e-6),
            )),
    );
    w.insert_collider(
        ColliderBuilder::cuboid(0.005, 0.01, 0.01)
            .density(0.0)
            .position(Pose::from_translation(pad_offset)),
        Some(finger),
    );
    let frame1 = if weld {
        Pose::from_translation(Vector::new(0.0, 0.0, -0.05))
    } else {
        Pose::IDENTITY
    };
    let j = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(frame1)
        .contacts_enabled(false)
        .build();
    w.multibody_joints.insert(parent, finger, j, true).unwrap();
    let idx = w
        .multibody_joints
        .rigid_body_link(finger)
        .unwrap()
        .multibody;
    {
        let mb = w.multibody_joints.get_multibody_mut(idx).unwrap();
        mb.forward_kinematics(&w.bodies, true);
        mb.set_self_contacts_enabled(false);
        let n = mb.ndofs();
        for d in 0..n {
            mb.damping_mut()[d] = 0.0;
            mb.armature_mut()[d] = armature;
        }
    }
    let _ = Rotation::IDENTITY;
    for k in 0..500 {
        let fp = *w.bodies[finger].position();
        let com = fp.transform_point(com_offset);
        for h in [finger] {
            w.bodies[h].reset_forces(false);
        }
        w.bodies[finger].add_force_at_point(Vector::new(20.0, 0.0, 0.0), com, true);
        w.step();
        if k == 499 {
            let fp = *w.bodies[finger].position();
            let pad_face = fp.transform_point(pad_offset).x + 0.005;
            let cube_x = w.bodies[cube].translation().x;
            let gap_finger_cube = (cube_x - 0.02) - pad_face;
            let gap_cube_wall = 0.1 - (cube_x + 0.02);
            let mut dists = vec![];
            for p in w.narrow_phase.contact_pairs() {
                for m in p.manifolds() {
                    for pt in &m.points {
                        dists.push((pt.dist * 1e3, pt.data.impulse / 0.002));
                    }
                }
            }
            println!(
                "weld {weld} m {weld_mass} pad {pad_offset:?} com {com_offset:?} arm {armature} hz {hz}: finger-cube gap {:.3} mm, cube-wall gap {:.3} mm; contacts (mm, N) {:.2?}",
                gap_finger_cube * 1e3,
                gap_cube_wall * 1e3,
                dists
            );
        }
    }
}

#[test]
fn repro() {
    for hz in [30.0, 120.0] {
        run(false, 0.0, Vector::ZERO, Vector::ZERO, 0.0, hz);
        run(
            false,
            0.0,
            Vector::new(0.0, 0.0, 0.045),
            Vector::ZERO,
            0.0,
            hz,
        );
        run(
            false,
            0.0,
            Vector::new(0.0, 0.0, 0.045),
            Vector::new(0.0, 0.0, 0.02),
            0.0,
            hz,
        );
        run(
            true,
            0.5,
            Vector::new(0.0, 0.0, 0.045),
            Vector::ZERO,
            0.0,
            hz,
        );
        run(
            true,
            0.0,
            Vector::new(0.0, 0.0, 0.045),
            Vector::ZERO,
            0.0,
            hz,
        );
        run(
            false,
            0.0,
            Vector::new(0.0, 0.0, 0.045),
            Vector::ZERO,
            0.1,
            hz,
        );
    }
}
