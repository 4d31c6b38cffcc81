//! robomimic's `env_args` for a ds4d dataset: the robosuite environment name, `type` 1
//! (robosuite), and `env_kwargs` with the controller configuration (OSC_POSE with the
//! controller's gains and delta limits) and the camera settings, as robomimic's
//! `EnvUtils.create_env_from_metadata` and `dataset_states_to_obs.py` read them.

use serde_json::{Value, json};

use super::{CONTROL_RATE_HZ, EnvConfig, GripperAction};
use crate::tasks::{RewardShaping, TaskSpec};

/// robomimic's env type for robosuite environments (`EnvType.ROBOSUITE_TYPE`).
pub const ROBOSUITE_ENV_TYPE: i64 = 1;

/// robosuite's class name of a built-in task (`lift` -> `Lift`); other tasks keep their name.
pub fn robosuite_env_name(task: &str) -> String {
    match task {
        "lift" => "Lift",
        "stack" => "Stack",
        "pick_place_can" => "PickPlaceCan",
        "nut_assembly_square" => "NutAssemblySquare",
        "nut_assembly_round" => "NutAssemblyRound",
        "door" => "Door",
        other => other,
    }
    .to_string()
}

/// The `env_version` datasets carry: `ds4d-<crate version>`. robomimic adapters recognise ds4d
/// datasets by its prefix.
pub fn env_version() -> String {
    format!("ds4d-{}", env!("CARGO_PKG_VERSION"))
}

/// `env_args` for `spec` run with `config`; `cameras` (e.g. `["agentview",
/// "robot0_eye_in_hand"]`) at `camera_size` (height, width) when images are recorded.
pub fn env_args(
    spec: &TaskSpec,
    config: &EnvConfig,
    cameras: &[String],
    camera_size: (u32, u32),
) -> Value {
    let osc = &config.osc;
    let p = osc.max_delta_position_m;
    let r = osc.max_delta_rotation_rad;
    let images = !cameras.is_empty();
    let camera_names: Vec<String> = if images {
        cameras.to_vec()
    } else {
        vec!["agentview".into(), "robot0_eye_in_hand".into()]
    };
    let mut args = json!({
        "env_name": robosuite_env_name(&spec.name),
        "env_version": env_version(),
        "type": ROBOSUITE_ENV_TYPE,
        "env_kwargs": {
            "has_renderer": false,
            "has_offscreen_renderer": images,
            "ignore_done": true,
            "use_object_obs": true,
            "use_camera_obs": images,
            "control_freq": CONTROL_RATE_HZ as i64,
            "horizon": spec.horizon_steps,
            "controller_configs": {
                "type": "OSC_POSE",
                "input_max": 1,
                "input_min": -1,
                "output_max": [p, p, p, r, r, r],
                "output_min": [-p, -p, -p, -r, -r, -r],
                "kp": osc.kp_position,
                "damping": osc.damping_ratio,
                "impedance_mode": "fixed",
                "kp_limits": [0, 300],
                "damping_limits": [0, 10],
                "position_limits": null,
                "orientation_limits": null,
                "uncouple_pos_ori": true,
                "control_delta": true,
                "interpolation": null,
                "ramp_ratio": 0.2
            },
            "robots": ["Panda"],
            "camera_depths": false,
            "camera_heights": camera_size.0,
            "camera_widths": camera_size.1,
            "camera_names": camera_names,
            "reward_shaping": matches!(config.reward_shaping, RewardShaping::Shaped),
            "reward_scale": config.reward_scale,
        }
    });
    // ds4d's own kwarg, written only when it is not the default, so that files of the default
    // gripper stay as they were; EnvDS4D reads it back (robosuite's own gripper is this rule)
    if config.gripper_action != GripperAction::OpeningTarget {
        args["env_kwargs"]["gripper_action"] = json!(config.gripper_action.name());
    }
    args
}

/// The gripper rule a dataset's `env_args` name (`env_kwargs.gripper_action`; absent: the
/// opening target, ds4d's default). An unknown name is an error naming it.
pub fn gripper_action_of(env_args: &Value) -> Result<GripperAction, String> {
    match &env_args["env_kwargs"]["gripper_action"] {
        Value::Null => Ok(GripperAction::OpeningTarget),
        Value::String(name) => GripperAction::from_name(name).ok_or_else(|| {
            format!("env_kwargs.gripper_action '{name}' is neither 'target' nor 'robosuite'")
        }),
        other => Err(format!(
            "env_kwargs.gripper_action is {other}, not a name ('target' or 'robosuite')"
        )),
    }
}
