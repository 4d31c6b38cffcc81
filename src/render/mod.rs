//! The renderer: the Panda (COLLADA meshes), the task's table, fixtures and objects, lit and
//! shadowed, seen from a task camera, drawn with wgpu into any texture view; offscreen camera
//! observations (RGB8, rows top to bottom) for datasets; the pointing-direction cue.
//!
//! ```text
//! Model + TaskSpec + Layout --SceneGeometry::new--> meshes, draw items, ray targets, cameras
//! Gpu + SceneGeometry --RenderScene::new--> GPU vertex/index buffers (once per episode)
//! per frame: SceneState (robot body poses, task body poses, gripper)
//!   --Renderer::render--> any texture view (window or offscreen)
//!   --Offscreen::render_rgb--> [camera][row top to bottom][column][r, g, b] bytes
//! ```
//!
//! The simulator is not imported: poses come in as `Se3`s, and the pointing cue casts its ray
//! against the scene's own primitives (`SceneGeometry::cast_ray`).

mod camera;
mod gpu;
pub mod mesh;
mod offscreen;
pub mod raycast;
mod renderer;
mod scene;

pub use camera::{CameraView, FAR_M, NEAR_M, to_columns_f32, to_matrix4};
pub use gpu::Gpu;
pub use offscreen::{OFFSCREEN_FORMAT, ObservationRenderer, Offscreen, read_png, write_png};
pub use renderer::{
    COARSE_VIEWPORT_MAX_HEIGHT, FrameOptions, MAX_POINTING_DISTANCE_M, OBSERVATION_SHADOW_MAP_SIZE,
    POINTING_BAND_M, RenderScene, Renderer, RendererOptions, Viewport, pointing_distance_color,
    to_key_light,
};
pub use scene::{
    Attachment, DrawItem, FLOOR_HALF_EXTENT_M, GRIPPER_FRAME, MOUNT_RADIUS_M, MeshId, RayHit,
    RayTarget, SceneCamera, SceneGeometry, SceneState, Surface, UNIT_BOX, UNIT_CYLINDER,
    UNIT_CYLINDER_COARSE, UNIT_DISK,
};

/// The scene shader (WGSL), compiled into the binary.
pub const SCENE_SHADER_WGSL: &str = include_str!("../../shaders/scene.wgsl");

/// Why rendering could not be set up or a frame could not be produced.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no GPU adapter found ({0}); without a GPU install Mesa's lavapipe (Debian: mesa-vulkan-drivers)"
    )]
    NoAdapter(String),
    #[error("cannot open the GPU device: {0}")]
    Device(String),
    #[error("GPU error: {0}")]
    Gpu(String),
    #[error("mesh: {0}")]
    Mesh(String),
    #[error("scene: {0}")]
    Scene(String),
    #[error("scene state: {0}")]
    State(String),
    #[error("unknown camera `{name}`; this task has: {}", known.join(", "))]
    UnknownCamera { name: String, known: Vec<String> },
    #[error("{0}")]
    Io(String),
    #[error("bad image size {width}x{height}: {reason}")]
    Size {
        width: u32,
        height: u32,
        reason: String,
    },
}
