//! After `Data::new`, no algorithm and no controller call touches the heap, nor does a task's
//! success, reward or observation evaluation: a counting global allocator sees zero allocations
//! across every hot call. (One test in this binary, so nothing
//! else allocates concurrently.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ds4d::control::{
    GripperConfig, GripperController, OperationalSpaceController, OscConfig, PANDA_REST_POSTURE,
};
use ds4d::model::algo::{self, ReferenceFrame};
use ds4d::model::{Data, Model};
use ds4d::spatial::{Se3, Vector3};
use ds4d::tasks::{self, BodyId, JointId, RewardShaping, TaskScene};

/// Every movable body at one pose, the gripper beside it, one grasp and one contact.
struct FixedScene {
    world_from_body: Se3,
    gripper: Se3,
}

impl TaskScene for FixedScene {
    fn world_from_body(&self, _body: BodyId) -> Se3 {
        self.world_from_body
    }
    fn world_from_gripper(&self) -> Se3 {
        self.gripper
    }
    fn in_contact(&self, a: BodyId, b: BodyId) -> bool {
        a.0 + b.0 == 3
    }
    fn is_grasped(&self, body: BodyId) -> bool {
        body.0.is_multiple_of(2)
    }
    fn joint_position_rad(&self, joint: JointId) -> f64 {
        0.1 * joint.0 as f64
    }
}

struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    f();
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

#[test]
fn hot_calls_do_not_allocate() {
    for model in [Model::panda_arm7(), Model::panda_full9()] {
        let mut data = Data::new(&model);
        let frame = model.frame_index("panda_hand_tcp").unwrap();
        let q: Vec<f64> = model.neutral_configuration();
        let v = vec![0.3; model.nv];
        let a = vec![-0.2; model.nv];
        let tau = vec![1.0; model.nv];
        let count = allocations_during(|| {
            algo::forward_kinematics(&model, &mut data, &q);
            algo::update_frame_placements(&model, &mut data);
            algo::frames_forward_kinematics(&model, &mut data, &q);
            algo::compute_frame_jacobian(
                &model,
                &mut data,
                &q,
                frame,
                ReferenceFrame::LocalWorldAligned,
            );
            algo::compute_frame_jacobian(&model, &mut data, &q, frame, ReferenceFrame::Local);
            algo::rnea(&model, &mut data, &q, &v, &a);
            algo::compute_generalized_gravity(&model, &mut data, &q);
            algo::nonlinear_effects(&model, &mut data, &q, &v);
            algo::crba(&model, &mut data, &q);
            algo::cholesky::decompose(&model, &mut data).unwrap();
            algo::aba(&model, &mut data, &q, &v, &tau);
        });
        assert_eq!(
            count, 0,
            "{}: algorithms allocated {count} times",
            model.name
        );
    }
    let mut controller =
        OperationalSpaceController::new(Model::panda_full9(), OscConfig::default()).unwrap();
    let gripper = GripperController::new(GripperConfig::default());
    let mut q = PANDA_REST_POSTURE.to_vec();
    q.extend([0.02, 0.02]);
    let v = vec![0.1; 9];
    let count = allocations_during(|| {
        controller
            .set_goal_from_delta_action(&q, &[0.5, -0.2, 0.1, 0.0, 0.1, -0.3])
            .unwrap();
        for _ in 0..10 {
            controller.compute_torques(&q, &v).unwrap();
            gripper.finger_forces(0.03, [q[7], q[8]]);
        }
    });
    assert_eq!(count, 0, "controller allocated {count} times");

    for task in tasks::builtin_tasks() {
        let spec = tasks::load_builtin(task.name).unwrap();
        let scene = FixedScene {
            world_from_body: Se3::from_translation(Vector3::new(0.1, 0.0, 0.85)),
            gripper: Se3::from_translation(Vector3::new(0.1, 0.02, 0.9)),
        };
        let mut observation = Vec::with_capacity(spec.object_observation_size());
        let count = allocations_during(|| {
            for _ in 0..10 {
                let _ = spec.is_success(&scene);
                let _ = spec.reward(&scene, RewardShaping::Shaped, 1.0);
                let _ = spec.stage_values(&scene);
                spec.object_observation(&scene, &mut observation);
            }
        });
        assert_eq!(
            count, 0,
            "{}: task evaluation allocated {count} times",
            task.name
        );
        assert_eq!(observation.len(), spec.object_observation_size());
    }
}
