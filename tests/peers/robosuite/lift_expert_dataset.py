"""robosuite's side of the GMM comparison in ``docs/table2.md`` (stop 32): ds4d's scripted Lift
plan run in robosuite, recorded in robomimic's low-dim layout with the four observation keys of
ds4d's Lift datasets, so that robomimic 0.3.0 trains the same cell on robosuite's data and
rolls it out in robosuite.

The plan is ds4d's (``src/policy/scripted.rs``): hover 8 cm above the cube, descend, close for
8 steps, rise to z 1.0; each step 0.6 of the remaining error as an OSC_POSE delta, capped at 0.5
while approaching and 1.0 after; the yaw turned to the cube's nearest face; the gripper +1 / -1
(robosuite's rule). Each demo ends once the success check has held for 10 consecutive steps
(robosuite's ``collect_human_demonstrations``' ``task_completion_hold_count``, and ds4d's Lift
``success_hold_steps``); every tenth is in ``mask/valid``, the rest in ``mask/train``.

robomimic 0.3.0's rollouts need robosuite 1.4 (its ``EnvRobosuite``; robosuite 1.5 changed the
controller configs) and import ``mujoco_py`` for one exception type. The interpreter used:

    python3 -m venv PEER && PEER/bin/pip install robosuite==1.4.1 mujoco==3.1.6 'numpy<2' \\
        'opencv-python-headless<4.11' h5py
    # robomimic and torch from ds4d's .venv, after PEER's own packages:
    SITE=PEER/lib/python3.11/site-packages
    echo $PWD/.venv/lib/python3.11/site-packages > $SITE/zz_ds4d.pth
    # robomimic 0.3.0's env_robosuite imports mujoco_py.builder.MujocoException only:
    mkdir $SITE/mujoco_py && echo 'from . import builder' > $SITE/mujoco_py/__init__.py
    echo 'class MujocoException(Exception): pass' > $SITE/mujoco_py/builder.py

    MUJOCO_GL=egl PEER/bin/python tests/peers/robosuite/lift_expert_dataset.py OUT.hdf5 [N]
    MUJOCO_GL=egl PEER/bin/python -m robomimic.scripts.train --config CONFIG.json
"""

import json
import sys

import h5py
import numpy as np
import robosuite as suite
import robosuite.utils.transform_utils as T

KEYS = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
POS_SCALE_M = 0.05  # OSC_POSE's output_max for a +1 position action
ROT_SCALE_RAD = 0.5  # and for a +1 rotation action
MAX_STEPS = 300
SUCCESS_HOLD_STEPS = 10


def toward(goal: np.ndarray, eef: np.ndarray, speed: float) -> np.ndarray:
    """ds4d's expert rule: 0.6 of the remaining error per step, capped at ``speed``."""
    return np.clip((goal - eef) / POS_SCALE_M * 0.6, -speed, speed)


def yaw_of(quat_xyzw: np.ndarray) -> float:
    m = T.quat2mat(quat_xyzw)
    return float(np.arctan2(m[1, 0], m[0, 0]))


def yaw_error(target: float, current: float, period: float = np.pi / 2) -> float:
    """The turn to the nearest of the cube's faces, in (-period / 2, period / 2]."""
    e = (target - current) % period
    return e - period if e > period / 2 else e


def demo(env, seed: int):
    """One episode of the plan from ``seed``: (observations, actions) if it succeeded."""
    np.random.seed(seed)
    obs = env.reset()
    phase, phase_steps = 0, 0
    rec = {k: [] for k in KEYS}
    actions = []
    held = 0
    for _ in range(MAX_STEPS):
        eef, cube = obs["robot0_eef_pos"], obs["cube_pos"]
        if phase == 0:
            goal, grip = cube + np.array([0.0, 0.0, 0.08]), -1.0
            if np.linalg.norm(goal - eef) < 0.01:
                phase, phase_steps = 1, 0
        elif phase == 1:
            goal, grip = cube.copy(), -1.0
            if np.linalg.norm(goal - eef) < 0.004:
                phase, phase_steps = 2, 0
        elif phase == 2:
            goal, grip = cube.copy(), 1.0
            if phase_steps >= 8:
                phase, phase_steps = 3, 0
        else:
            goal, grip = np.array([eef[0], eef[1], 1.0]), 1.0
        phase_steps += 1
        speed = 0.5 if phase <= 2 else 1.0
        action = np.zeros(7)
        action[:3] = toward(goal, eef, speed)
        turn = yaw_error(yaw_of(obs["cube_quat"]), yaw_of(obs["robot0_eef_quat"]))
        action[5] = np.clip(turn / ROT_SCALE_RAD * 0.6, -speed, speed)
        action[6] = grip
        for k in KEYS:
            rec[k].append(obs["object-state"] if k == "object" else obs[k])
        actions.append(action)
        obs, _, _, _ = env.step(action)
        held = held + 1 if env._check_success() else 0
        if held >= SUCCESS_HOLD_STEPS:
            return {k: np.array(v) for k, v in rec.items()}, np.array(actions)
    return None


def main() -> None:
    out_path = sys.argv[1]
    n_demos = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    env_kwargs = dict(
        controller_configs=suite.load_controller_config(default_controller="OSC_POSE"),
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        reward_shaping=False,
        control_freq=20,
        ignore_done=True,
    )
    env = suite.make("Lift", robots="Panda", **env_kwargs)
    demos, seed = [], 0
    while len(demos) < n_demos:
        result = demo(env, seed)
        seed += 1
        if result is not None:
            demos.append(result)
    lengths = [len(a) for _, a in demos]
    print(f"{len(demos)} demos from {seed} attempts, mean {np.mean(lengths):.1f} steps")
    with h5py.File(out_path, "w") as f:
        data = f.create_group("data")
        for i, (rec, actions) in enumerate(demos):
            g = data.create_group(f"demo_{i}")
            for k in KEYS:
                g.create_dataset(f"obs/{k}", data=rec[k])
                # each step's successor (the last step's is itself)
                g.create_dataset(f"next_obs/{k}", data=np.concatenate([rec[k][1:], rec[k][-1:]]))
            n = len(actions)
            g.create_dataset("actions", data=actions)
            g.create_dataset("rewards", data=np.r_[np.zeros(n - 1), 1.0])
            g.create_dataset("dones", data=np.r_[np.zeros(n - 1), 1].astype(np.int64))
            g.attrs["num_samples"] = n
        data.attrs["total"] = sum(lengths)
        data.attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "type": 1, "env_kwargs": {"robots": ["Panda"], **env_kwargs}}
        )
        names = [f"demo_{i}" for i in range(len(demos))]
        valid = names[::10]
        train = [d for d in names if d not in set(valid)]
        f.create_dataset("mask/train", data=np.array(train, "S"))
        f.create_dataset("mask/valid", data=np.array(valid, "S"))
    print(f"wrote {out_path}: {sum(lengths)} samples")


if __name__ == "__main__":
    main()
