//! Offscreen rendering on the machine's adapter (lavapipe in CI): golden images with a
//! tolerance, image orientation (rows top to bottom, not mirrored), the gripper's shadow, the
//! pointing cue, multi-camera readback and refusals.
//!
//! Set DS4D_UPDATE_GOLDEN=1 to rewrite tests/golden/ from the current renderer (then look at the
//! images before committing them).
#![cfg(feature = "gui")]

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, OnceLock};

use ds4d::control::PANDA_REST_POSTURE;
use ds4d::model::Model;
use ds4d::render::{
    CameraView, FrameOptions, Gpu, ObservationRenderer, Offscreen, RenderError, RenderScene,
    Renderer, RendererOptions, SceneGeometry, SceneState, read_png, to_key_light, write_png,
};
use ds4d::spatial::{Se3, Vector3};
use ds4d::tasks::{TaskSpec, load_builtin, sample_layout};

/// A pixel differs when one of its channels differs by more than this (0-255)...
const CHANNEL_TOLERANCE: u8 = 24;
/// ... and an image matches when at most this fraction of its pixels differ.
const MAX_DIFFERING_FRACTION: f64 = 0.01;

/// One GPU for the whole test binary (lavapipe startup is slow), used by one test at a time.
fn gpu() -> MutexGuard<'static, Gpu> {
    static GPU: OnceLock<Mutex<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        Mutex::new(Gpu::new().unwrap_or_else(|e| {
            panic!("{e} (CI installs Mesa's lavapipe with scripts/install-deps.sh)")
        }))
    })
    .lock()
    .unwrap_or_else(|poisoned| poisoned.into_inner())
}

struct Fixture {
    model: Model,
    spec: TaskSpec,
    scene: RenderScene,
    state: SceneState,
}

fn rest_q(model: &Model) -> Vec<f64> {
    let mut q = vec![0.04; model.nv];
    q[..7].copy_from_slice(&PANDA_REST_POSTURE);
    q
}

fn fixture(gpu: &Gpu, task: &str, seed: u64) -> Fixture {
    let model = Model::panda_full9();
    let spec = load_builtin(task).unwrap();
    let layout = sample_layout(&spec, seed).unwrap();
    let geometry = SceneGeometry::new(&model, &spec, &layout).unwrap();
    let state = SceneState::for_configuration(&geometry, &model, &rest_q(&model)).unwrap();
    Fixture {
        model,
        spec,
        scene: RenderScene::new(gpu, geometry),
        state,
    }
}

fn render(
    gpu: &Gpu,
    f: &Fixture,
    cameras: &[CameraView],
    width: u32,
    height: u32,
    cue: bool,
) -> Vec<u8> {
    let mut renderer = Renderer::new(gpu, RendererOptions::observation(cameras.len()));
    let mut offscreen = Offscreen::new(gpu, width, height, cameras.len()).unwrap();
    let mut out = vec![0u8; cameras.len() * offscreen.image_bytes()];
    let options = FrameOptions {
        pointing_cue: cue,
        ..Default::default()
    };
    offscreen
        .render_rgb(
            gpu,
            &mut renderer,
            &f.scene,
            &f.state,
            cameras,
            &options,
            &mut out,
        )
        .unwrap();
    out
}

fn pixel(rgb: &[u8], width: u32, (u, v): (f64, f64)) -> [u8; 3] {
    let i = (v as usize * width as usize + u as usize) * 3;
    [rgb[i], rgb[i + 1], rgb[i + 2]]
}

fn luminance(p: [u8; 3]) -> f64 {
    0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64
}

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

/// Compares with tests/golden/NAME (or rewrites it under DS4D_UPDATE_GOLDEN=1); returns the
/// fraction of differing pixels.
fn check_golden(name: &str, width: u32, height: u32, rgb: &[u8]) -> f64 {
    let path = golden_path(name);
    if std::env::var_os("DS4D_UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        write_png(&path, width, height, rgb).unwrap();
    }
    let (w, h, golden) = read_png(&path)
        .unwrap_or_else(|e| panic!("{e}; run with DS4D_UPDATE_GOLDEN=1 to create it"));
    assert_eq!((w, h), (width, height), "{name}: size");
    let differing = golden
        .chunks_exact(3)
        .zip(rgb.chunks_exact(3))
        .filter(|(a, b)| {
            a.iter()
                .zip(*b)
                .any(|(x, y)| x.abs_diff(*y) > CHANNEL_TOLERANCE)
        })
        .count();
    let fraction = differing as f64 / (width * height) as f64;
    if fraction > MAX_DIFFERING_FRACTION {
        let actual = std::env::temp_dir().join(format!("ds4d-actual-{name}"));
        write_png(&actual, width, height, rgb).unwrap();
        panic!(
            "{name}: {:.2} % of pixels differ by more than {CHANNEL_TOLERANCE} (allowed {:.2} %); this run's image: {}",
            100.0 * fraction,
            100.0 * MAX_DIFFERING_FRACTION,
            actual.display()
        );
    }
    fraction
}

