"""robosuite's side of ``at_the_edge_of_its_reach_the_arm_settles_where_robosuites_does``.

Drives robosuite 1.5.2's PickPlaceCan Panda (OSC_POSE) toward the can's target compartment at
carry height, (0.1975, 0.4025, 1.02), with the gripper straight down at its start yaw: the law of
the ds4d test (position error / 0.05 clipped, times 0.5; rotation error / 0.5 clipped). Prints
where it stops after 300 steps, its approach axis and the largest joint torque command.
Run with an interpreter that has robosuite and mujoco (``pip install robosuite==1.5.2
mujoco==3.3.0``; mujoco 4 breaks robosuite 1.5.2) and scipy.
"""

import numpy as np
import robosuite
from scipy.spatial.transform import Rotation


def main() -> None:
    env = robosuite.make(
        "PickPlaceCan",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=20,
        horizon=1000,
        ignore_done=True,
    )
    target = np.array([0.1975, 0.4025, 1.02])
    for seed in (0, 1):
        np.random.seed(seed)
        obs = env.reset()
        start = Rotation.from_quat(obs["robot0_eef_quat"]).as_matrix()
        yaw = np.arctan2(start[1, 0], start[0, 0])
        desired = Rotation.from_euler("z", yaw).as_matrix() @ np.diag([1.0, -1.0, -1.0])
        peak = np.zeros(7)
        for step in range(300):
            eef = obs["robot0_eef_pos"]
            current = Rotation.from_quat(obs["robot0_eef_quat"]).as_matrix()
            error = Rotation.from_matrix(desired @ current.T).as_rotvec()
            action = np.zeros(7)
            action[:3] = np.clip((target - eef) / 0.05, -1, 1) * 0.5
            action[3:6] = np.clip(error / 0.5, -1, 1)
            action[6] = 1.0
            obs, _, _, _ = env.step(action)
            if step >= 150:
                peak = np.maximum(peak, np.abs(env.sim.data.ctrl[:7]))
        axis = Rotation.from_quat(obs["robot0_eef_quat"]).as_matrix()[:, 2]
        print(
            f"seed {seed}: stops at {np.round(obs['robot0_eef_pos'], 3)}, "
            f"approach axis {np.round(axis, 3)}, peak torque per joint from step 150 "
            f"{np.round(peak, 1)} N m"
        )


if __name__ == "__main__":
    main()
