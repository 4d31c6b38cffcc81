//! The renderer's per-step CPU work touches no heap: setting robot and object poses from the
//! simulator's numbers (one by one or from a `TaskScene`), resolving the dataset cameras and casting the pointing ray (a counting
//! global allocator sees zero allocations). The GPU frame itself goes through wgpu, which
//! allocates its own command encoders. One test in this binary, so nothing else allocates
//! concurrently.
#![cfg(feature = "gui")]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ds4d::control::PANDA_REST_POSTURE;
use ds4d::model::algo::frames_forward_kinematics;
use ds4d::model::{Data, Model};
use ds4d::render::{SceneGeometry, SceneState};
use ds4d::spatial::{Se3, Vector3};
use ds4d::tasks::{BodyId, JointId, TaskScene, load_builtin, sample_layout};

/// The simulator's view at one step: every movable body at one pose.
struct FixedScene(Se3);

impl TaskScene for FixedScene {
    fn world_from_body(&self, _body: BodyId) -> Se3 {
        self.0
    }
    fn world_from_gripper(&self) -> Se3 {
        self.0
    }
    fn in_contact(&self, _a: BodyId, _b: BodyId) -> bool {
        false
    }
    fn is_grasped(&self, _body: BodyId) -> bool {
        false
    }
    fn joint_position_rad(&self, _joint: JointId) -> f64 {
        0.0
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

#[test]
fn per_step_scene_updates_do_not_allocate() {
    let model = Model::panda_full9();
    let spec = load_builtin("stack").unwrap();
    let layout = sample_layout(&spec, 4).unwrap();
    let geometry = SceneGeometry::new(&model, &spec, &layout).unwrap();
    let mut data = Data::new(&model);
    let mut q = vec![0.04; model.nv];
    q[..7].copy_from_slice(&PANDA_REST_POSTURE);
    frames_forward_kinematics(&model, &mut data, &q);
    let mut state = SceneState::new(&geometry, &data.world_from_body).unwrap();
    let cube_a = spec.body_id("cubeA").unwrap();

    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut hits = 0;
    let mut eye_height_m = 0.0;
    for step in 0..100 {
        q[0] = 0.01 * step as f64;
        frames_forward_kinematics(&model, &mut data, &q);
        state.set_robot(&geometry, &data.world_from_body).unwrap();
        let world = FixedScene(Se3::from_translation(Vector3::new(0.1, 0.0, 0.83)));
        state.set_task_bodies_from(&spec, &world).unwrap();
        state
            .set_task_body(
                cube_a,
                Se3::from_translation(Vector3::new(0.0, 0.0, 0.83 + 0.001 * step as f64)),
            )
            .unwrap();
        let agent = geometry.camera_view(&state, "agentview").unwrap();
        let eye = geometry.camera_view(&state, "robot0_eye_in_hand").unwrap();
        eye_height_m += eye.world_from_camera.translation.z - agent.world_from_camera.translation.z;
        hits += usize::from(geometry.cast_pointing_ray(&state, 2.0).is_some());
    }
    let allocations = ALLOCATIONS.load(Ordering::SeqCst) - before;
    assert_eq!(allocations, 0);
    // the gripper points down at the table or a cube every step; the wrist camera stays below
    // agentview (1.35 m)
    assert_eq!(hits, 100);
    assert!(eye_height_m < 0.0);
}
