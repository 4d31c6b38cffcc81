//! Control: the operational-space pose controller and the finger controller. Takes joint
//! positions/velocities and a goal, returns joint torques/forces; never depends on the simulator.

mod gripper;
mod osc;

pub use gripper::{GripperConfig, GripperController};
pub use osc::{
    ARM_DOF, ControlError, OperationalSpaceController, OscConfig, OscState, PANDA_REST_POSTURE,
    TaskInertia,
};
