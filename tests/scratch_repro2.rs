use rapier3d::math::Vector;
use rapier3d::prelude::*;

/// A free pad first slides down beside a cube (inside the prediction distance), then presses it
/// sideways against a wall with 20 N.
fn run(recycle: bool, hz: f32) {
    let mut w = PhysicsWorld::default();
    w.gravity = Vector::ZERO;
    w.integration_parameters.dt = 0.002;
    w.integration_parameters.contact_recycling = recycle;
    w.integration_parameters.contact_softness = SpringCoefficients::new(hz, 10.0);
    w.integration_parameters.static_contact_softness = SpringCoefficients::new(hz, 10.0);
    // wall face at x = 0.04, cube [0, 0.04] in x, pad starts 15 mm left of the cube, 30 mm higher
    w.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.05, 0.0, 0.0)),
        ColliderBuilder::cuboid(0.01, 0.1, 0.1),
    );
    let (cube, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.02, 0.0, 0.0))
            .can_sleep(false),
        ColliderBuilder::cuboid(0.02, 0.02, 0.02).density(0.074 / 6.4e-5),
    );
    let (pad, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(-0.015 - 0.0076, 0.0, 0.03))
            .can_sleep(false)
            .lock_rotations(),
        ColliderBuilder::cuboid(0.0076, 0.00875, 0.00925).density(0.015 / 4.9e-6),
    );
    for k in 0..1000 {
        w.bodies[pad].reset_forces(false);
        if k < 250 {
            w.bodies[pad].set_linvel(Vector::new(0.0, 0.0, -0.06), true);
        } else if k == 250 {
            w.bodies[pad].set_linvel(Vector::ZERO, true);
        } else {
            w.bodies[pad].add_force(Vector::new(20.0, 0.0, 0.0), true);
        }
        w.step();
    }
    let pad_face = w.bodies[pad].translation().x + 0.0076;
    let cube_face = w.bodies[cube].translation().x - 0.02;
    let mut reported = vec![];
    for p in w.narrow_phase.contact_pairs() {
        for m in p.manifolds() {
            for pt in &m.points {
                if pt.data.impulse > 0.0 {
                    reported.push((pt.dist * 1e3, pt.data.impulse / 0.002));
                }
            }
        }
    }
    println!(
        "recycle {recycle} hz {hz}: pad-cube penetration {:.3} mm, pad z {:.4} cube x {:.4}; loaded contacts (dist mm, N) {:.2?}",
        (pad_face - cube_face) * 1e3,
        w.bodies[pad].translation().z,
        w.bodies[cube].translation().x,
        reported
    );
}

#[test]
fn repro2() {
    for hz in [60.0, 100.0, 240.0] {
        run(false, hz);
        run(true, hz);
    }
}
