//! After `Data::new`, no algorithm and no controller call touches the heap: a counting global
//! allocator sees zero allocations across every hot call. (One test in this binary, so nothing
//! else allocates concurrently.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ds4d::control::{
    GripperConfig, GripperController, OperationalSpaceController, OscConfig, PANDA_REST_POSTURE,
};
use ds4d::model::algo::{self, ReferenceFrame};
use ds4d::model::{Data, Model};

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
}
