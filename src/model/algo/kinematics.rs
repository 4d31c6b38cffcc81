//! Forward kinematics: the placement of every body (and frame) in the world for a configuration q.

use super::check_len;
use crate::model::{Data, Model};

/// Fills `data.parent_from_body` and `data.world_from_body` for configuration `q` (nv).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    check_len(model, "q", q.len());
    forward_kinematics_up_to(model, data, q, model.nv);
}

/// Forward kinematics of bodies 1..=last only (ancestors come first in the depth-first order).
#[inline]
pub(crate) fn forward_kinematics_up_to(model: &Model, data: &mut Data, q: &[f64], last: usize) {
    for i in 1..=last {
        let parent_from_body = model.joints[i - 1].parent_from_body(q[i - 1]);
        data.parent_from_body[i] = parent_from_body;
        data.world_from_body[i] = data.world_from_body[model.parents[i]] * parent_from_body;
    }
}

/// Fills `data.world_from_frame` from `data.world_from_body` (run `forward_kinematics` first).
pub fn update_frame_placements(model: &Model, data: &mut Data) {
    for (frame, world_from_frame) in model.frames.iter().zip(data.world_from_frame.iter_mut()) {
        *world_from_frame = data.world_from_body[frame.body] * frame.body_from_frame;
    }
}

/// `forward_kinematics` then `update_frame_placements`.
pub fn frames_forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    forward_kinematics(model, data, q);
    update_frame_placements(model, data);
}
