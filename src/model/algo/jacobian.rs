//! Frame Jacobian: the map from joint velocities to a frame's twist, in world-aligned or local axes.

use nalgebra::DMatrix;

use super::check_len;
use super::kinematics::forward_kinematics_up_to;
use crate::model::{Data, JointKind, Model};

/// In which axes the frame's twist is expressed; both take the velocity of the frame's origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// World axes at the frame origin (Pinocchio's LOCAL_WORLD_ALIGNED).
    LocalWorldAligned,
    /// The frame's own axes (Pinocchio's LOCAL).
    Local,
}

/// Forward kinematics along the frame's chain, then its Jacobian into `data.jacobian` (6 x nv,
/// linear rows first). Also sets `data.world_from_frame[frame_id]`.
pub fn compute_frame_jacobian<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    frame_id: usize,
    reference: ReferenceFrame,
) -> &'d DMatrix<f64> {
    check_len(model, "q", q.len());
    forward_kinematics_up_to(model, data, q, model.frames[frame_id].body);
    frame_jacobian(model, data, frame_id, reference)
}

/// The Jacobian of frame `frame_id` from the body placements already in `data.world_from_body`.
pub fn frame_jacobian<'d>(
    model: &Model,
    data: &'d mut Data,
    frame_id: usize,
    reference: ReferenceFrame,
) -> &'d DMatrix<f64> {
    let frame = &model.frames[frame_id];
    let world_from_frame = data.world_from_body[frame.body] * frame.body_from_frame;
    data.world_from_frame[frame_id] = world_from_frame;
    data.jacobian.fill(0.0);
    let p_frame = world_from_frame.translation;
    let frame_from_world = world_from_frame.rotation.transpose();
    let mut body = frame.body;
    // walk from the frame's body to the root; joint `body` moves body `body`
    while body > 0 {
        let joint = &model.joints[body - 1];
        let world_from_joint = &data.world_from_body[body];
        let axis_world = world_from_joint.rotation * joint.axis;
        let (mut linear, mut angular) = match joint.kind {
            JointKind::Revolute => (
                axis_world.cross(&(p_frame - world_from_joint.translation)),
                axis_world,
            ),
            JointKind::Prismatic => (axis_world, nalgebra::Vector3::zeros()),
        };
        if reference == ReferenceFrame::Local {
            linear = frame_from_world * linear;
            angular = frame_from_world * angular;
        }
        let column = body - 1;
        for r in 0..3 {
            data.jacobian[(r, column)] = linear[r];
            data.jacobian[(r + 3, column)] = angular[r];
        }
        body = model.parents[body];
    }
    &data.jacobian
}
