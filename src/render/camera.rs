//! A perspective camera in MuJoCo's convention (looks along its -z, image up is its +y, vertical
//! field of view in degrees) and its clip transform for wgpu (depth 0 at near, 1 at far).

use nalgebra::Matrix4;

use crate::spatial::{Se3, Vector3};

/// Near and far clip distances, metres.
pub const NEAR_M: f64 = 0.01;
pub const FAR_M: f64 = 20.0;

/// Where a camera is and what it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraView {
    pub world_from_camera: Se3,
    /// Vertical field of view, degrees.
    pub fovy_deg: f64,
}

impl CameraView {
    pub fn new(world_from_camera: Se3, fovy_deg: f64) -> Self {
        Self {
            world_from_camera,
            fovy_deg,
        }
    }

    /// A camera at `eye_world` looking at `target_world` with world +z up in the image.
    pub fn look_at(eye_world: Vector3<f64>, target_world: Vector3<f64>, fovy_deg: f64) -> Self {
        let back = (eye_world - target_world).normalize();
        let mut right = Vector3::z().cross(&back);
        if right.norm() < 1e-9 {
            right = Vector3::x();
        }
        let right = right.normalize();
        let up = back.cross(&right);
        let rotation = crate::spatial::Matrix3::from_columns(&[right, up, back]);
        Self::new(Se3::new(rotation, eye_world), fovy_deg)
    }

    /// `camera_from_world` as a 4x4 matrix.
    pub fn view_matrix(&self) -> Matrix4<f64> {
        to_matrix4(&self.world_from_camera.inverse())
    }

    /// `clip_from_camera`: right-handed perspective, clip depth in [0, 1] (wgpu), for an image
    /// `aspect` = width / height.
    pub fn projection_matrix(&self, aspect: f64) -> Matrix4<f64> {
        let f = 1.0 / (0.5 * self.fovy_deg.to_radians()).tan();
        let (n, far) = (NEAR_M, FAR_M);
        Matrix4::new(
            f / aspect,
            0.0,
            0.0,
            0.0,
            0.0,
            f,
            0.0,
            0.0,
            0.0,
            0.0,
            far / (n - far),
            n * far / (n - far),
            0.0,
            0.0,
            -1.0,
            0.0,
        )
    }

    /// `clip_from_world` for an image of the given aspect (width / height).
    pub fn clip_from_world(&self, aspect: f64) -> Matrix4<f64> {
        self.projection_matrix(aspect) * self.view_matrix()
    }

    /// The pixel (column, row from the top, continuous: pixel centres at +0.5) where a world
    /// point appears in a width x height image, or `None` behind the camera.
    pub fn project_to_pixel(
        &self,
        point_world: &Vector3<f64>,
        width: u32,
        height: u32,
    ) -> Option<(f64, f64)> {
        let clip = self.clip_from_world(width as f64 / height as f64) * point_world.push(1.0);
        if clip.w <= 0.0 {
            return None;
        }
        let (x, y) = (clip.x / clip.w, clip.y / clip.w);
        Some((
            (x + 1.0) * 0.5 * width as f64,
            (1.0 - y) * 0.5 * height as f64,
        ))
    }
}

/// An `Se3` as a homogeneous 4x4 matrix.
pub fn to_matrix4(a_from_b: &Se3) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&a_from_b.rotation);
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&a_from_b.translation);
    m
}

/// Column-major f32 copy of a 4x4 matrix (WGSL's `mat4x4<f32>` layout).
pub fn to_columns_f32(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0.0f32; 4]; 4];
    for (c, column) in out.iter_mut().enumerate() {
        for (r, value) in column.iter_mut().enumerate() {
            *value = m[(r, c)] as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::quaternion_wxyz_to_matrix;

    #[test]
    fn agentview_sees_the_table_centre_in_the_lower_middle_and_robot_side_up() {
        // robosuite's agentview: in front of the table, looking back at the robot and down
        let camera = CameraView::new(
            Se3::new(
                quaternion_wxyz_to_matrix([0.653, 0.271, 0.271, 0.653]),
                Vector3::new(0.5, 0.0, 1.35),
            ),
            45.0,
        );
        let (u, v) = camera
            .project_to_pixel(&Vector3::new(0.0, 0.0, 0.8), 84, 84)
            .unwrap();
        // centred horizontally; below the image centre (rows grow downwards)
        assert!((u - 42.0).abs() < 1e-6, "{u}");
        assert!(v > 42.0 && v < 84.0, "{v}");
        // the robot base (far side, higher) appears above the table centre
        let (_, v_base) = camera
            .project_to_pixel(&Vector3::new(-0.56, 0.0, 0.912), 84, 84)
            .unwrap();
        assert!(v_base < v);
        // facing -x with z up, world +y is on the image's right (not mirrored)
        let (u_plus_y, _) = camera
            .project_to_pixel(&Vector3::new(0.0, 0.2, 0.8), 84, 84)
            .unwrap();
        assert!(u_plus_y > 50.0, "{u_plus_y}");
        // behind the camera
        assert!(
            camera
                .project_to_pixel(&Vector3::new(2.0, 0.0, 1.6), 84, 84)
                .is_none()
        );
    }

    #[test]
    fn depth_is_zero_at_near_and_one_at_far() {
        let camera = CameraView::look_at(Vector3::zeros(), -Vector3::z(), 45.0);
        let clip = camera.clip_from_world(1.0);
        for (distance, depth) in [(NEAR_M, 0.0), (FAR_M, 1.0)] {
            let p = clip * nalgebra::Vector4::new(0.0, 0.0, -distance, 1.0);
            assert!((p.z / p.w - depth).abs() < 1e-9);
        }
    }
}