#[test]
fn golden_lift_agentview_and_eye_in_hand_84() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let cameras = [
        f.scene.geometry.camera_view(&f.state, "agentview").unwrap(),
        f.scene
            .geometry
            .camera_view(&f.state, "robot0_eye_in_hand")
            .unwrap(),
    ];
    let out = render(&gpu, &f, &cameras, 84, 84, false);
    let (agent, hand) = out.split_at(84 * 84 * 3);
    check_golden("lift_agentview_84.png", 84, 84, agent);
    check_golden("lift_eye_in_hand_84.png", 84, 84, hand);
}

#[test]
fn golden_lift_agentview_256_with_pointing_cue() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let camera = f.scene.geometry.camera_view(&f.state, "agentview").unwrap();
    let out = render(&gpu, &f, &[camera], 256, 256, true);
    check_golden("lift_agentview_cue_256.png", 256, 256, &out);
}

#[test]
fn golden_frontview_128_of_door_and_pick_place_can() {
    let gpu = gpu();
    for task in ["door", "pick_place_can", "nut_assembly_square"] {
        let f = fixture(&gpu, task, 0);
        let camera = f.scene.geometry.camera_view(&f.state, "frontview").unwrap();
        let out = render(&gpu, &f, &[camera], 128, 128, false);
        check_golden(&format!("{task}_frontview_128.png"), 128, 128, &out);
    }
}

#[test]
fn agentview_shows_the_cube_where_it_projects_rows_top_to_bottom() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 3);
    let camera = f.scene.geometry.camera_view(&f.state, "agentview").unwrap();
    let (w, h) = (96, 80);
    let out = render(&gpu, &f, &[camera], w, h, false);
    let cube = f.spec.body_id("cube").unwrap();
    let centre = f.state.world_from_task_body[cube.0].translation;
    let at_cube = pixel(&out, w, camera.project_to_pixel(&centre, w, h).unwrap());
    assert!(
        at_cube[0] > 120 && at_cube[1] < 60 && at_cube[2] < 60,
        "cube pixel {at_cube:?}"
    );
    // the robot stands on the far side: the upper rows hold it, the lower rows the table top
    let table_front = pixel(
        &out,
        w,
        camera
            .project_to_pixel(&Vector3::new(0.2, 0.0, 0.8), w, h)
            .unwrap(),
    );
    let (_, v_front) = camera
        .project_to_pixel(&Vector3::new(0.2, 0.0, 0.8), w, h)
        .unwrap();
    let (_, v_cube) = camera.project_to_pixel(&centre, w, h).unwrap();
    assert!(v_front > v_cube, "the table's front edge is below the cube");
    assert!(luminance(table_front) > 150.0, "table {table_front:?}");
    // a red cube placed at +y appears right of the image centre (not mirrored)
    let mut state = f.state.clone();
    state
        .set_task_body(cube, Se3::from_translation(Vector3::new(0.0, 0.25, 0.83)))
        .unwrap();
    let mut renderer = Renderer::new(&gpu, RendererOptions::observation(1));
    let mut offscreen = Offscreen::new(&gpu, w, h, 1).unwrap();
    let mut moved = vec![0u8; offscreen.image_bytes()];
    offscreen
        .render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &state,
            &[camera],
            &FrameOptions::default(),
            &mut moved,
        )
        .unwrap();
    let (u, v) = camera
        .project_to_pixel(&Vector3::new(0.0, 0.25, 0.83), w, h)
        .unwrap();
    assert!(u > w as f64 * 0.6, "{u}");
    let p = pixel(&moved, w, (u, v));
    assert!(p[0] > 120 && p[1] < 60, "{p:?}");
}

#[test]
fn the_gripper_casts_a_shadow_on_the_table() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let camera = f.scene.geometry.camera_view(&f.state, "agentview").unwrap();
    let (w, h) = (128, 128);
    // move the cube out of the way, 0.3 m to the side
    let mut state = f.state.clone();
    let cube = f.spec.body_id("cube").unwrap();
    state
        .set_task_body(cube, Se3::from_translation(Vector3::new(0.2, -0.3, 0.83)))
        .unwrap();
    let mut renderer = Renderer::new(&gpu, RendererOptions::default());
    let mut offscreen = Offscreen::new(&gpu, w, h, 1).unwrap();
    let mut out = vec![0u8; offscreen.image_bytes()];
    offscreen
        .render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &state,
            &[camera],
            &FrameOptions::default(),
            &mut out,
        )
        .unwrap();
    // where the light's ray through the middle of the hand (a solid block 4 cm below its
    // flange) meets the table top (z = 0.8)
    let hand = &f.model.frames[f.model.frame_index("panda_hand").unwrap()];
    let gripper = (state.world_from_robot_body[hand.body] * hand.body_from_frame)
        .transform_point(&Vector3::new(0.0, 0.0, 0.04));
    let to_light = to_key_light();
    let shadow_point = gripper - to_light * ((gripper.z - 0.8) / to_light.z);
    let in_shadow = luminance(pixel(
        &out,
        w,
        camera.project_to_pixel(&shadow_point, w, h).unwrap(),
    ));
    // the same table, 0.25 m towards the camera and aside: lit
    let lit_point = shadow_point + Vector3::new(0.25, 0.1, 0.0);
    let lit = luminance(pixel(
        &out,
        w,
        camera.project_to_pixel(&lit_point, w, h).unwrap(),
    ));
    assert!(
        in_shadow < 0.8 * lit,
        "shadow {in_shadow:.0} vs lit {lit:.0}"
    );
}

#[test]
fn pointing_cue_marks_the_cube_below_the_gripper_in_its_distance_colour() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let cube = f.spec.body_id("cube").unwrap();
    let cube_top = f.state.world_from_task_body[cube.0].translation + Vector3::new(0.0, 0.0, 0.02);
    // a gripper 5 cm above the cube top pointing straight down (approach axis -z)
    let mut state = f.state.clone();
    state.world_from_gripper = Se3::new(
        ds4d::spatial::rotation_about_axis(&Vector3::x(), std::f64::consts::PI),
        cube_top + Vector3::new(0.0, 0.0, 0.05),
    );
    let hit = f.scene.geometry.cast_pointing_ray(&state, 2.0).unwrap();
    assert_eq!(hit.body, Some(cube));
    assert!((hit.distance_m - 0.05).abs() < 0.0025, "{}", hit.distance_m);
    let camera = CameraView::look_at(cube_top + Vector3::new(0.25, 0.0, 0.25), cube_top, 45.0);
    let (w, h) = (128, 128);
    let mut renderer = Renderer::new(&gpu, RendererOptions::observation(1));
    let mut offscreen = Offscreen::new(&gpu, w, h, 1).unwrap();
    let mut with_cue = vec![0u8; offscreen.image_bytes()];
    let mut without = vec![0u8; offscreen.image_bytes()];
    let cue = FrameOptions {
        pointing_cue: true,
        ..Default::default()
    };
    offscreen
        .render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &state,
            &[camera],
            &cue,
            &mut with_cue,
        )
        .unwrap();
    offscreen
        .render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &state,
            &[camera],
            &FrameOptions::default(),
            &mut without,
        )
        .unwrap();
    // at the hit point: the marker in the 5 cm colour (yellow) instead of the red cube
    let at_hit = camera.project_to_pixel(&hit.point_world, w, h).unwrap();
    let marked = pixel(&with_cue, w, at_hit);
    let plain = pixel(&without, w, at_hit);
    assert!(plain[0] > 120 && plain[1] < 60, "cube {plain:?}");
    let code = ds4d::render::pointing_distance_color(hit.distance_m);
    assert!(code[1] > 0.7, "{code:?}");
    assert!(marked[1] > 150, "marker {marked:?}");
    // switched off, the cue is absent: the images differ only around the cue
    let changed = with_cue
        .chunks_exact(3)
        .zip(without.chunks_exact(3))
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 10 && changed < (w * h / 10) as usize,
        "{changed} pixels changed"
    );
}

#[test]
fn two_cameras_in_one_frame_match_single_renders_with_padded_rows() {
    let gpu = gpu();
    let f = fixture(&gpu, "stack", 1);
    // 84 * 4 = 336 bytes per row: padded to 512 in the readback buffer
    let cameras = [
        f.scene.geometry.camera_view(&f.state, "agentview").unwrap(),
        f.scene
            .geometry
            .camera_view(&f.state, "robot0_eye_in_hand")
            .unwrap(),
    ];
    let both = render(&gpu, &f, &cameras, 84, 84, false);
    let first = render(&gpu, &f, &cameras[..1], 84, 84, false);
    let second = render(&gpu, &f, &cameras[1..], 84, 84, false);
    assert_eq!(both.len(), 2 * 84 * 84 * 3);
    let differing = |a: &[u8], b: &[u8]| a.iter().zip(b).filter(|(x, y)| x != y).count();
    assert_eq!(
        differing(&both[..84 * 84 * 3], &first),
        0,
        "agentview differs"
    );
    // the second image sits 84 rows down the shared texture: lavapipe may round a few edge
    // pixels differently there
    let edge_bytes = differing(&both[84 * 84 * 3..], &second);
    assert!(edge_bytes <= 30, "eye in hand: {edge_bytes} bytes differ");
    // the same state renders the same bytes
    assert!(render(&gpu, &f, &cameras, 84, 84, false) == both);
    // a moved arm changes the eye-in-hand image
    let mut q = rest_q(&f.model);
    q[0] += 0.4;
    let state = SceneState::for_configuration(&f.scene.geometry, &f.model, &q).unwrap();
    let moved = Fixture {
        model: f.model.clone(),
        spec: f.spec.clone(),
        scene: RenderScene::new(&gpu, f.scene.geometry.clone()),
        state,
    };
    let cameras_moved = [
        moved
            .scene
            .geometry
            .camera_view(&moved.state, "agentview")
            .unwrap(),
        moved
            .scene
            .geometry
            .camera_view(&moved.state, "robot0_eye_in_hand")
            .unwrap(),
    ];
    let after = render(&gpu, &moved, &cameras_moved, 84, 84, false);
    assert!(after[84 * 84 * 3..] != both[84 * 84 * 3..]);
}

#[test]
fn bad_requests_are_errors_not_panics() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let camera = f.scene.geometry.camera_view(&f.state, "agentview").unwrap();
    let mut renderer = Renderer::new(&gpu, RendererOptions::observation(1));
    let mut offscreen = Offscreen::new(&gpu, 32, 32, 1).unwrap();
    let options = FrameOptions::default();
    // wrong output size
    let mut small = vec![0u8; 10];
    assert!(matches!(
        offscreen.render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &f.state,
            &[camera],
            &options,
            &mut small
        ),
        Err(RenderError::State(_))
    ));
    // two cameras for a one-camera target
    let mut out = vec![0u8; 2 * offscreen.image_bytes()];
    assert!(
        offscreen
            .render_rgb(
                &gpu,
                &mut renderer,
                &f.scene,
                &f.state,
                &[camera, camera],
                &options,
                &mut out
            )
            .is_err()
    );
    // a state of another scene
    let mut state = f.state.clone();
    state.world_from_task_body.pop();
    let mut out = vec![0u8; offscreen.image_bytes()];
    assert!(
        offscreen
            .render_rgb(
                &gpu,
                &mut renderer,
                &f.scene,
                &state,
                &[camera],
                &options,
                &mut out
            )
            .is_err()
    );
    // an unknown camera names the known ones
    let error = f
        .scene
        .geometry
        .camera_view(&f.state, "leftview")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("agentview") && error.contains("robot0_eye_in_hand"),
        "{error}"
    );
    // zero and oversized targets
    assert!(Offscreen::new(&gpu, 0, 84, 1).is_err());
    assert!(Offscreen::new(&gpu, 84, 100_000, 2).is_err());
    // the renderer still works after the refusals
    offscreen
        .render_rgb(
            &gpu,
            &mut renderer,
            &f.scene,
            &f.state,
            &[camera],
            &options,
            &mut out,
        )
        .unwrap();
    assert!(out.iter().any(|&b| b > 0));
}

#[test]
fn observation_renderer_draws_the_recorded_state_each_step() {
    let gpu = gpu();
    let f = fixture(&gpu, "lift", 0);
    let names = ["agentview", "robot0_eye_in_hand"];
    let mut observer = ObservationRenderer::new(&gpu, &f.scene, &names, 84, 84).unwrap();
    assert_eq!(observer.image_bytes(), 84 * 84 * 3);
    let mut images = vec![0u8; 2 * observer.image_bytes()];
    observer
        .render(&gpu, &f.scene, &f.state, &mut images)
        .unwrap();
    // the same pixels as the offscreen target given the same cameras
    let cameras = names.map(|n| f.scene.geometry.camera_view(&f.state, n).unwrap());
    assert!(render(&gpu, &f, &cameras, 84, 84, false) == images);
    // a lifted cube (as the simulator would report it) moves in the agentview image
    let cube = f.spec.body_id("cube").unwrap();
    let mut state = f.state.clone();
    let lifted = Vector3::new(0.0, 0.0, 0.95);
    state
        .set_task_body(cube, Se3::from_translation(lifted))
        .unwrap();
    let mut after = vec![0u8; images.len()];
    observer.render(&gpu, &f.scene, &state, &mut after).unwrap();
    let p = pixel(
        &after[..84 * 84 * 3],
        84,
        cameras[0].project_to_pixel(&lifted, 84, 84).unwrap(),
    );
    assert!(p[0] > 120 && p[1] < 60, "lifted cube {p:?}");
    assert!(after != images);
    // unknown cameras are refused up front
    let error =
        ObservationRenderer::new(&gpu, &f.scene, &["agentview", "wristcam"], 84, 84).unwrap_err();
    assert!(
        matches!(error, RenderError::UnknownCamera { .. }),
        "{error}"
    );
}
